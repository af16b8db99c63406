"""Merging task results into the results document, with the paper-claim numbers.

:func:`merge` assembles the document from results in any order and refuses
duplicates, unknown and missing tasks.
"""

from __future__ import annotations

import math
import platform
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from agents.rollout import Rollout
from masenv.simulator import metrics
from train.bench.bundles import LEARNED
from train.bench.planning import plan
from train.bench.scoring import bench_scenario, metric_names
from train.bench.settings import BenchConfig
from train.bench.tasks import BenchTask, TaskResult
from train.bench.tuning import tuning_record

__all__ = ["claims", "figure_traces", "machine_text", "merge"]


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
        first = next(t for t in tasks if t.controller == name)
        doc["controllers"][name] = {
            "diverged": int(diverged.sum()),
            "wall_s": float(sum(r.wall_s for r in rows)),
            "tuning": tuning_record(cfg, name, first.policy, first.options),
            "agents": {
                a: {m: _stats(per[name][m][:, j]) for m in names}
                for j, a in enumerate(agents)
            },
        }
    doc["claims"] = claims(per)
    doc["tasks"] = [t.task_id for t in tasks]
    doc["chunk_size"] = cfg.chunk_size
    doc["machine"] = machine_text()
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
      (the residual's target: >= 30 % on backlash-mismatch), and
      ``tv_ratio_<learned>_vs_atcbaic``: mean TV(u) / mean TV(u) of atcbaic.

    The same numbers against the tuned ATCBAIC (row ``atcbaic-tuned``) carry
    its name in the key: ``rms_improvement_atcbaic_tuned_vs_nocomp``,
    ``phase_lag_reduction_atcbaic_tuned_vs_pid``,
    ``rms_ratio_dsc_vs_atcbaic_tuned``, ``rms_improvement_<learned>_vs_atcbaic_tuned``
    and ``tv_ratio_<learned>_vs_atcbaic_tuned``.
    """
    out: dict[str, float] = {}
    for base in ATCBAIC_ROWS:
        if base in per:
            out.update(_claims_against(per, base))
    return out


#: The ATCBAIC rows the claims are reported against: specification and tuned.
ATCBAIC_ROWS = ("atcbaic", "atcbaic-tuned")


def _claims_against(
    per: dict[str, dict[str, np.ndarray]], base: str
) -> dict[str, float]:
    """The claim numbers of :func:`claims` with ``base`` as the ATCBAIC row."""

    def agent_means(name: str, metric: str) -> np.ndarray:
        return np.nanmean(per[name][metric], axis=0)

    tag = "" if base == "atcbaic" else "_" + base.replace("-", "_")
    out: dict[str, float] = {}
    if "atcbaic-nocomp" in per:
        imp = metrics.improvement(
            agent_means(base, "rms"), agent_means("atcbaic-nocomp", "rms")
        )
        out[f"rms_improvement{tag}_vs_nocomp"] = float(np.nanmean(imp))
    if "pid" in per:
        imp = metrics.improvement(
            np.abs(agent_means(base, "phase_lag_deg")),
            np.abs(agent_means("pid", "phase_lag_deg")),
        )
        out[f"phase_lag_reduction{tag}_vs_pid"] = float(np.nanmean(imp))
    if "dsc" in per:
        ratio = agent_means("dsc", "rms") / agent_means(base, "rms")
        out[f"rms_ratio_dsc_vs_atcbaic{tag}"] = float(np.nanmean(ratio))
    for kind in LEARNED:
        if kind in per:
            key = kind.replace("-", "_")
            base_rms = float(np.nanmean(agent_means(base, "rms")))
            out[f"rms_improvement_{key}_vs_atcbaic{tag}"] = (
                1.0 - float(np.nanmean(agent_means(kind, "rms"))) / base_rms
            )
            out[f"tv_ratio_{key}_vs_atcbaic{tag}"] = float(
                np.nanmean(agent_means(kind, "u_tv"))
            ) / float(np.nanmean(agent_means(base, "u_tv")))
    return out


def machine_text() -> str:
    """Short machine description for the README footnote."""
    import os

    cpu = platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"
