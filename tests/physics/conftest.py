"""Shared builders and an independent reference simulator for the physics tests.

The reference below integrates eq. (1) of Li et al. (2026) straight from the
:class:`~masenv.simulator.config.AgentConfig` term lists, in plain Python/NumPy, without
touching :mod:`masenv.simulator.compile` or :mod:`masenv.simulator.kernels`: classic RK4
at ``dt``, the
actuator updated once per plant step from the held command. It is the reference for
delay-free plants (a zero delay means the *current* state: x(t - 0) = x(t) at every
RK4 stage, style guide rule 37); delayed plants are checked against the
continuous method-of-steps reference of ``dde_reference``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from masenv import scenarios
from masenv.scenarios.paper import identified
from masenv.simulator.config import (
    ActuatorConfig,
    AgentConfig,
    CommConfig,
    GraphConfig,
    Scenario,
    SimConfig,
    Term,
)
from masenv.simulator.core import BatchedCore

# ------------------------------------------------------------------- builders
ELEMENTARY: dict[str, Callable[[float], float]] = {
    "const": lambda v: 1.0,
    "linear": lambda v: v,
    "sin": math.sin,
    "cos": math.cos,
    "tanh": math.tanh,
    "xabsx": lambda v: v * abs(v),
    "square": lambda v: v * v,
}


def lin(coef: float, state: int, delayed: bool = False) -> Term:
    return Term(coef=coef, kind="linear", state=state, delayed=delayed)


def fn(kind: str, coef: float, state: int, delayed: bool = False) -> Term:
    return Term(coef=coef, kind=kind, state=state, delayed=delayed)


def make_agent(
    drift: Sequence[Sequence[Term]],
    *,
    gain: float = 1.0,
    delays: Sequence[float] | None = None,
    x0: Sequence[float] | None = None,
    actuator: ActuatorConfig | None = None,
    name: str = "test",
    kind: str = "ugv",
    **extra: Any,
) -> AgentConfig:
    """An agent of order ``len(drift)``; defaults: no delay, ideal actuator, x0 = 0."""
    n = len(drift)
    return AgentConfig(
        name=name,
        kind=kind,
        order=n,
        gain=gain,
        drift=tuple(tuple(eq) for eq in drift),
        delays=tuple(delays) if delays is not None else (0.0,) * n,
        x0=tuple(x0) if x0 is not None else (0.0,) * n,
        actuator=actuator if actuator is not None else ActuatorConfig(kind="none"),
        **extra,
    )


def make_scenario(
    agents: Sequence[AgentConfig],
    *,
    graph: GraphConfig | None = None,
    comm: CommConfig | None = None,
    name: str = "physics-test",
    **sim: Any,
) -> Scenario:
    """Scenario around ``agents``; ``sim`` keywords go to :class:`SimConfig`.

    Without ``graph`` the followers form a chain 0 -> 1 -> ... with follower 0
    pinned (every follower is reached by the leader, the graph is not symmetric).
    """
    agents = tuple(agents)
    n = len(agents)
    if graph is None:
        adj = tuple(
            tuple(1.0 if k == j - 1 else 0.0 for k in range(n)) for j in range(n)
        )
        graph = GraphConfig(adjacency=adj, pinning=(1.0,) + (0.0,) * (n - 1))
    sim.setdefault("state_delay_max", 0.5)
    return Scenario(
        name=name,
        agents=agents,
        nominal=tuple(identified(a) for a in agents),
        graph=graph,
        comm=comm if comm is not None else CommConfig(),
        sim=SimConfig(**sim),
    )


def with_sim(scn: Scenario, **changes: Any) -> Scenario:
    return dataclasses.replace(scn, sim=dataclasses.replace(scn.sim, **changes))


def with_comm(scn: Scenario, **changes: Any) -> Scenario:
    return dataclasses.replace(scn, comm=dataclasses.replace(scn.comm, **changes))


def get(name: str, **sim: Any) -> Scenario:
    scn = scenarios.get(name)
    return with_sim(scn, **sim) if sim else scn


# --------------------------------------------------------------------- runner
@dataclasses.dataclass
class Trace:
    """Per-env-step records of a :class:`BatchedCore` run (index 0 = after reset)."""

    x: np.ndarray  # (S + 1, B, N, n)
    obs: np.ndarray  # (S + 1, B, N, obs)
    rew: np.ndarray  # (S, B, N)
    w: np.ndarray  # (S, B, N)
    u: np.ndarray  # (S, B, N)
    y_meas: np.ndarray  # (S + 1, B, N)
    link_age: np.ndarray  # (S + 1, B, E)
    link_delay: np.ndarray  # (S + 1, B, E) drawn delay of each link
    recv: np.ndarray  # (S + 1, B, E, 1 + m) packet held by each receiver
    t: np.ndarray  # (S + 1, B)
    diverged: np.ndarray  # (S, B)

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))


def run_core(
    scn: Scenario,
    actions: np.ndarray,
    seeds: Sequence[int | None] | None = (0,),
    core: BatchedCore | None = None,
) -> Trace:
    """Reset (unless ``seeds`` is None and ``core`` is given) and apply ``actions``.

    ``actions`` has shape (S, B, N, 1 + message_dim).
    """
    actions = np.asarray(actions, dtype=np.float64)
    if core is None:
        core = BatchedCore(scn, actions.shape[1])
    obs0 = core.reset(seeds=seeds)
    xs, obs, ys, ages, ts = [core.x.copy()], [obs0], [core.y_meas.copy()], [], []
    ages.append(core.link_age.copy())
    delays = [core.link_delay.copy()]
    recv = [core.recv.copy()]
    ts.append(core.t.copy())
    rews, ws, us, divs = [], [], [], []
    for a in actions:
        o, r, d = core.step(a)
        xs.append(core.x.copy())
        obs.append(o)
        rews.append(r)
        ws.append(core.w.copy())
        us.append(core.u.copy())
        ys.append(core.y_meas.copy())
        ages.append(core.link_age.copy())
        delays.append(core.link_delay.copy())
        recv.append(core.recv.copy())
        ts.append(core.t.copy())
        divs.append(d.copy())
    return Trace(
        x=np.array(xs),
        obs=np.array(obs),
        rew=np.array(rews),
        w=np.array(ws),
        u=np.array(us),
        y_meas=np.array(ys),
        link_age=np.array(ages),
        link_delay=np.array(delays),
        recv=np.array(recv),
        t=np.array(ts),
        diverged=np.array(divs),
    )


def const_actions(
    scn: Scenario, steps: int, value: float | Sequence[float], envs: int = 1
):
    """(steps, envs, N, 1 + m) actions with command fraction ``value`` per agent."""
    a = np.zeros((steps, envs, scn.size, 1 + scn.comm.message_dim))
    a[..., 0] = np.asarray(value, dtype=np.float64)
    return a


# ------------------------------------------------------------ reference model
def term_value(
    term: Term, x: np.ndarray, xd: np.ndarray, delays: Sequence[float]
) -> float:
    """c g1(x_s1(t - d1 tau_s1)) g2(x_s2(t - d2 tau_s2)); tau = 0 reads current x."""

    def factor(kind: str, state: int, delayed: bool) -> float:
        src = xd if delayed and delays[state - 1] > 0.0 else x
        return ELEMENTARY[kind](float(src[state - 1]))

    v = term.coef * factor(term.kind, term.state, term.delayed)
    if term.kind2 is not None:
        v *= factor(term.kind2, term.state2, term.delayed2)
    return v


def agent_rhs(
    agent: AgentConfig,
    x: np.ndarray,
    xd: np.ndarray,
    w: float,
    t: float,
    delays: Sequence[float] | None = None,
) -> np.ndarray:
    """Right-hand side of eq. (1) for one follower."""
    n = agent.order
    delays = agent.delays if delays is None else delays
    dx = np.zeros(n)
    for i in range(n):
        dx[i] = x[i + 1] if i < n - 1 else agent.gain * w
        dx[i] += sum(term_value(term, x, xd, delays) for term in agent.drift[i])
    for s in agent.disturbances:
        dx[s.state - 1] += s.amplitude * math.sin(s.freq * t + s.phase)
    return dx


def actuator_ref(act: ActuatorConfig, w_prev: float, u: float) -> float:
    """Classic backlash as 'clip the held output into the band' (or w = u)."""
    if act.kind == "none":
        return u
    if act.kind != "backlash":
        raise NotImplementedError(act.kind)
    assert act.gap_drift == 0.0
    lo = act.slope * (u - act.gap_right)
    hi = act.slope * (u - act.gap_left)
    return min(max(w_prev, lo), hi)


def reference_run(
    scn: Scenario, commands: np.ndarray, delays: np.ndarray | None = None
) -> np.ndarray:
    """Integrate every follower of ``scn`` with the held commands (physical units).

    ``commands`` has shape (P, N): the command over each of P plant steps.
    Returns the states after every plant step, shape (P + 1, N, n_max), padded with
    zeros. Delayed arguments x_i(t_k - tau_i) are the linear interpolation of the
    grid history (constant x0 before t = 0), frozen over the RK4 step.
    """
    dt = scn.sim.dt
    n_max = max(a.order for a in scn.agents)
    out = np.zeros((len(commands) + 1, scn.size, n_max))
    for j, agent in enumerate(scn.agents):
        n = agent.order
        tau = np.asarray(agent.delays if delays is None else delays[j][:n], dtype=float)
        hist = [np.array(agent.x0, dtype=float)]
        x = hist[0].copy()
        w = agent.actuator.w0
        for k, u_all in enumerate(commands):
            u = float(np.clip(u_all[j], -scn.sim.u_max, scn.sim.u_max))
            w = actuator_ref(agent.actuator, w, u)
            t = k * dt
            grid = np.arange(k + 1, dtype=float)
            h = np.array(hist)
            xd = np.array(
                [
                    np.interp(k - tau[i] / dt, grid, h[:, i], left=h[0, i])
                    for i in range(n)
                ]
            )

            def f(
                xs: np.ndarray, ts: float, xd=xd, w=w, tau=tau, agent=agent
            ) -> np.ndarray:
                return agent_rhs(agent, xs, xd, w, ts, tau)

            k1 = f(x, t)
            k2 = f(x + 0.5 * dt * k1, t + 0.5 * dt)
            k3 = f(x + 0.5 * dt * k2, t + 0.5 * dt)
            k4 = f(x + dt * k3, t + dt)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            hist.append(x.copy())
        out[:, j, :n] = np.array(hist)
    return out


def in_neighbours(scn: Scenario, j: int) -> list[int]:
    """In-neighbours k of follower j in ascending order (the obs slot order)."""
    return [k for k, a in enumerate(scn.graph.adjacency[j]) if a > 0]


def edge_index(core: BatchedCore, j: int, k: int) -> int:
    """Index of link k -> j in ``core.link_age`` (columns of ``edge_i``: (j, k))."""
    hits = np.flatnonzero((core.p.edge_i[:, 0] == j) & (core.p.edge_i[:, 1] == k))
    assert len(hits) == 1
    return int(hits[0])
