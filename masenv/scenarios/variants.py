"""Named variants of the paper scenario and random large-scale scenarios."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from masenv.scenarios.paper import default, identified, paper_agents, paper_graph
from masenv.simulator.config import (
    AGENT_KINDS,
    ActuatorConfig,
    AgentConfig,
    CommConfig,
    GraphConfig,
    Scenario,
    Sinusoid,
    Term,
)
from masenv.simulator.random_graphs import random_graph

__all__ = [
    "MISMATCH_DRIFT",
    "MISMATCH_DRIFT_FREQ",
    "MISMATCH_GAP_FACTOR",
    "MISMATCH_SLOPE_FACTOR",
    "PI_IDENTIFIED_THRESHOLD_FACTOR",
    "PI_IDENTIFIED_WEIGHT_FACTORS",
    "backlash_mismatch",
    "comm_delay",
    "homogeneous",
    "large",
    "no_backlash",
    "no_delay",
    "nominal",
    "pi_actuator",
    "random_scenario",
]

#: Identification error of the PI weights (alternating +-15 %, docs/model.md §8.9.3).
PI_IDENTIFIED_WEIGHT_FACTORS = (1.15, 0.85, 1.15, 0.85, 1.15)
#: Identified PI thresholds are 10 % low (docs/model.md §8.9.3).
PI_IDENTIFIED_THRESHOLD_FACTOR = 0.9


def _map_agents(scn: Scenario, name: str, **changes: object) -> Scenario:
    agents = tuple(dataclasses.replace(a, **changes) for a in scn.agents)  # type: ignore[arg-type]
    return scn.replace(
        name=name, agents=agents, nominal=tuple(identified(a) for a in agents)
    )


def no_delay() -> Scenario:
    """Default scenario with every state delay set to zero."""
    scn = default()
    agents = tuple(dataclasses.replace(a, delays=(0.0,) * a.order) for a in scn.agents)
    return scn.replace(name="no-delay", agents=agents)


def no_backlash() -> Scenario:
    """Default scenario with ideal actuators (w = u); the designer knows it."""
    return _map_agents(default(), "no-backlash", actuator=ActuatorConfig(kind="none"))


def nominal() -> Scenario:
    """Neither delays nor backlash: the nominal strict-feedback plants."""
    scn = no_backlash()
    agents = tuple(dataclasses.replace(a, delays=(0.0,) * a.order) for a in scn.agents)
    return scn.replace(name="nominal", agents=agents)


def pi_actuator() -> Scenario:
    """Prandtl-Ishlinskii "rounded gear backlash" actuators (docs/model.md §3.2)."""
    true_pi = ActuatorConfig(kind="pi")
    ident = dataclasses.replace(
        true_pi,
        pi_weights=tuple(
            p * f
            for p, f in zip(
                true_pi.pi_weights, PI_IDENTIFIED_WEIGHT_FACTORS, strict=True
            )
        ),
        pi_thresholds=tuple(
            r * PI_IDENTIFIED_THRESHOLD_FACTOR for r in true_pi.pi_thresholds
        ),
    )
    scn = default()
    agents = tuple(dataclasses.replace(a, actuator=true_pi) for a in scn.agents)
    nominal_agents = tuple(
        dataclasses.replace(identified(a, error=0.0), actuator=ident) for a in agents
    )
    return scn.replace(name="pi-actuator", agents=agents, nominal=nominal_agents)


#: True backlash gaps relative to the paper scenario's (the identified ones stay).
MISMATCH_GAP_FACTOR = 1.6
#: True actuator slope relative to the paper scenario's.
MISMATCH_SLOPE_FACTOR = 0.9
#: Relative amplitude of the slow sinusoidal drift of the true gaps.
MISMATCH_DRIFT = 0.2
#: Angular frequency of that drift (rad/s): one cycle per 40 s episode.
MISMATCH_DRIFT_FREQ = 2 * np.pi / 40.0


def backlash_mismatch() -> Scenario:
    """Worn gears: true gaps 60 % wider than identified, drifting, slope 10 % low.

    The designer's knowledge (``nominal``) is that of the ``default`` scenario, so
    the paper's approximate inverse is built from gaps that are now far too small
    (0.85 / 1.6 = 53 % of the mean true gap) and from a wrong slope: the case the
    paper leaves to future work (online compensation).
    """
    scn = default()
    agents = tuple(
        dataclasses.replace(
            a,
            actuator=dataclasses.replace(
                a.actuator.scaled(MISMATCH_GAP_FACTOR, MISMATCH_SLOPE_FACTOR),
                gap_drift=MISMATCH_DRIFT,
                gap_drift_freq=MISMATCH_DRIFT_FREQ,
            ),
        )
        for a in scn.agents
    )
    return scn.replace(name="backlash-mismatch", agents=agents)


def comm_delay() -> Scenario:
    """Piecewise-constant random link delays U[20, 150] ms (docs/model.md §5.2)."""
    return default().replace(name="comm-delay", comm=CommConfig(model="uniform"))


def homogeneous() -> Scenario:
    """Five identical second-order agents (UGV-A) on the paper graph."""
    ugv = paper_agents()[0]
    x0s = (0.3, -0.3, 0.5, -0.5, 0.1)  # the paper scenario's initial outputs
    agents = tuple(
        dataclasses.replace(ugv, name=f"UGV-{j}", x0=(x0, 0.0))
        for j, x0 in enumerate(x0s)
    )
    return Scenario(
        name="homogeneous",
        agents=agents,
        nominal=tuple(identified(a) for a in agents),
        graph=paper_graph(),
    )


# ------------------------------------------------------------------ random scenarios
#: Parameter ranges for random agents (uniform draws, docs/model.md §10.1 magnitudes).
LARGE_RANGES = {
    "delay": (0.05, 0.4),  # s
    "gap": (0.05, 0.4),  # backlash half-width
    "asym": (0.8, 1.2),  # left/right gap ratio
    "coef_scale": (0.8, 1.2),  # multiplier on the template drift coefficients
    "gain_scale": (0.8, 1.2),  # multiplier on the template gain
    "x0": (-0.5, 0.5),  # m
    "dist_amp": (0.0, 0.2),
    "dist_freq": (0.2, 2.0),  # rad/s
}
#: Probability of an extra edge k -> j beyond the spanning tree, and in-degree cap.
LARGE_EDGE_PROB = 0.1
LARGE_MAX_IN_DEGREE = 3
#: Fraction of followers that receive the leader.
LARGE_PIN_FRACTION = 0.1


def _scale_term(t: Term, s: float) -> Term:
    return dataclasses.replace(t, coef=t.coef * s)


def _random_agent(
    rng: np.random.Generator, j: int, templates: tuple[AgentConfig, ...]
) -> AgentConfig:
    tpl = templates[int(rng.integers(len(templates)))]
    r = LARGE_RANGES
    coef = float(rng.uniform(*r["coef_scale"]))
    gap = float(rng.uniform(*r["gap"]))
    asym = float(rng.uniform(*r["asym"]))
    return dataclasses.replace(
        tpl,
        name=f"{tpl.name}-{j}",
        gain=tpl.gain * float(rng.uniform(*r["gain_scale"])),
        drift=tuple(tuple(_scale_term(t, coef) for t in eq) for eq in tpl.drift),
        delays=tuple(float(rng.uniform(*r["delay"])) for _ in range(tpl.order)),
        x0=(float(rng.uniform(*r["x0"])),) + (0.0,) * (tpl.order - 1),
        disturbances=(
            Sinusoid(
                state=2 if tpl.order >= 2 else 1,
                amplitude=float(rng.uniform(*r["dist_amp"])),
                freq=float(rng.uniform(*r["dist_freq"])),
                phase=float(rng.uniform(0, 2 * np.pi)),
            ),
        ),
        actuator=ActuatorConfig(
            kind="backlash",
            slope=tpl.actuator.slope,
            gap_right=gap,
            gap_left=-gap * asym,
        ),
    )


def _random_graph(rng: np.random.Generator, n: int) -> GraphConfig:
    adj = np.zeros((n, n))
    n_pin = max(1, round(LARGE_PIN_FRACTION * n))
    pinned = rng.choice(n, size=n_pin, replace=False)
    order = np.concatenate(
        [pinned, rng.permutation(np.setdiff1d(np.arange(n), pinned))]
    )
    for pos in range(n_pin, n):  # spanning forest rooted at the pinned followers
        j, parent = order[pos], order[int(rng.integers(pos))]
        adj[j, parent] = 1.0
    for j in range(n):
        for k in rng.permutation(n):
            if (
                k != j
                and adj[j].sum() < LARGE_MAX_IN_DEGREE
                and rng.random() < LARGE_EDGE_PROB
            ):
                adj[j, k] = 1.0
    pin = np.zeros(n)
    pin[pinned] = 1.0
    return GraphConfig(
        adjacency=tuple(map(tuple, adj.tolist())), pinning=tuple(pin.tolist())
    )


def large(n: int, seed: int) -> Scenario:
    """``n`` random followers drawn from the paper templates on a random rooted graph.

    Parameters are drawn from :data:`LARGE_RANGES` with ``np.random.default_rng(seed)``,
    so the scenario is a fixed, reproducible configuration.
    """
    rng = np.random.default_rng(seed)
    templates = paper_agents()
    agents = tuple(_random_agent(rng, j, templates) for j in range(n))
    return Scenario(
        name=f"large-{n}",
        agents=agents,
        nominal=tuple(identified(a) for a in agents),
        graph=_random_graph(rng, n),
    )


def random_scenario(
    n_agents: int,
    rng: np.random.Generator | int,
    *,
    pinned: int = 1,
    max_in_degree: int = 2,
    cycles: int = 0,
    edge_prob: float = 0.0,
    kinds: Sequence[str] = AGENT_KINDS,
    name: str | None = None,
) -> Scenario:
    """``n_agents`` followers of the paper's types on a random leader-rooted graph.

    Each follower copies a uniformly drawn paper agent (docs/model.md §10.1) of one of
    ``kinds`` and redraws its delays, backlash gaps, drift and gain scales, initial
    output and disturbance from :data:`LARGE_RANGES`; the designer's knowledge is
    :func:`~masenv.scenarios.paper.identified` as in the paper scenario. The graph
    is :func:`masenv.simulator.random_graphs.random_graph` with the given ``pinned``,
    ``max_in_degree``, ``cycles`` and ``edge_prob``. The graph is drawn first (its
    arguments are checked before any draw), then the agents, all from ``rng``, so
    one seed gives one scenario.

    Parameters
    ----------
    n_agents : int
        Number of followers K.
    rng : numpy.random.Generator or int
        Generator (or seed of ``np.random.default_rng``).
    pinned, max_in_degree, cycles, edge_prob
        See :func:`~masenv.simulator.random_graphs.random_graph` (checked before
        anything is
        drawn).
    kinds : sequence of str, optional
        Agent types to draw from (subset of ``AGENT_KINDS``).
    name : str, optional
        Scenario name (default ``random-<K>``).

    Returns
    -------
    Scenario
        The validated scenario.

    Examples
    --------
    >>> scn = random_scenario(8, 0, pinned=2, cycles=1)
    >>> scn.size, sum(p > 0 for p in scn.graph.pinning)
    (8, 2)
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    wanted = tuple(kinds) if not isinstance(kinds, str) else (kinds,)
    bad = [k for k in wanted if k not in AGENT_KINDS]
    if bad or not wanted:
        raise ValueError(
            f"random_scenario.kinds: expected a non-empty subset of {AGENT_KINDS}, "
            f"got {wanted!r}"
        )
    templates = tuple(a for a in paper_agents() if a.kind in wanted)
    graph = random_graph(  # first: it checks its arguments before any draw
        n_agents,
        gen,
        pinned=pinned,
        max_in_degree=max_in_degree,
        cycles=cycles,
        edge_prob=edge_prob,
    )
    agents = tuple(_random_agent(gen, j, templates) for j in range(n_agents))
    return Scenario(
        name=f"random-{n_agents}" if name is None else name,
        agents=agents,
        nominal=tuple(identified(a) for a in agents),
        graph=graph,
    )
