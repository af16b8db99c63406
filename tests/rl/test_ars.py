"""ARS over the linear per-kind policy: it learns, it is deterministic, its bundle
round-trips and the bench runs it as the ``ars`` row."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.learned_rollout import rollout_learned
from agents.linear_policy import LinearPolicy, linear_actions
from agents.policies import load_policy
from masenv import scenarios
from train.bench import cli as bench_cli
from train.bench import pipeline
from train.bench import settings as bench_settings
from train.learn.ars import (
    DIVERGED_COST,
    ArsConfig,
    config_from_args,
    episode_cost,
    train,
)

#: A small task: 6 s episodes, 4 directions, 1 seed each (8 envs per batch).
SMALL = {
    "horizon": 6.0,
    "directions": 4,
    "top": 2,
    "seeds_per_direction": 1,
    "eval_every": 4,
    "val_seeds": (100, 101),
}


@pytest.fixture(scope="module")
def small_run():
    return train(ArsConfig(iterations=12, **SMALL))


def test_ars_improves_the_small_task_cost(small_run) -> None:
    """From the zero policy (no command) the validation cost falls by at least 0.5,
    i.e. the geometric-mean RMS shrinks by e^0.5 = 1.6x or more."""
    hist = small_run.history
    assert hist[0]["iteration"] == 0
    assert hist[-1]["iteration"] == 12
    start, best = hist[0]["cost"], min(h["cost"] for h in hist)
    assert best <= start - 0.5, [h["cost"] for h in hist]
    assert small_run.policy.info["validation"]["cost"] == best
    assert small_run.env_steps == 12 * 8 * 300 + 4 * 2 * 300


def test_same_seed_same_bits_other_seed_other_weights() -> None:
    a = train(ArsConfig(iterations=2, **SMALL))
    b = train(ArsConfig(iterations=2, **SMALL))
    c = train(ArsConfig(iterations=2, seed=1, **SMALL))
    assert np.array_equal(a.policy.weights, b.policy.weights)
    assert np.array_equal(a.policy.obs_std, b.policy.obs_std)
    assert [h["cost"] for h in a.history] == [h["cost"] for h in b.history]
    assert not np.array_equal(a.policy.weights, c.policy.weights)


def test_bundle_round_trip_acts_identically(small_run, tmp_path) -> None:
    pol = small_run.policy
    path = pol.save(tmp_path / "ars")
    back = load_policy(path)
    assert isinstance(back, LinearPolicy)
    assert np.array_equal(back.weights, pol.weights)
    assert back.options == pol.options
    assert back.policy_input == pol.policy_input
    rng = np.random.default_rng(3)
    obs = rng.normal(size=(2, 5, pol.policy_input.size))
    start = pol.policy_input.offset("kind")
    obs[..., start : start + 3] = 0.0
    obs[..., start] = 1.0  # every agent of the first kind
    np.testing.assert_array_equal(back.act(obs), pol.act(obs))
    meta = json.loads((path / "policy.json").read_text())
    assert meta["learner_options"]["inverse_dead_band"] == 1e-2
    del meta["weights"]
    (path / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="weights"):
        LinearPolicy.load(path)


def test_linear_actions_against_a_loop() -> None:
    rng = np.random.default_rng(0)
    x, w = rng.normal(size=(3, 4)), rng.normal(size=(3, 1, 5))
    mu, sd = rng.normal(size=(3, 4)), rng.uniform(0.5, 2, (3, 4))
    want = [
        np.clip(w[i, 0, :4] @ ((x[i] - mu[i]) / sd[i]) + w[i, 0, 4], -1, 1)
        for i in range(3)
    ]
    np.testing.assert_allclose(linear_actions(x, w, mu, sd)[:, 0], want)


def test_episode_cost_and_divergence() -> None:
    rms = np.array([[1e-3, 1e-2], [1.0, 1.0]])
    tv = np.array([[10.0, 0.0], [0.0, 0.0]])
    c = episode_cost(rms, tv, np.array([False, True]), 0.1, 10.0)
    assert c[0] == pytest.approx(np.log([1e-3, 1e-2]).mean() + 0.1 * np.log(2) / 2)
    assert c[1] == DIVERGED_COST


def test_bench_loads_and_runs_the_ars_row(small_run, tmp_path) -> None:
    path = small_run.policy.save(tmp_path / "ars")
    assert bench_cli.policy_args([str(path)]) == {"ars": str(path)}
    cfg = bench_settings.BenchConfig(
        scenario="default",
        controllers=("ars",),
        policies={"ars": str(path)},
        seeds=(0,),
        horizon=2.0,
        progress=False,
        figures=False,
    )
    doc, rolls = pipeline.run(cfg)
    assert set(doc["controllers"]) == {"ars"}
    # its tuning record: the budget to the selected checkpoint at the 20 ms RL step
    rec = doc["controllers"]["ars"]["tuning"]
    steps = small_run.policy.info["validation"]["env_steps"]
    assert rec["budget_env_s"] == pytest.approx(steps * 0.02)
    assert rec["budget_agent_steps"] == steps * 5
    assert rec["selection_seeds"] == [100, 101]
    assert rolls["ars"].y.shape == (1, 1001, 5)
    # the bench's rollout is the policy's own learned rollout
    ro = rollout_learned(small_run.policy, "default", [0], horizon=2.0)
    np.testing.assert_array_equal(ro.u, rolls["ars"].u)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("top", 5),
        ("iterations", 0),
        ("noise", 0.0),
        ("features", ("bogus",)),
        ("val_seeds", (1000,)),
        ("inverse_dead_band", 0.0),
        ("scenario", "nope"),
        ("tv_weight_by_kind", (("boat", 1.0),)),
        ("tv_weight_by_kind", (("quad", -1.0),)),
        ("tv_weight_by_kind", (("quad", 1.0), ("quad", 2.0))),
        ("tv_weight_by_kind", "quad"),
        ("feature_scales", (("xi", 0.1),)),  # V2-t (the default) learns them
    ],
)
def test_config_rejects_bad_values_by_name(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        ArsConfig(**{"directions": 4, "top": 2, field: value})


def test_per_agent_tv_weights_enter_the_cost_per_agent() -> None:
    """A per-agent weight vector weighs each agent's TV term by its own weight."""
    rms = np.array([[1e-3, 1e-2]])
    tv = np.array([[10.0, 30.0]])
    c = episode_cost(rms, tv, np.array([False]), np.array([0.0, 2.0]), 10.0)
    want = np.log([1e-3, 1e-2]).mean() + (0.0 * np.log(2) + 2.0 * np.log(4)) / 2
    assert c[0] == pytest.approx(want)
    scalar = episode_cost(rms, tv, np.array([False]), 0.5, 10.0)
    vector = episode_cost(rms, tv, np.array([False]), np.array([0.5, 0.5]), 10.0)
    assert scalar[0] == pytest.approx(vector[0])


