"""The bench's scenario and its per-seed metrics, shared by every bench module.

:func:`bench_scenario` turns a scenario into the one every benchmark row runs (one
plant step per env step, the bench's horizon and initial-state jitter);
:func:`evaluate` scores a rollout per seed and agent. The error decomposition uses
both, so they sit below the bench's tasks and its decomposition alike.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from agents.rollout import BENCH_X0_STD, Rollout
from masenv import scenarios
from masenv.simulator import metrics
from masenv.simulator.config import LeaderConfig, Scenario
from masenv.simulator.leader import reference_freqs

__all__ = ["METRICS", "bench_scenario", "evaluate", "leader_omegas", "metric_names"]

#: Metrics reported per agent (keys of :func:`masenv.simulator.metrics.summarize`).
METRICS = (
    "rms",
    "iae",
    "max_abs",
    "phase_lag_deg",
    "amplitude_ratio",
    "u_rms",
    "u_tv",
    "sat_frac",
)


def bench_scenario(
    scenario: str | Scenario, horizon: float, x0_std: float = BENCH_X0_STD
) -> Scenario:
    """The scenario at the controllers' design rate (one plant step per env step),
    with per-seed initial-state jitter ``x0_std`` (name, JSON file or scenario)."""
    scn = scenarios.resolve(scenario)
    sim = dataclasses.replace(scn.sim, substeps=1, horizon=horizon, x0_std=x0_std)
    return scn.replace(sim=sim)


def leader_omegas(leader: LeaderConfig) -> tuple[float, ...] | None:
    """Reference frequencies for the lag metrics, dominant (largest |A|) first.

    ``None`` for a non-sinusoidal reference; ties keep the configuration order.
    """
    freqs = reference_freqs(leader)
    if not freqs:
        return None
    amp = {w: abs(a) for a, w in zip(leader.amplitudes, leader.freqs, strict=True)}
    return tuple(sorted(freqs, key=lambda w: -amp[w]))


def metric_names(scn: Scenario) -> tuple[str, ...]:
    """Metrics a run on ``scn`` reports: :data:`METRICS` plus per-component ones."""
    omegas = leader_omegas(scn.leader)
    if omegas is None or len(omegas) < 2:
        return METRICS
    extra = tuple(
        metrics.component_key(m, w)
        for w in omegas
        for m in ("phase_lag_deg", "amplitude_ratio")
    )
    return METRICS + extra


def evaluate(
    scn: Scenario, ro: Rollout, window: tuple[float, float] | None
) -> dict[str, np.ndarray]:
    """Per-seed, per-agent metrics: ``metric -> (S, N)`` (nan for diverged seeds)."""
    omegas = leader_omegas(scn.leader)
    names = metric_names(scn)
    out = {m: np.full((len(ro.diverged), scn.size), np.nan) for m in names}
    for s in range(len(ro.diverged)):
        if ro.diverged[s]:
            continue
        res = metrics.summarize(
            ro.t, ro.y[s], ro.y_ref, ro.u[s], scn.sim.u_max, omegas, window
        )
        for m in names:
            out[m][s] = res[m]
    return out
