"""Closed-loop throughput cases of ``masenv speed``.

The paper's controller at its 500 Hz design rate on the default scenario, in the
fused loop (:meth:`masenv.simulator.core.BatchedCore.run_closed_loop`): one environment,
and
a batch for the aggregate rate. Importing this module registers the cases and their
real-time-factor targets with :mod:`masenv.speed` (the CLI imports it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import controllers

# the default cases register first, so the table's order never depends on which
# case module a process imported first
import train.speed.loops  # noqa: F401
from masenv import scenarios
from masenv.simulator.core import BatchedCore
from train.speed.registry import (
    CASES,
    BenchSettings,
    Case,
    Runner,
    Target,
    register_case,
    register_target,
)

__all__ = ["CLOSED_LOOP_BATCH", "CONTROLLER", "ClosedLoopRunner"]

#: Controller of the closed-loop cases.
CONTROLLER = "atcbaic"
#: Batch size of the aggregate case (enough envs to amortise the per-step calls).
CLOSED_LOOP_BATCH = 16
#: Real-time-factor targets: one env (ATCBAIC at 500 Hz, 1000x; the first target
#: was 150x) and the batch of 16.
RTF_SINGLE_TARGET = 1000.0
RTF_BATCH_TARGET = 250.0


class ClosedLoopRunner:
    """ATCBAIC + plant at the 2 ms design rate, ``batch`` envs, fused loop."""

    def __init__(self, scenario: str, batch: int, seed: int) -> None:
        scn = scenarios.get(scenario)
        self.scenario = scn.replace(sim=dataclasses.replace(scn.sim, substeps=1))
        self.core = BatchedCore(self.scenario, batch)
        ctx = controllers.ControlContext.from_scenario(self.scenario)
        self.controller = controllers.make(CONTROLLER, ctx)
        self.units_per_step = batch
        self.sim_dt = self.scenario.sim.env_dt
        self.seeds = [seed + b for b in range(batch)]
        self.max_steps = self.scenario.sim.max_steps
        self._k = 0

    def prepare(self) -> None:
        self.core.reset(self.seeds)
        self.controller.reset(len(self.seeds))
        self._k = 0

    def run(self, n: int) -> None:
        while n > 0:  # episodes restart at the horizon, as in the other cases
            m = min(n, self.max_steps - self._k)
            self.core.run_closed_loop(self.controller, m)
            self._k += m
            n -= m
            if self._k >= self.max_steps:
                self.prepare()


def _builder(batch: int | None) -> Callable[[BenchSettings], Runner]:
    def build(settings: BenchSettings) -> Runner:
        size = CLOSED_LOOP_BATCH if batch is None else batch
        return ClosedLoopRunner(settings.scenario, size, settings.seed)

    return build


def _rtf(key: str) -> Callable[[Mapping[str, Any]], float | None]:
    def value(result: Mapping[str, Any]) -> float | None:
        case = result["cases"].get(key)
        if case is None or case.get("status") != "ok":
            return None
        rtf = case.get("real_time_factor")
        return None if rtf is None else float(rtf)

    return value


if "atcbaic_single" not in CASES:
    register_case(
        Case(
            key="atcbaic_single",
            label="(5) ATCBAIC closed loop 500 Hz, single env (RTF)",
            build=_builder(1),
        )
    )
    register_case(
        Case(
            key="atcbaic_batch",
            label=f"(6) ATCBAIC closed loop 500 Hz, batch {CLOSED_LOOP_BATCH} (RTF)",
            build=_builder(None),
        )
    )
    register_target(
        Target(
            key="atcbaic_single_rtf",
            label="(5) closed-loop real-time factor, one env",
            threshold=RTF_SINGLE_TARGET,
            unit="x real time",
            value=_rtf("atcbaic_single"),
        )
    )
    register_target(
        Target(
            key="atcbaic_batch_rtf",
            label=f"(6) closed-loop aggregate RTF, {CLOSED_LOOP_BATCH} envs",
            threshold=RTF_BATCH_TARGET,
            unit="x real time",
            value=_rtf("atcbaic_batch"),
        )
    )
