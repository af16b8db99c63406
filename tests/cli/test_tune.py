"""``masenv tune``: a tiny budget lowers the validation cost, deterministically; the
tuned rows load and run in the bench; bad input is refused by name before work."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from train.bench import cli as bench_cli
from train.bench import pipeline
from train.bench.bundles import MODELS_DIR
from train.bench.settings import BenchConfig, BenchError
from train.bench.tuning_info import SPECIFICATION
from train.cli import main
from train.learn import tune as tune_mod
from train.learn.tune import TuneConfig, load_tuned, tune
from train.learn.tune_space import options_from_table, space_for

#: pid-ff on 6 s episodes, 2 directions of 1 seed, validations every 2 iterations.
SMALL = {
    "target": "pid-ff",
    "horizon": 6.0,
    "directions": 2,
    "top": 1,
    "seeds_per_direction": 1,
    "eval_every": 2,
    "val_seeds": (100, 101),
    "budget_env_s": 252.0,
}


@pytest.fixture(scope="module")
def small_run():
    return tune(TuneConfig(**SMALL))


def test_budget_is_spent_and_the_validation_cost_falls(small_run) -> None:
    cfg = TuneConfig(**SMALL)
    # 8 iterations of 2 x 2 x 1 x 6 s, validations at 0, 2, 4, 6, 8 of 2 x 6 s
    assert cfg.iterations == 8
    assert small_run.env_s == 8 * 24 + 5 * 12 <= cfg.budget_env_s
    hist = small_run.history
    assert [h["iteration"] for h in hist] == [0, 2, 4, 6, 8]
    assert hist[0]["values"] == space_for("pid-ff", (2, 2, 3, 3, 3)).table(
        np.zeros(len(hist[0]["values"]))
    )
    assert small_run.selected["cost"] == min(h["cost"] for h in hist)
    assert small_run.selected["cost"] < hist[0]["cost"] - 0.05, [
        h["cost"] for h in hist
    ]


def test_same_seed_same_values_other_seed_other_values(small_run) -> None:
    again = tune(TuneConfig(**SMALL))
    other = tune(TuneConfig(**{**SMALL, "seed": 1}))
    assert again.table == small_run.table
    assert [h["cost"] for h in again.history] == [h["cost"] for h in small_run.history]
    assert other.table != small_run.table


def test_values_stay_inside_the_log_bounds() -> None:
    space = space_for("atcbaic", (2, 3))
    vals = space.values(np.full(space.dim, 50.0))
    np.testing.assert_allclose(vals, space.spec * np.exp(space.upper))
    opts = space.options(np.full(space.dim, -50.0))
    assert opts["iota"] == pytest.approx(0.01)  # the command filter's floor
    assert options_from_table("pid-ff", {"kp[3]": 7.0})["kp"][2] == 7.0
    with pytest.raises(ValueError, match="bogus"):
        options_from_table("pid-ff", {"bogus": 1.0})


def _write_run(small_run, root: Path) -> Path:
    cfg = TuneConfig(**SMALL)
    doc = tune_mod.tuned_document(cfg, small_run, {"command": "test"})
    root.mkdir()
    (root / tune_mod.TUNED_FILE).write_text(json.dumps(doc))
    return root


def test_bench_runs_the_tuned_row_with_its_values(small_run, tmp_path) -> None:
    run = _write_run(small_run, tmp_path / "run")
    args = argparse.Namespace(
        scenario="default",
        controllers="pid,pid-ff",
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
    cfg = bench_cli.config_from_args(args)
    want = options_from_table("pid-ff", small_run.table)
    assert cfg.controller_options["pid-ff"] == want
    doc, rolls = pipeline.run(cfg)
    rec = doc["controllers"]["pid-ff"]["tuning"]
    assert rec["values"] == small_run.table
    assert rec["budget_env_s"] == small_run.env_s
    assert rec["budget_agent_steps"] == round(small_run.env_s / 0.002) * 5
    assert rec["selection_seeds"] == [100, 101]
    assert doc["controllers"]["pid"]["tuning"]["method"] == SPECIFICATION
    assert doc["controllers"]["pid"]["tuning"]["budget_env_s"] == 0
    # the values reach the controller: not the default-constant row
    plain = BenchConfig(
        controllers=("pid-ff",), seeds=(0,), horizon=2.0, progress=False, figures=False
    )
    _, base = pipeline.run(plain)
    assert not np.array_equal(base["pid-ff"].u, rolls["pid-ff"].u)
    assert any("pid-ff: ARS" in line for line in bench_cli.tuning_lines(doc))


def test_bench_refuses_a_tuned_file_of_another_row(small_run, tmp_path) -> None:
    run = _write_run(small_run, tmp_path / "run")
    with pytest.raises(BenchError, match="atcbaic-tuned"):
        bench_cli.tuned_options(
            ("atcbaic-tuned",), "default", {"atcbaic-tuned": str(run)}
        )
    with pytest.raises(ValueError, match="not a tuned row"):
        load_tuned(tmp_path)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("target", "lqr"),
        ("top", 9),
        ("budget_env_s", 10.0),
        ("budget_env_s", -1.0),
        ("val_seeds", (1000,)),
        ("scenario", "nope"),
        ("noise", 0.0),
    ],
)
def test_config_rejects_bad_values_by_name(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        TuneConfig(**{**SMALL, field: value})


def test_cli_refuses_bad_options_before_any_episode(tmp_path, capsys) -> None:
    out = tmp_path / "taken"
    out.mkdir()
    (out / "x").write_text("")
    assert main(["tune", "pid-ff", "--out", str(out)]) == 2
    assert "--out" in capsys.readouterr().err
    new = tmp_path / "new"
    assert main(["tune", "pid-ff", "--out", str(new), "--set", "bogus=1"]) == 2
    assert "bogus" in capsys.readouterr().err
    assert main(["tune", "pid-ff", "--out", str(new), "--set", "top=99"]) == 2
    assert "TuneConfig.top" in capsys.readouterr().err
    assert not new.exists()


def test_default_bench_lists_the_shipped_tuned_rows_with_their_values(
    tmp_path,
) -> None:
    args = argparse.Namespace(
        scenario="default",
        controllers=None,
        set=["pid-ff.t_rate=0.05"],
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
    assert {"atcbaic-tuned", "pid-ff"} <= set(cfg.controllers)
    for row in ("atcbaic-tuned", "pid-ff"):
        shipped = load_tuned(MODELS_DIR / "default" / row)
        assert cfg.tuned[row].endswith(f"{row}/tuned.json")
        want = options_from_table(row, shipped["values"])
        if row == "pid-ff":
            want["t_rate"] = 0.05  # a --set of the row wins over its file
        assert cfg.controller_options[row] == want


def test_per_kind_tv_weights_are_the_ars_rows_option() -> None:
    """The tuned rows can share the ``ars`` row's objective: per-kind TV weights
    reach the cost agent by agent; bad pairs are refused by name."""
    from masenv import scenarios
    from train.learn.tune import ScriptedRunner, TuneConfig

    cfg = TuneConfig(target="pid-ff", tv_weight=0.1, tv_weight_by_kind=(("quad", 2.0),))
    kinds = [a.kind for a in scenarios.resolve("default").agents]
    expected = [2.0 if k == "quad" else 0.1 for k in kinds]
    assert ScriptedRunner(cfg).tv_weights.tolist() == expected
    assert cfg.to_dict()["tv_weight_by_kind"] == [["quad", 2.0]]
    with pytest.raises(ValueError, match=r"TuneConfig\.tv_weight_by_kind"):
        TuneConfig(target="pid-ff", tv_weight_by_kind=(("boat", 1.0),))
