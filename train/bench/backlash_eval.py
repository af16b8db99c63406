r"""Learned backlash compensators against their targets, and the gap sweep.

``python -m train.bench.backlash_eval report --scenario S --policy P [--policy P2]``
runs, on the test seeds (default 0-4) and the bench's horizon and window, every
fair row (``atcbaic-nocomp``, ``atcbaic``, the adaptive inverse when registered,
the learned rows of the bundles), the error decomposition of
:mod:`train.bench.decompose`
(the oracle rows) and the *gain split* of each learned row, and writes one JSON
document with the target numbers:

* ``recovery``: :math:`(R_\mathrm{nocomp} - R_\mathrm{learned}) /
  (R_\mathrm{nocomp} - R_\mathrm{oracle})`, the share of the RMS gap between no
  compensation and the oracle inverse that the learned row closes;
* ``tv_vs_oracle``: team TV(u) of the learned row / that of the oracle inverse;
* ``improvement_vs_<row>``: :math:`1 - R_\mathrm{learned} / R_\mathrm{row}`;
* ``vs_oracle``: :math:`R_\mathrm{learned} / R_\mathrm{oracle} - 1`.

Gain split. A learned row's gain over its base controller,
:math:`G = R_\mathrm{base} - R_\mathrm{learned}`, is split with a counterfactual:
the *same* policy on top of the same base controller on the ideal-actuator plant
(:func:`train.bench.decompose.ideal_scenario`, w = u) gains
:math:`G_\mathrm{ideal} = R^\mathrm{ideal}_\mathrm{base} -
R^\mathrm{ideal}_\mathrm{learned}`; what it gains there has nothing to do with
backlash (a feed-forward of the consensus-chain lag, a loop-gain change). The
backlash part is :math:`G - G_\mathrm{ideal}` and its share
:math:`(G - G_\mathrm{ideal}) / G` (target: >= 60 %). For a residual on
``atcbaic`` the ideal plant still sees ATCBAIC's inverse (it is part of the
controller), so there the counterfactual also contains the residual's answer to
the inverse's own gap jumps.

``python -m train.bench.backlash_eval sweep --policy P ...`` is the gap sweep: the
``backlash-wide-drift`` scenario rebuilt at multiples of its gap factor
(default 0.5x-3x), every fair row, the oracle inverse and the learned rows per
factor; it writes the JSON and a PNG (team RMS against the gap factor).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import controllers
from agents.rollout import BENCH_X0_STD, rollout
from agents.scripted import ScriptedPolicy
from masenv import scenarios
from masenv.scenarios import backlash
from masenv.simulator import metrics
from masenv.simulator.config import Scenario
from train.bench.bundles import learned_row, load_checked
from train.bench.decompose import (
    ADAPTIVE_CONTROLLER,
    decompose,
    ideal_scenario,
    oracle_scenario,
    row_metrics,
)
from train.bench.scoring import bench_scenario
from train.bench.settings import parse_seeds
from train.common.outputs import write_file_atomic

__all__ = ["SWEEP_FACTORS", "fair_rows", "gain_split", "report", "row", "sweep"]

#: Gap multiples of the sweep (relative to the scenario's own gap factor).
SWEEP_FACTORS = (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
#: Base controller of each learned row.
_BASE = {"ppo-residual": "atcbaic", "ppo-residual-nocomp": "atcbaic-nocomp"}


def row(
    scn: Scenario,
    what: str | Any,
    seeds: Sequence[int],
    horizon: float,
    window: tuple[float, float],
    x0_std: float = BENCH_X0_STD,
) -> dict[str, Any]:
    """Metrics of one row: a controller name or a loaded learned policy."""
    bench = bench_scenario(scn, horizon, x0_std)
    if isinstance(what, str):
        ctx = controllers.ControlContext.from_scenario(bench)
        ro = rollout(bench, ScriptedPolicy(controllers.make(what, ctx)), seeds)
    else:
        from agents.learned_rollout import rollout_learned

        ro = rollout_learned(what, scn, seeds, horizon, x0_std=x0_std)
    return row_metrics(bench, ro, window)


def fair_rows() -> tuple[str, ...]:
    """The scripted fair rows: no compensation, identified and adaptive inverse."""
    rows = ["atcbaic-nocomp", "atcbaic"]
    if ADAPTIVE_CONTROLLER in controllers.names():
        rows.append(ADAPTIVE_CONTROLLER)
    return tuple(rows)


def gain_split(
    scn: Scenario,
    name: str,
    pol: Any,
    true_rows: dict[str, dict[str, Any]],
    seeds: Sequence[int],
    horizon: float,
    window: tuple[float, float],
) -> dict[str, Any]:
    """The backlash and non-backlash parts of a learned row's gain (module doc)."""
    base = _BASE[name]
    ideal = ideal_scenario(scn)
    base_ideal = row(ideal, base, seeds, horizon, window)["team_rms"]
    learned_ideal = row(ideal, pol, seeds, horizon, window)["team_rms"]
    gain = true_rows[base]["team_rms"] - true_rows[name]["team_rms"]
    gain_ideal = base_ideal - learned_ideal
    return {
        "base": base,
        "gain": gain,
        "base_rms_ideal": base_ideal,
        "learned_rms_ideal": learned_ideal,
        "gain_ideal": gain_ideal,
        "gain_backlash": gain - gain_ideal,
        "backlash_share_of_gain": (gain - gain_ideal) / gain if gain else float("nan"),
    }


