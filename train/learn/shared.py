"""What the training engines share: run scenario, validation, provenance, CLI glue.

The SB3 path (:mod:`train.learn.sb3`) and the RLlib path (:mod:`train.learn.rllib`)
both build their run from :func:`config_from_args`, train on
:func:`training_scenario`, score validation rollouts with :func:`evaluate_policy`
(the benchmark's metrics), record :func:`provenance` and return a
:class:`TrainResult` printed by :func:`summary_lines`. Neither engine imports the
other: ``masenv train`` picks one in :mod:`train.learn.command`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.bundle import Policy
from agents.learned_rollout import rollout_learned
from masenv import scenarios
from masenv.simulator import metrics
from masenv.simulator.config import Scenario
from train.bench.scoring import evaluate
from train.common.provenance import provenance
from train.learn.config import TrainConfig, config_from_args

__all__ = [
    "TrainResult",
    "config_from_args",
    "evaluate_policy",
    "provenance",
    "relocated",
    "summary_lines",
    "training_scenario",
]


@dataclass(slots=True)
class TrainResult:
    """Summary of one training run."""

    out: Path
    policy_path: Path
    timesteps: int
    wall_s: float
    learn_s: float
    history: list[dict[str, Any]] = field(default_factory=list)
    best: dict[str, Any] | None = None
    final: dict[str, Any] | None = None


def relocated(res: TrainResult, out: Path) -> TrainResult:
    """``res`` with its paths moved from the staging directory to ``out``."""
    policy = out / res.policy_path.relative_to(res.out)
    return dataclasses.replace(res, out=out, policy_path=policy)


def training_scenario(cfg: TrainConfig) -> Scenario:
    """The training scenario: ``cfg.scenario`` with the run's horizon and x0 jitter."""
    scn = scenarios.resolve(cfg.scenario)
    sim = dataclasses.replace(
        scn.sim,
        horizon=scn.sim.horizon if cfg.horizon is None else cfg.horizon,
        x0_std=cfg.x0_std,
    )
    return scn.replace(sim=sim)


def evaluate_policy(
    policy: Policy,
    scenario: str,
    seeds: Sequence[int],
    horizon: float,
    x0_std: float,
) -> dict[str, Any]:
    """Benchmark metrics of a policy: mean RMS (over agents), per agent RMS, TV(u).

    Returns
    -------
    dict
        ``rms_mean``, ``rms`` (per agent), ``u_tv_mean``, ``u_tv`` (per agent),
        ``diverged`` (count); RMS in output units; per-agent values are means
        over seeds of the second-half metrics (nan for diverged seeds).
    """
    from train.bench.scoring import bench_scenario

    ro = rollout_learned(policy, scenario, seeds, horizon, x0_std)
    scn = bench_scenario(scenario, horizon, x0_std)
    window = metrics.default_window(np.array([0.0, horizon]))
    per = evaluate(scn, ro, window)
    rms = np.nanmean(per["rms"], axis=0) if np.isfinite(per["rms"]).any() else None
    tv = np.nanmean(per["u_tv"], axis=0) if np.isfinite(per["u_tv"]).any() else None
    return {
        "rms_mean": math.nan if rms is None else float(np.mean(rms)),
        "rms": [] if rms is None else [float(v) for v in rms],
        "u_tv_mean": math.nan if tv is None else float(np.mean(tv)),
        "u_tv": [] if tv is None else [float(v) for v in tv],
        "diverged": int(ro.diverged.sum()),
    }


def summary_lines(res: TrainResult) -> list[str]:
    """The validation line (start, best, final mean RMS) and the policy path."""
    lines = []
    if res.history:
        first, best, final = res.history[0], res.best or {}, res.final or {}
        lines.append(
            f"validation mean RMS: start {1e3 * first['rms_mean']:.2f} mm, best "
            f"{1e3 * best.get('rms_mean', math.nan):.2f} mm (at "
            f"{best.get('timesteps', 0)}), final "
            f"{1e3 * final.get('rms_mean', math.nan):.2f} mm"
        )
    lines.append(f"policy: {res.policy_path}")
    return lines
