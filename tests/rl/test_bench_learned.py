"""The shipped learned policies plug into ``masenv bench``."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper_types_scenario

from agents import LearnedPolicy, rollout_learned
from agents.policies import load_policy
from train.bench import bundles, pipeline
from train.bench import cli as bench_cli
from train.bench import settings as bench_settings


@pytest.mark.parametrize("scenario", ["default", "backlash-mismatch"])
def test_shipped_models_exist_and_are_small(scenario: str) -> None:
    # ppo and ppo-residual ship for both, the linear ARS policy for default; the
    # sac and mappo rows exist (LEARNED) but no sac or mappo model ships (the best
    # scratch network learner is PPO)
    shipped = {"ppo", "ppo-residual"} | ({"ars"} if scenario == "default" else set())
    assert set(bundles.available_learned(scenario)) == shipped
    for kind in bundles.available_learned(scenario):
        path = bundles.policy_path(scenario, kind)
        size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        assert size < 5 * 2**20, (path, size)
        assert (path / "PROVENANCE.md").exists()


@pytest.mark.slow
def test_bench_learned_rows_short_run(tmp_path: object) -> None:
    cfg = bench_settings.BenchConfig(
        scenario="backlash-mismatch",
        controllers=("atcbaic", "ppo-residual"),
        seeds=(0, 1),
        horizon=12.0,
        progress=False,
        figures=False,
    )
    doc, rolls = pipeline.run(cfg)
    assert set(doc["controllers"]) == {"atcbaic", "ppo-residual"}
    for ro in rolls.values():
        assert ro.y.shape == (1, 6001, 5)  # first seed, plant-rate samples of 12 s
        assert np.isfinite(ro.y).all()
    res = doc["controllers"]["ppo-residual"]["agents"]["follower_2"]["rms"]
    assert np.isfinite(res["mean"])
    assert "rms_improvement_ppo_residual_vs_atcbaic" in doc["claims"]
    # the residual engages at 10 s: before, the row *is* ATCBAIC bit for bit (same
    # seeds, same controller); after, the shipped policy changes the command
    base, learned = rolls["atcbaic"], rolls["ppo-residual"]
    engage = round(10.0 / 2e-3)
    assert np.array_equal(learned.u[:, : engage + 1], base.u[:, : engage + 1])
    assert not np.array_equal(learned.u[:, engage + 1 :], base.u[:, engage + 1 :])


def test_policy_argument_is_routed_by_kind() -> None:
    path = str(bundles.policy_path("default", "ppo-residual"))
    assert bench_cli.policy_args([path]) == {"ppo-residual": path}
    with pytest.raises(ValueError, match="two ppo-residual"):
        bench_cli.policy_args([path, path])


@pytest.mark.parametrize("kind", ["ppo", "ppo-residual"])
def test_shipped_default_models_run_with_another_agent_count(kind: str) -> None:
    """Regression: the default model on an 8-agent scenario failed after the warm-up
    with a broadcast error; the policy input no longer depends on N."""
    policy = load_policy(bundles.policy_path("default", kind))  # torch or SB3
    assert "agent_id" not in policy.policy_input.entries
    scn = paper_types_scenario(8, fan_in=2)
    horizon = 10.2 if kind == "ppo-residual" else 0.4
    ro = rollout_learned(policy, scn, [0], horizon=horizon)
    assert ro.y.shape == (1, round(horizon / 2e-3) + 1, 8)
    assert np.isfinite(ro.y).all()
    wide = paper_types_scenario(6, fan_in=5)
    if any(policy.policy_input.per_neighbour):  # reads 4 neighbour slots
        with pytest.raises(ValueError, match="in-neighbours"):
            rollout_learned(policy, wide, [0], horizon=10.2)
    else:  # aggregates only (xi, v_star): any in-degree
        assert np.isfinite(rollout_learned(policy, wide, [0], horizon=0.4).y).all()


def _no_simulation(*args, **kwargs):
    raise AssertionError("a row was simulated before the bundle was checked")


def test_a_bundle_that_cannot_face_the_scenario_is_refused_before_any_row(
    monkeypatch,
) -> None:
    """A policy reading 4 in-neighbours on a scenario with 5 used to fail only
    after every scripted row had run, with a message not naming --policy."""
    monkeypatch.setattr("agents.rollout.rollout", _no_simulation)
    monkeypatch.setattr("train.bench.execute.run_task", _no_simulation)
    cfg = bench_settings.BenchConfig(
        scenario=paper_types_scenario(6, fan_in=5),
        controllers=("pid", "ppo-residual"),
        seeds=(100,),
        horizon=1.0,
        policies={"ppo-residual": str(bundles.policy_path("default", "ppo-residual"))},
        progress=False,
        figures=False,
    )
    with pytest.raises(bench_settings.BenchError, match="in-neighbours") as err:
        pipeline.run(cfg)
    assert err.value.option == "--policy"
    assert "cannot act on scenario" in str(err.value)


@pytest.mark.parametrize("period", ["x", 0, 2.5, True])
def test_a_bad_recorded_period_is_refused_at_load_by_name(tmp_path, period) -> None:
    import json
    import shutil

    bundle = tmp_path / "ppo"
    shutil.copytree(bundles.policy_path("default", "ppo"), bundle)
    meta = json.loads((bundle / "policy.json").read_text())
    meta["train_config"]["period"] = period
    (bundle / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(bench_settings.BenchError, match=r"train_config\.period"):
        bundles.load_checked(bundle)


def test_non_finite_network_weights_are_refused_at_load(tmp_path) -> None:
    import shutil

    import torch

    bundle = tmp_path / "ppo-residual"  # an SB3 bundle (ppo is a torch one)
    shutil.copytree(bundles.policy_path("default", "ppo-residual"), bundle)
    policy = LearnedPolicy.load(bundle)
    with torch.no_grad():
        next(policy.model.policy.parameters()).view(-1)[0] = float("nan")
    policy.model.save(bundle / "model.zip")
    with pytest.raises(bench_settings.BenchError, match="non-finite weights"):
        bundles.load_checked(bundle)


def test_a_residual_that_never_engages_is_refused_before_any_row(monkeypatch) -> None:
    """A 2 s bench of a residual that engages at 10 s used to fail after every
    scripted row had run (found running the backlash report block short)."""
    monkeypatch.setattr("agents.rollout.rollout", _no_simulation)
    monkeypatch.setattr("train.bench.execute.run_task", _no_simulation)
    cfg = bench_settings.BenchConfig(
        controllers=("pid", "ppo-residual"),
        seeds=(100,),
        horizon=2.0,
        progress=False,
        figures=False,
    )
    with pytest.raises(bench_settings.BenchError, match="engage_time") as err:
        pipeline.run(cfg)
    assert err.value.option == "--policy"
