"""Running tasks: one task as one batch of the core, or a list of them in turn.

:func:`run_task` is pure and deterministic (only the wall time differs between two
runs), so any executor (the serial bench here, a Ray sweep) gives the same numbers.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import controllers
from agents.rollout import Rollout, rollout
from agents.scripted import ScriptedPolicy
from train.bench.bundles import LEARNED, bundle_digest, load_cached
from train.bench.scoring import bench_scenario, evaluate
from train.bench.tasks import BenchTask, TaskResult

__all__ = ["run_serial", "run_task"]


def run_task(task: BenchTask) -> TaskResult:
    """Run one task: its seeds as one batch, metrics per seed.

    Deterministic: the same task gives the same metrics, divergence flags and
    trajectory (bit for bit) in any process and in any order of tasks; only
    ``wall_s`` differs.
    """
    start = time.perf_counter()
    base = task.scenario()
    scn = bench_scenario(base, task.horizon, task.x0_std)
    if task.controller in LEARNED:
        if task.policy is None or task.policy_digest is None:
            raise ValueError(f"task {task.task_id}: a learned row needs a policy")
        if bundle_digest(task.policy) != task.policy_digest:
            raise ValueError(
                f"task {task.task_id}: policy bundle {task.policy} changed since "
                "planning (digest mismatch)"
            )
        import torch

        from agents.learned_rollout import rollout_learned

        torch.set_num_threads(1)
        pol = load_cached(task.policy, task.policy_digest)
        ro = rollout_learned(pol, base, task.seeds, task.horizon, x0_std=task.x0_std)
    else:
        ctx = controllers.ControlContext.from_scenario(scn)
        ctrl = controllers.make(task.controller, ctx, **dict(task.options))
        ro = rollout(scn, ScriptedPolicy(ctrl), task.seeds)
    per = evaluate(scn, ro, task.window)
    trajectory = None
    if task.record:
        trajectory = Rollout(
            t=ro.t,
            y=ro.y[:1].copy(),
            y_ref=ro.y_ref,
            u=ro.u[:1].copy(),
            w=ro.w[:1].copy(),
            diverged=ro.diverged[:1].copy(),
            wall=ro.wall,
        )
    return TaskResult(
        task_id=task.task_id,
        controller=task.controller,
        seeds=task.seeds,
        metrics=per,
        diverged=ro.diverged.copy(),
        wall_s=time.perf_counter() - start,
        trajectory=trajectory,
    )


class _Progress:
    """tqdm over tasks if available (the ``rl`` extra), else silent."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._bar: Any = None
        if enabled:
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=total, unit="task", file=sys.stderr, leave=False)
            except ImportError:
                self._bar = None

    def step(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_description(text)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_serial(tasks: Sequence[BenchTask], progress: bool = False) -> list[TaskResult]:
    """Run tasks one after the other in this process (a progress bar over tasks)."""
    bar = _Progress(len(tasks), progress)
    out = []
    try:
        for task in tasks:
            out.append(run_task(task))
            bar.step(f"{task.controller} seeds {task.seeds[0]}..{task.seeds[-1]}")
    finally:
        bar.close()
    return out
