"""Closed-loop rollouts of scripted policies and the trajectory record they return.

Shared by the benchmark (:mod:`train.bench.execute`) and the learned-policy rollouts
of :mod:`agents.learned_rollout`: both layers import these types from here, so
``agents`` never imports ``train``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from agents.scripted import ScriptedPolicy
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import reference
from masenv.simulator.recorder import TrajectoryRecorder

__all__ = ["BENCH_X0_STD", "Rollout", "rollout"]

#: Initial-state jitter (std, state units) the benchmark adds per seed so that seeds
#: differ; the scenario itself starts from the table values of docs/model.md §10.1.
BENCH_X0_STD = 0.05


@dataclass(frozen=True, slots=True)
class Rollout:
    """Sampled closed-loop trajectories of one controller over S seeds."""

    t: np.ndarray  # (T,)
    y: np.ndarray  # (S, T, N) true outputs
    y_ref: np.ndarray  # (T,)
    u: np.ndarray  # (S, T, N) commands
    w: np.ndarray  # (S, T, N) actuator outputs
    diverged: np.ndarray  # (S,)
    wall: float  # seconds


def rollout(
    scn: Scenario,
    policy: ScriptedPolicy,
    seeds: Sequence[int],
    progress: Callable[[int], None] | None = None,
) -> Rollout:
    """Run ``policy`` on all ``seeds`` at once (one batch) for the scenario horizon.

    Packed compiled controllers run in the fused loop
    (:meth:`BatchedCore.run_closed_loop`, bit-identical to the Python loop);
    anything else through ``policy.act`` step by step.
    """
    core = BatchedCore(scn, len(seeds))
    obs = core.reset(list(seeds))
    policy.reset(num_envs=len(seeds))
    n_steps = scn.sim.max_steps
    rec = TrajectoryRecorder(len(seeds), scn.size, n_steps + 1)
    rec.record(core)
    chunk = max(1, n_steps // 100)
    fused = hasattr(policy.controller, "kernel")
    start = time.perf_counter()
    k = 0
    while k < n_steps:
        m = min(chunk, n_steps - k)
        if fused:
            rec.extend(core.run_closed_loop(policy.controller, m, record=True)[1])
        else:
            for _ in range(m):
                obs, _, _ = core.step(policy.act(obs))
                rec.record(core)
        k += m
        if progress is not None:
            progress(m)
    wall = time.perf_counter() - start
    t = np.arange(n_steps + 1) * scn.sim.env_dt
    y_ref = reference(scn.leader, t)[0]
    return Rollout(
        t=t,
        y=rec.y,
        y_ref=y_ref,
        u=rec.u,
        w=rec.w,
        diverged=core.diverged.copy(),
        wall=wall,
    )
