"""``masenv bench``: every controller on every seed, common random numbers, as tasks.

A benchmark run is a list of independent tasks, so the same code serves the serial
bench here and any distributed executor (a Ray sweep runs exactly these tasks)::

    tasks = plan(cfg)                        # list[BenchTask]: validated, ordered
    results = [run_task(t) for t in tasks]   # TaskResult each: pure, deterministic
    doc = merge(cfg, results)                # the results.json document
    write(doc, figure_traces(results), cfg.out)   # atomic results directory

* :func:`plan` resolves the scenario (registered name, JSON file or
  :class:`~masenv.simulator.config.Scenario`), checks every controller name, ``--set``
  option,
  learned-policy bundle, the window and the memory a task needs, then splits the
  seeds into chunks of ``cfg.chunk_size``: one :class:`BenchTask` per (controller,
  chunk). Everything is checked here, before any simulation.
* :class:`BenchTask` is frozen and serialisable (:meth:`BenchTask.to_dict`): the
  resolved scenario as JSON, the controller and its options, the learned-policy
  bundle and its SHA-256, the seeds of the chunk, horizon, window and ``x0_std``,
  and a stable :attr:`BenchTask.task_id` (SHA-256 of all of that and the package
  version), the key of a results store.
* :func:`run_task` runs one chunk as one batch of
  :class:`masenv.simulator.core.BatchedCore` (env b seeded with ``seeds[b]``) and
  returns a
  :class:`TaskResult`: per-seed, per-agent metrics, divergence flags, wall time,
  and the trajectory of the chunk's first seed if the task is the first chunk (the
  figures need seed ``seeds[0]`` only). Memory is bounded by the chunk, not by the
  number of seeds. Env b of a batch is bit-identical to a single env with the same
  seed, so the per-seed results do not depend on the chunk size.
* :func:`merge` assembles the document from results in any order and refuses
  duplicates, unknown and missing tasks.
* :func:`write` writes ``results.json`` (nested
  ``controllers.<name>.agents.<agent>.<metric> = {mean, std, per_seed}``),
  ``results.md`` (the table and the paper-claim lines), ``results.csv`` (long
  format) and PNG figures into a staging directory and moves it into place
  (:class:`train.common.outputs.RunDirectory`): an interrupted run never leaves mixed
  outputs.

Common random numbers: every random quantity (disturbances, measurement noise, link
delays, initial conditions) is drawn from the env's own generator at reset or from
its counter-based stream, independently of the actions, so every controller sees
the same realisations for the same seed.

Multi-sine leaders: each component is fitted (method-spec 5.2); the per-component
lags and amplitude ratios are reported as ``phase_lag_deg@<omega>`` /
``amplitude_ratio@<omega>`` (and tabulated), and ``phase_lag_deg`` is the lag at the
dominant (largest-amplitude) component.
"""

from __future__ import annotations

import argparse
import ast
import collections
import dataclasses
import functools
import hashlib
import json
import math
import platform
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import controllers
from agents.rollout import BENCH_X0_STD, Rollout, rollout
from agents.scripted import ScriptedPolicy
from masenv import scenarios
from masenv.simulator import metrics
from masenv.simulator.config import (
    MAX_TIME,
    LeaderConfig,
    Scenario,
    scenario_from_json,
    scenario_to_json,
)
from masenv.simulator.leader import reference_freqs
from masenv.simulator.validation import MAX_SEED, OptionError, check_int, check_real
from train.common.outputs import RunDirectory, check_target, figures_skip_reason

__all__ = [
    "DEFAULT_CHUNK",
    "METRICS",
    "BenchConfig",
    "BenchError",
    "BenchTask",
    "Rollout",
    "TaskResult",
    "claims",
    "evaluate",
    "figure_traces",
    "figures_skip_reason",
    "leader_omegas",
    "main",
    "merge",
    "parse_seeds",
    "plan",
    "rollout",
    "run",
    "run_task",
    "write",
]

#: Metrics reported per agent (keys of :func:`masenv.simulator.metrics.summarize`).
METRICS = (
    "rms",
    "iae",
    "max_abs",
    "phase_lag_deg",
    "amplitude_ratio",
    "u_rms",
    "u_tv",
    "sat_frac",
)
#: Controllers compared by default (issue 3 section 4).
DEFAULT_CONTROLLERS = ("atcbaic", "atcbaic-nocomp", "lk", "dsc", "pid")
#: Rows filled by learned policies, loaded from :data:`MODELS_DIR` (the row of a
#: bundle is its kind, ``ppo-residual-nocomp`` for a residual on the uncompensated
#: base: :func:`learned_row`).
LEARNED = ("ppo", "ppo-residual", "ppo-residual-nocomp", "sac", "mappo")
#: Shipped trained policies: ``models/<scenario>/<kind>/``.
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
#: Golden-metrics file guarded by tests/regression (regenerated only explicitly).
GOLDEN_PATH = (
    Path(__file__).resolve().parents[2] / "tests" / "regression" / "golden_metrics.json"
)
#: Settings of the golden run: short horizon so the regression test stays quick.
GOLDEN_HORIZON = 10.0
GOLDEN_SEEDS = (0,)
#: Length of the steady-state zoom of the command / actuator-output panel (s).
ZOOM_SECONDS = 8.0
#: Seeds per task (one batch of the core). 16 seeds of 40 s record 38 MB.
DEFAULT_CHUNK = 16
#: Largest trajectory record one task may allocate (bytes): y, u, w per seed.
MAX_TASK_BYTES = 2**30
#: Most seeds of one benchmark run (the document keeps every per-seed value).
MAX_SEEDS = 1_000_000
#: Version of the task layout (part of every task id).
TASK_FORMAT = 1
#: Recorded signals of a rollout (bytes per sample and agent: 3 float64).
_RECORDED = 3


#: An invalid benchmark setting (``option`` names the CLI option at fault).
BenchError = OptionError


