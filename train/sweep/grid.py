"""The grid of a sweep: ``--set`` values, grid points and the validated plan.

A sweep is the Cartesian product ``scenarios x axis_1 x axis_2 x ...`` (the last
axis varies fastest); an :class:`Axis` holds the values of one controller
parameter (one ``--set NAME.FIELD=VALUES`` option, :func:`parse_values`). Every
:class:`GridPoint` is one ``masenv bench`` run (:meth:`SweepConfig.bench_config`),
planned by :func:`train.bench.planning.plan` into the tasks the serial bench runs;
:func:`plan_sweep` checks every point before anything runs and keeps each
distinct task once (a controller without an axis has the same tasks at every
value of it).
"""

from __future__ import annotations

import itertools
import math
import re
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.rollout import BENCH_X0_STD
from masenv.simulator.validation import OptionError
from train.bench import planning
from train.bench import settings as bench_settings
from train.bench.settings import BenchConfig, BenchError
from train.bench.tasks import BenchTask
from train.common.overrides import (
    MAX_AXIS_VALUES,
    RANGE_DIGITS,
    controller_field,
    format_value,
    parse_values,
    split_assignment,
)
from train.sweep.store import code_fingerprint

__all__ = [
    "MAX_AXIS_VALUES",
    "RANGE_DIGITS",
    "Axis",
    "GridPoint",
    "SweepConfig",
    "SweepPlan",
    "grid",
    "grid_dict",
    "parse_axes",
    "parse_values",
    "plan_sweep",
]

#: Version of the sweep directory layout (``sweep.json``, ``results/index.json``).
SWEEP_FORMAT = 1
#: Most grid points of one sweep.
MAX_POINTS = 10_000
#: Most tasks of one sweep (grid points x controllers x seed chunks), checked
#: before the plan lists them: each task is a record held in memory while planning.
MAX_TASKS = 200_000
#: Longest label part of a point directory name.
MAX_LABEL = 80


# ------------------------------------------------------------------------- axes
@dataclass(frozen=True, slots=True)
class Axis:
    """One grid axis: the values of one controller parameter.

    Attributes
    ----------
    controller : str
        Controller name (a benchmarked one).
    field : str
        Field of the controller's parameter dataclass.
    values : tuple
        The values, in order (at least one).
    """

    controller: str
    field: str
    values: tuple[Any, ...]

    @property
    def key(self) -> str:
        """``controller.field``."""
        return f"{self.controller}.{self.field}"


def parse_axes(items: Sequence[str]) -> tuple[Axis, ...]:
    """``--set NAME.FIELD=VALUES`` options as axes (:func:`parse_values`)."""
    axes: list[Axis] = []
    for item in items:
        key, text = split_assignment(item, "NAME.FIELD=VALUES")
        name, fld = controller_field(key, item, "NAME.FIELD=VALUES")
        if any(a.controller == name and a.field == fld for a in axes):
            raise BenchError(f"--set: {name}.{fld} given twice", "--set")
        axes.append(Axis(name, fld, parse_values(text, f"--set {name}.{fld}")))
    return tuple(axes)


