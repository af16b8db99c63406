"""The paper-style heterogeneous scenario (docs/model.md §10.1) and its named variants.

Numbers are literature-style reconstructions, not identified Quanser parameters
(docs/model.md §10): each agent below is one row of the table of §10.1.
"""

from __future__ import annotations

import math

from masenv.simulator.config import (
    ActuatorConfig,
    AgentConfig,
    CommConfig,
    GraphConfig,
    NominalAgent,
    Scenario,
    Sinusoid,
    Term,
)

__all__ = [
    "IDENTIFICATION_ERROR",
    "NOMINAL_GAIN_FACTOR",
    "default",
    "identified",
    "paper_agents",
    "paper_graph",
]

#: Relative under-estimate of identified backlash slope and gaps (docs/model.md §8.9.2).
IDENTIFICATION_ERROR = 0.15
#: Designer's over-estimate of the channel gain b m, q0 = 1/(1.2 b m) (docs/model.md
#: §8.10).
NOMINAL_GAIN_FACTOR = 1.2


def _lin(c: float, s: int, delayed: bool = False) -> Term:
    return Term(coef=c, kind="linear", state=s, delayed=delayed)


def _fn(kind: str, c: float, s: int, delayed: bool = False) -> Term:
    return Term(coef=c, kind=kind, state=s, delayed=delayed)


def _const(c: float) -> Term:
    return Term(coef=c, kind="const")


def _backlash(m: float, b_r: float, b_l: float) -> ActuatorConfig:
    return ActuatorConfig(kind="backlash", slope=m, gap_right=b_r, gap_left=b_l)


def paper_agents() -> tuple[AgentConfig, ...]:
    """The five followers of docs/model.md §10.1 (rows 1-5)."""
    quad_a_lag = 0.15  # T_theta of QUAD-A (s), row 4
    quad_b_lag = 0.2  # T_theta of QUAD-B (s), row 5
    return (
        AgentConfig(  # row 1: UGV-A (QCar-like)
            name="UGV-A",
            kind="ugv",
            order=2,
            gain=1.2,
            drift=(
                (_fn("sin", 0.2, 1, True),),
                (_lin(-0.8, 2), _fn("xabsx", -0.3, 2), _lin(0.4, 2, True)),
            ),
            delays=(0.3, 0.2),
            disturbances=(Sinusoid(state=2, amplitude=0.1, freq=1.0),),
            actuator=_backlash(1.0, 0.30, -0.30),
            x0=(0.3, 0.0),
        ),
        AgentConfig(  # row 2: UGV-B (loaded)
            name="UGV-B",
            kind="ugv",
            order=2,
            gain=0.9,
            drift=(
                (_fn("cos", 0.15, 1, True), _const(-0.15)),
                (
                    _lin(-1.0, 2),
                    _fn("xabsx", -0.2, 2),
                    _fn("sin", 0.3, 2, True),
                    Term(
                        coef=0.2,
                        kind="linear",
                        state=1,
                        delayed=True,
                        kind2="cos",
                        state2=1,
                    ),
                ),
            ),
            delays=(0.4, 0.25),
            disturbances=(
                Sinusoid(state=2, amplitude=0.15, freq=0.8, phase=math.pi / 2),
            ),
            actuator=_backlash(0.9, 0.40, -0.35),
            x0=(-0.3, 0.0),
        ),
        AgentConfig(  # row 3: WMR (QBot-like)
            name="WMR",
            kind="wmr",
            order=3,
            gain=4.0,
            drift=(
                (_fn("sin", 0.1, 1, True),),
                (_lin(-0.5, 2), _fn("sin", -0.2, 2, True)),
                (_lin(-4.0, 3), _lin(0.3, 2, True)),
            ),
            delays=(0.2, 0.3, 0.15),
            disturbances=(
                Sinusoid(state=2, amplitude=0.05, freq=2.0),
                Sinusoid(state=3, amplitude=0.1, freq=0.5),
            ),
            actuator=_backlash(1.0, 0.45, -0.50),
            x0=(0.5, 0.0, 0.0),
        ),
        AgentConfig(  # row 4: QUAD-A, x-channel under a first-order attitude loop
            name="QUAD-A",
            kind="quad",
            order=3,
            gain=1.0 / quad_a_lag,
            drift=(
                (_fn("sin", 0.05, 1, True),),
                (_lin(-0.3, 2), _lin(0.1, 2, True)),
                (_lin(-1.0 / quad_a_lag, 3), _fn("sin", 0.2, 3, True)),
            ),
            delays=(0.1, 0.2, 0.1),
            disturbances=(Sinusoid(state=2, amplitude=0.2, freq=0.3),),
            actuator=_backlash(1.0, 0.10, -0.10),
            x0=(-0.5, 0.0, 0.0),
        ),
        AgentConfig(  # row 5: QUAD-B
            name="QUAD-B",
            kind="quad",
            order=3,
            gain=1.0 / quad_b_lag,
            drift=(
                (_fn("cos", 0.05, 1, True), _const(-0.05)),
                (_lin(-0.4, 2), _fn("tanh", 0.2, 2, True)),
                (_lin(-1.0 / quad_b_lag, 3), _lin(0.1, 3, True)),
            ),
            delays=(0.15, 0.25, 0.1),
            disturbances=(
                Sinusoid(state=2, amplitude=0.15, freq=0.4, phase=1.0 + math.pi / 2),
            ),
            actuator=_backlash(1.0, 0.12, -0.08),
            x0=(0.1, 0.0, 0.0),
        ),
    )


def paper_graph() -> GraphConfig:
    """The 5-node directed graph with its 3<->4 cycle (docs/model.md §4)."""
    return GraphConfig(
        adjacency=(
            (0, 0, 0, 0, 0),
            (1, 0, 0, 0, 0),
            (0, 1, 0, 1, 0),
            (0, 0, 1, 0, 0),
            (1, 0, 0, 1, 0),
        ),
        pinning=(1, 0, 0, 1, 0),
    )


def identified(
    agent: AgentConfig,
    error: float = IDENTIFICATION_ERROR,
    gain_factor: float = NOMINAL_GAIN_FACTOR,
    actuator: ActuatorConfig | None = None,
) -> NominalAgent:
    """Designer's knowledge of ``agent``: channel gain and identified actuator.

    The identified backlash slope and gaps are under-estimated by ``error``
    (docs/model.md §8.9.2); the channel gain b m is over-estimated by
    ``gain_factor`` (docs/model.md §8.10). ``actuator`` overrides the identified model.
    """
    act = agent.actuator if actuator is None else actuator
    slope = act.slope if act.kind in ("none", "backlash") else 1.0
    ident = act.scaled(gap_factor=1.0 - error, slope_factor=1.0 - error)
    return NominalAgent(
        kind=agent.kind,
        order=agent.order,
        gain=gain_factor * agent.gain * slope,
        actuator=ident,
    )


def default() -> Scenario:
    """docs/model.md §10.1: 2 UGVs, a WMR and 2 quadrotor channels, y_r = sin(0.5 t)."""
    agents = paper_agents()
    return Scenario(
        name="default",
        agents=agents,
        nominal=tuple(identified(a) for a in agents),
        graph=paper_graph(),
        comm=CommConfig(),
    )