def test_tv_weight_by_kind_from_set_overrides_only_its_kind() -> None:
    """``--set tv_weight_by_kind=...`` weighs the quadrotors only; the others keep
    ``tv_weight``; the pairs round-trip through the JSON config."""
    import argparse

    args = argparse.Namespace(
        set=['tv_weight_by_kind=[["quad", 1.5]]', "tv_weight=0.2"],
        seed=None,
        scenario=None,
        horizon=None,
    )
    cfg = config_from_args(args)
    assert cfg.tv_weight_by_kind == (("quad", 1.5),)
    scen = scenarios.resolve("default")
    want = [1.5 if a.kind == "quad" else 0.2 for a in scen.agents]
    np.testing.assert_array_equal(cfg.tv_weights(scen), want)
    assert set(cfg.tv_weights(scen)) == {0.2, 1.5}
    data = json.loads(json.dumps(cfg.to_dict()))
    assert (
        ArsConfig(
            **{
                **data,
                "features": tuple(data["features"]),
                "val_seeds": tuple(data["val_seeds"]),
            }
        )
        == cfg
    )


@pytest.mark.parametrize(
    "value",
    [
        (("nb_rate", 0.1),),  # not a feature of the run
        (("xi", 0.0),),
        (("xi", 0.1), ("xi", 0.2)),
        "xi",
    ],
)
def test_feature_scales_rejected_by_name(value: object) -> None:
    with pytest.raises(ValueError, match="feature_scales"):
        ArsConfig(normalize=False, feature_scales=value)


def test_v1_feature_scales_divide_the_named_inputs() -> None:
    """V1-t with ``xi`` scaled by 0.1: the bundle's statistics are 0.1 on the xi
    column and 1 elsewhere, and the policy's action is W [x / scale; 1]."""
    res = train(
        ArsConfig(iterations=1, normalize=False, feature_scales=(("xi", 0.1),), **SMALL)
    )
    pol = res.policy
    col = pol.policy_input.entries.index("xi")
    assert np.all(pol.obs_std[:, col] == 0.1)
    assert np.all(np.delete(pol.obs_std, col, axis=1) == 1.0)
    assert np.all(pol.obs_mean == 0.0)
    w = np.zeros_like(pol.weights)
    w[:, 0, col] = 0.05
    pol.weights = w
    obs = np.zeros((1, 5, pol.policy_input.size))
    start = pol.policy_input.offset("kind")
    obs[..., start] = 1.0
    obs[..., pol.policy_input.offset("xi")] = 1.0
    np.testing.assert_allclose(pol.act(obs)[..., 0], 0.5)  # 0.05 * 1.0 / 0.1
