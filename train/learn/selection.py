"""Model selection and the validation log shared by every training engine.

The SB3 path (:mod:`train.learn.sb3`) and the RLlib path (:mod:`train.learn.rllib`)
evaluate on the same validation seeds and must pick their ``best/`` bundle by the
same rule and write the same ``eval.csv``; both live here so they cannot drift.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["is_better", "write_eval_csv"]


def is_better(
    res: Mapping[str, Any],
    best: Mapping[str, Any] | None,
    select: str | None,
    tv_ratio: float,
) -> bool:
    """Whether validation result ``res`` replaces ``best`` (``TrainConfig.select``).

    Lower finite mean RMS wins; under ``"best-tv"`` only results whose TV(u) ratio
    (against the first evaluation) is at most ``tv_ratio``. A best whose every seed
    diverged (NaN) is beaten by any finite result; ties keep the earlier one.
    """
    if best is None:
        return True
    if select == "best-tv" and not res["u_tv_ratio"] <= tv_ratio:
        return False
    rms = res["rms_mean"]
    return math.isfinite(rms) and not rms >= best["rms_mean"]


def write_eval_csv(
    path: Path, history: Sequence[Mapping[str, Any]], agents: Sequence[str]
) -> None:
    """One row per validation: timesteps, means, diverged count, per-agent RMS/TV.

    Per-agent columns of a result with fewer entries (every seed diverged) are NaN.
    """
    head = ["timesteps", "rms_mean", "u_tv_mean", "diverged"]
    head += [f"rms_{a}" for a in agents] + [f"u_tv_{a}" for a in agents]
    rows = [",".join(head)]
    n = len(agents)
    for h in history:
        rms = list(h["rms"]) + [math.nan] * (n - len(h["rms"]))
        tv = list(h["u_tv"]) + [math.nan] * (n - len(h["u_tv"]))
        vals = [h["timesteps"], h["rms_mean"], h["u_tv_mean"], h["diverged"], *rms, *tv]
        rows.append(",".join(repr(v) if isinstance(v, float) else str(v) for v in vals))
    path.write_text("\n".join(rows) + "\n")
