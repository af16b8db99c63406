"""What a benchmark writes: the table, the claim lines, the CSV, the figures.

:func:`write` puts ``results.json``, ``results.md``, ``results.csv`` and the PNG
figures into a staging directory and moves it into place
(:class:`train.common.outputs.RunDirectory`): an interrupted run never leaves mixed
outputs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.rollout import Rollout
from train.bench.bundles import LEARNED
from train.bench.decompose import markdown as decomposition_markdown
from train.bench.tuning_info import tuning_cell
from train.common.outputs import RunDirectory, figures_skip_reason

__all__ = [
    "claim_lines",
    "csv_text",
    "markdown_table",
    "write",
    "write_csv",
    "write_figures",
]

#: Length of the steady-state zoom of the command / actuator-output panel (s).
ZOOM_SECONDS = 8.0


_TABLE_METRICS = (
    ("rms", 1e3, "RMS (mm)"),
    ("phase_lag_deg", 1.0, "lag (deg)"),
    ("u_tv", 1.0, "TV(u)"),
)


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON ``null``).

    Standard JSON has no NaN or infinity; a diverged row's metrics are NaN, so
    ``results.json`` writes them as ``null`` and stays readable by strict parsers.
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj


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
        + " | diverged | tuning |"
    )
    lines = [head, "|" + "---|" * (len(agents) + 4)]
    for name, res in doc["controllers"].items():
        for k, (key, scale, label) in enumerate(_table_rows(doc)):
            cells = []
            for a in agents:
                st = res["agents"][a][key]
                cells.append(f"{st['mean'] * scale:.2f} ± {st['std'] * scale:.2f}")
            # the budget once per row (a document from before budgets: blank)
            tuning = tuning_cell(res["tuning"]) if k == 0 and "tuning" in res else ""
            lines.append(
                f"| {name} | {label} | "
                + " | ".join(cells)
                + f" | {res['diverged']} | {tuning} |"
            )
    return "\n".join(lines)


def tuning_lines(doc: dict[str, Any]) -> list[str]:
    """One line per row with tuned constants: its budget and its values."""
    out = []
    for name, res in doc["controllers"].items():
        rec = res.get("tuning") or {}
        if "values" not in rec:
            continue
        values = ", ".join(f"{k}={v:.4g}" for k, v in rec["values"].items())
        out.append(
            f"{name}: {rec['method']}; budget {rec['budget_env_s']:,.0f} env-s "
            f"({rec['budget_agent_steps']:,} agent-steps), {rec['cpu_s']:.0f} CPU-s, "
            f"selection seeds {rec['selection_seeds']}; values {values}"
        )
    return out


def claim_lines(doc: dict[str, Any]) -> list[str]:
    """Human-readable paper-claim lines, against the specification ATCBAIC and,
    when benchmarked, the tuned one."""
    c = doc["claims"]
    out = []
    for base in ("atcbaic", "atcbaic-tuned"):
        tag = "" if base == "atcbaic" else "_" + base.replace("-", "_")
        out += _claim_lines_against(c, base, tag)
    return out


def _claim_lines_against(c: dict[str, float], base: str, tag: str) -> list[str]:
    out = []
    if f"rms_improvement{tag}_vs_nocomp" in c:
        out.append(
            f"RMS improvement of {base} over atcbaic-nocomp: "
            f"{100 * c[f'rms_improvement{tag}_vs_nocomp']:.1f} % "
            "(paper: 50 %)"
        )
    if f"phase_lag_reduction{tag}_vs_pid" in c:
        out.append(
            f"phase-lag reduction of {base} vs pid: "
            f"{100 * c[f'phase_lag_reduction{tag}_vs_pid']:.1f} % "
            "(paper: 20 %)"
        )
    for kind in LEARNED:
        key = kind.replace("-", "_")
        if f"rms_improvement_{key}_vs_atcbaic{tag}" in c:
            ratio = 1.0 - c[f"rms_improvement_{key}_vs_atcbaic{tag}"]
            out.append(
                f"{kind} vs {base}: mean RMS x{ratio:.3g} "
                f"(improvement {100 * (1 - ratio):.1f} %), "
                f"TV(u) x{c[f'tv_ratio_{key}_vs_atcbaic{tag}']:.2f}"
            )
    if f"rms_ratio_dsc_vs_atcbaic{tag}" in c:
        equal = "at equal filter constant" if not tag else "(dsc at its spec constants)"
        out.append(
            f"RMS(dsc) / RMS({base}) {equal}: {c[f'rms_ratio_dsc_vs_atcbaic{tag}']:.2f}"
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
    provenance: Mapping[str, Any] | None = None,
) -> Path:
    """Write every artefact of a run into ``out`` atomically; return ``out``.

    ``results.json`` (strict JSON: NaN as ``null``; with the run id),
    ``results.md``, ``results.csv``, the
    figures if ``figures`` (and matplotlib is installed) and the manifest (with
    ``provenance``, default :func:`train.common.provenance.provenance` taken now)
    are written into a staging directory that replaces ``out`` only when complete.
    """
    command = doc.get("command", "")
    with RunDirectory(out, "bench", command=command, provenance=provenance) as run_dir:
        doc = {**doc, "run_id": run_dir.run_id}
        stage = run_dir.path
        (stage / "results.json").write_text(
            json.dumps(strict_json(doc), indent=1, allow_nan=False)
        )
        table = markdown_table(doc)
        extra = ""
        if "decomposition" in doc:
            extra = "\n" + decomposition_markdown(doc["decomposition"]) + "\n"
        (stage / "results.md").write_text(
            table + "\n\n" + "\n".join(claim_lines(doc)) + "\n" + extra
        )
        (stage / "results.csv").write_text(csv_text(doc))
        if figures and figures_skip_reason() is None:
            write_figures(doc, figures_data, stage, run_dir.run_id)
        return run_dir.commit()
