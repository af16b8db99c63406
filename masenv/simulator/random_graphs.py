"""Random leader-rooted directed graphs for large-scale scenarios.

:func:`random_graph` draws a graph configuration with a chosen number of followers,
pinned followers, in-degree bound and directed cycles among the followers; the
graph algebra it checks against is :mod:`masenv.simulator.graph`.
"""

from __future__ import annotations

import numpy as np

from masenv.simulator.config import MAX_AGENTS, MAX_WEIGHT, GraphConfig
from masenv.simulator.graph import in_degree, unreachable
from masenv.simulator.types import FloatArray, IntArray
from masenv.simulator.validation import check_int, check_real

__all__ = ["GRAPH_ATTEMPTS", "random_graph"]

#: Random forests :func:`random_graph` draws before it gives up placing the cycles.
GRAPH_ATTEMPTS = 32


def random_graph(
    n_followers: int,
    rng: np.random.Generator,
    *,
    pinned: int = 1,
    max_in_degree: int = 2,
    cycles: int = 0,
    edge_prob: float = 0.0,
    weight: float = 1.0,
    pin_weight: float = 1.0,
) -> GraphConfig:
    r"""A random leader-rooted directed graph.

    Construction (all draws from ``rng``, so a seed fixes the graph):

    1. a random order of the followers; the first ``pinned`` receive the leader
       (weight ``pin_weight``);
    2. every other follower receives from one uniformly chosen earlier follower (a
       spanning forest hanging off the pinned followers: every follower is reachable
       from the leader);
    3. every further forward edge k -> j (k earlier than j) is added with
       probability ``edge_prob`` while j has fewer than ``max_in_degree``
       in-neighbours, so steps 1-3 give an acyclic graph;
    4. ``cycles`` backward edges k -> j, each from a follower k that j reaches
       along forward edges, so each closes at least one directed cycle (the paper's
       graph has one, 3 <-> 4). ``min(max_in_degree, N - pinned)`` cycles always
       fit; if more do not fit the drawn forest, steps 1-4 are redrawn (at most
       :data:`GRAPH_ATTEMPTS` times, so a seed still fixes the graph).

    Parameters
    ----------
    n_followers : int
        Number of followers N, 1..MAX_AGENTS.
    rng : numpy.random.Generator
        Source of every random choice.
    pinned : int, optional
        Number of followers that receive the leader, 1..N.
    max_in_degree : int, optional
        Bound on every follower's in-degree (neighbour slots of an observation),
        0..N-1; at least 1 if some follower is not pinned.
    cycles : int, optional
        Number of cycle-closing edges (0: the graph is acyclic).
    edge_prob : float, optional
        Probability of each extra forward edge, in [0, 1].
    weight, pin_weight : float, optional
        Edge and pinning weights, in (0, MAX_WEIGHT].

    Returns
    -------
    GraphConfig
        A validated, leader-rooted graph with ``max_in_degree(A) <= max_in_degree``,
        exactly ``pinned`` pinned followers and ``has_cycle(A) == (cycles > 0)``.

    Raises
    ------
    TypeError
        If ``rng`` is not a :class:`numpy.random.Generator` or a count is not an int.
    ValueError
        If a bound is out of range or the cycles do not fit the in-degree bound
        (checked before building where it can be; the message names the argument).

    Examples
    --------
    >>> g = random_graph(6, np.random.default_rng(0), pinned=2, cycles=1)
    >>> leader_rooted(g.adjacency, g.pinning), has_cycle(g.adjacency)
    (True, True)
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"random_graph.rng: expected a numpy.random.Generator, got "
            f"{type(rng).__name__}"
        )
    n = check_int(n_followers, "random_graph.n_followers", 1, MAX_AGENTS)
    n_pin = check_int(pinned, "random_graph.pinned", 1, n)
    lo_deg = 1 if n_pin < n else 0
    deg_max = check_int(max_in_degree, "random_graph.max_in_degree", lo_deg, n - 1)
    n_cyc = check_int(cycles, "random_graph.cycles", 0, None)
    prob = check_real(edge_prob, "random_graph.edge_prob", 0.0, 1.0)
    w = check_real(weight, "random_graph.weight", 0.0, MAX_WEIGHT, lo_open=True)
    w_pin = check_real(
        pin_weight, "random_graph.pin_weight", 0.0, MAX_WEIGHT, lo_open=True
    )
    if n_cyc:
        free = n * deg_max - (n - n_pin)
        if n_pin == n:
            raise ValueError(
                "random_graph.cycles: a cycle needs a follower that is not pinned "
                f"(pinned = n_followers = {n})"
            )
        if n_cyc > free:
            raise ValueError(
                f"random_graph.cycles: {n_cyc} cycle-closing edges do not fit "
                f"max_in_degree {deg_max}: {free} in-neighbour slots remain after the "
                "spanning forest"
            )
    for _attempt in range(GRAPH_ATTEMPTS):
        order = rng.permutation(n)
        adj = np.zeros((n, n))
        for pos in range(n_pin, n):  # spanning forest rooted at the pinned followers
            adj[order[pos], order[int(rng.integers(pos))]] = w
        if prob > 0.0:
            for pos in range(1, n):
                j = order[pos]
                room = deg_max - int((adj[j] > 0).sum())
                earlier = rng.permutation(order[:pos])
                hits = earlier[(rng.random(pos) < prob) & (adj[j, earlier] == 0)]
                adj[j, hits[: max(room, 0)]] = w
        if _close_cycles(adj, order, n_cyc, deg_max, w, rng):
            break
    else:
        raise ValueError(
            f"random_graph.cycles: {n_cyc} cycle-closing edges did not fit "
            f"max_in_degree {deg_max} in {GRAPH_ATTEMPTS} random forests (at least "
            f"min(max_in_degree, n_followers - pinned) = {min(deg_max, n - n_pin)} "
            "always fit)"
        )
    pin = np.zeros(n)
    pin[order[:n_pin]] = w_pin
    graph = GraphConfig(
        adjacency=tuple(map(tuple, adj.tolist())), pinning=tuple(pin.tolist())
    )
    assert not unreachable(adj, pin)  # the forest reaches every follower
    assert int(in_degree(adj).max()) <= deg_max
    return graph


def _close_cycles(
    adj: FloatArray,
    order: IntArray,
    count: int,
    deg_max: int,
    w: float,
    rng: np.random.Generator,
) -> bool:
    """Add ``count`` edges k -> j with j reaching k along forward edges (in place).

    Returns False (leaving ``adj`` partly filled) if they do not fit the bound.
    """
    if count == 0:
        return True
    n = adj.shape[0]
    # bitsets: descendants of j along the (acyclic) forward edges; in-neighbours of j
    desc = [0] * n
    for j in order[::-1].tolist():
        for c in np.flatnonzero(adj[:, j] > 0).tolist():
            desc[j] |= desc[c] | (1 << c)
    inn = [sum(1 << k for k in np.flatnonzero(adj[j] > 0).tolist()) for j in range(n)]
    deg = [int(v).bit_count() for v in inn]
    for _ in range(count):
        pool = [j for j in range(n) if deg[j] < deg_max and desc[j] & ~inn[j]]
        if not pool:
            return False
        j = pool[int(rng.integers(len(pool)))]
        free = desc[j] & ~inn[j]
        choices = [k for k in range(free.bit_length()) if free >> k & 1]
        k = choices[int(rng.integers(len(choices)))]
        adj[j, k] = w
        inn[j] |= 1 << k
        deg[j] += 1
    return True
