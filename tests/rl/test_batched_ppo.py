"""Batched PPO: advantage recursion, loss, the trainer's bookkeeping, learning."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agents import policies, torch_policy
from agents.policies import load_policy
from agents.torch_policy import ACTOR_FILE, TorchPolicy
from train.learn import batched_ppo as bp
from train.speed import ppo_cases
from train.speed import registry as speed_registry

#: A small trainer: 8 copies, 8 steps per rollout, episodes of 0.1 s (5 steps).
TINY: dict[str, Any] = {
    "scenario": "nominal",
    "num_envs": 8,
    "n_steps": 8,
    "episode_seconds": 0.1,
    "total_steps": 1,
    "hidden": (16,),
    "critic_hidden": (16,),
    "stagger": False,
}


def _naive_gae(
    rew: Any, val: Any, nxt: Any, done: Any, term: Any, gamma: float, lam: float
) -> np.ndarray:
    """Per-stream recursion written from the definition (the reference)."""
    t_len, m = rew.shape
    adv = np.zeros((t_len, m))
    for j in range(m):
        last = 0.0
        for t in reversed(range(t_len)):
            boot = 0.0 if term[t, j] else gamma * nxt[t, j]
            delta = rew[t, j] + boot - val[t, j]
            last = delta + (0.0 if done[t, j] else gamma * lam * last)
            adv[t, j] = last
    return adv


def _random_batch(seed: int, t_len: int = 12, m: int = 7) -> tuple[Any, ...]:
    rng = np.random.default_rng(seed)
    rew, val, nxt = (rng.normal(size=(t_len, m)) for _ in range(3))
    done = rng.random((t_len, m)) < 0.2
    term = done & (rng.random((t_len, m)) < 0.5)
    return rew, val, nxt, done, term


def test_gae_matches_the_definition_and_torchrl() -> None:
    rew, val, nxt, done, term = _random_batch(3)
    r, v, n, d, e = (torch.as_tensor(a) for a in (rew, val, nxt, done, term))
    adv, target = bp.gae(r, v, n, d, e, 0.97, 0.9)
    ref = _naive_gae(rew, val, nxt, done, term, 0.97, 0.9)
    np.testing.assert_allclose(adv.numpy(), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(target.numpy(), ref + val, rtol=1e-12)
    functional = pytest.importorskip("torchrl.objectives.value.functional")

    def tr(a: np.ndarray) -> torch.Tensor:  # torchrl: (..., T, 1)
        return torch.as_tensor(a.T[..., None])

    adv_t, _ = functional.generalized_advantage_estimate(
        0.97, 0.9, tr(val), tr(nxt), tr(rew), tr(done), tr(term)
    )
    # torchrl casts its masks to float32: agreement to float32 precision
    np.testing.assert_allclose(adv_t[..., 0].numpy().T, ref, rtol=1e-5, atol=1e-5)


def test_gae_bootstraps_time_limits_but_not_terminations() -> None:
    rew = torch.tensor([[1.0, 1.0]])
    val = torch.zeros(1, 2)
    nxt = torch.full((1, 2), 10.0)
    done = torch.tensor([[True, True]])
    term = torch.tensor([[False, True]])
    adv, _ = bp.gae(rew, val, nxt, done, term, 0.5, 0.9)
    assert adv.tolist() == [[1.0 + 0.5 * 10.0, 1.0]]


def test_ppo_loss_is_the_clipped_surrogate() -> None:
    old = torch.zeros(3)
    logp = torch.log(torch.tensor([1.5, 0.5, 1.1]))  # ratios 1.5, 0.5, 1.1
    adv = torch.tensor([2.0, -1.0, 1.0])
    loss = bp.ppo_loss(logp, old, adv, torch.ones(3), 0.2)
    # min(1.5*2, 1.2*2) = 2.4; min(0.5*-1, 0.8*-1) = -0.8; min(1.1, 1.1) = 1.1
    assert math.isclose(float(loss), -(2.4 - 0.8 + 1.1) / 3, rel_tol=1e-6)
    masked = bp.ppo_loss(logp, old, adv, torch.tensor([0.0, 1.0, 0.0]), 0.2)
    assert math.isclose(float(masked), 0.8, rel_tol=1e-6)


def test_running_stats_equal_the_moments_of_all_batches() -> None:
    rng = np.random.default_rng(0)
    parts = [rng.normal(2.0, 3.0, size=(n, 4)) for n in (5, 17, 1, 40)]
    stats = bp.RunningStats(4)
    for part in parts:
        stats.update(part)
    whole = np.concatenate(parts)
    np.testing.assert_allclose(stats.mean, whole.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(stats.var, whole.var(axis=0), rtol=1e-12)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("critic", "global"),
        ("num_envs", 0),
        ("gamma", 1.5),
        ("reward", "quadratic"),
        ("input_norm", "batch"),
        ("hidden", (64, 0)),
        ("eval_seeds", (3, 100)),
        ("seed_offset", 0),
        ("episode_seconds", -1.0),
        ("learn_std", 1),
        ("scenario", "nope"),
        ("tv_weight_by_kind", (("boat", 1.0),)),
        ("tv_weight_by_kind", (("ugv", -1.0),)),
        ("tv_weight_by_kind", (("ugv", 1.0), ("ugv", 2.0))),
    ],
)
def test_config_rejects_bad_fields_by_name(field: str, value: Any) -> None:
    kwargs: dict[str, Any] = {field: value}
    with pytest.raises(ValueError, match=f"BatchedPPOConfig.{field}"):
        bp.BatchedPPOConfig(**kwargs)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("input_scales", (("xi", 0.0),)),
        ("input_scales", (("xi", 0.1), ("xi", 0.2))),
        ("input_scales", "xi"),
        ("input_symlog", ("xi", "xi")),
    ],
)
def test_fixed_scales_reject_bad_pairs_by_name(field: str, value: Any) -> None:
    with pytest.raises(ValueError, match=f"BatchedPPOConfig.{field}"):
        bp.BatchedPPOConfig(input_norm="fixed", **{field: value})


#: The learner view of the recipe tests: the tiny trainer's with the local features.
FEATURED = {
    **TINY,
    "policy_entries": ("kind", "xi", "xi_rate", "y_rate"),
    "input_norm": "fixed",
}


def test_fixed_scales_divide_named_blocks_and_symlog_compresses() -> None:
    cfg = bp.BatchedPPOConfig(
        **FEATURED,
        input_scales=(("xi", 0.001), ("xi_rate", 0.01)),
        input_symlog=("xi",),
    )
    trainer = bp.BatchedPPO(cfg)
    trainer.iterate()
    pin = trainer.policy_input
    i, r = pin.offset("xi"), pin.offset("xi_rate")
    scale = trainer.actor.obs_scale.numpy()
    assert scale[i] == pytest.approx(0.001)
    assert scale[r] == pytest.approx(0.01)
    assert (scale[: pin.offset("xi")] == 1.0).all()  # the kind one-hot: raw
    assert (trainer.actor.obs_loc.numpy() == 0.0).all()  # fixed: no shift
    obs = torch.zeros(3, pin.size)
    obs[:, i] = torch.tensor([0.001, -1.0, 0.0])
    obs[:, r] = 0.05
    z = trainer.actor.normalise(obs)
    expect = [math.log(2.0), -math.log(1001.0), 0.0]
    np.testing.assert_allclose(z[:, i].numpy(), expect, rtol=1e-6)
    np.testing.assert_allclose(z[:, r].numpy(), 5.0, rtol=1e-6)  # linear
    # the critic reads the same transform of the policy input
    assert torch.equal(trainer._critic_symlog[: pin.size], trainer.actor.obs_symlog)


def test_fixed_scales_name_an_unknown_block_before_training() -> None:
    cfg = bp.BatchedPPOConfig(**FEATURED, input_scales=(("xi_int", 0.1),))
    with pytest.raises(ValueError, match=r"input_scales.*xi_int"):
        bp.BatchedPPO(cfg)


def test_symlog_bundle_round_trip_acts_like_the_torch_actor(tmp_path: Path) -> None:
    cfg = bp.BatchedPPOConfig(
        **FEATURED, input_scales=(("xi", 0.001),), input_symlog=("xi", "xi_rate")
    )
    trainer = bp.BatchedPPO(cfg)
    trainer.iterate()
    obs = trainer.binding.build(trainer.stepper.reset([7] * 8))
    with torch.no_grad():
        mean = trainer.actor(torch.from_numpy(obs.reshape(-1, obs.shape[-1])))
    want = np.clip(mean.numpy().astype(np.float64), -1, 1).reshape(8, 5, -1)
    pol = trainer.policy()
    np.testing.assert_allclose(pol.act(obs), want, atol=1e-5)
    back = load_policy(pol.save(tmp_path / "b"))
    assert isinstance(back, TorchPolicy)
    assert back.obs_symlog is not None
    np.testing.assert_array_equal(back.obs_symlog, trainer.actor.obs_symlog.numpy())
    np.testing.assert_array_equal(back.act(obs), pol.act(obs))


def test_log_xi_reward_is_the_log_of_the_measured_consensus_error() -> None:
    cfg = bp.BatchedPPOConfig(
        **{**FEATURED, "input_norm": "none"},
        reward="log_xi",
        log_eps0=0.002,
        reward_norm=False,
        tv_weight_by_kind=(),
    )
    trainer = bp.BatchedPPO(cfg)
    batch = trainer.collect()
    obs = batch["obs"].numpy()
    i = trainer.policy_input.offset("xi")
    # the reward of step t is that of the inputs after it: those of step t + 1
    # inside an episode (episodes of 5 steps here)
    got = batch["reward"].numpy()[:3]
    want = -np.log1p((obs[1:4, :, i] / 0.002) ** 2)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_log_xi_reward_needs_the_xi_feature() -> None:
    cfg = bp.BatchedPPOConfig(
        **{**TINY, "policy_entries": ("kind", "y")},
        reward="log_xi",
        options=dataclasses.replace(bp.DEFAULT_OPTIONS, features=("y_rate",)),
    )
    with pytest.raises(ValueError, match=r"BatchedPPOConfig\.reward"):
        bp.BatchedPPO(cfg)


def test_tv_weights_charge_each_kind_its_command_changes() -> None:
    base = {**FEATURED, "input_norm": "none", "reward_norm": False}
    plain = bp.BatchedPPO(bp.BatchedPPOConfig(**base, tv_weight_by_kind=()))
    tv = bp.BatchedPPO(bp.BatchedPPOConfig(**base, tv_weight_by_kind=(("quad", 2.0),)))
    a, b = plain.collect(), tv.collect()  # same seeds: the same actions
    np.testing.assert_array_equal(a["act"].numpy(), b["act"].numpy())
    loss = (a["reward"] - b["reward"]).numpy().reshape(8, 8, 5)
    kinds = [ag.kind for ag in plain.scenario.agents]
    for j, kind in enumerate(kinds):
        if kind == "quad":
            assert (loss[..., j] >= 0).all()
            assert loss[..., j].max() > 0
        else:
            np.testing.assert_allclose(loss[..., j], 0.0, atol=1e-6)


def test_episodes_end_at_the_limit_and_bootstrap_there() -> None:
    trainer = bp.BatchedPPO(bp.BatchedPPOConfig(**TINY))
    batch = trainer.collect()
    steps = trainer.episode_steps
    assert steps == 5
    ends = batch["done"].numpy()
    # every copy ends after steps 5 (index 4) of its first episode, nowhere else
    assert ends[steps - 1].all()
    assert ends.sum() == ends.shape[1]
    assert not batch["term"].any()
    # the value after the last step of an episode is the bootstrap of its true
    # last observation, not of the reset one
    boot = batch["next_value"][steps - 1]
    fresh = batch["value"][steps]
    assert not torch.allclose(boot, fresh)


def test_staggered_episodes_end_at_spread_steps() -> None:
    cfg = bp.BatchedPPOConfig(**{**TINY, "num_envs": 32, "stagger": True})
    trainer = bp.BatchedPPO(cfg)
    batch = trainer.collect()
    first_end = batch["done"].numpy()[:, :: trainer.n_agents].argmax(axis=0)
    assert len(set(first_end.tolist())) > 1


def test_central_critic_reads_the_state_and_the_actor_does_not() -> None:
    cfg = bp.BatchedPPOConfig(**{**TINY, "critic": "central"})
    trainer = bp.BatchedPPO(cfg)
    p = trainer.policy_input.size
    assert trainer.critic_dim == p + trainer.state_layout.size
    first = trainer.actor.body[0]
    assert first.in_features == p
    batch = trainer.collect()
    # the state part differs between agents' copies only by copy, not by agent
    state = batch["cin"][:, :, p:].reshape(cfg.n_steps, cfg.num_envs, 5, -1)
    assert torch.equal(state[:, :, 0], state[:, :, 4])
    assert trainer.policy().kind == "mappo"


def test_same_seed_same_training() -> None:
    def run() -> list[np.ndarray]:
        trainer = bp.BatchedPPO(bp.BatchedPPOConfig(**TINY))
        trainer.iterate()
        trainer.iterate()
        return [w for pair in trainer.policy().layers for w in pair]

    a, b = run(), run()
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_bundle_round_trip_acts_like_the_torch_actor(tmp_path: Path) -> None:
    trainer = bp.BatchedPPO(bp.BatchedPPOConfig(**TINY))
    trainer.iterate()
    pol = trainer.policy({"note": "tiny"})
    obs = trainer.binding.build(trainer.stepper.reset([7] * 8))
    with torch.no_grad():
        mean = trainer.actor(torch.from_numpy(obs.reshape(-1, obs.shape[-1])))
    want = np.clip(mean.numpy().astype(np.float64), -1, 1).reshape(8, 5, -1)
    np.testing.assert_allclose(pol.act(obs), want, atol=1e-5)
    pol.save(tmp_path / "b")
    assert torch_policy.BUNDLE_META == policies.BUNDLE_META
    back = load_policy(tmp_path / "b")
    assert isinstance(back, TorchPolicy)
    assert back.kind == "ppo"
    assert back.period == 10
    assert back.info == {"note": "tiny"}
    np.testing.assert_array_equal(back.act(obs), pol.act(obs))


def test_bundle_load_names_what_is_wrong(tmp_path: Path) -> None:
    trainer = bp.BatchedPPO(bp.BatchedPPOConfig(**TINY))
    root = trainer.policy().save(tmp_path / "b")
    (root / ACTOR_FILE).unlink()
    with pytest.raises(ValueError, match=ACTOR_FILE):
        TorchPolicy.load(root)
    trainer.policy().save(root)
    arrays = dict(np.load(root / ACTOR_FILE))
    arrays["w0"] = arrays["w0"][:, :-1]  # no longer the policy input's size
    np.savez(root / ACTOR_FILE, **arrays)
    with pytest.raises(ValueError, match=r"layers\[0\]"):
        TorchPolicy.load(root)


def test_batched_speed_cases_are_registered_and_run() -> None:
    for key in ("ppo_batched", "ppo_zero_cost_batched"):
        assert key in ppo_cases.PPO_CASES
        assert not speed_registry.CASES[key].default
    assert "ppo_batched_vs_zero_cost" in speed_registry.TARGETS
    loop = ppo_cases._BatchedPPOLoop(True, {**TINY, "scenario": "default"}, 0)
    assert loop.units_per_step == 8 * 8 * 5
    loop.run(2)
    assert loop.trainer.iterations == 2


#: Learning check of the shipped recipe (the trainer's defaults, without the CAPS
#: term, which slows the first metres): budget (agent-steps) and the factor by
#: which the validation RMS of the deterministic actor must fall from the
#: untrained one's on ``default`` (5 agents, 40 s, window [20, 40] s). Measured on
#: the dev box (seed 7, seeds 100-101): 3.22 -> 0.267 m (x 0.083) at 2.05M
#: agent-steps (71 s at load 5); at 1.06M the same run was still in the early
#: drift (10.3 m): the budget is the smaller of the two measured, and the factor
#: leaves a margin of 3 on the measured one.
LEARN_STEPS = 2_000_000
LEARN_FACTOR = 0.25


@pytest.mark.slow
def test_training_lowers_validation_rms_by_a_factor() -> None:
    cfg = bp.BatchedPPOConfig(
        scenario="default",
        total_steps=LEARN_STEPS,
        caps_temporal=0.0,
        eval_seeds=(100, 101),
        eval_every=0,
        seed=7,
    )
    res = bp.train(cfg)
    first, last = res.history[0], res.history[-1]
    assert last["diverged"] == 0
    assert res.best.info["agent_steps"] >= LEARN_STEPS
    assert last["rms_mean"] <= LEARN_FACTOR * first["rms_mean"], (first, last)