# ------------------------------------------------------------------------ config
@dataclass(frozen=True, slots=True, kw_only=True)
class BenchConfig:
    """Settings of one benchmark run.

    ``scenario`` is a registered name, a scenario JSON file or a
    :class:`~masenv.simulator.config.Scenario`; ``seeds`` are distinct ints in
    ``[0, 2**63 - 1]``; ``controllers`` are distinct names of the ``controllers``
    registry or of :data:`LEARNED`; ``controller_options`` map a benchmarked
    scripted controller to fields of its parameter dataclass; ``policies`` map a
    learned row to a policy bundle (default: the shipped one for a registered
    scenario); ``chunk_size`` seeds run as one batch (one task).
    """

    scenario: str | Scenario = "default"
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    horizon: float = 40.0
    window: tuple[float, float] | None = None
    out: str = "results"
    x0_std: float = BENCH_X0_STD
    progress: bool = True
    figures: bool = True
    controller_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    policies: dict[str, str] = field(default_factory=dict)
    command: str = ""
    chunk_size: int = DEFAULT_CHUNK
    decompose: bool = False

    def __post_init__(self) -> None:
        o = "BenchConfig"
        names = tuple(self.controllers)
        object.__setattr__(self, "controllers", names)
        if not names:
            raise BenchError(f"{o}.controllers: need at least one", "--controllers")
        if len(set(names)) != len(names):
            raise BenchError(
                f"{o}.controllers: listed twice: {_dups(names)}", "--controllers"
            )
        seeds = tuple(self.seeds)
        if not 1 <= len(seeds) <= MAX_SEEDS:
            raise BenchError(f"{o}.seeds: need 1..{MAX_SEEDS} seeds", "--seeds")
        try:
            checked = tuple(
                check_int(s, f"{o}.seeds[{k}]", 0, MAX_SEED)
                for k, s in enumerate(seeds)
            )
        except (TypeError, ValueError) as exc:
            raise BenchError(str(exc), "--seeds") from None
        if len(set(checked)) != len(checked):
            raise BenchError(f"{o}.seeds: listed twice: {_dups(checked)}", "--seeds")
        object.__setattr__(self, "seeds", checked)
        horizon = _checked(
            check_real,
            "--horizon",
            self.horizon,
            f"{o}.horizon",
            0.0,
            MAX_TIME,
            lo_open=True,
            unit="s",
        )
        x0_std = _checked(check_real, "--x0-std", self.x0_std, f"{o}.x0_std", 0.0)
        chunk = _checked(
            check_int, "--chunk-size", self.chunk_size, f"{o}.chunk_size", 1, MAX_SEEDS
        )
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "x0_std", x0_std)
        object.__setattr__(self, "chunk_size", chunk)
        if self.window is not None:
            object.__setattr__(self, "window", _check_window(self.window, horizon))


def _dups(values: Sequence[Any]) -> list[Any]:
    """The first few values that occur more than once, sorted."""
    return sorted(v for v, n in collections.Counter(values).items() if n > 1)[:5]


def _checked(check: Callable[..., Any], option: str, *args: Any, **kw: Any) -> Any:
    """``check(*args, **kw)`` with its errors as :class:`BenchError` of ``option``."""
    try:
        return check(*args, **kw)
    except (TypeError, ValueError) as exc:
        raise BenchError(str(exc), option) from None


def _check_window(window: Any, horizon: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in window)
    except (TypeError, ValueError):
        raise BenchError(
            f"BenchConfig.window: expected (t_start, t_end), got {window!r}", "--window"
        ) from None
    if not (0.0 <= lo < hi <= horizon):
        raise BenchError(
            f"BenchConfig.window: need 0 <= t_start < t_end <= horizon {horizon:g}, "
            f"got {window!r}",
            "--window",
        )
    return (lo, hi)


def bench_scenario(
    scenario: str | Scenario, horizon: float, x0_std: float = BENCH_X0_STD
) -> Scenario:
    """The scenario at the controllers' design rate (one plant step per env step),
    with per-seed initial-state jitter ``x0_std`` (name, JSON file or scenario)."""
    scn = scenarios.resolve(scenario)
    sim = dataclasses.replace(scn.sim, substeps=1, horizon=horizon, x0_std=x0_std)
    return scn.replace(sim=sim)


def leader_omegas(leader: LeaderConfig) -> tuple[float, ...] | None:
    """Reference frequencies for the lag metrics, dominant (largest |A|) first.

    ``None`` for a non-sinusoidal reference; ties keep the configuration order.
    """
    freqs = reference_freqs(leader)
    if not freqs:
        return None
    amp = {w: abs(a) for a, w in zip(leader.amplitudes, leader.freqs, strict=True)}
    return tuple(sorted(freqs, key=lambda w: -amp[w]))


def metric_names(scn: Scenario) -> tuple[str, ...]:
    """Metrics a run on ``scn`` reports: :data:`METRICS` plus per-component ones."""
    omegas = leader_omegas(scn.leader)
    if omegas is None or len(omegas) < 2:
        return METRICS
    extra = tuple(
        metrics.component_key(m, w)
        for w in omegas
        for m in ("phase_lag_deg", "amplitude_ratio")
    )
    return METRICS + extra


def evaluate(
    scn: Scenario, ro: Rollout, window: tuple[float, float] | None
) -> dict[str, np.ndarray]:
    """Per-seed, per-agent metrics: ``metric -> (S, N)`` (nan for diverged seeds)."""
    omegas = leader_omegas(scn.leader)
    names = metric_names(scn)
    out = {m: np.full((len(ro.diverged), scn.size), np.nan) for m in names}
    for s in range(len(ro.diverged)):
        if ro.diverged[s]:
            continue
        res = metrics.summarize(
            ro.t, ro.y[s], ro.y_ref, ro.u[s], scn.sim.u_max, omegas, window
        )
        for m in names:
            out[m][s] = res[m]
    return out


# ------------------------------------------------------------------------- tasks
def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _freeze(value: Any, where: str) -> Any:
    """Option values as hashable, JSON-serialisable data (lists become tuples)."""
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v, where) for v in value)
    if value is None or isinstance(value, (bool, int, float, str)):
        if isinstance(value, float) and not math.isfinite(value):
            raise BenchError(f"{where}: must be finite, got {value!r}", "--set")
        return value
    raise BenchError(
        f"{where}: expected a number, string, bool or sequence, got "
        f"{type(value).__name__}",
        "--set",
    )


def _thaw(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_thaw(v) for v in value)
    return value


