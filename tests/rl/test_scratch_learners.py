"""Scratch learners: SAC and the centralised-critic PPO (MAPPO-style).

The fairness rules are checked on the real networks: the MAPPO actor's output does
not depend on the state part of its observation; the policy input refuses the
privileged state block; bundles of every scratch kind save, load and act the same.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from conftest import short_scenario

from agents import LearnedPolicy, rollout_learned
from agents.mappo import CentralCriticPolicy, CriticStateStepper
from agents.policy_input import PolicyInput, entries_of
from agents.sac import build_sac
from agents.sb3_build import build_ppo, make_vec_env
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import StateLayout
from train.learn.config import LEARNER_PRESET, PPOConfig, SACConfig, TrainConfig

OPTS = LEARNER_PRESET


def _ppo_kwargs(kind: str) -> dict:
    cfg = TrainConfig(kind=kind, ppo=PPOConfig(n_steps=16, batch_size=40, n_epochs=1))
    return dataclasses.asdict(cfg.resolved().ppo)


def _mappo(scn, copies: int = 1):
    venv, pin = make_vec_env("mappo", scn, copies, options=OPTS, critic_state=True)
    model = build_ppo(venv, "mappo", _ppo_kwargs("mappo"), 0, actor_dim=pin.size)
    return venv, pin, model


def test_mappo_observation_is_policy_input_then_state() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.1)
    venv, pin, _ = _mappo(scn, 2)
    obs = venv.reset()
    state = StateLayout.for_scenario(scn)
    assert obs.shape == (2 * scn.size, pin.size + state.size)
    np.testing.assert_array_equal(obs[:, pin.size :], np.repeat(venv.state(), 5, 0))


def test_mappo_actor_output_does_not_depend_on_the_state_part() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.1)
    venv, pin, model = _mappo(scn)
    policy = model.policy
    assert isinstance(policy, CentralCriticPolicy)
    with torch.no_grad():  # train the weights away from zero first: a real test
        for p in policy.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    obs = torch.as_tensor(venv.reset())
    other = obs.clone()
    other[:, pin.size :] = torch.randn_like(other[:, pin.size :]) * 100.0
    with torch.no_grad():
        a1 = policy.get_distribution(obs).distribution.mean
        a2 = policy.get_distribution(other).distribution.mean
        v1, v2 = policy.predict_values(obs), policy.predict_values(other)
    torch.testing.assert_close(a1, a2, rtol=0, atol=0)
    assert not torch.allclose(v1, v2)  # the critic reads the state
    first = policy.mlp_extractor.policy_net[0]
    assert first.in_features == pin.size  # no weight could reach the state


def test_policy_input_refuses_the_privileged_state_block() -> None:
    scn = short_scenario("default", 1.0)
    venv, pin = make_vec_env("ppo", scn, 1, options=OPTS)
    stepper = CriticStateStepper(venv.core)
    with pytest.raises(ValueError, match="privileged"):
        PolicyInput.for_source(("policy_input", "state"), entries_of(stepper), scn)
    bad = dataclasses.replace(
        pin,
        entries=(*pin.entries, "state"),
        widths=(*pin.widths, 1),
        per_neighbour=(*pin.per_neighbour, False),
    )
    with pytest.raises(ValueError, match="privileged"):
        bad.bind(entries_of(stepper), scn)


def test_env_observation_has_no_privileged_block() -> None:
    scn = short_scenario("default", 1.0)
    from masenv.clients.learner_view import LearnerStepper

    view = LearnerStepper(BatchedCore(scn, 1), OPTS)
    assert not any(e.privileged for e in entries_of(view))


@pytest.mark.parametrize("kind", ["sac", "mappo", "ppo"])
def test_scratch_bundles_round_trip_and_act_identically(kind, tmp_path) -> None:
    scn = short_scenario("default", 0.4, x0_std=0.1)
    if kind == "sac":
        venv, pin = make_vec_env("sac", scn, 1, options=OPTS)
        kw = SACConfig(learning_starts=10, batch_size=8).sb3_kwargs()
        kw.update(gamma=0.99, log_std_init=-1.0)
        model = build_sac(venv, kw, 0)
        model.learn(40)
    elif kind == "mappo":
        venv, pin, model = _mappo(scn)
        model.learn(16)
    else:
        venv, pin = make_vec_env("ppo", scn, 1, options=OPTS)
        model = build_ppo(venv, "ppo", _ppo_kwargs("ppo"), 0)
        model.learn(16)
    pol = LearnedPolicy.from_training(
        model, venv, kind, "default", None, pin, options=OPTS
    )
    pol.save(tmp_path / "b")
    back = LearnedPolicy.load(tmp_path / "b")
    assert back.kind == kind
    assert back.options == OPTS
    r1 = rollout_learned(pol, scn, [7, 8], 0.4)
    r2 = rollout_learned(back, scn, [7, 8], 0.4)
    np.testing.assert_array_equal(r1.u, r2.u)
    assert not np.allclose(r1.u, 0.0)


def test_learned_rollout_uses_the_policy_command_scale() -> None:
    scn = short_scenario("default", 0.2, x0_std=0.0)
    venv, pin = make_vec_env("ppo", scn, 1, options=LearnerOptions(command_scale=0.5))
    model = build_ppo(venv, "ppo", _ppo_kwargs("ppo"), 0)
    pol = LearnedPolicy.from_training(
        model,
        venv,
        "ppo",
        "default",
        None,
        pin,
        options=LearnerOptions(command_scale=0.5),
    )
    ro = rollout_learned(pol, scn, [0], 0.2)
    assert np.abs(ro.u).max() <= 0.5 + 1e-12
