"""What a suite run writes: ``results.json``, ``results.md`` and one figure.

The table has one line per condition and one column per row; a cell is
``team RMS / worst-agent RMS (mm), TV(u)``, with the divergences when there are
any, or ``n/a: <reason>`` for a bundle that cannot act on the condition. The last
line holds every row's tuning method and budget. Everything is written into a
staging directory that replaces ``--out`` only when complete
(:class:`train.common.outputs.RunDirectory`), like the bench.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from train.bench.report import strict_json
from train.bench.suites import get_suite
from train.bench.tuning_info import tuning_cell
from train.common.outputs import RunDirectory, figures_skip_reason

__all__ = ["FIGURE", "cell", "markdown", "write", "write_figure"]

#: File name of the suite's figure.
FIGURE = "heldout.png"
#: Metres to millimetres.
_MM = 1e3


def cell(rec: Mapping[str, Any], seeds: int) -> str:
    """One table cell: ``team / worst mm, TV`` (+ divergences), or ``n/a``."""
    if rec["status"] != "ok":
        return f"n/a: {rec['reason']}"
    div = rec["diverged"]
    values = (rec["team_rms"], rec["worst_agent_rms"], rec["tv"])
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        return f"diverged {div}/{seeds}"  # no seed left to score
    text = (
        f"{rec['team_rms'] * _MM:.1f} / {rec['worst_agent_rms'] * _MM:.1f}, "
        f"TV {rec['tv']:.1f}"
    )
    return text + (f", **diverged {div}/{seeds}**" if div else "")


def _seeds_text(seeds: list[int]) -> str:
    """``0-4`` for a run of consecutive seeds, else ``1, 3, 7``."""
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def markdown(doc: Mapping[str, Any]) -> str:
    """The suite's table, its legend and the command that made it."""
    rows = list(doc["rows"])
    seeds = len(doc["seeds"])
    lines = [
        "| condition | " + " | ".join(rows) + " |",
        "|" + "---|" * (len(rows) + 1),
    ]
    for cond in doc["conditions"]:
        cells = [cell(cond["rows"][r], seeds) for r in rows]
        lines.append(f"| {cond['name']} | " + " | ".join(cells) + " |")
    lines.append(
        "| tuning | " + " | ".join(tuning_cell(doc["tuning"][r]) for r in rows) + " |"
    )
    window = doc.get("window") or ("?", "?")
    legend = [
        "",
        f"Cells: team RMS / worst-agent RMS (mm), mean TV(u) over agents; seeds "
        f"{_seeds_text(doc['seeds'])}, {doc['horizon']:g} s, window "
        f"[{window[0]:g}, {window[1]:g}] s. Learned rows run the bundles trained on "
        f"`{doc['trained_on']}`, not retrained. Conditions:",
        "",
    ]
    legend += [f"- `{c['name']}`: {c['description']}" for c in doc["conditions"]]
    return "\n".join(lines + legend) + "\n"


def _value(rec: Mapping[str, Any], key: str) -> float:
    """``rec[key]`` as a float; nan for an n/a row or a missing value."""
    value = rec.get(key) if rec["status"] == "ok" else None
    return float(value) if isinstance(value, (int, float)) else math.nan


def _panel(ax: Any, doc: Mapping[str, Any], key: str, tick: str | None) -> None:
    """Grouped bars of ``key`` per condition and row (ticks: ``tick``), log scale.

    Bars are left out where a row is n/a or diverged on every seed.
    """
    rows = list(doc["rows"])
    conds = doc["conditions"]
    width = 0.8 / max(len(rows), 1)
    x = np.arange(len(conds))
    scale = _MM if key.endswith("rms") else 1.0
    for i, row in enumerate(rows):
        bars, ticks = [], []
        for c in conds:
            rec = c["rows"][row]
            bars.append(scale * _value(rec, key))
            ticks.append(scale * _value(rec, tick) if tick else np.nan)
        pos = x + (i - (len(rows) - 1) / 2) * width
        drawn = ax.bar(pos, bars, width, label=row)
        if tick is not None:
            colour = drawn.patches[0].get_facecolor()
            ax.plot(pos, ticks, "_", color=colour, ms=8, mew=2)
    ax.set_xticks(x, [c["name"] for c in conds], rotation=30, ha="right")
    ax.set_yscale("log")


def write_figure(doc: Mapping[str, Any], path: Path, run_id: str = "") -> Path:
    """Team RMS per condition (worst agent as a tick) and mean TV(u), log scales."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = max(9.0, 1.1 * len(doc["conditions"]))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(width, 8.0), sharex=True)
    _panel(top, doc, "team_rms", "worst_agent_rms")
    top.set_ylabel("team RMS (bars), worst agent (ticks), mm")
    top.set_title(f"suite {doc['suite']}: learned rows trained on {doc['trained_on']}")
    top.legend(fontsize=7, ncol=min(len(doc["rows"]), 5))
    _panel(bottom, doc, "tv", None)
    bottom.set_ylabel("TV(u), mean over agents")
    fig.tight_layout()
    meta = {"masenv-run": run_id} if run_id else None
    fig.savefig(path, dpi=100, metadata=meta)
    plt.close(fig)
    return path


def write(doc: Mapping[str, Any], out: str | Path, *, figures: bool = True) -> Path:
    """Write ``results.json`` (strict JSON), ``results.md`` and the figure."""
    get_suite(str(doc["suite"]))
    with RunDirectory(out, "bench", command=str(doc.get("command", ""))) as run_dir:
        full = {**doc, "run_id": run_dir.run_id}
        stage = run_dir.path
        (stage / "results.json").write_text(
            json.dumps(strict_json(full), indent=1, allow_nan=False)
        )
        (stage / "results.md").write_text(markdown(full))
        if figures and figures_skip_reason() is None:
            write_figure(full, stage / FIGURE, run_dir.run_id)
        return run_dir.commit()