@dataclass(frozen=True, slots=True, kw_only=True)
class BenchTask:
    """One controller on one chunk of seeds: the unit of work of a benchmark.

    Attributes
    ----------
    scenario_json : str
        The resolved scenario (before the bench's horizon / substeps / jitter) as
        :func:`masenv.simulator.config.scenario_to_json` text.
    controller : str
        Row name: a ``controllers`` registry name or a :data:`LEARNED` kind.
    options : tuple of (str, value)
        Controller parameter overrides, sorted by name.
    policy : str or None
        Policy bundle directory of a learned row.
    policy_digest : str or None
        SHA-256 of the bundle's files (checked again by :func:`run_task`).
    seeds : tuple of int
        The seeds of this chunk (env b gets ``seeds[b]``).
    horizon : float
        Episode length (s).
    window : tuple of float
        Steady-state window of the metrics (s).
    x0_std : float
        Initial-state jitter.
    record : bool
        Keep the trajectory of ``seeds[0]`` (the figures' seed).
    task_id : str
        SHA-256 (first 24 hex digits) of all the above, the package version and
        :data:`TASK_FORMAT`; ``policy`` enters only through its digest.
    """

    scenario_json: str
    controller: str
    options: tuple[tuple[str, Any], ...] = ()
    policy: str | None = None
    policy_digest: str | None = None
    seeds: tuple[int, ...]
    horizon: float
    window: tuple[float, float]
    x0_std: float
    record: bool = False
    task_id: str = field(init=False, default="")

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "window", tuple(float(v) for v in self.window))
        object.__setattr__(self, "options", tuple(sorted(self.options)))
        object.__setattr__(self, "task_id", self._digest())

    def _digest(self) -> str:
        from masenv import __version__

        payload = {
            "format": TASK_FORMAT,
            "version": __version__,
            "scenario": _sha256(self.scenario_json),
            "controller": self.controller,
            "options": [[k, v] for k, v in self.options],
            "policy_digest": self.policy_digest,
            "seeds": list(self.seeds),
            "horizon": self.horizon,
            "window": list(self.window),
            "x0_std": self.x0_std,
            "record": self.record,
        }
        return hashlib.sha256(_canonical(payload).encode()).hexdigest()[:24]

    def scenario(self) -> Scenario:
        """The resolved scenario of the task."""
        return _scenario_from_json(self.scenario_json)

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible data (:meth:`from_dict` restores an equal task)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["options"] = [[k, v] for k, v in self.options]
        out["seeds"] = list(self.seeds)
        out["window"] = list(self.window)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BenchTask:
        """Rebuild a task; raises ``ValueError`` if its ``task_id`` does not match."""
        kwargs = {k: v for k, v in data.items() if k != "task_id"}
        kwargs["options"] = tuple((k, _thaw(v)) for k, v in kwargs.get("options", ()))
        task = cls(**kwargs)
        if "task_id" in data and data["task_id"] != task.task_id:
            raise ValueError(
                f"BenchTask.from_dict: task_id {data['task_id']!r} does not match the "
                f"task's content ({task.task_id!r})"
            )
        return task


@functools.lru_cache(maxsize=16)
def _sha256(text: str) -> str:
    """SHA-256 of a (large, shared) scenario text, once per text per process."""
    return hashlib.sha256(text.encode()).hexdigest()


@functools.lru_cache(maxsize=16)
def _scenario_from_json(text: str) -> Scenario:
    return scenario_from_json(text)


@dataclass(frozen=True, slots=True, kw_only=True)
class TaskResult:
    """What :func:`run_task` returns for one :class:`BenchTask`.

    Attributes
    ----------
    task_id : str
        Id of the task.
    controller : str
        Row name.
    seeds : tuple of int
        The task's seeds, in order.
    metrics : dict of str to ndarray, shape (S, N)
        Per-seed, per-agent metrics (nan for diverged seeds).
    diverged : ndarray of bool, shape (S,)
        Seeds whose state left the bound.
    wall_s : float
        Wall time of the task (s); the only field that differs between two runs.
    trajectory : Rollout or None
        The rollout of ``seeds[0]`` (one seed) if the task recorded it.
    """

    task_id: str
    controller: str
    seeds: tuple[int, ...]
    metrics: dict[str, np.ndarray]
    diverged: np.ndarray
    wall_s: float
    trajectory: Rollout | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible data (floats round-trip exactly; nan stays nan)."""
        traj = None
        if self.trajectory is not None:
            ro = self.trajectory
            traj = {k: getattr(ro, k).tolist() for k in ("t", "y", "y_ref", "u", "w")}
            traj["diverged"] = ro.diverged.tolist()
            traj["wall"] = ro.wall
        return {
            "task_id": self.task_id,
            "controller": self.controller,
            "seeds": list(self.seeds),
            "metrics": {k: v.tolist() for k, v in self.metrics.items()},
            "diverged": self.diverged.tolist(),
            "wall_s": self.wall_s,
            "trajectory": traj,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TaskResult:
        """Inverse of :meth:`to_dict`."""
        traj = data.get("trajectory")
        ro = None
        if traj is not None:
            ro = Rollout(
                **{
                    k: np.asarray(traj[k], dtype=np.float64)
                    for k in ("t", "y", "y_ref", "u", "w")
                },
                diverged=np.asarray(traj["diverged"], dtype=bool),
                wall=float(traj["wall"]),
            )
        return cls(
            task_id=str(data["task_id"]),
            controller=str(data["controller"]),
            seeds=tuple(int(s) for s in data["seeds"]),
            metrics={
                k: np.asarray(v, dtype=np.float64) for k, v in data["metrics"].items()
            },
            diverged=np.asarray(data["diverged"], dtype=bool),
            wall_s=float(data["wall_s"]),
            trajectory=ro,
        )


def policy_path(scenario: str, kind: str) -> Path:
    """Where the shipped policy of ``kind`` for ``scenario`` lives."""
    return MODELS_DIR / scenario / kind


def available_learned(scenario: str | Scenario) -> tuple[str, ...]:
    """Learned rows with a shipped policy for a *registered* scenario name (and the
    ``rl`` extra); none for scenario files or objects."""
    if not isinstance(scenario, str) or scenario not in scenarios.names():
        return ()
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return ()
    return tuple(k for k in LEARNED if policy_path(scenario, k).exists())


def learned_row(pol: Any) -> str:
    """The bench row of a loaded policy: its kind, or ``ppo-residual-nocomp`` for a
    residual whose base controller has ``backlash_compensation=False``."""
    kind = str(pol.kind)
    res = getattr(pol, "residual", None)
    nocomp = res is not None and res.base_options.get("backlash_compensation") is False
    return "ppo-residual-nocomp" if kind == "ppo-residual" and nocomp else kind


def _bundle_dir(path: str | Path) -> Path:
    root = Path(path)
    return root.parent if root.is_file() else root


def bundle_digest(path: str | Path) -> str:
    """SHA-256 over the names and contents of a bundle's regular files."""
    root = _bundle_dir(path)
    h = hashlib.sha256()
    for p in sorted(q for q in root.iterdir() if q.is_file()):
        h.update(p.name.encode() + b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=8)
def _load_policy(path: str, digest: str) -> Any:
    """Load (once per process and bundle content) a learned policy bundle."""
    del digest  # part of the cache key only
    from agents.policies import load_policy as load_bundle

    return load_bundle(path)


