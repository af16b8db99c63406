"""The golden metrics guarded by the regression tests (written only on purpose)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from train.bench.pipeline import run
from train.bench.settings import BenchConfig
from train.common.outputs import write_file_atomic

__all__ = [
    "GOLDEN_HORIZON",
    "GOLDEN_PATH",
    "GOLDEN_SEEDS",
    "golden_document",
    "write_golden",
]

#: Golden-metrics file guarded by tests/regression (regenerated only explicitly).
GOLDEN_PATH = (
    Path(__file__).resolve().parents[2] / "tests" / "regression" / "golden_metrics.json"
)
#: Settings of the golden run: short horizon so the regression test stays quick.
GOLDEN_HORIZON = 10.0
GOLDEN_SEEDS = (0,)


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
    write_file_atomic(GOLDEN_PATH, json.dumps(golden_document(), indent=1) + "\n")
