"""Planning a benchmark: every check, then the list of tasks.

:func:`plan` resolves the scenario, checks every controller name, ``--set``
option, learned-policy bundle, the window and the memory a task needs, and splits
the seeds into chunks: one :class:`~train.bench.tasks.BenchTask` per (controller,
chunk). Nothing is simulated before these checks pass.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

import controllers
from masenv import scenarios
from masenv.simulator import metrics
from masenv.simulator.config import Scenario, scenario_to_json
from train.bench.bundles import LEARNED, learned_bundle
from train.bench.scoring import bench_scenario
from train.bench.settings import BenchConfig, BenchError
from train.bench.tasks import BenchTask

__all__ = ["MAX_TASK_BYTES", "plan"]

#: Largest trajectory record one task may allocate (bytes): y, u, w per seed.
MAX_TASK_BYTES = 2**30
#: Recorded signals of a rollout (bytes per sample and agent: 3 float64).
_RECORDED = 3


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
            bundle, digest = learned_bundle(cfg, name, base)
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