def load_policy(path: str | Path, option: str = "--policy") -> tuple[Any, str]:
    """Load a policy bundle before any simulation; return it and its digest.

    Any failure (missing files, truncated zip, bad metadata) becomes a
    :class:`BenchError` naming the path, so the CLI prints one line.
    """
    root = _bundle_dir(path)
    if not root.is_dir():
        raise BenchError(
            f"{path}: no policy bundle there (train one: masenv train)", option
        )
    try:
        digest = bundle_digest(root)
        return _load_policy(str(root.resolve()), digest), digest
    except ImportError as exc:
        raise BenchError(
            f"{path}: learned policies need the 'rl' extra ({exc})", option
        ) from None
    except Exception as exc:  # an untrusted file: report any failure as one line
        raise BenchError(
            f"{path}: not a loadable policy bundle ({type(exc).__name__}: {exc})",
            option,
        ) from None


def _controller_options(
    cfg: BenchConfig, ctx: controllers.ControlContext
) -> dict[str, tuple[tuple[str, Any], ...]]:
    """Every ``--set`` option checked by building its controller once."""
    unknown = sorted(set(cfg.controller_options) - set(cfg.controllers))
    if unknown:
        raise BenchError(
            f"options for {unknown}, which are not benchmarked "
            f"(controllers: {', '.join(cfg.controllers)})",
            "--set",
        )
    out: dict[str, tuple[tuple[str, Any], ...]] = {}
    for name, opts in cfg.controller_options.items():
        if name in LEARNED:
            raise BenchError(f"{name}: learned policies take no options", "--set")
        params = controllers.defaults(name)
        known = [f.name for f in dataclasses.fields(params)]
        bad = sorted(set(opts) - set(known))
        if bad:
            raise BenchError(
                f"{name}.{bad[0]}: {type(params).__name__} has no field {bad[0]!r}; "
                f"fields: {', '.join(known)}",
                "--set",
            )
        frozen = tuple(
            (str(k), _freeze(v, f"{name}.{k}")) for k, v in sorted(opts.items())
        )
        try:
            controllers.make(name, ctx, **dict(frozen))
        except (TypeError, ValueError) as exc:
            raise BenchError(f"{name}: {exc}", "--set") from None
        out[name] = frozen
    return out


def plan(cfg: BenchConfig) -> list[BenchTask]:
    """Validate ``cfg`` and split it into tasks (controller-major, seed order).

    Raises
    ------
    BenchError
        For an unknown scenario or controller, a bad option, a missing or broken
        policy bundle, a window outside the horizon, or a chunk whose trajectory
        record would exceed :data:`MAX_TASK_BYTES` (the ``option`` attribute names
        the CLI option). Nothing is simulated before these checks pass.
    """
    try:
        base = scenarios.resolve(cfg.scenario)
        scn = bench_scenario(base, cfg.horizon, cfg.x0_std)
    except (TypeError, ValueError) as exc:
        raise BenchError(str(exc), "--scenario") from None
    known = set(controllers.names())
    bad = [c for c in cfg.controllers if c not in known and c not in LEARNED]
    if bad:
        raise BenchError(
            f"unknown controller(s) {bad}; known: {', '.join([*known, *LEARNED])}",
            "--controllers",
        )
    ctx = controllers.ControlContext.from_scenario(scn)
    options = _controller_options(cfg, ctx)
    window = cfg.window or metrics.default_window(np.array([0.0, cfg.horizon]))
    _check_memory(cfg, scn)
    scenario_json = scenario_to_json(base)
    chunks = [
        cfg.seeds[k : k + cfg.chunk_size]
        for k in range(0, len(cfg.seeds), cfg.chunk_size)
    ]
    tasks: list[BenchTask] = []
    for name in cfg.controllers:
        bundle, digest = None, None
        if name in LEARNED:
            bundle, digest = _learned_bundle(cfg, name, base)
        for k, chunk in enumerate(chunks):
            tasks.append(
                BenchTask(
                    scenario_json=scenario_json,
                    controller=name,
                    options=options.get(name, ()),
                    policy=bundle,
                    policy_digest=digest,
                    seeds=chunk,
                    horizon=cfg.horizon,
                    window=window,
                    x0_std=cfg.x0_std,
                    record=k == 0,
                )
            )
    return tasks


def _learned_bundle(cfg: BenchConfig, kind: str, base: Scenario) -> tuple[str, str]:
    if kind in cfg.policies:
        path = Path(cfg.policies[kind])
    elif isinstance(cfg.scenario, str) and cfg.scenario in scenarios.names():
        path = policy_path(cfg.scenario, kind)
    else:
        raise BenchError(
            f"{kind}: no shipped policy for scenario {base.name!r}; pass a bundle",
            "--policy",
        )
    pol, digest = load_policy(path)
    if learned_row(pol) != kind:
        raise BenchError(
            f"{path} holds a {learned_row(pol)!r} policy, not {kind!r}", "--policy"
        )
    return str(_bundle_dir(path).resolve()), digest


def _check_memory(cfg: BenchConfig, scn: Scenario) -> None:
    samples = round(cfg.horizon / scn.sim.dt) + 1
    per_seed = samples * scn.size * _RECORDED * 8
    if per_seed > MAX_TASK_BYTES:
        raise BenchError(
            f"one seed of {cfg.horizon:g} s records {per_seed / 2**20:.0f} MiB > "
            f"{MAX_TASK_BYTES / 2**20:.0f} MiB; use a shorter horizon",
            "--horizon",
        )
    size = min(cfg.chunk_size, len(cfg.seeds))
    if size * per_seed > MAX_TASK_BYTES:
        raise BenchError(
            f"a task of {size} seeds records {size * per_seed / 2**20:.0f} MiB > "
            f"{MAX_TASK_BYTES / 2**20:.0f} MiB; use a chunk size <= "
            f"{MAX_TASK_BYTES // per_seed}",
            "--chunk-size",
        )


