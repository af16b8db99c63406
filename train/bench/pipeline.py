"""A whole benchmark in this process: plan, run, merge, decompose, write."""

from __future__ import annotations

from typing import Any

from agents.rollout import Rollout
from train.bench.decompose import decompose
from train.bench.execute import run_serial
from train.bench.merge import figure_traces, merge
from train.bench.planning import plan
from train.bench.report import write
from train.bench.settings import BenchConfig
from train.common.outputs import check_target

__all__ = ["attach_decomposition", "main", "run"]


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
    dec = decompose(
        cfg.scenario,
        cfg.seeds,
        cfg.horizon,
        window=(float(doc["window"][0]), float(doc["window"][1])),
        x0_std=cfg.x0_std,
        chunk_size=cfg.chunk_size,
    )
    return {**doc, "decomposition": dec.to_dict()}


def main(cfg: BenchConfig) -> dict[str, Any]:
    """Check the output, run, write every artefact into ``cfg.out``; return the doc.

    Figures are skipped when matplotlib is missing (see :func:`figures_skip_reason`;
    the CLI says so before the run).
    """
    check_target(cfg.out)
    doc, traces = run(cfg)
    write(doc, traces, cfg.out, figures=cfg.figures)
    return doc
