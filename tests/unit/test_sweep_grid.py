"""The sweep grid: ``--set`` values and ranges, grid order, labels, the plan.

No simulation runs here: the plan is pure validation and task bookkeeping.
"""

from __future__ import annotations

import shlex

import numpy as np
import pytest

from train.bench import cli as bench_cli
from train.bench import planning
from train.bench.settings import BenchError
from train.cli import build_parser
from train.sweep.grid import (
    MAX_AXIS_VALUES,
    MAX_POINTS,
    MAX_TASKS,
    Axis,
    SweepConfig,
    grid,
    parse_axes,
    parse_values,
    plan_sweep,
)


@pytest.mark.parametrize(
    ("text", "values"),
    [
        ("0.01,0.02,0.05", (0.01, 0.02, 0.05)),
        ("0.01", (0.01,)),
        ("3", (3,)),
        ("true, false", (True, False)),
        ("zero,measured", ("zero", "measured")),
        ("'a,b',c", ("a,b", "c")),  # quoted commas do not split
        ("(8, 8, 4, 2)", ((8, 8, 4, 2),)),  # one tuple-valued value
        ("(8,8,4,2),(4,4,2,1)", ((8, 8, 4, 2), (4, 4, 2, 1))),
        ("[0.1, 0.2]", ([0.1, 0.2],)),
        ("range(3)", (0, 1, 2)),
        ("range(5, 13, 2)", (5, 7, 9, 11)),
        ("range(3, 0, -1)", (3, 2, 1)),
        ("linspace(0.01, 0.05, 5)", (0.01, 0.02, 0.03, 0.04, 0.05)),
        ("linspace(2, 6, 1)", (2.0,)),
        ("geomspace(0.001, 0.1, 3)", (0.001, 0.01, 0.1)),
        ("geomspace(-1, -100, 3)", (-1.0, -10.0, -100.0)),
        ("1, linspace(2, 3, 2), 9", (1, 2.0, 3.0, 9)),
    ],
)
def test_values_known_answers(text: str, values: tuple[object, ...]) -> None:
    got = parse_values(text)
    assert got == values
    assert [type(v) for v in got] == [type(v) for v in values]


def test_range_values_are_the_decimal_ones() -> None:
    raw = np.linspace(0.01, 0.1, 10)
    assert raw[1] != 0.02  # binary noise that the rounding removes
    assert parse_values("linspace(0.01, 0.1, 10)")[:3] == (0.01, 0.02, 0.03)
    assert np.geomspace(0.005, 0.08, 5)[2] != 0.02
    assert parse_values("geomspace(0.005, 0.08, 5)") == (0.005, 0.01, 0.02, 0.04, 0.08)
    # rounding keeps 12 significant digits and nothing else
    (v,) = parse_values("linspace(0.123456789012345, 1, 1)")
    assert v == 0.123456789012


@pytest.mark.parametrize(
    "text",
    [
        "",
        "0.1,,0.2",
        "0.1,",
        "(1,2",
        "1)",
        "'open",
        "0.1,0.1",
        "1, 1.0",  # equal values in Python are one value
        "range(0)",
        "range(1, 2, 0)",
        "range(1.5)",
        "range(1, 2, 3, 4)",
        "linspace(0, 1)",
        "linspace(0, 1, 0)",
        "linspace(0, 1, 2.5)",
        "linspace(0, inf, 3)",
        "linspace(0, 1, 'a')",
        "geomspace(0, 1, 3)",
        "geomspace(-1, 1, 3)",
        f"range({MAX_AXIS_VALUES + 1})",
        f"linspace(0, 1, {MAX_AXIS_VALUES + 1})",
        "range(2), 0",  # 0 twice
    ],
)
def test_bad_values_are_named_errors(text: str) -> None:
    with pytest.raises(BenchError) as info:
        parse_values(text, "--set atcbaic.iota")
    assert info.value.option == "--set"
    assert "atcbaic.iota" in str(info.value)


def test_axes_from_set_options() -> None:
    axes = parse_axes(["atcbaic.iota=0.01,0.05", "pid.t_f=0.05"])
    assert axes == (
        Axis("atcbaic", "iota", (0.01, 0.05)),
        Axis("pid", "t_f", (0.05,)),
    )
    assert axes[0].key == "atcbaic.iota"
    for bad in (["atcbaic.iota"], ["iota=1"], [".iota=1"], ["atcbaic.=1"]):
        with pytest.raises(BenchError, match=r"NAME\.FIELD=VALUES"):
            parse_axes(bad)
    with pytest.raises(BenchError, match="twice"):
        parse_axes(["pid.t_f=0.1", "pid.t_f=0.2"])


def test_grid_order_and_directories() -> None:
    cfg = SweepConfig(
        scenarios=("default", "comm-delay"),
        controllers=("atcbaic", "pid"),
        axes=(
            Axis("atcbaic", "iota", (0.01, 0.05)),
            Axis("pid", "t_f", (0.05,)),  # one value: fixed, not in the labels
            Axis("atcbaic", "c", (2.0, 4.0, 6.0)),
        ),
    )
    points = grid(cfg)
    assert len(points) == 2 * 2 * 1 * 3
    # scenario-major, the last axis fastest
    assert [(p.scenario, p.values) for p in points[:4]] == [
        ("default", (0.01, 0.05, 2.0)),
        ("default", (0.01, 0.05, 4.0)),
        ("default", (0.01, 0.05, 6.0)),
        ("default", (0.05, 0.05, 2.0)),
    ]
    assert points[6].scenario == "comm-delay"
    assert [p.index for p in points] == list(range(12))
    assert points[1].dirname == "001-default-atcbaic.iota=0.01-atcbaic.c=4.0"
    assert len({p.dirname for p in points}) == 12
    assert points[1].options(cfg.axes) == {
        "atcbaic": {"iota": 0.01, "c": 4.0},
        "pid": {"t_f": 0.05},
    }