def run_task(task: BenchTask) -> TaskResult:
    """Run one task: its seeds as one batch, metrics per seed.

    Deterministic: the same task gives the same metrics, divergence flags and
    trajectory (bit for bit) in any process and in any order of tasks; only
    ``wall_s`` differs.
    """
    start = time.perf_counter()
    base = task.scenario()
    scn = bench_scenario(base, task.horizon, task.x0_std)
    if task.controller in LEARNED:
        if task.policy is None or task.policy_digest is None:
            raise ValueError(f"task {task.task_id}: a learned row needs a policy")
        if bundle_digest(task.policy) != task.policy_digest:
            raise ValueError(
                f"task {task.task_id}: policy bundle {task.policy} changed since "
                "planning (digest mismatch)"
            )
        import torch

        from agents.ppo import rollout_learned

        torch.set_num_threads(1)
        pol = _load_policy(task.policy, task.policy_digest)
        ro = rollout_learned(pol, base, task.seeds, task.horizon, x0_std=task.x0_std)
    else:
        ctx = controllers.ControlContext.from_scenario(scn)
        ctrl = controllers.make(task.controller, ctx, **dict(task.options))
        ro = rollout(scn, ScriptedPolicy(ctrl), task.seeds)
    per = evaluate(scn, ro, task.window)
    trajectory = None
    if task.record:
        trajectory = Rollout(
            t=ro.t,
            y=ro.y[:1].copy(),
            y_ref=ro.y_ref,
            u=ro.u[:1].copy(),
            w=ro.w[:1].copy(),
            diverged=ro.diverged[:1].copy(),
            wall=ro.wall,
        )
    return TaskResult(
        task_id=task.task_id,
        controller=task.controller,
        seeds=task.seeds,
        metrics=per,
        diverged=ro.diverged.copy(),
        wall_s=time.perf_counter() - start,
        trajectory=trajectory,
    )


# ------------------------------------------------------------------------- merge
def _stats(values: np.ndarray) -> dict[str, Any]:
    finite = values[np.isfinite(values)]
    return {
        "mean": float(finite.mean()) if finite.size else math.nan,
        "std": float(finite.std()) if finite.size else math.nan,
        "per_seed": [float(v) for v in values],
    }


def _ordered(
    tasks: Sequence[BenchTask], results: Iterable[TaskResult]
) -> list[TaskResult]:
    """Results in plan order; refuses duplicates, unknown and missing tasks."""
    expected = {t.task_id for t in tasks}
    by_id: dict[str, TaskResult] = {}
    for res in results:
        if res.task_id in by_id:
            raise ValueError(f"merge: two results for task {res.task_id}")
        if res.task_id not in expected:
            raise ValueError(f"merge: result for unknown task {res.task_id}")
        by_id[res.task_id] = res
    missing = [t.task_id for t in tasks if t.task_id not in by_id]
    if missing:
        raise ValueError(
            f"merge: {len(missing)} of {len(tasks)} tasks have no result "
            f"(first: {missing[0]})"
        )
    return [by_id[t.task_id] for t in tasks]


def merge(cfg: BenchConfig, results: Iterable[TaskResult]) -> dict[str, Any]:
    """The results document of ``cfg`` from task results in any order.

    Raises
    ------
    ValueError
        If a task of :func:`plan` has no result, or a result is duplicated or
        belongs to no planned task.
    """
    tasks = plan(cfg)
    ordered = _ordered(tasks, results)
    scn = bench_scenario(tasks[0].scenario(), cfg.horizon, cfg.x0_std)
    agents = [f"follower_{j}" for j in range(scn.size)]
    names = metric_names(scn)
    per: dict[str, dict[str, np.ndarray]] = {}
    doc: dict[str, Any] = {
        "scenario": scn.name,
        "scenario_source": cfg.scenario if isinstance(cfg.scenario, str) else None,
        "seeds": list(cfg.seeds),
        "horizon": cfg.horizon,
        "x0_std": cfg.x0_std,
        "window": list(tasks[0].window),
        "dt": scn.sim.dt,
        "metrics": list(names),
        "agents": {a: scn.agents[j].name for j, a in enumerate(agents)},
        "controllers": {},
    }
    for name in cfg.controllers:
        rows = [r for r in ordered if r.controller == name]
        per[name] = {m: np.concatenate([r.metrics[m] for r in rows]) for m in names}
        diverged = np.concatenate([r.diverged for r in rows])
        doc["controllers"][name] = {
            "diverged": int(diverged.sum()),
            "wall_s": float(sum(r.wall_s for r in rows)),
            "agents": {
                a: {m: _stats(per[name][m][:, j]) for m in names}
                for j, a in enumerate(agents)
            },
        }
    doc["claims"] = claims(per)
    doc["tasks"] = [t.task_id for t in tasks]
    doc["chunk_size"] = cfg.chunk_size
    doc["machine"] = _machine()
    doc["command"] = cfg.command
    return doc


def figure_traces(results: Iterable[TaskResult]) -> dict[str, Rollout]:
    """The recorded first-seed trajectory of every controller (for the figures)."""
    return {r.controller: r.trajectory for r in results if r.trajectory is not None}


def claims(per: dict[str, dict[str, np.ndarray]]) -> dict[str, float]:
    """Paper-claim numbers (mean over agents of per-agent seed means).

    * ``rms_improvement_vs_nocomp``: 1 - RMS(atcbaic)/RMS(atcbaic-nocomp) (paper: 50 %);
    * ``phase_lag_reduction_vs_pid``: 1 - |lag(atcbaic)|/|lag(pid)| (paper: 20 %);
    * ``rms_ratio_dsc_vs_atcbaic``: RMS(dsc)/RMS(atcbaic) at equal filter constant;
    * ``rms_improvement_<learned>_vs_atcbaic``: 1 - mean RMS / mean RMS(atcbaic)
      (issue 4 target for the residual: >= 30 % on backlash-mismatch), and
      ``tv_ratio_<learned>_vs_atcbaic``: mean TV(u) / mean TV(u) of atcbaic.
    """

    def agent_means(name: str, metric: str) -> np.ndarray:
        return np.nanmean(per[name][metric], axis=0)

    out: dict[str, float] = {}
    if "atcbaic" in per and "atcbaic-nocomp" in per:
        imp = metrics.improvement(
            agent_means("atcbaic", "rms"), agent_means("atcbaic-nocomp", "rms")
        )
        out["rms_improvement_vs_nocomp"] = float(np.nanmean(imp))
    if "atcbaic" in per and "pid" in per:
        imp = metrics.improvement(
            np.abs(agent_means("atcbaic", "phase_lag_deg")),
            np.abs(agent_means("pid", "phase_lag_deg")),
        )
        out["phase_lag_reduction_vs_pid"] = float(np.nanmean(imp))
    if "atcbaic" in per and "dsc" in per:
        ratio = agent_means("dsc", "rms") / agent_means("atcbaic", "rms")
        out["rms_ratio_dsc_vs_atcbaic"] = float(np.nanmean(ratio))
    for kind in LEARNED:
        if "atcbaic" in per and kind in per:
            key = kind.replace("-", "_")
            base_rms = float(np.nanmean(agent_means("atcbaic", "rms")))
            out[f"rms_improvement_{key}_vs_atcbaic"] = (
                1.0 - float(np.nanmean(agent_means(kind, "rms"))) / base_rms
            )
            out[f"tv_ratio_{key}_vs_atcbaic"] = float(
                np.nanmean(agent_means(kind, "u_tv"))
            ) / float(np.nanmean(agent_means("atcbaic", "u_tv")))
    return out


