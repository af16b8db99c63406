"""The trajectory recorder: samples of a batched core, one row per call.

Every closed-loop rollout that keeps a trajectory (the benchmark's scripted and
learned rollouts, the residual learners' plant-rate samples, the oracle rollout of
the decomposition, ``masenv simulate``) records through :class:`TrajectoryRecorder`,
so a sample means the same thing everywhere: the true outputs :math:`y_j = x_{j,1}`,
the commands :math:`u_j`, the actuator outputs :math:`w_j` and, if asked, the
simulated time and the full states, read from the core right after a reset or a
step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np

from masenv.simulator.types import FloatArray

__all__ = ["CoreSignals", "TrajectoryRecorder"]


class CoreSignals(Protocol):
    """What the recorder reads from a core (a ``BatchedCore``)."""

    @property
    def x(self) -> FloatArray:
        """States (S, N, n)."""

    @property
    def u(self) -> FloatArray:
        """Commands (S, N) of the last plant step."""

    @property
    def w(self) -> FloatArray:
        """Actuator outputs (S, N)."""

    @property
    def t(self) -> FloatArray:
        """Simulated time (S,)."""


class TrajectoryRecorder:
    """Samples of outputs, commands and actuator outputs (optionally time and states).

    Parameters
    ----------
    num_envs : int
        S.
    n_agents : int
        N.
    n_samples : int
        Capacity T (samples beyond it are dropped).
    n_states : int, optional
        Padded order n; if given, the time (S, T) and the states (S, T, N, n) are
        recorded too.

    Attributes
    ----------
    y, u, w : ndarray, shape (S, T, N)
        True outputs, commands and actuator outputs; the first ``count`` samples
        are filled.
    t : ndarray, shape (S, T), or None
        Simulated time of each sample (with ``n_states``).
    x : ndarray, shape (S, T, N, n), or None
        States of each sample (with ``n_states``).
    count : int
        Samples recorded.

    Raises
    ------
    ValueError
        If a size is not an integer >= 1 (``n_samples`` >= 0), before allocating.
    """

    def __init__(
        self, num_envs: int, n_agents: int, n_samples: int, n_states: int | None = None
    ) -> None:
        for name, value, low in (
            ("num_envs", num_envs, 1),
            ("n_agents", n_agents, 1),
            ("n_samples", n_samples, 0),
            ("n_states", 1 if n_states is None else n_states, 1),
        ):
            whole = isinstance(value, (int, np.integer)) and type(value) is not bool
            if not whole or value < low:
                raise ValueError(f"TrajectoryRecorder.{name}: must be an int >= {low}")
        self.y: FloatArray = np.zeros((num_envs, n_samples, n_agents))
        self.u: FloatArray = np.zeros_like(self.y)
        self.w: FloatArray = np.zeros_like(self.y)
        self.t: FloatArray | None = None
        self.x: FloatArray | None = None
        if n_states is not None:
            self.t = np.zeros((num_envs, n_samples))
            self.x = np.zeros((num_envs, n_samples, n_agents, n_states))
        self.count = 0

    @property
    def capacity(self) -> int:
        """Most samples the recorder keeps (T)."""
        return int(self.y.shape[1])

    def record(self, core: CoreSignals) -> None:
        """Append the core's current samples (dropped once the recorder is full)."""
        k = self.count
        if k >= self.capacity:
            return
        self.y[:, k] = core.x[:, :, 0]
        self.u[:, k] = core.u
        self.w[:, k] = core.w
        if self.x is not None and self.t is not None:
            self.t[:, k] = core.t
            self.x[:, k] = core.x
        self.count = k + 1

    def extend(self, records: Mapping[str, FloatArray]) -> None:
        """Append the ``{"y", "u", "w"}`` records (m, S, N) of a fused loop.

        Raises
        ------
        ValueError
            If the recorder keeps time and states (a fused loop records neither)
            or the records do not fit.
        """
        if self.x is not None:
            raise ValueError("TrajectoryRecorder.extend: fused records hold no states")
        m = int(records["y"].shape[0])
        k = self.count
        if k + m > self.capacity:
            raise ValueError(
                f"TrajectoryRecorder.extend: {m} samples after {k} exceed the "
                f"capacity {self.capacity}"
            )
        for arr, key in ((self.y, "y"), (self.u, "u"), (self.w, "w")):
            arr[:, k : k + m] = records[key].transpose(1, 0, 2)
        self.count = k + m
