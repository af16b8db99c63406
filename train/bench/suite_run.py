"""``masenv bench --suite NAME``: every row on every condition of a suite.

Each condition of the suite (:mod:`train.bench.suites`) is one ordinary benchmark:
a :class:`~train.bench.settings.BenchConfig` on the condition's scenario, planned
by :func:`train.bench.planning.plan`, run by :func:`train.bench.execute.run_serial`
and merged by :func:`train.bench.merge.merge`, so the horizon, the window, the
seeds, common random numbers and the metrics are exactly the bench's. Learned rows
run the bundles trained on ``default`` (the shipped ones, or ``--policy``) without
retraining; a bundle that cannot act on a condition (an agent kind it was not
trained on, more in-neighbours than it reads) is reported as ``n/a: <reason>``.

Every condition is planned (and every bundle loaded) before the first simulation.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from masenv.clients.infos import END_DIVERGED, END_HORIZON, end_reason_name
from train.bench.bundles import LEARNED, available_learned, load_checked, policy_path
from train.bench.execute import run_serial
from train.bench.merge import machine_text, merge
from train.bench.planning import plan
from train.bench.scoring import bench_scenario
from train.bench.settings import DEFAULT_CHUNK, BenchConfig, BenchError
from train.bench.suites import Condition, get_suite
from train.bench.tasks import BenchTask
from train.bench.tuning_info import tuning_info

__all__ = [
    "SCRIPTED_ROWS",
    "PlannedCondition",
    "SuiteConfig",
    "default_rows",
    "plan_suite",
    "run_suite",
    "summarize",
]

#: Scripted rows of a suite run by default (the learned ones follow when shipped).
SCRIPTED_ROWS = ("atcbaic", "atcbaic-nocomp", "lk", "dsc", "pid")
#: Scenario whose shipped bundles the learned rows of a suite use.
TRAINED_ON = "default"


def default_rows() -> tuple[str, ...]:
    """The scripted rows, the tuned rows with shipped values, then every learned
    row with a shipped ``default`` bundle."""
    from train.bench.tuning import shipped_tuned

    return (*SCRIPTED_ROWS, *shipped_tuned(TRAINED_ON), *available_learned(TRAINED_ON))


@dataclass(frozen=True, slots=True, kw_only=True)
class SuiteConfig:
    """Settings of one suite run (each condition then is one :class:`BenchConfig`).

    ``policies`` map a learned row to its bundle (default: the shipped ``default``
    bundle); ``tuned`` maps a tuned row to the ``tuned.json`` whose values
    ``controller_options`` carry (with the scripted rows' ``--set`` overrides).
    """

    suite: str = "heldout"
    controllers: tuple[str, ...] = field(default_factory=default_rows)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    horizon: float = 40.0
    chunk_size: int = DEFAULT_CHUNK
    policies: Mapping[str, str] = field(default_factory=dict)
    tuned: Mapping[str, str] = field(default_factory=dict)
    controller_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    out: str = "results"
    figures: bool = True
    progress: bool = True
    command: str = ""

    def __post_init__(self) -> None:
        get_suite(self.suite)  # ValueError naming --suite
        object.__setattr__(self, "controllers", tuple(self.controllers))


@dataclass(frozen=True, slots=True)
class PlannedCondition:
    """One condition, checked: its bench settings and tasks, and the n/a rows."""

    condition: Condition
    bench: BenchConfig | None
    tasks: tuple[BenchTask, ...]
    unavailable: Mapping[str, str]


def _bundles(cfg: SuiteConfig) -> dict[str, tuple[str, Any]]:
    """Every learned row's bundle path and loaded policy (loaded once, here)."""
    out: dict[str, tuple[str, Any]] = {}
    for row in cfg.controllers:
        if row not in LEARNED:
            continue
        path = cfg.policies.get(row, str(policy_path(TRAINED_ON, row)))
        if not Path(path).exists():
            raise BenchError(
                f"{row}: no bundle at {path} (a suite runs the bundles trained on "
                f"{TRAINED_ON!r}; pass one with --policy)",
                "--policy",
            )
        pol, _ = load_checked(path)
        out[row] = (path, pol)
    return out


def _reason(exc: Exception) -> str:
    """A bundle's refusal as a short reason (the scenario's name dropped)."""
    text = str(exc)
    head, sep, rest = text.partition(": ")
    return rest if sep and head.startswith("scenario ") else text


def plan_suite(cfg: SuiteConfig) -> list[PlannedCondition]:
    """Check every condition and row; plan every condition's tasks.

    Raises
    ------
    BenchError
        For a bad row, option, bundle or setting (as the bench's own checks).
    """
    bundles = _bundles(cfg)
    planned = []
    for cond in get_suite(cfg.suite):
        scn = cond.scenario()
        staged = bench_scenario(scn, cfg.horizon)
        unavailable: dict[str, str] = {}
        for row, (_, pol) in bundles.items():
            try:
                pol.check(staged)
            except ValueError as exc:
                unavailable[row] = _reason(exc)
        rows = tuple(r for r in cfg.controllers if r not in unavailable)
        bench = None
        tasks: tuple[BenchTask, ...] = ()
        if rows:
            bench = BenchConfig(
                scenario=scn,
                controllers=rows,
                seeds=cfg.seeds,
                horizon=cfg.horizon,
                chunk_size=cfg.chunk_size,
                policies={r: bundles[r][0] for r in rows if r in bundles},
                tuned={r: p for r, p in cfg.tuned.items() if r in rows},
                controller_options={
                    k: dict(v) for k, v in cfg.controller_options.items() if k in rows
                },
                out=cfg.out,
                figures=False,
                progress=cfg.progress,
                command=f"{cfg.command} [condition {cond.name}]",
            )
            tasks = tuple(plan(bench))
        planned.append(PlannedCondition(cond, bench, tasks, unavailable))
    return planned


def _end_reasons(diverged: np.ndarray) -> list[str]:
    return [end_reason_name(END_DIVERGED if d else END_HORIZON) for d in diverged]


def summarize(
    doc: Mapping[str, Any], row: str, per_seed_diverged: np.ndarray
) -> dict[str, Any]:
    """One row of one condition: team and worst-agent RMS, TV, divergences.

    Team RMS (m) and TV(u) are means over agents of the per-agent seed means;
    the worst agent is the one with the largest seed-mean RMS. Diverged seeds
    carry no metrics (the bench's rule) and are counted in ``diverged``.
    """
    res = doc["controllers"][row]
    agents = list(doc["agents"])
    rms = np.array([res["agents"][a]["rms"]["mean"] for a in agents], dtype=float)
    tv = np.array([res["agents"][a]["u_tv"]["mean"] for a in agents], dtype=float)
    finite = np.isfinite(rms)
    worst = int(np.nanargmax(rms)) if finite.any() else None
    reasons = _end_reasons(per_seed_diverged)
    return {
        "status": "ok",
        "team_rms": float(np.mean(rms[finite])) if finite.any() else None,
        "worst_agent_rms": float(rms[worst]) if worst is not None else None,
        "worst_agent": doc["agents"][agents[worst]] if worst is not None else None,
        "tv": float(np.nanmean(tv)) if np.isfinite(tv).any() else None,
        "diverged": int(res["diverged"]),
        "end_reasons": {r: reasons.count(r) for r in sorted(set(reasons))},
        "end_reason_per_seed": reasons,
        "agent_rms": {a: float(v) for a, v in zip(agents, rms, strict=True)},
        "tuning": res["tuning"],
    }


def _condition_doc(
    pc: PlannedCondition, cfg: SuiteConfig, results: Sequence[Any]
) -> dict[str, Any]:
    scn = pc.condition.scenario()
    out: dict[str, Any] = {
        "name": pc.condition.name,
        "description": pc.condition.description,
        "scenario": scn.name,
        "agents": scn.size,
        "rows": {},
    }
    doc = None
    if pc.bench is not None:
        with warnings.catch_warnings():  # the phase-lag claims of a ramp or step
            warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)
            doc = merge(pc.bench, results)  # leader are nan: no warning per cell
    if doc is not None:
        out["window"] = doc["window"]
    for row in cfg.controllers:
        if row in pc.unavailable:
            out["rows"][row] = {"status": "n/a", "reason": pc.unavailable[row]}
            continue
        assert doc is not None  # every row was available somewhere
        diverged = np.concatenate([r.diverged for r in results if r.controller == row])
        out["rows"][row] = summarize(doc, row, diverged)
    return out


