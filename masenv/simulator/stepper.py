"""The batched-stepper interface every view drives, and wrappers' pass-through signals.

:class:`BatchedStepper` is what the Gymnasium, SB3, RLlib and learner views step:
B copies of a scenario, arrays in and out (no dicts). A
:class:`~masenv.simulator.core.BatchedCore` is one; so is any wrapper that changes
what goes in and out of ``step``.

Wrappers around a :class:`masenv.simulator.core.BatchedCore` (or a stepper that looks
like
one) change what goes in and out of ``step`` -- policy inputs, learner features,
the critic's state, the actuator inverse -- but report the plant's own signals and
sizes unchanged. :class:`StepperSignals` holds that one pass-through, so the
wrappers do not each restate it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from masenv.simulator.config import Scenario
from masenv.simulator.types import BoolArray, FloatArray

__all__ = ["BatchedStepper", "StepperSignals", "as_stepper"]


@runtime_checkable
class BatchedStepper(Protocol):
    """B copies of a scenario stepped together, arrays in and out (no dicts).

    The views (:class:`CentralizedEnv`, :class:`masenv.clients.sb3_vec_env.Sb3VecEnv`)
    only use
    the members below. Observations are per agent, ``(B, N, obs_dim)`` float32;
    actions ``(B, N, action_dim)`` in [-1, 1]; rewards ``(B, N)``.
    """

    scenario: Scenario
    num_envs: int

    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        ...

    @property
    def action_dim(self) -> int:
        """Action length per agent."""
        ...

    @property
    def max_steps(self) -> int:
        """Steps of one episode (the truncation limit)."""
        ...

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Finite per-agent lower and upper observation bounds, shape (obs_dim,)."""
        ...

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs ``envs`` (default all) and return every observation."""
        ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Advance every env one step: ``(obs, reward, diverged)``."""
        ...

    @property
    def x(self) -> FloatArray:
        """True plant states (B, N, n)."""
        ...

    @property
    def u(self) -> FloatArray:
        """Commands (B, N), physical units."""
        ...

    @property
    def w(self) -> FloatArray:
        """Actuator outputs (B, N)."""
        ...

    @property
    def t(self) -> FloatArray:
        """Simulated time of every env (s)."""
        ...

    @property
    def diverged(self) -> BoolArray:
        """Envs whose state diverged (B,)."""
        ...


def as_stepper(core: Any) -> BatchedStepper:
    """Check that ``core`` is a :class:`BatchedStepper` (a ``BatchedCore`` is one).

    Raises
    ------
    TypeError
        If ``core`` does not provide the stepper members.
    """
    if not isinstance(core, BatchedStepper):
        raise TypeError(
            f"core must be a BatchedCore or a BatchedStepper, got {type(core).__name__}"
        )
    return core


class StepperSignals:
    """The wrapped stepper's plant signals, read through (``self.stepper``)."""

    stepper: Any

    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        return int(self.stepper.n_agents)

    @property
    def action_dim(self) -> int:
        """Action length per agent (command plus message entries)."""
        return int(self.stepper.action_dim)

    @property
    def max_steps(self) -> int:
        """Steps of one episode."""
        return int(self.stepper.max_steps)

    @property
    def x(self) -> FloatArray:
        """True plant states (B, N, n)."""
        return self.stepper.x

    @property
    def u(self) -> FloatArray:
        """Commands (B, N)."""
        return self.stepper.u

    @property
    def w(self) -> FloatArray:
        """Actuator outputs (B, N)."""
        return self.stepper.w

    @property
    def t(self) -> FloatArray:
        """Simulated time (B,)."""
        return self.stepper.t

    @property
    def diverged(self) -> BoolArray:
        """Diverged envs (B,)."""
        return np.asarray(self.stepper.diverged)