class _Progress:
    """tqdm over tasks if available (the ``rl`` extra), else silent."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._bar: Any = None
        if enabled:
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=total, unit="task", file=sys.stderr, leave=False)
            except ImportError:
                self._bar = None

    def step(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_description(text)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_serial(tasks: Sequence[BenchTask], progress: bool = False) -> list[TaskResult]:
    """Run tasks one after the other in this process (a progress bar over tasks)."""
    bar = _Progress(len(tasks), progress)
    out = []
    try:
        for task in tasks:
            out.append(run_task(task))
            bar.step(f"{task.controller} seeds {task.seeds[0]}..{task.seeds[-1]}")
    finally:
        bar.close()
    return out


def run(cfg: BenchConfig) -> tuple[dict[str, Any], dict[str, Rollout]]:
    """Plan, run every task here, merge: the document and the figures' traces.

    The traces hold the first seed of every controller only (shape (1, T, N)).
    """
    results = run_serial(plan(cfg), cfg.progress)
    return attach_decomposition(cfg, merge(cfg, results)), figure_traces(results)


def attach_decomposition(cfg: BenchConfig, doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with the error decomposition of ``cfg`` if ``cfg.decompose``.

    The decomposition's rows (some of them privileged oracles) live under
    ``doc["decomposition"]``, never under ``doc["controllers"]``: the fair
    comparison, the claims and the figures do not see them.
    """
    if not cfg.decompose:
        return doc
    from train.bench.decompose import decompose

    dec = decompose(
        cfg.scenario,
        cfg.seeds,
        cfg.horizon,
        window=(float(doc["window"][0]), float(doc["window"][1])),
        x0_std=cfg.x0_std,
    )
    return {**doc, "decomposition": dec.to_dict()}


def _machine() -> str:
    """Short machine description for the README footnote."""
    import os

    cpu = platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


# ----------------------------------------------------------------------- writers
_TABLE_METRICS = (
    ("rms", 1e3, "RMS (mm)"),
    ("phase_lag_deg", 1.0, "lag (deg)"),
    ("u_tv", 1.0, "TV(u)"),
)


def _table_rows(doc: dict[str, Any]) -> list[tuple[str, float, str]]:
    rows = list(_TABLE_METRICS)
    components = [m for m in doc.get("metrics", ()) if m.startswith("phase_lag_deg@")]
    if components:  # multi-sine: the dominant-component lag, then every component
        rows[1] = ("phase_lag_deg", 1.0, "lag, dominant (deg)")
        for m in components:
            rows.insert(-1, (m, 1.0, f"lag at {m.split('@')[1]} rad/s (deg)"))
    return rows


def markdown_table(doc: dict[str, Any]) -> str:
    """The results table: per controller, per agent mean +- std over seeds."""
    agents = list(doc["agents"])
    head = (
        "| controller | metric | "
        + " | ".join(doc["agents"][a] for a in agents)
        + " | diverged |"
    )
    lines = [head, "|" + "---|" * (len(agents) + 3)]
    for name, res in doc["controllers"].items():
        for key, scale, label in _table_rows(doc):
            cells = []
            for a in agents:
                st = res["agents"][a][key]
                cells.append(f"{st['mean'] * scale:.2f} ± {st['std'] * scale:.2f}")
            lines.append(
                f"| {name} | {label} | " + " | ".join(cells) + f" | {res['diverged']} |"
            )
    return "\n".join(lines)


def claim_lines(doc: dict[str, Any]) -> list[str]:
    """Human-readable paper-claim lines."""
    c = doc["claims"]
    out = []
    if "rms_improvement_vs_nocomp" in c:
        out.append(
            "RMS improvement of atcbaic over atcbaic-nocomp: "
            f"{100 * c['rms_improvement_vs_nocomp']:.1f} % "
            "(paper: 50 %)"
        )
    if "phase_lag_reduction_vs_pid" in c:
        out.append(
            "phase-lag reduction of atcbaic vs pid: "
            f"{100 * c['phase_lag_reduction_vs_pid']:.1f} % "
            "(paper: 20 %)"
        )
    for kind in LEARNED:
        key = kind.replace("-", "_")
        if f"rms_improvement_{key}_vs_atcbaic" in c:
            ratio = 1.0 - c[f"rms_improvement_{key}_vs_atcbaic"]
            out.append(
                f"{kind} vs atcbaic: mean RMS x{ratio:.3g} "
                f"(improvement {100 * (1 - ratio):.1f} %), "
                f"TV(u) x{c[f'tv_ratio_{key}_vs_atcbaic']:.2f}"
            )
    if "rms_ratio_dsc_vs_atcbaic" in c:
        out.append(
            "RMS(dsc) / RMS(atcbaic) at equal filter constant: "
            f"{c['rms_ratio_dsc_vs_atcbaic']:.2f}"
        )
    return out


def csv_text(doc: dict[str, Any]) -> str:
    """Long format: controller, agent, agent_name, metric, seed, value."""
    rows = ["controller,agent,agent_name,metric,seed,value"]
    for name, res in doc["controllers"].items():
        for a, mets in res["agents"].items():
            for m, st in mets.items():
                for seed, v in zip(doc["seeds"], st["per_seed"], strict=True):
                    rows.append(f"{name},{a},{doc['agents'][a]},{m},{seed},{v!r}")
    return "\n".join(rows) + "\n"


def write_csv(doc: dict[str, Any], path: Path) -> None:
    """Write :func:`csv_text` to ``path``."""
    path.write_text(csv_text(doc))


