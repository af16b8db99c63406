"""Pass-through plant signals of wrapped batched steppers.

Wrappers around a :class:`masenv.core.BatchedCore` (or a stepper that looks like
one) change what goes in and out of ``step`` -- policy inputs, learner features,
the critic's state, the actuator inverse -- but report the plant's own signals and
sizes unchanged. :class:`StepperSignals` holds that one pass-through, so the
wrappers do not each restate it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from masenv.types import BoolArray, FloatArray

__all__ = ["StepperSignals"]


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
