"""The grid of a sweep: ``--set`` values, grid points and the validated plan.

A sweep is the Cartesian product ``scenarios x axis_1 x axis_2 x ...`` (the last
axis varies fastest); an :class:`Axis` holds the values of one controller
parameter (one ``--set NAME.FIELD=VALUES`` option, :func:`parse_values`). Every
:class:`GridPoint` is one ``masenv bench`` run (:meth:`SweepConfig.bench_config`),
planned by :func:`train.bench.benchmark.plan` into the tasks the serial bench runs;
:func:`plan_sweep` checks every point before anything runs and keeps each
distinct task once (a controller without an axis has the same tasks at every
value of it).
"""

from __future__ import annotations

import ast
import itertools
import math
import re
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.rollout import BENCH_X0_STD
from masenv.simulator.validation import OptionError, check_int
from train.bench import benchmark
from train.bench.benchmark import BenchConfig, BenchError, BenchTask
from train.sweep.store import code_fingerprint

__all__ = [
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
#: Most values of one ``--set`` axis.
MAX_AXIS_VALUES = 1_000
#: Most tasks of one sweep (grid points x controllers x seed chunks), checked
#: before the plan lists them: each task is a record held in memory while planning.
MAX_TASKS = 200_000
#: Significant digits kept of ``linspace`` / ``geomspace`` values (drops the
#: binary noise: ``linspace(0.01, 0.05, 5)`` gives 0.03, not 0.030000000000000002).
RANGE_DIGITS = 12
#: Longest label part of a point directory name.
MAX_LABEL = 80


# ------------------------------------------------------------------ values / axes
_RANGE = re.compile(r"(linspace|geomspace|range)\s*\((.*)\)", re.DOTALL)


def _split_top_level(text: str, where: str) -> list[str]:
    """Split at commas outside brackets and quotes."""
    parts: list[str] = []
    depth, quote, start = 0, "", 0
    for k, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
            if depth < 0:
                raise BenchError(f"{where}: unbalanced {ch!r} in {text!r}", "--set")
        elif ch == "," and depth == 0:
            parts.append(text[start:k])
            start = k + 1
    if depth or quote:
        raise BenchError(f"{where}: unbalanced brackets or quotes in {text!r}", "--set")
    parts.append(text[start:])
    return parts


def _literal(text: str) -> Any:
    """A Python literal, else the text itself (as ``masenv bench --set`` reads it)."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return text


def _range_args(kind: str, text: str, where: str) -> tuple[Any, ...]:
    try:
        args = ast.literal_eval(f"({text},)") if text.strip() else ()
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        args = None
    if not isinstance(args, tuple) or not all(
        isinstance(a, (int, float)) and not isinstance(a, bool) for a in args
    ):
        raise BenchError(
            f"{where}: {kind}(...) takes numbers only, got {kind}({text})", "--set"
        )
    return args


def _count(value: Any, where: str) -> int:
    try:
        return int(
            check_int(value, f"{where}: the number of values", 1, MAX_AXIS_VALUES)
        )
    except (TypeError, ValueError) as exc:
        raise BenchError(str(exc), "--set") from None


def _expand(kind: str, text: str, where: str) -> list[Any]:
    """The values of ``linspace(lo, hi, n)``, ``geomspace(lo, hi, n)`` or
    ``range([start,] stop[, step])``."""
    args = _range_args(kind, text, where)
    if kind == "range":
        if not 1 <= len(args) <= 3 or not all(isinstance(a, int) for a in args):
            raise BenchError(
                f"{where}: range takes 1 to 3 integers, got range({text})", "--set"
            )
        if len(args) == 3 and args[2] == 0:
            raise BenchError(f"{where}: range step must not be 0", "--set")
        values = range(*args)
        if not 1 <= len(values) <= MAX_AXIS_VALUES:
            raise BenchError(
                f"{where}: range({text}) has {len(values)} values; need 1.."
                f"{MAX_AXIS_VALUES}",
                "--set",
            )
        return list(values)
    if len(args) != 3:
        raise BenchError(
            f"{where}: {kind} takes (lo, hi, n), got {kind}({text})", "--set"
        )
    lo, hi, n = args
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise BenchError(f"{where}: {kind} bounds must be finite", "--set")
    num = _count(n, where)
    if kind == "geomspace" and (lo == 0 or hi == 0 or (lo > 0) != (hi > 0)):
        raise BenchError(
            f"{where}: geomspace bounds must be non-zero and of one sign, got "
            f"{lo!r}, {hi!r}",
            "--set",
        )
    grid = np.linspace(lo, hi, num) if kind == "linspace" else np.geomspace(lo, hi, num)
    return [float(f"{v:.{RANGE_DIGITS}g}") for v in grid.tolist()]


def parse_values(text: str, where: str = "--set") -> tuple[Any, ...]:
    """The values of one ``--set`` axis.

    ``text`` is a comma list (commas inside brackets or quotes do not split) of

    * Python literals: ``0.01``, ``True``, ``'measured'``, ``(8.0, 8.0, 4.0, 2.0)``
      (a tuple-valued field takes one tuple per value); anything that is not a
      literal is the string itself, as in ``masenv bench --set``;
    * ``linspace(lo, hi, n)`` / ``geomspace(lo, hi, n)``: n evenly / geometrically
      spaced floats from lo to hi inclusive (rounded to :data:`RANGE_DIGITS`
      significant digits);
    * ``range([start,] stop[, step])``: Python's integer range (stop excluded).

    Raises
    ------
    BenchError
        For an empty list or value, unbalanced brackets, a bad range, more than
        :data:`MAX_AXIS_VALUES` values or a value listed twice (option ``--set``).
    """
    values: list[Any] = []
    for piece in _split_top_level(text, where):
        item = piece.strip()
        if not item:
            raise BenchError(f"{where}: empty value in {text!r}", "--set")
        match = _RANGE.fullmatch(item)
        if match:
            values.extend(_expand(match.group(1), match.group(2), where))
        else:
            values.append(_literal(item))
        if len(values) > MAX_AXIS_VALUES:
            raise BenchError(f"{where}: more than {MAX_AXIS_VALUES} values", "--set")
    keys = [_value_key(v) for v in values]
    if len(set(keys)) != len(keys):
        dup = next(v for v, k in zip(values, keys, strict=True) if keys.count(k) > 1)
        raise BenchError(f"{where}: value {dup!r} listed twice", "--set")
    return tuple(values)


def _value_key(value: Any) -> tuple[str, Any]:
    """Equal keys for values that configure a controller alike (1 and 1.0)."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, (int, float)):
        return ("number", float(value))
    return (type(value).__name__, repr(value))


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
        key, sep, text = item.partition("=")
        name, dot, fld = key.strip().rpartition(".")
        if not sep or not dot or not name or not fld:
            raise BenchError(
                f"--set: expected NAME.FIELD=VALUES, got {item!r}", "--set"
            )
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
    they mean in :class:`~train.bench.benchmark.BenchConfig` and are checked by it.
    ``seeds_text`` is how the seeds were given (for the points' bench commands).
    """

    scenarios: tuple[str, ...] = ("default",)
    controllers: tuple[str, ...] = benchmark.DEFAULT_CONTROLLERS
    axes: tuple[Axis, ...] = ()
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    seeds_text: str = ""
    horizon: float = 40.0
    chunk_size: int = benchmark.DEFAULT_CHUNK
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
        if self.chunk_size != benchmark.DEFAULT_CHUNK:
            parts.append(f"--chunk-size {self.chunk_size}")
        parts += [f"--policy {shlex.quote(p)}" for p in self.policies.values()]
        for ctrl, opts in options.items():
            for fld, value in opts.items():
                parts.append("--set " + shlex.quote(f"{ctrl}.{fld}={value!r}"))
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
        The task ids of every point, in :func:`train.bench.benchmark.plan` order.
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
        For anything :func:`train.bench.benchmark.plan` refuses at any point (unknown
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
            tasks = benchmark.plan(bench_cfg)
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