# ------------------------------------------------------------------------ config
@dataclass(frozen=True, slots=True, kw_only=True)
class SweepConfig:
    """Settings of one sweep: the grid and the bench settings every point shares.

    ``scenarios`` are registered names or scenario JSON files; ``axes`` the
    controller-parameter axes (:class:`Axis`); ``controllers``, ``seeds``,
    ``horizon``, ``chunk_size``, ``x0_std``, ``window`` and ``policies`` mean what
    they mean in :class:`~train.bench.settings.BenchConfig` and are checked by it.
    ``seeds_text`` is how the seeds were given (for the points' bench commands).
    """

    scenarios: tuple[str, ...] = ("default",)
    controllers: tuple[str, ...] = bench_settings.DEFAULT_CONTROLLERS
    axes: tuple[Axis, ...] = ()
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    seeds_text: str = ""
    horizon: float = 40.0
    chunk_size: int = bench_settings.DEFAULT_CHUNK
    x0_std: float = BENCH_X0_STD
    window: tuple[float, float] | None = None
    policies: dict[str, str] = field(default_factory=dict)
    out: str = "out/sweep"
    figures: bool = False
    command: str = ""

    def __post_init__(self) -> None:
        names = tuple(s.strip() for s in self.scenarios)
        if not names or not all(names):
            raise BenchError(
                "SweepConfig.scenarios: need at least one non-empty name or file",
                "--scenarios",
            )
        if len(set(names)) != len(names):
            dups = sorted({s for s in names if names.count(s) > 1})
            raise BenchError(
                f"SweepConfig.scenarios: listed twice: {dups}", "--scenarios"
            )
        object.__setattr__(self, "scenarios", names)
        object.__setattr__(self, "controllers", tuple(self.controllers))
        object.__setattr__(self, "axes", tuple(self.axes))
        keys = [a.key for a in self.axes]
        if len(set(keys)) != len(keys):
            raise BenchError(
                f"SweepConfig.axes: an axis is given twice: {keys}", "--set"
            )
        for axis in self.axes:
            if not axis.values:
                raise BenchError(f"{axis.key}: an axis needs a value", "--set")
        size = len(names) * math.prod(len(a.values) for a in self.axes)
        if size > MAX_POINTS:
            raise BenchError(
                f"the grid has {size} points > {MAX_POINTS}; split the sweep",
                "--set",
            )
        probe = self.bench_config(names[0], {}, out="probe")  # checks seeds etc.
        object.__setattr__(self, "seeds", probe.seeds)
        object.__setattr__(self, "horizon", probe.horizon)
        object.__setattr__(self, "chunk_size", probe.chunk_size)
        chunks = -(-len(probe.seeds) // probe.chunk_size)
        tasks = size * len(self.controllers) * chunks
        if tasks > MAX_TASKS:
            raise BenchError(
                f"the sweep has {size} points x {len(self.controllers)} controllers x "
                f"{chunks} seed chunks = {tasks} tasks > {MAX_TASKS}; pass fewer "
                "--seeds or a larger --chunk-size, or split the sweep",
                "--seeds",
            )
        object.__setattr__(self, "x0_std", probe.x0_std)

    def bench_config(
        self, scenario: str, options: Mapping[str, Mapping[str, Any]], out: str
    ) -> BenchConfig:
        """The :class:`BenchConfig` of one grid point."""
        return BenchConfig(
            scenario=scenario,
            controllers=self.controllers,
            seeds=self.seeds,
            horizon=self.horizon,
            window=self.window,
            out=out,
            x0_std=self.x0_std,
            progress=False,
            figures=self.figures,
            controller_options={k: dict(v) for k, v in options.items()},
            policies=dict(self.policies),
            command=self.bench_command(scenario, options),
            chunk_size=self.chunk_size,
        )

    def bench_command(
        self, scenario: str, options: Mapping[str, Mapping[str, Any]]
    ) -> str:
        """The ``masenv bench`` command that runs one grid point serially.

        ``masenv bench`` has no options for ``window`` and ``x0_std``: a sweep
        that changes them (through this API) names them only in ``index.json``.
        """
        seeds = self.seeds_text or "--seeds " + ",".join(str(s) for s in self.seeds)
        parts = [
            "masenv bench",
            f"--scenario {shlex.quote(scenario)}",
            f"--controllers {','.join(self.controllers)}",
            seeds,
            f"--horizon {self.horizon:g}",
        ]
        if self.chunk_size != bench_settings.DEFAULT_CHUNK:
            parts.append(f"--chunk-size {self.chunk_size}")
        parts += [f"--policy {shlex.quote(p)}" for p in self.policies.values()]
        for ctrl, opts in options.items():
            for fld, value in opts.items():
                text = f"{ctrl}.{fld}={format_value(value)}"
                parts.append("--set " + shlex.quote(text))
        return " ".join(parts)


@dataclass(frozen=True, slots=True)
class GridPoint:
    """One grid point: a scenario and one value of every axis.

    Attributes
    ----------
    index : int
        Position in the grid (scenario-major, last axis fastest).
    scenario : str
        Scenario name or file, as given.
    values : tuple
        One value per axis of the sweep, in axis order.
    dirname : str
        Directory of the point's results under ``results/``.
    """

    index: int
    scenario: str
    values: tuple[Any, ...]
    dirname: str

    def options(self, axes: Sequence[Axis]) -> dict[str, dict[str, Any]]:
        """Controller options of the point: ``{controller: {field: value}}``."""
        out: dict[str, dict[str, Any]] = {}
        for axis, value in zip(axes, self.values, strict=True):
            out.setdefault(axis.controller, {})[axis.field] = value
        return out


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]+", "_", text).strip("_")[:MAX_LABEL]


