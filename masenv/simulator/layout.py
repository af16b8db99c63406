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
``kind one-hot``       agent type, :data:`masenv.simulator.config.AGENT_KINDS`
``time``               t / horizon
=====================  ===========================================================

:meth:`ObsLayout.entries` names these blocks (:class:`Entry`), so that consumers
(the learned policies' input builder :class:`agents.policy_input.PolicyInput`, a
future observation extension) select them by name rather than by offset.

The global state of :meth:`masenv.clients.pettingzoo_env.ConsensusEnv.state` (the same
vector in every
view: ``info["state"]`` of the Gymnasium view, ``state`` of the TorchRL views) has
the layout :class:`StateLayout`:

==========  ============  ====================================================
slice       shape         content
==========  ============  ====================================================
``X``       N * n_max     true plant states x_{j,1..n_max}, agent-major, zeros
                          beyond each agent's order n_j
``W``       N             actuator outputs w_j (command units)
``U``       N             commands u_j held over the last env step
``Y_REF``   1             leader output y_r(t)
``YD_REF``  1             leader velocity dy_r/dt
``TIME``    1             simulated time t (s)
==========  ============  ====================================================

It is the instantaneous plant state, not a Markov state: the delayed states, the
actuators' internal memory and the packets in flight are history the critic does
not see.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from masenv.simulator.config import AGENT_KINDS, ActuatorConfig, Scenario
from masenv.simulator.graph import max_in_degree
from masenv.simulator.types import FloatArray

__all__ = ["Entry", "ObsLayout", "StateLayout", "actuator_output_bound"]

#: Envelope of the actuator outputs in the state box: this many times the largest
#: static gain of any actuator times ``u_max`` (plus |w0|). Backlash, PI and
#: Su-type hysteresis outputs stay within their static gain times the command plus
#: a gap-sized offset, far inside it; the state is clipped to its box anyway.
W_ENVELOPE = 10.0


@dataclass(frozen=True, slots=True)
class Entry:
    """A named block of a per-agent observation vector.

    Parameters
    ----------
    name : str
        Block name (``"y"``, ``"neighbours"``, ...).
    start : int
        Index of the block's first entry.
    width : int
        Entries per block, or per neighbour slot if ``slots`` is not None.
    slots : int or None
        Number of neighbour slots of a per-neighbour block (the block then spans
        ``slots * width`` entries, slot-major, ascending in-neighbour index; padded
        slots are zeros), ``None`` for a plain block.
    privileged : bool
        The block holds information no agent measures or receives (the global
        state appended for a centralised critic): a policy input refuses it
        (:class:`agents.policy_input.PolicyInput`).
    """

    name: str
    start: int
    width: int
    slots: int | None = None
    privileged: bool = False

    @property
    def size(self) -> int:
        """Number of entries the block spans."""
        return self.width * (1 if self.slots is None else self.slots)

    @property
    def stop(self) -> int:
        """One past the block's last entry."""
        return self.start + self.size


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

    def entries(self) -> tuple[Entry, ...]:
        """The named blocks of the observation, in order (they tile it exactly)."""
        return (
            Entry("y", self.Y, 1),
            Entry("u_prev", self.U_PREV, 1),
            Entry("leader_weight", self.LEADER_WEIGHT, 1),
            Entry("y_ref", self.Y_REF, 1),
            Entry("yd_ref", self.YD_REF, 1),
            Entry(
                "neighbours", self.NEIGHBOURS, self.neighbour_stride, self.max_in_degree
            ),
            Entry("kind", self.KIND, self.n_kinds),
            Entry("time", self.TIME, 1),
        )

    def names(self) -> list[str]:
        """Human-readable name of every entry (for the README table and plots)."""
        out = ["y", "u_prev", "leader_weight", "y_ref", "yd_ref"]
        for s in range(self.max_in_degree):
            out += [f"nb{s}_weight", f"nb{s}_y"]
            out += [f"nb{s}_msg{m}" for m in range(self.message_dim)]
        out += [f"kind_{k}" for k in AGENT_KINDS[: self.n_kinds]]
        out.append("time")
        return out


