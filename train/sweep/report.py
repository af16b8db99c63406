"""The merged results of a sweep: every point's bench documents and the summaries.

``OUT/results/`` is written atomically once every task is done
(:class:`train.common.outputs.RunDirectory`): one directory per grid point holding what
``masenv bench`` writes for it (:func:`train.bench.merge.merge` and
:func:`train.bench.report.write`), and across the grid ``index.json`` (grid, points,
claims, execution statistics), ``summary.md`` and ``summary.csv``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from train.bench import merge as bench_merge
from train.bench import report as bench_report
from train.bench.tasks import TaskResult
from train.common.outputs import RunDirectory
from train.common.provenance import provenance
from train.sweep.grid import SWEEP_FORMAT, SweepPlan, grid_dict
from train.sweep.store import code_fingerprint

__all__ = [
    "RESULTS_DIR",
    "summary_csv",
    "summary_markdown",
    "summary_rows",
    "write_report",
]

#: Sub-directory of the merged results.
RESULTS_DIR = "results"
#: Metrics of the summary table: (key, scale, column label).
SUMMARY_METRICS = (
    ("rms", 1e3, "RMS (mm)"),
    ("phase_lag_deg", 1.0, "lag (deg)"),
    ("u_tv", 1.0, "TV(u)"),
)


# ----------------------------------------------------------------------- report
def summary_rows(
    plan: SweepPlan, docs: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """One row per (point, controller): metric means over agents, divergences.

    Each metric is the mean over agents of the per-agent means over seeds (as the
    paper-claim numbers are).
    """
    rows = []
    for point, doc in zip(plan.points, docs, strict=True):
        for ctrl, res in doc["controllers"].items():
            row: dict[str, Any] = {
                "point": point.index,
                "dir": point.dirname,
                "scenario": point.scenario,
                **{a.key: v for a, v in zip(plan.cfg.axes, point.values, strict=True)},
                "controller": ctrl,
                "diverged": res["diverged"],
            }
            for key, _, _ in SUMMARY_METRICS:
                means = [res["agents"][a][key]["mean"] for a in doc["agents"]]
                finite = [m for m in means if math.isfinite(m)]
                row[key] = float(np.mean(finite)) if finite else math.nan
            rows.append(row)
    return rows


def summary_markdown(plan: SweepPlan, rows: Sequence[Mapping[str, Any]]) -> str:
    """The cross-grid table (links to every point's ``results.md``)."""
    cfg = plan.cfg
    axes = [a.key for a in cfg.axes]
    head = ["point", "scenario", *axes, "controller"]
    head += [label for _, _, label in SUMMARY_METRICS] + ["diverged"]
    lines = [
        f"# masenv sweep: {len(plan.points)} points x {len(cfg.controllers)} "
        f"controllers x {len(cfg.seeds)} seeds x {cfg.horizon:g} s",
        "",
        "Metrics: mean over agents of the per-agent means over seeds; "
        "per-agent and per-seed values in each point's results.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in rows:
        cells = [f"[{row['point']}]({row['dir']}/results.md)", str(row["scenario"])]
        cells += [repr(row[a]) for a in axes] + [str(row["controller"])]
        cells += [f"{row[k] * scale:.4g}" for k, scale, _ in SUMMARY_METRICS]
        cells.append(str(row["diverged"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_csv(plan: SweepPlan, docs: Sequence[Mapping[str, Any]]) -> str:
    """Long format across the grid: one row per point, controller, agent, metric."""
    axes = [a.key for a in plan.cfg.axes]
    head = ["point", "dir", "scenario", *axes, "controller", "agent", "agent_name"]
    rows = [",".join([*head, "metric", "mean", "std", "diverged"])]
    for point, doc in zip(plan.points, docs, strict=True):
        fixed = [str(point.index), point.dirname, point.scenario]
        fixed += [_csv_cell(repr(v)) for v in point.values]
        for ctrl, res in doc["controllers"].items():
            for agent, mets in res["agents"].items():
                for metric, st in mets.items():
                    rows.append(
                        ",".join(
                            [
                                *fixed,
                                ctrl,
                                agent,
                                doc["agents"][agent],
                                metric,
                                repr(st["mean"]),
                                repr(st["std"]),
                                str(res["diverged"]),
                            ]
                        )
                    )
    return "\n".join(rows) + "\n"


def _csv_cell(text: str) -> str:
    return (
        '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text
    )


def write_report(
    plan: SweepPlan,
    results: Mapping[str, TaskResult],
    out: Path,
    execution: Mapping[str, Any],
    figures: bool,
) -> Path:
    """Merge every point (the bench's ``merge``) and write ``OUT/results``.

    Each point's directory is what ``masenv bench`` writes
    (:func:`train.bench.report.write`); ``index.json``, ``summary.md`` and
    ``summary.csv`` sit next to them. The whole directory replaces the previous
    one atomically.
    """
    docs = []
    prov = provenance(plan.cfg.command)  # once for every point's manifest
    with RunDirectory(
        out / RESULTS_DIR, "sweep", command=plan.cfg.command, provenance=prov
    ) as run_dir:
        stage = run_dir.path
        for point, bench_cfg, ids in zip(
            plan.points, plan.configs, plan.point_tasks, strict=True
        ):
            rows = [results[i] for i in ids]
            doc = bench_merge.merge(bench_cfg, rows)
            docs.append(doc)
            bench_report.write(
                doc,
                bench_merge.figure_traces(rows),
                stage / point.dirname,
                figures=figures,
                provenance=prov,
            )
        rows_ = summary_rows(plan, docs)
        index = {
            "format": SWEEP_FORMAT,
            "run_id": run_dir.run_id,
            "command": plan.cfg.command,
            "fingerprint": code_fingerprint(),
            "grid": grid_dict(plan.cfg),
            "points": [
                {
                    "index": p.index,
                    "dir": p.dirname,
                    "scenario": p.scenario,
                    "options": p.options(plan.cfg.axes),
                    "bench_command": c.command,
                    "tasks": list(ids),
                    "claims": d["claims"],
                }
                for p, c, ids, d in zip(
                    plan.points, plan.configs, plan.point_tasks, docs, strict=True
                )
            ],
            "tasks_total": len(plan.tasks),
            "execution": dict(execution),
            "summary": rows_,
        }
        (stage / "index.json").write_text(json.dumps(index, indent=1) + "\n")
        (stage / "summary.md").write_text(summary_markdown(plan, rows_))
        (stage / "summary.csv").write_text(summary_csv(plan, docs))
        return run_dir.commit()
