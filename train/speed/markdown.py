"""The Markdown tables of ``masenv speed`` results."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["format_markdown"]


def _num(value: float | None, unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    if unit == "x":
        return f"{value:.1f}x"
    if abs(value) >= 100:
        return f"{value:,.0f}"
    return f"{value:.3g}"


def _verdict(passed: bool | None) -> str:
    return "n/a" if passed is None else ("PASS" if passed else "MISS")


def format_markdown(result: Mapping[str, Any]) -> str:
    """Render :func:`run_speed` results as Markdown (cases, targets, memory).

    Parameters
    ----------
    result : mapping
        Output of :func:`run_speed` (or its JSON).

    Returns
    -------
    str
        The tables and a short header with settings, machine and calibration.
    """
    st, mach, cal = result["settings"], result["machine"], result["calibration"]
    load = mach.get("loadavg")
    load_s = "n/a" if not load else ", ".join(f"{v:.2f}" for v in load)
    lines = [
        f"masenv speed: scenario `{st['scenario']}`, {st['repeats']} interleaved "
        f"repeats of ~{st['seconds']:g} s per case, B={st['batch']}",
        f"python {mach['python']}, numpy {mach['numpy']}, numba {mach['numba']}, "
        f"{mach['cpu_count']} CPUs, load average {load_s}; calibration loop "
        f"`sum(range(100000))`: {cal['ms_median']:.2f} ms (median of rounds; "
        "typical desktop 0.7-0.9 ms)",
        "",
        "| case | env-steps/s (median) | spread | min - max | x mpe2 | "
        "real-time factor | ns / agent-substep |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for entry in result["cases"].values():
        if entry["status"] != "ok":
            lines.append(f"| {entry['label']} | skipped: {entry['reason']} | | | | | |")
            continue
        rtf = entry.get("real_time_factor")
        ns = entry.get("ns_per_agent_substep")
        lines.append(
            f"| {entry['label']} | {_num(entry['median'])} | "
            f"{100 * entry['spread']:.0f}% | "
            f"{_num(entry['min'])} - {_num(entry['max'])} | "
            f"{_num(entry.get('ratio_vs_mpe2'), 'x')} | "
            f"{_num(rtf, 'x')} | {_num(ns)} |"
        )
    lines += ["", "| target | measured | required | result |", "|---|---:|---:|---|"]
    for tgt in result["targets"]:
        unit = tgt["unit"]
        req = (
            f"< {tgt['threshold']:g} {unit}"
            if tgt["key"] == "memory_flat"
            else f">= {_num(tgt['threshold'], unit)}"
        )
        val = tgt["value"]
        if tgt["key"] == "memory_flat" and val is not None:
            shown = f"{val:+.1f} {unit}"
        else:
            shown = _num(val, unit)
        lines.append(
            f"| {tgt['label']} | {shown} | {req} | {_verdict(tgt['passed'])} |"
        )
    mem = result.get("memory")
    if mem:
        peak = mem["tracemalloc_peak_kib"]
        rss = mem["rss_growth_kib"]
        rss_s = "n/a" if rss is None else f"{rss:+.0f} KiB"
        lines += [
            "",
            f"memory (ParallelEnv, L={mem['steps']} steps): tracemalloc peak "
            f"{peak['1x']:.1f} KiB at L vs {peak['10x']:.1f} KiB at 10 L; "
            f"RSS growth over the extra 9 L steps {rss_s}",
        ]
    return "\n".join(lines)