def write_figures(
    doc: dict[str, Any], rolls: Mapping[str, Rollout], out: Path, run_id: str = ""
) -> list[Path]:
    """Outputs vs leader, tracking errors, u and w per controller; comparison chart.

    ``rolls`` holds one trajectory (the first seed) per controller; every PNG
    carries ``run_id`` in its metadata (``masenv-run``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    meta = {"masenv-run": run_id} if run_id else None
    names = [doc["agents"][a] for a in doc["agents"]]
    paths = []
    for ctrl, ro in rolls.items():
        fig, axes = plt.subplots(3, 1, figsize=(9, 9))
        axes[1].sharex(axes[0])
        axes[0].plot(ro.t, ro.y_ref, "k--", lw=1.5, label="leader $y_r$")
        for j, nm in enumerate(names):
            axes[0].plot(ro.t, ro.y[0, :, j], lw=1, label=nm)
            axes[1].plot(ro.t, 1e3 * (ro.y[0, :, j] - ro.y_ref), lw=1)
        axes[0].set_ylabel("output (m)")
        axes[0].legend(ncol=3, fontsize=8)
        axes[1].set_ylabel("tracking error (mm)")
        lim = np.nanmax(
            np.abs(1e3 * (ro.y[0, len(ro.t) // 2 :] - ro.y_ref[len(ro.t) // 2 :, None]))
        )
        if np.isfinite(lim) and lim > 0:
            axes[1].set_ylim(-3 * lim, 3 * lim)
        # show the agent where the actuator nonlinearity bites hardest
        j = int(np.nanargmax(np.nanmean(np.abs(ro.u[0] - ro.w[0]), axis=0)))
        zoom = ro.t >= ro.t[-1] - ZOOM_SECONDS  # steady state: the gap is visible
        for sig, label in ((ro.u, "command u"), (ro.w, "actuator output w")):
            axes[2].plot(
                ro.t[zoom], sig[0, zoom, j], lw=0.9, label=f"{label} ({names[j]})"
            )
        axes[2].set_ylabel("u, w")
        axes[2].set_xlabel("t (s)")
        axes[2].legend(fontsize=8)
        fig.suptitle(f"{ctrl} on {doc['scenario']} (seed {doc['seeds'][0]})")
        fig.tight_layout()
        p = out / f"trajectories_{ctrl}.png"
        fig.savefig(p, dpi=100, metadata=meta)
        plt.close(fig)
        paths.append(p)
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / max(len(rolls), 1)
    x = np.arange(len(names))
    for i, (ctrl, res) in enumerate(doc["controllers"].items()):
        means = [1e3 * res["agents"][a]["rms"]["mean"] for a in doc["agents"]]
        stds = [1e3 * res["agents"][a]["rms"]["std"] for a in doc["agents"]]
        ax.bar(x + i * width, means, width, yerr=stds, label=ctrl)
    ax.set_xticks(x + width * (len(rolls) - 1) / 2, names)
    ax.set_ylabel("steady-state RMS tracking error (mm)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / "comparison.png"
    fig.savefig(p, dpi=100, metadata=meta)
    plt.close(fig)
    paths.append(p)
    return paths


def write(
    doc: dict[str, Any],
    figures_data: Mapping[str, Rollout],
    out: str | Path,
    *,
    figures: bool = True,
) -> Path:
    """Write every artefact of a run into ``out`` atomically; return ``out``.

    ``results.json`` (with the run id), ``results.md``, ``results.csv``, the
    figures if ``figures`` (and matplotlib is installed) and the manifest are
    written into a staging directory that replaces ``out`` only when complete.
    """
    with RunDirectory(out, "bench", command=doc.get("command", "")) as run_dir:
        doc = {**doc, "run_id": run_dir.run_id}
        stage = run_dir.path
        (stage / "results.json").write_text(json.dumps(doc, indent=1))
        table = markdown_table(doc)
        extra = ""
        if "decomposition" in doc:
            from train.bench.decompose import markdown as decomposition_markdown

            extra = "\n" + decomposition_markdown(doc["decomposition"]) + "\n"
        (stage / "results.md").write_text(
            table + "\n\n" + "\n".join(claim_lines(doc)) + "\n" + extra
        )
        (stage / "results.csv").write_text(csv_text(doc))
        if figures and figures_skip_reason() is None:
            write_figures(doc, figures_data, stage, run_dir.run_id)
        return run_dir.commit()


def main(cfg: BenchConfig) -> dict[str, Any]:
    """Check the output, run, write every artefact into ``cfg.out``; return the doc.

    Figures are skipped when matplotlib is missing (see :func:`figures_skip_reason`;
    the CLI says so before the run).
    """
    check_target(cfg.out)
    doc, traces = run(cfg)
    write(doc, traces, cfg.out, figures=cfg.figures)
    return doc


# --------------------------------------------------------------------------- CLI
def parse_seeds(text: str, option: str = "--seeds") -> tuple[int, ...]:
    """Seeds from ``5`` (the seed 5), ``100-104`` (100..104) or ``1,3,7``.

    A single integer is always that one seed (``--num-seeds K`` means 0..K-1).
    Every seed is an int in ``[0, 2**63 - 1]``; duplicates are an error.
    """
    raw = text.strip()
    try:
        if "," in raw:
            seeds = [int(s) for s in raw.split(",") if s.strip()]
        elif "-" in raw[1:]:
            lo_s, hi_s = raw.split("-", 1)
            lo, hi = int(lo_s), int(hi_s)
            if hi < lo:
                raise BenchError(f"{option}: empty range {raw!r}", option)
            if hi - lo + 1 > MAX_SEEDS:
                raise BenchError(f"{option}: more than {MAX_SEEDS} seeds", option)
            seeds = list(range(lo, hi + 1))
        else:
            seeds = [int(raw)]
    except ValueError as exc:
        if isinstance(exc, BenchError):
            raise
        raise BenchError(
            f"{option}: expected a seed, a list a,b,c or a range a-b, got {text!r}",
            option,
        ) from None
    if not seeds:
        raise BenchError(f"{option}: no seeds in {text!r}", option)
    bad = [s for s in seeds if not 0 <= s <= MAX_SEED]
    if bad:
        raise BenchError(
            f"{option}: seeds must be in [0, {MAX_SEED}], got {bad[0]}", option
        )
    if len(set(seeds)) != len(seeds):
        raise BenchError(f"{option}: seeds listed twice: {_dups(seeds)}", option)
    return tuple(seeds)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of ``masenv bench``."""
    parser.add_argument(
        "--scenario",
        default="default",
        help="registered scenario name or a scenario JSON file",
    )
    parser.add_argument(
        "--controllers",
        default=None,
        help="comma list (default: the five scripted controllers, plus ppo and "
        "ppo-residual where a trained policy ships for the scenario)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME.FIELD=VALUE",
        help="override a controller parameter, e.g. atcbaic.observer_init=zero "
        "(repeatable; fields of the controller's parameter dataclass)",
    )
    parser.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="PATH",
        help="trained policy bundle for the ppo / ppo-residual row (its kind decides "
        "the row; repeatable)",
    )
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument(
        "--seeds",
        default=None,
        help="seeds: one seed '7', a list '1,3,7' or a range '100-104' "
        "(default: --num-seeds 5)",
    )
    seeds.add_argument(
        "--num-seeds",
        type=int,
        default=None,
        metavar="K",
        help="the seeds 0..K-1",
    )
    parser.add_argument("--horizon", type=float, default=40.0, help="seconds")
    parser.add_argument(
        "--chunk-size",
        type=int,
        default=DEFAULT_CHUNK,
        help=f"seeds per batch (task); bounds the memory (default {DEFAULT_CHUNK})",
    )
    parser.add_argument("--out", default="results", help="output directory")
    parser.add_argument(
        "--decompose",
        action="store_true",
        help="also print the error decomposition (nocomp / identified / adaptive "
        "inverse and the privileged oracle rows: true inverse, ideal actuators, "
        "true neighbour rates) and each cause's share of the RMS",
    )
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--write-golden",
        action="store_true",
        help="regenerate tests/regression/golden_metrics.json",
    )


