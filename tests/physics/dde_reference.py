"""Independent continuous-time reference for the delayed plant (method of steps).

Written from the :class:`~masenv.simulator.config.AgentConfig` term lists through
``conftest.agent_rhs`` only (never :mod:`masenv.simulator.compile` or the kernels):
every
follower of eq. (1) is integrated with :func:`scipy.integrate.solve_ivp` (DOP853,
rtol 1e-11, atol 1e-13) segment by segment. The segments are

* the hold grid of the input (the command is constant on each, so the zero-order
  hold is exact),
* split at the breaking points m_1 tau_1 + m_2 tau_2 + ... (up to a given level),
  where the solution's derivatives jump because the constant initial history
  x(s) = x(0), s <= 0, does not continue the solution smoothly,
* no longer than the shortest positive delay, so every delayed argument lies in an
  already solved segment (or the initial history): the method of steps.

The history is the union of the segments' dense outputs (order 7).
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence

import numpy as np
from scipy.integrate import solve_ivp

from masenv.simulator.config import AgentConfig
from tests.physics.conftest import agent_rhs

RTOL = 1e-13
ATOL = 1e-15


class DelayedReference:
    """Reference solution of independent followers under held commands.

    Parameters
    ----------
    agents : sequence of AgentConfig
        Followers (ideal actuators: w = clip(u, -u_max, u_max)).
    commands : ndarray, shape (K, N)
        Command of each follower over each hold interval [k h_u, (k + 1) h_u).
    hold : float
        h_u, the hold period (s).
    u_max : float
        Command saturation.
    delays : sequence of sequence of float, optional
        Realised delays per agent (default: the configured ones).
    break_level : int
        Breaking points m . tau with sum(m) <= this level are segment ends.
    """

    def __init__(
        self,
        agents: Sequence[AgentConfig],
        commands: np.ndarray,
        hold: float,
        u_max: float,
        delays: Sequence[Sequence[float]] | None = None,
        break_level: int = 4,
    ) -> None:
        self.agents = list(agents)
        self.delays = [
            tuple(float(v) for v in (a.delays if delays is None else delays[j]))
            for j, a in enumerate(self.agents)
        ]
        self.orders = [a.order for a in self.agents]
        self.offsets = np.cumsum([0, *self.orders])
        self.x0 = np.concatenate([np.asarray(a.x0, dtype=float) for a in self.agents])
        self.commands = np.clip(np.asarray(commands, dtype=float), -u_max, u_max)
        self.hold = hold
        t_end = hold * len(commands)
        taus = sorted({d for ds in self.delays for d in ds if d > 0.0})
        self.taus = taus
        breaks = {round(k * hold, 12) for k in range(len(commands) + 1)}
        for level in range(1, break_level + 1):
            for combo in itertools.combinations_with_replacement(taus, level):
                t = sum(combo)
                if t < t_end:
                    breaks.add(round(t, 12))
        grid = sorted(breaks)
        max_len = min(taus) if taus else math.inf
        self.starts: list[float] = []
        self.sols: list = []
        x = self.x0.copy()
        for t0, t1 in itertools.pairwise(grid):
            pieces = max(1, math.ceil((t1 - t0) / max_len - 1e-9))
            for p in range(pieces):
                a = t0 + (t1 - t0) * p / pieces
                b = t0 + (t1 - t0) * (p + 1) / pieces
                k = min(int((0.5 * (a + b)) / hold), len(commands) - 1)
                sol = solve_ivp(
                    self._rhs,
                    (a, b),
                    x,
                    method="DOP853",
                    rtol=RTOL,
                    atol=ATOL,
                    dense_output=True,
                    args=(self.commands[k],),
                )
                assert sol.success, sol.message
                self.starts.append(a)
                self.sols.append(sol.sol)
                x = sol.y[:, -1]
        self.t_end = t_end

    def state(self, t: float) -> np.ndarray:
        """All followers' states at time t (concatenated), x0 for t <= 0."""
        if t <= 0.0:
            return self.x0
        s = max(bisect.bisect_right(self.starts, t) - 1, 0)
        return self.sols[s](t)

    def _rhs(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        past = {tau: self.state(t - tau) for tau in self.taus}
        out = np.empty_like(x)
        for j, agent in enumerate(self.agents):
            lo, hi = self.offsets[j], self.offsets[j + 1]
            xd = np.array(
                [
                    past[tau][lo + i] if tau > 0.0 else x[lo + i]
                    for i, tau in enumerate(self.delays[j])
                ]
            )
            out[lo:hi] = agent_rhs(agent, x[lo:hi], xd, float(u[j]), t, self.delays[j])
        return out

    def at(self, times: np.ndarray) -> np.ndarray:
        """States at ``times``, shape (len(times), N, n_max), zero padded."""
        n_max = max(self.orders)
        out = np.zeros((len(times), len(self.agents), n_max))
        for q, t in enumerate(times):
            v = self.state(float(t))
            for j in range(len(self.agents)):
                out[q, j, : self.orders[j]] = v[self.offsets[j] : self.offsets[j + 1]]
        return out