def actuator_output_bound(actuators: tuple[ActuatorConfig, ...], u_max: float) -> float:
    """Bound of |w| used by the state box (:data:`W_ENVELOPE` times the envelope)."""
    gain = 1.0
    offset = 0.0
    for act in actuators:
        if act.kind == "backlash":
            gain = max(gain, act.slope)
            offset = max(offset, act.slope * max(act.gap_right, -act.gap_left) * 2.0)
        elif act.kind == "pi":
            gain = max(gain, act.pi_p0 + sum(act.pi_weights))
            offset = max(offset, abs(act.pi_center) + max(act.pi_thresholds))
        elif act.kind == "hysteresis":
            gain = max(gain, act.hyst_c, abs(act.hyst_b1))
        offset = max(offset, abs(act.w0))
    return W_ENVELOPE * (gain * u_max + offset)


@dataclass(frozen=True, slots=True)
class StateLayout:
    """Index map of the global state vector (see the module table).

    Parameters
    ----------
    n_agents : int
        N.
    n_max : int
        Largest agent order (the padded state width).
    """

    n_agents: int
    n_max: int

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> StateLayout:
        """Layout for a scenario's agents."""
        return cls(scenario.size, max(a.order for a in scenario.agents))

    @property
    def X(self) -> slice:
        """Padded true states, agent-major."""
        return slice(0, self.n_agents * self.n_max)

    @property
    def W(self) -> slice:
        """Actuator outputs."""
        start = self.n_agents * self.n_max
        return slice(start, start + self.n_agents)

    @property
    def U(self) -> slice:
        """Commands."""
        start = self.n_agents * (self.n_max + 1)
        return slice(start, start + self.n_agents)

    @property
    def Y_REF(self) -> int:
        """Leader output."""
        return self.n_agents * (self.n_max + 2)

    @property
    def YD_REF(self) -> int:
        """Leader velocity."""
        return self.Y_REF + 1

    @property
    def TIME(self) -> int:
        """Simulated time (s)."""
        return self.Y_REF + 2

    @property
    def size(self) -> int:
        """Length of the state vector."""
        return self.Y_REF + 3

    def names(self) -> list[str]:
        """Name of every entry (``x{j}_{i}`` is state i of follower j, 1-based i)."""
        out = [f"x{j}_{i + 1}" for j in range(self.n_agents) for i in range(self.n_max)]
        out += [f"w{j}" for j in range(self.n_agents)]
        out += [f"u{j}" for j in range(self.n_agents)]
        return [*out, "y_ref", "yd_ref", "time"]

    def bounds(self, scenario: Scenario) -> tuple[FloatArray, FloatArray]:
        """Finite bounds of every entry (the ``state_space`` box).

        x within ``state_bound`` (the divergence bound; an env whose state leaves it
        is frozen and its episode ends), u within ``u_max``, w within
        :func:`actuator_output_bound`, the leader within ``obs_clip`` (as in the
        observations), t within [0, horizon].
        """
        sim = scenario.sim
        hi = np.empty(self.size)
        hi[self.X] = sim.state_bound
        hi[self.W] = actuator_output_bound(
            tuple(a.actuator for a in scenario.agents), sim.u_max
        )
        hi[self.U] = sim.u_max
        hi[self.Y_REF] = hi[self.YD_REF] = sim.obs_clip
        hi[self.TIME] = sim.horizon
        lo = -hi
        lo[self.TIME] = 0.0
        return lo, hi

    def build(
        self,
        x: FloatArray,
        w: FloatArray,
        u: FloatArray,
        y_ref: FloatArray,
        yd_ref: FloatArray,
        t: FloatArray,
        bounds: tuple[FloatArray, FloatArray],
    ) -> np.ndarray:
        """State vectors of B envs, clipped to ``bounds``, float32.

        Parameters
        ----------
        x : ndarray, shape (B, N, n_max)
        w, u : ndarray, shape (B, N)
        y_ref, yd_ref, t : ndarray, shape (B,)
        bounds : (lo, hi)
            From :meth:`bounds`.

        Returns
        -------
        ndarray, shape (B, size), float32
        """
        b = x.shape[0]
        out = np.empty((b, self.size))
        out[:, self.X] = x.reshape(b, -1)
        out[:, self.W] = w
        out[:, self.U] = u
        out[:, self.Y_REF] = y_ref
        out[:, self.YD_REF] = yd_ref
        out[:, self.TIME] = t
        np.clip(out, bounds[0], bounds[1], out=out)
        return out.astype(np.float32)