def grid(cfg: SweepConfig) -> list[GridPoint]:
    """Every grid point of ``cfg`` in order."""
    combos = list(itertools.product(cfg.scenarios, *(a.values for a in cfg.axes)))
    width = max(3, len(str(len(combos) - 1)))
    varying = [len(a.values) > 1 for a in cfg.axes]
    points = []
    for k, (scenario, *values) in enumerate(combos):
        name = Path(scenario).stem if scenario.endswith(".json") else scenario
        label = "-".join(
            [name]
            + [
                f"{a.key}={v!r}"
                for a, v, vary in zip(cfg.axes, values, varying, strict=True)
                if vary
            ]
        )
        points.append(
            GridPoint(k, scenario, tuple(values), f"{k:0{width}d}-{_slug(label)}")
        )
    return points


@dataclass(frozen=True, slots=True)
class SweepPlan:
    """A validated sweep: its points, their bench configs and the unique tasks.

    Attributes
    ----------
    cfg : SweepConfig
        The settings.
    points : tuple of GridPoint
        The grid.
    configs : tuple of BenchConfig
        The bench configuration of every point.
    point_tasks : tuple of tuple of str
        The task ids of every point, in :func:`train.bench.planning.plan` order.
    tasks : tuple of BenchTask
        Every distinct task once, in the order of first use.
    """

    cfg: SweepConfig
    points: tuple[GridPoint, ...]
    configs: tuple[BenchConfig, ...]
    point_tasks: tuple[tuple[str, ...], ...]
    tasks: tuple[BenchTask, ...]

    def to_dict(self) -> dict[str, Any]:
        """The ``sweep.json`` document."""
        cfg = self.cfg
        return {
            "format": SWEEP_FORMAT,
            "command": cfg.command,
            "fingerprint": code_fingerprint(),
            "grid": grid_dict(cfg),
            "points": [
                {
                    "index": p.index,
                    "dir": p.dirname,
                    "scenario": p.scenario,
                    "options": p.options(cfg.axes),
                    "bench_command": c.command,
                    "tasks": list(ids),
                }
                for p, c, ids in zip(
                    self.points, self.configs, self.point_tasks, strict=True
                )
            ],
            "tasks": [t.task_id for t in self.tasks],
        }


def grid_dict(cfg: SweepConfig) -> dict[str, Any]:
    """The grid settings as JSON-compatible data."""
    return {
        "scenarios": list(cfg.scenarios),
        "controllers": list(cfg.controllers),
        "axes": [{"key": a.key, "values": list(a.values)} for a in cfg.axes],
        "seeds": list(cfg.seeds),
        "horizon": cfg.horizon,
        "chunk_size": cfg.chunk_size,
        "x0_std": cfg.x0_std,
        "window": None if cfg.window is None else list(cfg.window),
        "policies": dict(cfg.policies),
    }


def plan_sweep(cfg: SweepConfig) -> SweepPlan:
    """Validate every grid point (the bench's ``plan``) and collect the tasks.

    Raises
    ------
    BenchError
        For anything :func:`train.bench.planning.plan` refuses at any point (unknown
        scenario or controller, a bad option value, a missing policy bundle, a
        window outside the horizon, a chunk over the memory bound); the message
        names the point. Nothing is simulated.
    """
    points = grid(cfg)
    configs, point_tasks = [], []
    unique: dict[str, BenchTask] = {}
    for point in points:
        bench_cfg = cfg.bench_config(
            point.scenario, point.options(cfg.axes), out=point.dirname
        )
        try:
            tasks = planning.plan(bench_cfg)
        except OptionError as exc:
            where = f"grid point {point.dirname}: " if cfg.axes else ""
            option = "--scenarios" if exc.option == "--scenario" else exc.option
            raise BenchError(f"{where}{exc}", option) from None
        configs.append(bench_cfg)
        point_tasks.append(tuple(t.task_id for t in tasks))
        for task in tasks:
            unique.setdefault(task.task_id, task)
    return SweepPlan(
        cfg, tuple(points), tuple(configs), tuple(point_tasks), tuple(unique.values())
    )