def test_scenario_files_are_labelled_by_their_stem(tmp_path) -> None:
    path = tmp_path / "my scenario.json"
    cfg = SweepConfig(scenarios=(str(path),), controllers=("pid",))
    (point,) = grid(cfg)
    assert point.dirname == "000-my_scenario"


def test_plan_shares_the_tasks_an_axis_does_not_change() -> None:
    cfg = SweepConfig(
        scenarios=("default", "comm-delay"),
        controllers=("atcbaic", "pid"),
        axes=(Axis("atcbaic", "iota", (0.01, 0.02, 0.05)),),
        seeds=tuple(range(5)),
        chunk_size=2,
        horizon=1.0,
    )
    plan = plan_sweep(cfg)
    chunks = 3  # 5 seeds in chunks of 2
    assert [len(ids) for ids in plan.point_tasks] == [2 * chunks] * 6
    # atcbaic: one set per (scenario, iota); pid: one set per scenario
    assert len(plan.tasks) == 2 * 3 * chunks + 2 * chunks
    assert len({t.task_id for t in plan.tasks}) == len(plan.tasks)
    # every point's tasks are exactly what the serial bench plans for it
    for bench_cfg, ids in zip(plan.configs, plan.point_tasks, strict=True):
        assert tuple(t.task_id for t in planning.plan(bench_cfg)) == ids
    pid_ids = [ids[chunks:] for ids in plan.point_tasks]
    assert pid_ids[0] == pid_ids[1] == pid_ids[2] != pid_ids[3]
    doc = plan.to_dict()
    assert doc["tasks"] == [t.task_id for t in plan.tasks]
    assert doc["points"][1]["options"] == {"atcbaic": {"iota": 0.02}}


def test_point_bench_command_plans_the_same_tasks() -> None:
    cfg = SweepConfig(
        scenarios=("default",),
        controllers=("atcbaic", "pid"),
        axes=(
            Axis("atcbaic", "observer_init", ("zero",)),
            Axis("pid", "kp", ((8.0, 8.0, 4.0, 2.0),)),
        ),
        seeds=(3, 1, 2),
        seeds_text="--seeds 3,1,2",
        chunk_size=2,
        horizon=1.0,
    )
    plan = plan_sweep(cfg)
    command = plan.configs[0].command
    argv = shlex.split(command)[1:]  # drop "masenv"
    args = build_parser().parse_args([*argv, "--out", "unused"])
    bench_cfg = bench_cli.config_from_args(args)
    assert tuple(t.task_id for t in planning.plan(bench_cfg)) == plan.point_tasks[0]


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"scenarios": ()}, "--scenarios"),
        ({"scenarios": ("default", "default")}, "--scenarios"),
        ({"scenarios": ("",)}, "--scenarios"),
        ({"seeds": (1, 1)}, "--seeds"),
        ({"seeds": ()}, "--seeds"),
        ({"horizon": -1.0}, "--horizon"),
        ({"chunk_size": 0}, "--chunk-size"),
        ({"controllers": ()}, "--controllers"),
        (
            {"axes": (Axis("pid", "t_f", (0.1,)), Axis("pid", "t_f", (0.2,)))},
            "--set",
        ),
        ({"axes": (Axis("pid", "t_f", ()),)}, "--set"),
        (
            {
                "axes": (
                    Axis("pid", "t_f", tuple(range(1000))),
                    Axis("pid", "t_f2", tuple(range(MAX_POINTS // 1000 + 1))),
                )
            },
            "--set",
        ),
    ],
)
def test_config_errors_name_the_option(kwargs: dict, option: str) -> None:
    with pytest.raises(BenchError) as info:
        SweepConfig(**kwargs)
    assert info.value.option == option


@pytest.mark.parametrize(
    ("kwargs", "option", "text"),
    [
        ({"scenarios": ("default", "nope")}, "--scenarios", "nope"),
        ({"controllers": ("pid", "nope")}, "--controllers", "nope"),
        (
            {"axes": (Axis("pid", "nope", (1.0,)),)},
            "--set",
            "nope",
        ),
        (
            {"axes": (Axis("atcbaic", "iota", (0.01, -1.0)),)},
            "--set",
            "atcbaic.iota=-1.0",  # the point at fault is named
        ),
        ({"axes": (Axis("lk", "iota", (0.01,)),)}, "--set", "not benchmarked"),
    ],
)
def test_plan_errors_name_the_option_and_point(
    kwargs: dict, option: str, text: str
) -> None:
    cfg = SweepConfig(
        **{"controllers": ("atcbaic", "pid"), "horizon": 1.0, **kwargs}  # type: ignore[arg-type]
    )
    with pytest.raises(BenchError) as info:
        plan_sweep(cfg)
    assert info.value.option == option
    assert text in str(info.value)


def test_too_many_tasks_is_refused_before_planning() -> None:
    """Points x controllers x seed chunks is bounded, naming --seeds/--chunk-size."""
    seeds = tuple(range(MAX_TASKS // 2 + 1))
    fits = SweepConfig(controllers=("pid", "atcbaic"), seeds=seeds[:-1], chunk_size=1)
    assert len(fits.seeds) == MAX_TASKS // 2
    with pytest.raises(BenchError) as info:
        SweepConfig(controllers=("pid", "atcbaic"), seeds=seeds, chunk_size=1)
    assert info.value.option == "--seeds"
    assert "--chunk-size" in str(info.value)
    assert f"{MAX_TASKS + 2} tasks" in str(info.value)