def report(
    scenario: str,
    policies: Sequence[str],
    seeds: Sequence[int],
    horizon: float = 40.0,
    *,
    neighbours: bool = False,
) -> dict[str, Any]:
    """Fair rows, decomposition, targets and gain split on ``scenario``."""
    scn = scenarios.resolve(scenario)
    window = metrics.default_window(np.array([0.0, horizon]))
    rows = {c: row(scn, c, seeds, horizon, window) for c in fair_rows()}
    loaded: dict[str, Any] = {}
    for path in policies:
        pol, _ = load_checked(path)
        name = learned_row(pol)
        loaded[name] = pol
        rows[name] = row(scn, pol, seeds, horizon, window)
    dec = decompose(scn, seeds, horizon, window=window, neighbours=neighbours)
    oracle = dec.rows["oracle-inverse"]
    out: dict[str, Any] = {
        "scenario": scn.name,
        "seeds": list(seeds),
        "horizon": horizon,
        "window": list(window),
        "agents": [a.name for a in scn.agents],
        "rows": rows,
        "decomposition": dec.to_dict(),
        "targets": {},
        "gain_split": {},
    }
    r_nocomp = rows["atcbaic-nocomp"]["team_rms"]
    for name, pol in loaded.items():
        r = rows[name]["team_rms"]
        tgt = {
            "recovery": (r_nocomp - r) / (r_nocomp - oracle["team_rms"]),
            "tv_vs_oracle": rows[name]["team_u_tv"] / oracle["team_u_tv"],
            "vs_oracle": r / oracle["team_rms"] - 1.0,
        }
        for other in fair_rows():
            tgt[f"improvement_vs_{other}"] = 1.0 - r / rows[other]["team_rms"]
        out["targets"][name] = tgt
        out["gain_split"][name] = gain_split(
            scn, name, pol, rows, seeds, horizon, window
        )
    return out


def sweep(
    policies: Sequence[str],
    seeds: Sequence[int],
    horizon: float = 40.0,
    factors: Sequence[float] = SWEEP_FACTORS,
) -> dict[str, Any]:
    """Team RMS of every row of the wide-drift scenario at ``factors`` x its gaps."""
    window = metrics.default_window(np.array([0.0, horizon]))
    loaded = []
    for path in policies:
        pol, _ = load_checked(path)
        loaded.append((learned_row(pol), pol))
    out: dict[str, Any] = {
        "scenario": "backlash-wide-drift",
        "trained_gap_factor": backlash.WIDE_GAP_FACTOR,
        "factors": list(factors),
        "seeds": list(seeds),
        "horizon": horizon,
        "rows": {},
    }
    for f in factors:
        scn = backlash.wide_drift(backlash.WIDE_GAP_FACTOR * f)
        res = {c: row(scn, c, seeds, horizon, window) for c in fair_rows()}
        res["oracle-inverse (privileged)"] = row(
            oracle_scenario(scn), "atcbaic", seeds, horizon, window
        )
        for name, pol in loaded:
            res[name] = row(scn, pol, seeds, horizon, window)
        for name, r in res.items():
            out["rows"].setdefault(name, []).append(r["team_rms"])
    return out


def plot_sweep(doc: dict[str, Any], path: Path) -> None:
    """Team RMS against the gap factor, one line per row (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, values in doc["rows"].items():
        style = "--" if "privileged" in name else "-"
        ax.plot(doc["factors"], 1e3 * np.asarray(values), style, marker="o", label=name)
    ax.axvline(1.0, color="grey", lw=0.8)
    ax.set_xlabel(
        f"gap / trained gap ({doc['trained_gap_factor']:g} x the paper gaps = 1)"
    )
    ax.set_ylabel("team RMS tracking error (mm)")
    ax.set_yscale("log")
    ax.set_title(f"gap sweep on {doc['scenario']}, seeds {doc['seeds']}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``report`` or ``sweep`` (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m train.bench.backlash_eval")
    p.add_argument("what", choices=("report", "sweep"))
    p.add_argument("--scenario", default="backlash-wide-drift")
    p.add_argument("--policy", action="append", default=[])
    p.add_argument("--seeds", default="0-4")
    p.add_argument("--horizon", type=float, default=40.0)
    p.add_argument("--neighbours", action="store_true")
    p.add_argument("--out", required=True, help="JSON path (sweep: and .png)")
    args = p.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    import torch

    torch.set_num_threads(1)
    if args.what == "report":
        doc = report(
            args.scenario, args.policy, seeds, args.horizon, neighbours=args.neighbours
        )
    else:
        doc = sweep(args.policy, seeds, args.horizon)
    out = Path(args.out)
    write_file_atomic(out, json.dumps(doc, indent=1) + "\n")
    if args.what == "sweep":
        plot_sweep(doc, out.with_suffix(".png"))
    json.dump(
        {k: doc[k] for k in ("targets", "gain_split") if k in doc} or doc["rows"],
        sys.stdout,
        indent=1,
    )
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
