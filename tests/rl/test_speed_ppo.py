"""``masenv speed`` PPO cases: zero-cost stepper and the PPO runner (tiny)."""

from __future__ import annotations

import numpy as np

from agents.residual import ResidualCore
from masenv import scenarios
from masenv.clients.sb3_vec_env import Sb3VecEnv
from train.speed import ppo_cases
from train.speed import registry as speed_registry


def test_ppo_cases_are_registered_but_not_default() -> None:
    for key in ppo_cases.PPO_CASES:
        assert key in speed_registry.CASES
        assert not speed_registry.CASES[key].default
    assert "ppo_vs_zero_cost" in speed_registry.TARGETS


def test_null_stepper_matches_the_residual_stepper_sizes() -> None:
    rc = ResidualCore(scenarios.get("default"), 2)
    null = ppo_cases.NullStepper(rc)
    a, b = Sb3VecEnv(core=rc), Sb3VecEnv(core=null)
    assert a.observation_space == b.observation_space
    assert a.action_space == b.action_space
    assert a.num_envs == b.num_envs == 10
    assert a.max_episode_steps == b.max_episode_steps
    obs = b.reset()
    assert obs.shape == (10, rc.layout.size + rc.n_extras)
    assert not obs.any()


def test_ppo_runner_learns_whole_rollouts() -> None:
    settings = speed_registry.BenchSettings(repeats=1, seconds=0.1)
    tiny = {"n_steps": 8, "batch_size": 40, "n_epochs": 1}
    for zero_cost in (True, False):
        runner = ppo_cases._ppo_builder(zero_cost, tiny)(settings)
        assert runner.units_per_step == 8 * 40
        runner.run(1)
        runner.run(1)
        assert runner.model.num_timesteps == 2 * 320  # type: ignore[attr-defined]


def test_ppo_ratio_target() -> None:
    value = speed_registry.TARGETS["ppo_vs_zero_cost"].value
    result = {
        "cases": {
            "ppo_residual": {"status": "ok", "rates": [90.0, 80.0, 95.0]},
            "ppo_zero_cost": {"status": "ok", "rates": [100.0, 100.0, 100.0]},
        }
    }
    assert np.isclose(value(result), 0.9)
    assert value({"cases": {}}) is None