def run_suite(cfg: SuiteConfig) -> dict[str, Any]:
    """Plan every condition, then run them in turn: the suite's document."""
    planned = plan_suite(cfg)
    start = time.process_time()
    wall = time.perf_counter()
    conditions = []
    for pc in planned:
        results = run_serial(pc.tasks, cfg.progress) if pc.tasks else []
        conditions.append(_condition_doc(pc, cfg, results))
    first_tasks = next((pc.tasks for pc in planned if pc.tasks), ())
    return {
        "suite": cfg.suite,
        "trained_on": TRAINED_ON,
        "rows": list(cfg.controllers),
        "seeds": list(cfg.seeds),
        "horizon": cfg.horizon,
        "window": list(first_tasks[0].window) if first_tasks else None,
        "tuning": {row: _row_tuning(cfg, row, conditions) for row in cfg.controllers},
        "conditions": conditions,
        "cpu_s": time.process_time() - start,
        "wall_s": time.perf_counter() - wall,
        "machine": machine_text(),
        "command": cfg.command,
    }


def _row_tuning(
    cfg: SuiteConfig, row: str, conditions: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """The row's tuning record (the same in every condition)."""
    for cond in conditions:
        rec = cond["rows"][row]
        if rec["status"] == "ok":
            return dict(rec["tuning"])
    bundle = cfg.policies.get(row, str(policy_path(TRAINED_ON, row)))
    return tuning_info(row, bundle if row in LEARNED else None)
