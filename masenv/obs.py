"""Observation layout shared by the environment, the kernels and every controller.

Each follower observes one fixed-size float vector (identical shape for all agents):

=====================  ===========================================================
slice                  content
=====================  ===========================================================
``Y``                  own measured output y_j (+ measurement noise)
``U_PREV``             own previous command u_j / u_max, in [-1, 1]
``LEADER_WEIGHT``      pinning weight B_j (0 if the leader is not received)
``Y_REF``              leader output y_r(t) if pinned, else 0
``YD_REF``             leader velocity dy_r/dt if pinned, else 0
``neighbour slot s``   ``[a_jk, y_k, m_k(1..message_dim)]`` of the s-th in-neighbour
                       k (ascending k) as *received* (communication delays apply);
                       all zeros for padded slots, so ``a_jk > 0`` is the mask
``kind one-hot``       agent type, :data:`masenv.config.AGENT_KINDS`
``time``               t / horizon
=====================  ===========================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from masenv.config import AGENT_KINDS, Scenario
from masenv.graph import max_in_degree
from masenv.types import FloatArray

__all__ = ["ObsLayout"]


@dataclass(frozen=True, slots=True)
class ObsLayout:
    """Index map of the per-agent observation vector.

    Parameters
    ----------
    max_in_degree : int
        Number of neighbour slots (maximum in-degree of the graph).
    message_dim : int
        Length of the message vector each action carries.
    n_kinds : int
        Length of the agent-type one-hot.
    """

    max_in_degree: int
    message_dim: int
    n_kinds: int = len(AGENT_KINDS)

    Y: int = 0
    U_PREV: int = 1
    LEADER_WEIGHT: int = 2
    Y_REF: int = 3
    YD_REF: int = 4
    NEIGHBOURS: int = 5

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> ObsLayout:
        """Layout for a scenario's graph and message size."""
        return cls(
            max_in_degree=max_in_degree(scenario.graph.adjacency),
            message_dim=scenario.comm.message_dim,
        )

    @property
    def neighbour_stride(self) -> int:
        """Entries per neighbour slot: weight, output, message."""
        return 2 + self.message_dim

    def neighbour(self, slot: int) -> int:
        """Index of the weight entry of neighbour slot ``slot``."""
        return self.NEIGHBOURS + slot * self.neighbour_stride

    @property
    def KIND(self) -> int:
        """Start of the agent-type one-hot."""
        return self.NEIGHBOURS + self.max_in_degree * self.neighbour_stride

    @property
    def TIME(self) -> int:
        """Index of the normalised time feature."""
        return self.KIND + self.n_kinds

    @property
    def size(self) -> int:
        """Length of the observation vector."""
        return self.TIME + 1

    def bounds(self, scenario: Scenario) -> tuple[FloatArray, FloatArray]:
        """Finite lower and upper bounds of every entry."""
        clip = scenario.sim.obs_clip
        lo = np.full(self.size, -clip)
        hi = np.full(self.size, clip)
        lo[self.U_PREV], hi[self.U_PREV] = -1.0, 1.0
        adj = np.asarray(scenario.graph.adjacency)
        lo[self.LEADER_WEIGHT] = 0.0
        hi[self.LEADER_WEIGHT] = max(max(scenario.graph.pinning), 1.0)
        for s in range(self.max_in_degree):
            i = self.neighbour(s)
            lo[i], hi[i] = 0.0, max(float(adj.max(initial=0.0)), 1.0)
            lo[i + 2 : i + 2 + self.message_dim] = -1.0
            hi[i + 2 : i + 2 + self.message_dim] = 1.0
        lo[self.KIND : self.KIND + self.n_kinds] = 0.0
        hi[self.KIND : self.KIND + self.n_kinds] = 1.0
        lo[self.TIME], hi[self.TIME] = 0.0, 1.0
        return lo, hi

    def names(self) -> list[str]:
        """Human-readable name of every entry (for the README table and plots)."""
        out = ["y", "u_prev", "leader_weight", "y_ref", "yd_ref"]
        for s in range(self.max_in_degree):
            out += [f"nb{s}_weight", f"nb{s}_y"]
            out += [f"nb{s}_msg{m}" for m in range(self.message_dim)]
        out += [f"kind_{k}" for k in AGENT_KINDS[: self.n_kinds]]
        out.append("time")
        return out
