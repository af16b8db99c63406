"""``masenv tune inverse``: ATCBAIC's per-agent backlash inverse set from a table.

The override reproduces the oracle inverse when given the true actuators and the
designer's inverse when absent; the search space starts at the designer's and
stays in its bounds; a tiny run lowers the validation cost on ``backlash-unknown``
and the bench runs the identified row with its record; bad input is refused by
name before any work.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

import numpy as np
import pytest

import controllers
from controllers import AtcbaicParams, ControlContext
from masenv import scenarios
from train.bench import cli as bench_cli
from train.bench import pipeline
from train.bench.decompose import oracle_scenario
from train.learn import tune as tune_mod
from train.learn.tune import TuneConfig, tune
from train.learn.tune_inverse import GAP_BOUND, GAP_UNIT, SLOPE_BOUND, InverseSpace
from train.learn.tune_space import options_from_table

ROW = "atcbaic-ars-inverse"
#: The inverse of backlash-unknown on 4 s episodes, 2 directions of 1 seed.
SMALL: dict[str, Any] = {
    "target": "inverse",
    "scenario": "backlash-unknown",
    "horizon": 4.0,
    "directions": 2,
    "top": 1,
    "seeds_per_direction": 1,
    "eval_every": 3,
    "val_seeds": (100, 101),
    "noise": 0.5,
    "step": 0.5,
    "tv_weight": 1.0,
    "budget_env_s": 240.0,
}


def _scenario(name: str):
    scn = scenarios.resolve(name)
    return scn.replace(sim=dataclasses.replace(scn.sim, substeps=1))


def _true_inverse(scn) -> dict[str, tuple[float, ...]]:
    acts = [a.actuator for a in scn.agents]
    return {
        "inverse_slope": tuple(a.slope for a in acts),
        "inverse_gap_right": tuple(a.gap_right for a in acts),
        "inverse_gap_left": tuple(a.gap_left for a in acts),
    }


@pytest.mark.parametrize("name", ["backlash-unknown", "backlash-asym"])
def test_true_parameters_give_the_oracle_inverse_and_none_the_designers(
    name: str,
) -> None:
    scn = _scenario(name)
    ctx = ControlContext.from_scenario(scn)
    oracle = controllers.make(
        "atcbaic", ControlContext.from_scenario(oracle_scenario(scn))
    )
    learned = controllers.make(ROW, ctx, **_true_inverse(scn))
    np.testing.assert_array_equal(learned.par, oracle.par)  # type: ignore[attr-defined]
    bare = controllers.make(ROW, ctx)
    plain = controllers.make("atcbaic", ctx)
    np.testing.assert_array_equal(bare.par, plain.par)  # type: ignore[attr-defined]
    assert not np.array_equal(bare.par, learned.par)  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("field", "kw"),
    [
        ("inverse_gap_right", {"inverse_slope": (1.0,)}),
        (
            "inverse_slope",
            {
                "inverse_slope": (0.0,),
                "inverse_gap_right": (1.0,),
                "inverse_gap_left": (-1.0,),
            },
        ),
        (
            "inverse_gap_right",
            {
                "inverse_slope": (1.0,),
                "inverse_gap_right": (-1.0,),
                "inverse_gap_left": (-1.0,),
            },
        ),
        (
            "inverse_gap_left",
            {
                "inverse_slope": (1.0,),
                "inverse_gap_right": (1.0,),
                "inverse_gap_left": (0.5,),
            },
        ),
        (
            "inverse_gap_left",
            {
                "inverse_slope": (1.0,),
                "inverse_gap_right": (1.0,),
                "inverse_gap_left": (float("nan"),),
            },
        ),
        (
            "inverse_slope",
            {
                "inverse_slope": "abc",
                "inverse_gap_right": (1.0,),
                "inverse_gap_left": (-1.0,),
            },
        ),
    ],
)
def test_bad_inverse_fields_are_refused_by_name(field: str, kw: dict) -> None:
    with pytest.raises(ValueError, match=field):
        AtcbaicParams(**kw)


def test_one_entry_per_agent_is_checked_when_built() -> None:
    ctx = ControlContext.from_scenario(_scenario("backlash-unknown"))
    one = {
        "inverse_slope": (1.0,),
        "inverse_gap_right": (1.0,),
        "inverse_gap_left": (-1.0,),
    }
    with pytest.raises(ValueError, match="inverse_slope"):
        controllers.make(ROW, ctx, **one)


def test_space_starts_at_the_designers_inverse_and_stays_in_bounds() -> None:
    scn = _scenario("backlash-asym")
    space = InverseSpace.from_nominal(scn.nominal)
    assert space.dim == 3 * scn.size
    zero = space.options(np.zeros(space.dim))
    assert zero["inverse_slope"] == tuple(n.actuator.slope for n in scn.nominal)
    assert zero["inverse_gap_right"] == tuple(n.actuator.gap_right for n in scn.nominal)
    assert zero["inverse_gap_left"] == tuple(n.actuator.gap_left for n in scn.nominal)
    # a positive crossing entry widens that side by GAP_UNIT per unit
    z = np.zeros((scn.size, 3))
    z[0] = [0.0, 1.0, 2.0]
    opts = space.options(z.ravel())
    right0, left0 = scn.nominal[0].actuator.gap_right, scn.nominal[0].actuator.gap_left
    assert opts["inverse_gap_right"][0] == pytest.approx(right0 + GAP_UNIT)
    assert opts["inverse_gap_left"][0] == pytest.approx(left0 - 2 * GAP_UNIT)
    big = space.parameters(np.full(space.dim, 1e3))
    small = space.parameters(np.full(space.dim, -1e3))
    np.testing.assert_allclose(big[0], space.slope * np.exp(SLOPE_BOUND))
    np.testing.assert_allclose(big[1], space.gap_right + GAP_UNIT * GAP_BOUND)
    np.testing.assert_allclose(small[0], space.slope * np.exp(-SLOPE_BOUND))
    assert (small[1] == 0).all()  # the signs hold
    assert (small[2] == 0).all()
    # the lower bound of a crossing entry is where it reaches 0: no flat stretch
    low = space.clip(np.full(space.dim, -1e3)).reshape(-1, 3)
    np.testing.assert_allclose(low[:, 1], -space.gap_right / GAP_UNIT)
    np.testing.assert_allclose(low[:, 2], space.gap_left / GAP_UNIT)
    table = space.table(z.ravel())
    assert options_from_table(ROW, table) == opts
    controllers.make(ROW, ControlContext.from_scenario(scn), **opts)


def test_table_needs_every_agent_numbered_from_one() -> None:
    with pytest.raises(ValueError, match="inverse_slope"):
        options_from_table(ROW, {"inverse_slope[2]": 1.0})
    with pytest.raises(ValueError, match="inverse_slope"):
        options_from_table(ROW, {"inverse_slope[x]": 1.0})


@pytest.fixture(scope="module")
def small_run():
    return tune(TuneConfig(**SMALL))


def test_identification_lowers_the_validation_cost(small_run) -> None:
    hist = small_run.history
    assert hist[0]["values"] == InverseSpace.from_nominal(
        scenarios.resolve("backlash-unknown").nominal
    ).table(np.zeros(15))
    assert small_run.selected["cost"] == min(h["cost"] for h in hist)
    assert small_run.selected["cost"] < hist[0]["cost"] - 0.05, [
        h["cost"] for h in hist
    ]
    rec = tune_mod.tuning_record(TuneConfig(**SMALL), small_run)
    assert "inverse parameters identified per agent" in rec["method"]


def test_bench_runs_the_identified_row_with_its_record(small_run, tmp_path) -> None:
    cfg = TuneConfig(**SMALL)
    doc = tune_mod.tuned_document(cfg, small_run, {"command": "test"})
    assert doc["row"] == ROW
    run = tmp_path / "run"
    run.mkdir()
    (run / tune_mod.TUNED_FILE).write_text(json.dumps(doc))
    args = argparse.Namespace(
        scenario="backlash-unknown",
        controllers=f"atcbaic,{ROW}",
        set=[],
        policy=[str(run)],
        seeds="0",
        num_seeds=None,
        horizon=2.0,
        out=str(tmp_path / "out"),
        no_figures=True,
        no_progress=True,
        chunk_size=16,
        decompose=False,
    )
    bcfg = bench_cli.config_from_args(args)
    assert bcfg.controller_options[ROW] == options_from_table(ROW, small_run.table)
    res, rolls = pipeline.run(bcfg)
    rec = res["controllers"][ROW]["tuning"]
    assert rec["values"] == small_run.table
    assert rec["budget_env_s"] == small_run.env_s
    assert not np.array_equal(rolls["atcbaic"].u, rolls[ROW].u)


@pytest.mark.parametrize(
    ("field", "kw"),
    [
        ("decay", {"decay": 0.0}),
        ("decay", {"decay": 1.5}),
        ("per_agent", {"per_agent": 1}),
        ("per_agent", {"per_agent": True, "target": "pid-ff"}),
    ],
)
def test_search_options_are_refused_by_name(field: str, kw: dict) -> None:
    with pytest.raises(ValueError, match=f"TuneConfig.{field}"):
        TuneConfig(**{**SMALL, **kw})


def test_per_agent_costs_sum_to_the_team_cost_and_drive_a_run() -> None:
    from train.learn.tune import ScriptedRunner

    cfg = TuneConfig(**{**SMALL, "per_agent": True, "decay": 0.9})
    run = ScriptedRunner(cfg)
    res = run.run(np.zeros(run.space.dim), [100, 101])
    np.testing.assert_allclose(run.agent_costs(res).mean(), res.cost.mean())
    out = tune(cfg)
    assert out.selected["cost"] < out.history[0]["cost"] - 0.05
    assert out.table != tune(TuneConfig(**SMALL)).table


@pytest.mark.parametrize("name", ["backlash-unknown", "backlash-asym"])
def test_default_bench_lists_the_shipped_identified_inverse(
    name: str, tmp_path
) -> None:
    from train.bench.bundles import MODELS_DIR
    from train.learn.tune import load_tuned

    args = argparse.Namespace(
        scenario=name,
        controllers=None,
        set=[],
        policy=[],
        seeds="0",
        num_seeds=None,
        horizon=2.0,
        out=str(tmp_path / "out"),
        no_figures=True,
        no_progress=True,
        chunk_size=16,
        decompose=False,
    )
    cfg = bench_cli.config_from_args(args)
    assert ROW in cfg.controllers
    shipped = load_tuned(MODELS_DIR / name / ROW)
    assert shipped["row"] == ROW
    assert shipped["scenario"] == name
    assert cfg.controller_options[ROW] == options_from_table(ROW, shipped["values"])
    assert shipped["tuning"]["selection_seeds"] == [100, 101, 102, 103, 104]
    # the shipped inverse builds on the scenario it was identified on
    controllers.make(
        ROW,
        ControlContext.from_scenario(_scenario(name)),
        **cfg.controller_options[ROW],
    )


def _record(it: int, rms: float, ratio: float, cost: float) -> dict:
    return {
        "iteration": it,
        "team_rms_mm": rms,
        "tv_ratio": ratio,
        "cost": cost,
        "diverged": 0,
        "z": [float(it)],
    }


def test_tv_rule_selects_the_lowest_rms_inside_the_bound_not_the_best_cost() -> None:
    from train.learn.tune import select_checkpoint

    hist = [
        _record(0, 50.0, 1.0, 0.0),
        _record(5, 17.0, 1.6, -3.0),  # best cost and RMS, TV too high
        _record(10, 19.0, 1.35, -2.5),
        _record(15, 21.0, 1.2, -2.4),
    ]
    sel = select_checkpoint(hist, 1.4)
    assert sel["iteration"] == 10
    assert "<= 1.4" in sel["rule"]
    assert select_checkpoint(hist, 2.0)["iteration"] == 5
    none = select_checkpoint(hist[1:2] + hist[3:], 1.1)
    assert none["iteration"] == 15
    assert none["rule"].startswith("no checkpoint")


def test_cost_window_scores_the_last_seconds_of_the_episode() -> None:
    from train.learn.tune import ScriptedRunner

    run = ScriptedRunner(TuneConfig(**{**SMALL, "cost_window": 1.0}))
    dt = run.scenario.sim.env_dt
    assert (run.steps - run.first) * dt == pytest.approx(1.0 + dt)
    default = ScriptedRunner(TuneConfig(**SMALL))
    assert default.first != run.first


@pytest.mark.parametrize(
    ("field", "kw"),
    [
        ("cost_window", {"cost_window": 5.0}),
        ("cost_window", {"cost_window": -1.0}),
        ("select_tv_ratio", {"select_tv_ratio": -1.0}),
        ("select_reference", {"select_reference": "base"}),
        ("select_reference", {"select_reference": "oracle", "target": "pid-ff"}),
    ],
)
def test_window_and_selection_options_are_refused_by_name(field: str, kw: dict) -> None:
    with pytest.raises(ValueError, match=f"TuneConfig.{field}"):
        TuneConfig(**{**SMALL, **kw})


def test_oracle_reference_is_the_true_inverse_and_the_rule_bounds_the_tv() -> None:
    from train.learn.tune import ScriptedRunner

    cfg = TuneConfig(**{**SMALL, "select_tv_ratio": 1.2, "select_reference": "oracle"})
    run = ScriptedRunner(cfg)
    assert run.reference_options() == _true_inverse(run.scenario)
    out = tune(cfg)
    ref = out.selected["reference"]
    tv = np.nanmean(run.run_reference(cfg.val_seeds).tv, axis=0).mean()
    assert ref["team_tv"] == pytest.approx(tv)
    ok = [h for h in out.history if h["tv_ratio"] <= 1.2]
    assert ok  # the bound binds on this run: the lowest RMS and cost are outside
    assert out.selected["tv_ratio"] <= 1.2
    assert out.selected["team_rms_mm"] == min(h["team_rms_mm"] for h in ok)
    assert out.selected["team_rms_mm"] > min(h["team_rms_mm"] for h in out.history)
    assert out.selected["cost"] > min(h["cost"] for h in out.history)
    np.testing.assert_array_equal(out.z, out.selected["z"])
    assert out.env_s == pytest.approx(cfg.spent_env_s(cfg.iterations))
