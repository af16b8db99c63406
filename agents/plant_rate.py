"""The plant-rate stepper: a core at one plant step per tick, stepped per RL period.

Learned policies act every RL period (``period`` plant steps) but are sampled and
scored at the plant rate, like the benchmark's scripted controllers.
:class:`PlantRateStepper` holds that plumbing (the plant-rate
:class:`~masenv.simulator.core.BatchedCore`, the RL-rate scenario, the signals and a
:class:`PlantRecorder` of y, u and w at every plant step); :class:`HoldCore` is the
stepper of the kinds that act with the env's own action (held over the period), and
:class:`agents.residual.ResidualCore` adds a base controller inside the step.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import Entry, ObsLayout
from masenv.simulator.recorder import TrajectoryRecorder
from masenv.simulator.types import BoolArray, FloatArray

__all__ = [
    "HoldCore",
    "PlantRateStepper",
    "PlantRecorder",
    "plant_scenario",
    "rl_scenario",
]


# --------------------------------------------------------------------- scenarios
def rl_scenario(scenario: Scenario, period: int) -> Scenario:
    """The scenario seen at the RL rate: ``sim.substeps = period``."""
    return scenario.replace(sim=dataclasses.replace(scenario.sim, substeps=period))


def plant_scenario(scenario: Scenario) -> Scenario:
    """The scenario at the plant rate (``sim.substeps = 1``): the controllers' rate."""
    return rl_scenario(scenario, 1)


# ---------------------------------------------------------------------- recorder
#: Plant-rate samples of y, u and w (the simulator's one trajectory recorder).
PlantRecorder = TrajectoryRecorder


# ------------------------------------------------------------------ base stepper
class PlantRateStepper:
    """A plant-rate core stepped ``period`` times per RL step (shared plumbing)."""

    def __init__(self, scenario: Scenario, num_envs: int, period: int) -> None:
        if isinstance(period, bool) or not isinstance(period, int) or period < 1:
            raise ValueError(f"period must be an int >= 1, got {period!r}")
        self.period = period
        self.scenario = rl_scenario(scenario, period)
        self.plant = plant_scenario(scenario)
        self.core = BatchedCore(self.plant, num_envs)
        self.num_envs = num_envs
        self.layout: ObsLayout = self.core.layout
        self.recorder: PlantRecorder | None = None

    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        return self.core.n_agents

    @property
    def max_steps(self) -> int:
        """RL steps per episode (the scenario horizon over the RL period)."""
        return self.scenario.sim.max_steps

    @property
    def x(self) -> FloatArray:
        """True plant states (B, N, n)."""
        return self.core.x

    @property
    def u(self) -> FloatArray:
        """Commands applied at the last plant step (B, N), physical units."""
        return self.core.u

    @property
    def w(self) -> FloatArray:
        """Actuator outputs (B, N)."""
        return self.core.w

    @property
    def t(self) -> FloatArray:
        """Simulated time (B,)."""
        return self.core.t

    @property
    def diverged(self) -> BoolArray:
        """Diverged envs (B,)."""
        return self.core.diverged

    def start_recording(self, n_steps: int) -> PlantRecorder:
        """Record y, u, w from the next full :meth:`reset` on.

        The recorder takes the sample right after the reset, every warm-up plant
        step (residual stepper) and every plant step of the next ``n_steps`` RL
        steps.
        """
        rec = PlantRecorder(
            self.num_envs,
            self.n_agents,
            n_steps * self.period + self._warmup_plant_steps() + 1,
        )
        self.recorder = rec
        return rec

    def _warmup_plant_steps(self) -> int:
        return 0


class HoldCore(PlantRateStepper):
    """The env's own action held over ``period`` plant steps of a plant-rate core.

    The states and observations equal those of ``BatchedCore`` at
    ``substeps = period`` (tested); the reward is the mean of the plant-step
    rewards over the period. Used to sample learned (non-residual) policies at the
    plant rate.

    Parameters
    ----------
    scenario : Scenario
        Scenario (its ``substeps`` is the default period).
    num_envs : int, default 1
        B.
    period : int, optional
        Plant steps per RL step (default: ``scenario.sim.substeps``).
    """

    def __init__(
        self, scenario: Scenario, num_envs: int = 1, period: int | None = None
    ) -> None:
        super().__init__(
            scenario, num_envs, scenario.sim.substeps if period is None else period
        )

    @property
    def action_dim(self) -> int:
        """Command plus message."""
        return self.core.action_dim

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Bounds of the environment observation."""
        return self.layout.bounds(self.scenario)

    def entries(self) -> tuple[Entry, ...]:
        """Named blocks of the observation (the environment's)."""
        return self.layout.entries()

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs (see :meth:`masenv.simulator.core.BatchedCore.reset`)."""
        obs = self.core.reset(seeds, envs)
        if envs is None and self.recorder is not None:
            self.recorder.record(self.core)
        return obs

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Hold ``actions`` (B, N, 1 + message_dim) for ``period`` plant steps."""
        acts = np.ascontiguousarray(actions, dtype=np.float64)
        total = np.zeros((self.num_envs, self.n_agents))
        obs = self.core.obs
        for _ in range(self.period):
            obs, rew, _ = self.core.step(acts)
            total += rew
            if self.recorder is not None:
                self.recorder.record(self.core)
        return obs, total / self.period, self.core.diverged
