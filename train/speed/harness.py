"""Timing and memory measurement of ``masenv speed`` cases."""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import resource
import statistics
import sys
import time
import tracemalloc
from typing import Any

import numpy as np

from masenv import scenarios
from masenv.clients.pettingzoo_env import ConsensusEnv
from masenv.simulator.config import Scenario
from train.speed.loops import ParallelLoop
from train.speed.registry import KIB, MEMORY_FLAT_BYTES, Runner

__all__ = [
    "CALIBRATION_LOOPS",
    "calibrate_steps",
    "calibration_ms",
    "measure_memory",
    "stats",
    "timed",
]

#: Presampled action sets of the batched case (each is B x N x (1 + md) floats).
PRESAMPLE_BATCHED = 16
#: Iterations of the calibration loop per measurement (best of).
CALIBRATION_LOOPS = 10
#: Shortest probe used to estimate a case's rate (s) and its share of ``seconds``.
PROBE_MIN_S = 0.02
PROBE_SHARE = 0.1
#: Factor by which a probe aims past ``probe`` so that the loop ends quickly.
PROBE_OVERSHOOT = 1.2
#: Memory is "flat" if the 10x run's tracemalloc peak exceeds the 1x peak by less.


def calibration_ms(loops: int = CALIBRATION_LOOPS) -> float:
    """Best-of-``loops`` time of ``sum(range(100000))`` in milliseconds.

    About 0.7-0.9 ms on a typical desktop, 1.5-2.2 ms on the project's dev box.
    """
    best = math.inf
    for _ in range(loops):
        t0 = time.perf_counter()
        sum(range(100000))
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def timed(runner: Runner, n: int) -> float:
    """Wall time (s) of ``runner.run(n)`` after its untimed ``prepare()``."""
    runner.prepare()
    gc.collect()
    t0 = time.perf_counter()
    runner.run(n)
    return time.perf_counter() - t0


def calibrate_steps(runner: Runner, seconds: float) -> tuple[int, float]:
    """Warm up (first call: numba compile or cache load), then size one repeat."""
    runner.prepare()
    t0 = time.perf_counter()
    runner.run(1)
    warmup_s = time.perf_counter() - t0
    probe = max(PROBE_MIN_S, PROBE_SHARE * seconds)
    n = 1
    while True:
        elapsed = timed(runner, n)
        if elapsed >= probe:
            break
        grow = math.ceil(n * PROBE_OVERSHOOT * probe / max(elapsed, 1e-9))
        n = max(n + 1, min(10 * n, grow))
    return max(1, round(n * seconds / elapsed)), warmup_s


def stats(rates: list[float]) -> dict[str, float]:
    """Median, min, max and spread ``(max - min) / median`` of per-round rates."""
    med = statistics.median(rates)
    return {
        "median": med,
        "min": min(rates),
        "max": max(rates),
        "spread": (max(rates) - min(rates)) / med if med > 0 else math.nan,
    }


def _rss_bytes() -> int | None:
    """Current resident set size (Linux ``/proc``), else the peak from getrusage."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return int(peak) * (1 if sys.platform == "darwin" else KIB)


def measure_memory(
    scenario: str | Scenario = "default", steps: int = 1000, seed: int = 0
) -> dict[str, Any]:
    """Memory of the ParallelEnv for episode lengths L = ``steps`` and 10 L.

    Parameters
    ----------
    scenario : str or Scenario, optional
        Scenario (``render_mode=None``: the env keeps no history).
    steps : int, optional
        L, in env steps.
    seed : int, optional
        Seed of the env and of the presampled actions.

    Returns
    -------
    dict
        ``tracemalloc_peak_kib`` for 1 L and 10 L (peak traced allocation during
        the run, above the level at its start), their difference
        ``tracemalloc_growth_kib``, ``rss_growth_kib`` (resident memory after 10 L
        steps minus after L steps, untraced run), and ``flat`` (growth below
        :data:`MEMORY_FLAT_BYTES`).
    """
    scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
    # One episode longer than 10 L, so both runs step inside one episode: a reset's
    # transient buffers (history weights, leader table) in the 10 L run only would
    # read as growth with episode length (it did: +149 KiB from resets alone).
    n_steps = 10 * steps + 1
    sim = dataclasses.replace(scn.sim, horizon=n_steps * scn.sim.env_dt)
    scn = dataclasses.replace(scn, sim=sim)
    env = ConsensusEnv(scn, max_cycles=n_steps)
    loop = ParallelLoop(env, scn.sim.env_dt, seed)
    # zero commands: random ones drive the open loop past state_bound within a few
    # thousand steps, and the resets that follow would be measured, not the steps
    loop.actions = [{a: np.zeros_like(v) for a, v in d.items()} for d in loop.actions]
    loop.run(2)  # warm-up
    peaks: dict[int, int] = {}
    for mult in (1, 10):
        loop.prepare()
        gc.collect()
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        loop.run(mult * steps)
        peaks[mult] = tracemalloc.get_traced_memory()[1] - base
        tracemalloc.stop()
    loop.prepare()
    loop.run(steps)
    gc.collect()
    rss_1 = _rss_bytes()
    loop.run(9 * steps)
    gc.collect()
    rss_10 = _rss_bytes()
    growth = peaks[10] - peaks[1]
    return {
        "steps": steps,
        "tracemalloc_peak_kib": {"1x": peaks[1] / KIB, "10x": peaks[10] / KIB},
        "tracemalloc_growth_kib": growth / KIB,
        "rss_growth_kib": None
        if rss_1 is None or rss_10 is None
        else (rss_10 - rss_1) / KIB,
        "flat": growth < MEMORY_FLAT_BYTES,
        "episodes_reset": loop.episodes,
    }