def seeds_from_args(args: argparse.Namespace) -> tuple[tuple[int, ...], str]:
    """The seeds of ``--seeds`` / ``--num-seeds`` and how they were given."""
    if args.seeds is not None:
        return parse_seeds(args.seeds), f"--seeds {args.seeds}"
    count = 5 if args.num_seeds is None else args.num_seeds
    if not 1 <= count <= MAX_SEEDS:
        raise BenchError(
            f"--num-seeds: must be in [1, {MAX_SEEDS}], got {count}", "--num-seeds"
        )
    return tuple(range(count)), f"--num-seeds {count}"


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """A checked :class:`BenchConfig` from ``masenv bench`` arguments.

    Every check that does not need a simulation runs here or in :func:`plan`,
    which the CLI calls before any work; errors are :class:`BenchError`.
    """
    seeds, seeds_text = seeds_from_args(args)
    policies = policy_args(args.policy)
    options = _option_args(args.set)
    names = args.controllers
    if names is None:
        learned = sorted(set(available_learned(args.scenario)) | set(policies))
        names = ",".join((*DEFAULT_CONTROLLERS, *learned))
    listed = tuple(c.strip() for c in names.split(",") if c.strip())
    unused = sorted(set(policies) - set(listed))
    if unused:
        raise BenchError(
            f"bundles for {unused}, which are not benchmarked (add them to "
            "--controllers)",
            "--policy",
        )
    check_target(args.out)
    return BenchConfig(
        scenario=args.scenario,
        controllers=listed,
        policies=policies,
        controller_options=options,
        seeds=seeds,
        horizon=args.horizon,
        out=args.out,
        figures=not args.no_figures,
        progress=not args.no_progress,
        chunk_size=args.chunk_size,
        decompose=args.decompose,
        command=(
            f"masenv bench --scenario {args.scenario} --controllers "
            f"{names} {seeds_text} --horizon {args.horizon:g}"
            + (
                ""
                if args.chunk_size == DEFAULT_CHUNK
                else f" --chunk-size {args.chunk_size}"
            )
            + "".join(f" --policy {p}" for p in args.policy)
            + "".join(f" --set {o}" for o in args.set)
            + (" --decompose" if args.decompose else "")
        ),
    )


def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv bench`` (prints the table and the claim lines).

    Every input is checked (seeds, controllers, options, policy bundles, scenario,
    output directory, window, memory) before the first simulation; an error is one
    line naming the option (exit code 2 via :func:`train.cli.main`).
    """
    if args.write_golden:
        write_golden()
        print(f"wrote {GOLDEN_PATH}")
        return 0
    cfg = config_from_args(args)  # OptionError: one line via train.cli.main
    tasks = plan(cfg)
    figures = cfg.figures
    if figures and (reason := figures_skip_reason()) is not None:
        print(f"masenv bench: figures skipped: {reason}", file=sys.stderr)
        figures = False
    start = time.perf_counter()
    results = run_serial(tasks, cfg.progress)
    doc = attach_decomposition(cfg, merge(cfg, results))
    out = write(doc, figure_traces(results), cfg.out, figures=figures)
    print(markdown_table(doc))
    print()
    for line in claim_lines(doc):
        print(line)
    if "decomposition" in doc:
        from train.bench.decompose import markdown as decomposition_markdown

        print()
        print(decomposition_markdown(doc["decomposition"]))
    print(
        f"\n{len(cfg.controllers)} controllers x {len(cfg.seeds)} seeds x "
        f"{cfg.horizon:g} s in {len(tasks)} tasks, "
        f"{time.perf_counter() - start:.1f} s; results in {out}"
    )
    return 0


def _option_args(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Parse ``--set name.field=value`` (value: a Python literal, else a string)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        name, dot, fld = key.rpartition(".")
        if not sep or not dot or not name or not fld:
            raise BenchError(f"--set: expected NAME.FIELD=VALUE, got {item!r}", "--set")
        try:
            value: Any = ast.literal_eval(text)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            value = text
        if fld in out.get(name, {}):
            raise BenchError(f"--set: {name}.{fld} given twice", "--set")
        out.setdefault(name, {})[fld] = value
    return out


def policy_args(paths: Sequence[str]) -> dict[str, str]:
    """Map ``--policy`` paths to their rows by the kind stored in each bundle.

    Every bundle is loaded here, before any simulation.
    """
    out: dict[str, str] = {}
    for path in paths:
        pol, _ = load_policy(path)
        kind = learned_row(pol)
        if kind in out:
            raise BenchError(
                f"--policy: two {kind} policies given ({out[kind]}, {path})", "--policy"
            )
        out[kind] = path
    return out


_policy_args = policy_args  # the name before masenv sweep shared it


def golden_document() -> dict[str, Any]:
    """Metrics of the golden run (default scenario, short horizon, seed 0)."""
    cfg = BenchConfig(
        horizon=GOLDEN_HORIZON, seeds=GOLDEN_SEEDS, progress=False, figures=False
    )
    doc, _ = run(cfg)
    return {
        "settings": {
            "scenario": cfg.scenario,
            "horizon": cfg.horizon,
            "seeds": list(cfg.seeds),
        },
        "controllers": {
            name: {
                a: {m: st["per_seed"] for m, st in mets.items()}
                for a, mets in res["agents"].items()
            }
            for name, res in doc["controllers"].items()
        },
    }


def write_golden() -> None:
    """Regenerate the golden metrics (only on purpose: ``--write-golden``)."""
    from train.common.outputs import write_file_atomic

    write_file_atomic(GOLDEN_PATH, json.dumps(golden_document(), indent=1) + "\n")


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m train.bench.benchmark")
    add_arguments(_parser)
    raise SystemExit(cli(_parser.parse_args()))
