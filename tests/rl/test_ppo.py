"""PPO bundles: zero-initialised residual, save/load round trip, rollouts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import short_scenario

import controllers
from agents import LearnedPolicy, rollout_learned
from agents.residual import ResidualConfig
from agents.rollout import rollout
from agents.sb3_build import build_ppo, critic_only, make_vec_env
from agents.scripted import ScriptedPolicy
from train.bench.scoring import bench_scenario
from train.learn.config import PPOConfig, TrainConfig


def ppo_kwargs(kind: str, **changes):
    cfg = TrainConfig(kind=kind, ppo=PPOConfig(n_steps=16, batch_size=40, n_epochs=1))
    ppo = cfg.resolved().ppo
    out = {f: getattr(ppo, f) for f in ppo.__dataclass_fields__}
    out.update(changes)
    return out


def residual_policy(engage: float = 0.2, randomise: bool = False) -> LearnedPolicy:
    res = ResidualConfig(engage_time=engage)
    venv, pin = make_vec_env("ppo-residual", short_scenario("default", 1.0), 1, res)
    model = build_ppo(venv, "ppo-residual", ppo_kwargs("residual"), seed=0)
    if randomise:
        gen = torch.Generator().manual_seed(0)
        with torch.no_grad():
            for p in model.policy.parameters():
                p.add_(0.1 * torch.randn(p.shape, generator=gen))
    policy = LearnedPolicy.from_training(
        model, venv, "ppo-residual", "default", res, pin, {"period": 10}
    )
    rng = np.random.default_rng(0)
    policy.obs_mean = rng.normal(size=venv.observation_space.shape)
    policy.obs_var = rng.uniform(0.5, 2.0, size=venv.observation_space.shape)
    return policy


def test_zero_initialised_residual_reproduces_the_base_controller() -> None:
    policy = residual_policy()
    obs = np.random.default_rng(1).normal(size=(3, 5, policy.obs_mean.shape[0]))
    assert np.array_equal(policy.act(obs), np.zeros((3, 5, 1)))
    seeds = [0, 4]
    ro = rollout_learned(policy, "backlash-mismatch", seeds, horizon=1.0)
    scn = bench_scenario("backlash-mismatch", 1.0)
    ctx = controllers.ControlContext.from_scenario(scn)
    ref = rollout(scn, ScriptedPolicy(controllers.make("atcbaic", ctx)), seeds)
    assert np.array_equal(ro.t, ref.t)
    assert np.array_equal(ro.y, ref.y)
    assert np.array_equal(ro.u, ref.u)
    assert np.array_equal(ro.w, ref.w)
    assert np.array_equal(ro.y_ref, ref.y_ref)


def test_save_load_round_trip(tmp_path) -> None:
    policy = residual_policy(randomise=True)
    obs = np.random.default_rng(2).normal(size=(2, 5, policy.obs_mean.shape[0]))
    acts = policy.act(obs)
    assert np.abs(acts).max() > 0
    path = policy.save(tmp_path / "bundle")
    loaded = LearnedPolicy.load(path)
    assert loaded.kind == "ppo-residual"
    assert loaded.scenario == "default"
    assert loaded.residual == policy.residual
    assert loaded.period == 10
    assert np.array_equal(loaded.obs_mean, policy.obs_mean)
    assert np.array_equal(loaded.act(obs), acts)
    ro1 = rollout_learned(policy, "default", [0, 1], horizon=0.6)
    ro2 = rollout_learned(loaded, "default", [0, 1], horizon=0.6)
    assert np.array_equal(ro1.y, ro2.y)
    assert np.array_equal(ro1.u, ro2.u)
    size = sum(p.stat().st_size for p in path.iterdir())
    assert size < 5e6
    with pytest.raises(ValueError, match="bundle"):
        LearnedPolicy.load(tmp_path)


def test_scratch_policy_rollout_at_plant_rate(tmp_path) -> None:
    venv, pin = make_vec_env("ppo", short_scenario("default", 1.0), 1)
    model = build_ppo(venv, "ppo", ppo_kwargs("ppo"), seed=0)
    policy = LearnedPolicy.from_training(model, venv, "ppo", "default", None, pin)
    ro = rollout_learned(policy, "default", [0, 1, 2], horizon=0.4)
    assert ro.y.shape == (3, 201, 5)  # 0.4 s / 2 ms + 1 samples
    # the command is held over each 20 ms RL period
    assert np.all(ro.u[:, 2:11] == ro.u[:, 1:2])
    loaded = LearnedPolicy.load(policy.save(tmp_path / "p"))
    assert loaded.residual is None
    assert loaded.policy_input == pin
    obs = np.random.default_rng(0).normal(size=(1, 5, pin.size)).astype(np.float32)
    assert np.array_equal(loaded.act(obs), policy.act(obs))


def test_critic_warmup_freezes_the_actor() -> None:
    venv, _ = make_vec_env(
        "ppo-residual",
        short_scenario("default", 1.0),
        1,
        ResidualConfig(engage_time=0.2),
    )
    model = build_ppo(venv, "ppo-residual", ppo_kwargs("residual"), seed=0)
    actor = [p.detach().clone() for p in model.policy.action_net.parameters()]
    actor.append(model.policy.log_std.detach().clone())
    critic = [p.detach().clone() for p in model.policy.value_net.parameters()]
    critic_only(model, True)
    model.learn(160)
    after = [p.detach() for p in model.policy.action_net.parameters()]
    after.append(model.policy.log_std.detach())
    assert all(torch.equal(a, b) for a, b in zip(actor, after, strict=True))
    assert not all(
        torch.equal(a, b)
        for a, b in zip(critic, model.policy.value_net.parameters(), strict=True)
    )
    critic_only(model, False)
    assert all(p.requires_grad for p in model.policy.parameters())
