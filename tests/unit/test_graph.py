"""Graph algebra: paper graph values, Laplacian and pinning properties, validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from masenv import scenarios
from masenv.scenarios.paper import paper_graph
from masenv.simulator import graph, random_graphs
from masenv.simulator.config import GraphConfig

MAX_N = 7
WEIGHTS = st.floats(min_value=0.1, max_value=5.0, allow_nan=False)
EIG_TOL = 1e-12
ZERO_EIG_TOL = 1e-9


@st.composite
def digraphs(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """Random weighted digraph (zero diagonal) with random, possibly empty, pinning."""
    n = draw(st.integers(1, MAX_N))
    mask = draw(st.lists(st.booleans(), min_size=n * n, max_size=n * n))
    w = draw(st.lists(WEIGHTS, min_size=n * n, max_size=n * n))
    A = np.where(np.array(mask).reshape(n, n), np.array(w).reshape(n, n), 0.0)
    np.fill_diagonal(A, 0.0)
    pin = draw(st.lists(st.one_of(st.just(0.0), WEIGHTS), min_size=n, max_size=n))
    return A, np.array(pin)


def _rooted(draw: st.DrawFn, n: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Leader-rooted graph on ``n >= 1`` nodes; also returns the visiting order."""
    order = draw(st.permutations(range(n)))
    n_pin = draw(st.integers(1, n))
    A = np.zeros((n, n))
    B = np.zeros(n)
    for j in order[:n_pin]:
        B[j] = draw(WEIGHTS)
    for pos in range(n_pin, n):  # spanning forest hanging off the pinned nodes
        A[order[pos], order[draw(st.integers(0, pos - 1))]] = draw(WEIGHTS)
    extra = draw(
        st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1), WEIGHTS))
    )
    for j, k, a in extra:
        if j != k:
            A[j, k] = a
    return A, B, list(order)


@st.composite
def rooted_graphs(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    A, B, _ = _rooted(draw, draw(st.integers(1, MAX_N)))
    return A, B


@st.composite
def graphs_with_unreachable(
    draw: st.DrawFn,
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Rooted part R plus a non-empty set U that only hears from U (no pinning)."""
    n = draw(st.integers(1, MAX_N))
    n_reached = draw(st.integers(0, n - 1))
    labels = draw(st.permutations(range(n)))
    reached, lost = list(labels[:n_reached]), sorted(labels[n_reached:])
    A = np.zeros((n, n))
    B = np.zeros(n)
    if n_reached:
        A_r, B_r, _ = _rooted(draw, n_reached)
        A[np.ix_(reached, reached)] = A_r
        B[reached] = B_r
    for j in range(n):  # edges into U only from U; edges into R from anywhere
        for k in range(n):
            if j != k and (j in reached or k in lost) and draw(st.booleans()):
                A[j, k] = draw(WEIGHTS)
    return A, B, lost


# ----------------------------------------------------------------- paper graph
def test_paper_graph_values() -> None:
    g = paper_graph()
    A, B = graph.adjacency_matrix(g), graph.pinning_vector(g)
    assert A.shape == (5, 5)
    assert B.tolist() == [1.0, 0.0, 0.0, 1.0, 0.0]
    np.testing.assert_array_equal(graph.h_gain(A, B), [1, 1, 2, 2, 2])
    eigs = graph.pinned_laplacian_eigs(A, B)
    np.testing.assert_allclose(eigs.real, [1, 1, 1, 2, 3], atol=EIG_TOL)
    np.testing.assert_allclose(eigs.imag, 0.0, atol=EIG_TOL)
    assert graph.in_neighbours(A) == [[], [0], [1, 3], [2], [0, 3]]
    np.testing.assert_array_equal(graph.in_degree(A), [0, 1, 2, 1, 2])
    assert graph.max_in_degree(A) == 2
    assert graph.unreachable(A, B) == []
    assert graph.leader_rooted(A, B)


def test_paper_graph_laplacian() -> None:
    A = graph.adjacency_matrix(paper_graph())
    L = graph.laplacian(A)
    np.testing.assert_array_equal(np.diag(L), [0, 1, 2, 1, 2])
    np.testing.assert_array_equal(L - np.diag(np.diag(L)), -A)


def test_neighbour_table_paper_graph() -> None:
    A = graph.adjacency_matrix(paper_graph())
    idx, weight = graph.neighbour_table(A, 3)
    assert idx.dtype == np.int64
    assert weight.dtype == np.float64
    assert idx.tolist() == [
        [-1, -1, -1],
        [0, -1, -1],
        [1, 3, -1],
        [2, -1, -1],
        [0, 3, -1],
    ]
    np.testing.assert_array_equal(weight, (idx >= 0).astype(float))
    idx_default, _ = graph.neighbour_table(A)
    assert idx_default.shape == (5, 2)


def test_neighbour_table_too_few_slots() -> None:
    A = graph.adjacency_matrix(paper_graph())
    with pytest.raises(ValueError, match="follower 2"):
        graph.neighbour_table(A, 1)


def test_bad_shapes_rejected() -> None:
    with pytest.raises(ValueError, match="square"):
        graph.laplacian(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="pinning"):
        graph.h_gain(np.zeros((2, 2)), np.zeros(3))


# ------------------------------------------------------------------ properties
@given(digraphs())
def test_laplacian_rows_sum_to_zero(g: tuple[np.ndarray, np.ndarray]) -> None:
    A, _ = g
    L = graph.laplacian(A)
    np.testing.assert_allclose(L.sum(axis=1), 0.0, atol=1e-12)
    assert np.all(np.diag(L) >= 0)


@given(digraphs())
def test_neighbour_table_matches_adjacency(g: tuple[np.ndarray, np.ndarray]) -> None:
    A, _ = g
    idx, weight = graph.neighbour_table(A)
    rebuilt = np.zeros_like(A)
    for j in range(A.shape[0]):
        used = idx[j] >= 0
        rebuilt[j, idx[j, used]] = weight[j, used]
        assert np.all(weight[j, ~used] == 0.0)
        assert list(idx[j, used]) == sorted(idx[j, used])
    np.testing.assert_array_equal(rebuilt, A)


@given(rooted_graphs())
def test_rooted_graph_eigs_positive(g: tuple[np.ndarray, np.ndarray]) -> None:
    A, B = g
    assert graph.unreachable(A, B) == []
    assert graph.leader_rooted(A, B)
    assert np.all(graph.pinned_laplacian_eigs(A, B).real > 0)


@given(graphs_with_unreachable())
def test_unreachable_named_and_singular(
    g: tuple[np.ndarray, np.ndarray, list[int]],
) -> None:
    A, B, lost = g
    assert graph.unreachable(A, B) == lost
    assert not graph.leader_rooted(A, B)
    eigs = graph.pinned_laplacian_eigs(A, B)
    assert eigs.real.min() <= ZERO_EIG_TOL
    assert eigs.real.min() >= -ZERO_EIG_TOL


@settings(max_examples=200)
@given(digraphs())
def test_unreachable_agrees_with_transitive_closure(
    g: tuple[np.ndarray, np.ndarray],
) -> None:
    # independent reference: j is reached iff some pinned k has a path k -> ... -> j,
    # i.e. (I + A)^(N-1) has a positive entry (j, k) for a pinned k
    A, B = g
    n = len(B)
    reach = np.linalg.matrix_power(np.eye(n) + (A > 0), max(n - 1, 1)) > 0
    expected = [j for j in range(n) if not (reach[j] & (B > 0)).any()]
    assert graph.unreachable(A, B) == expected


# ---------------------------------------------------------------- validation
def test_scenario_rejects_unreachable_follower() -> None:
    base = scenarios.get("default")
    adj = [list(row) for row in base.graph.adjacency]
    adj[4] = [0.0] * base.size  # follower_4 hears nobody and is not pinned
    bad = GraphConfig(adjacency=tuple(map(tuple, adj)), pinning=base.graph.pinning)
    assert graph.unreachable(graph.adjacency_matrix(bad), bad.pinning) == [4]
    with pytest.raises(ValueError, match="follower_4") as info:
        dataclasses.replace(base, graph=bad)
    assert base.agents[4].name in str(info.value)
    for j in range(4):
        assert f"follower_{j}" not in str(info.value)


@pytest.mark.parametrize(
    ("adjacency", "pinning", "field"),
    [
        (((1.0, 0.0), (0.0, 0.0)), (1.0, 0.0), "adjacency"),  # nonzero diagonal
        (((0.0, 0.0), (-1.0, 0.0)), (1.0, 0.0), "adjacency"),  # negative weight
        (((0.0, 0.0), (1.0,)), (1.0, 0.0), "adjacency"),  # wrong row length
        (((0.0, 0.0), (1.0, 0.0)), (1.0,), "pinning"),  # wrong pinning length
        (((0.0, 0.0), (1.0, 0.0)), (1.0, -1.0), "pinning"),  # negative pinning
    ],
)
def test_graph_config_validation(
    adjacency: tuple[tuple[float, ...], ...], pinning: tuple[float, ...], field: str
) -> None:
    with pytest.raises(ValueError, match=f"GraphConfig.{field}"):
        GraphConfig(adjacency=adjacency, pinning=pinning)


# ------------------------------------------------------------- random graphs
@st.composite
def graph_args(draw: st.DrawFn) -> dict:
    """Feasible arguments of :func:`random_graph` (cycles fit the bound)."""
    n = draw(st.integers(1, 12))
    pinned = draw(st.integers(1, n))
    lo = 1 if pinned < n else 0
    deg = draw(st.integers(lo, max(lo, n - 1)))
    # min(max_in_degree, n - pinned) cycles always fit (random_graph's docstring)
    cycles = draw(st.integers(0, min(deg, n - pinned, 3)))
    return {
        "n_followers": n,
        "pinned": pinned,
        "max_in_degree": deg,
        "cycles": cycles,
        "edge_prob": draw(st.sampled_from([0.0, 0.3, 1.0])),
        "seed": draw(st.integers(0, 2**32 - 1)),
    }


def _build(args: dict) -> GraphConfig:
    kw = dict(args)
    rng = np.random.default_rng(kw.pop("seed"))
    return random_graphs.random_graph(kw.pop("n_followers"), rng, **kw)


@settings(max_examples=150, derandomize=True)
@given(graph_args())
def test_random_graph_properties(args: dict) -> None:
    g = _build(args)
    A, B = graph.adjacency_matrix(g), graph.pinning_vector(g)
    n = args["n_followers"]
    assert A.shape == (n, n)
    # every follower reachable: checked against the transitive closure, not the code
    reach = np.linalg.matrix_power(np.eye(n) + (A > 0), max(n - 1, 1)) > 0
    assert all((reach[j] & (B > 0)).any() for j in range(n))
    assert int((A > 0).sum(axis=1).max()) <= args["max_in_degree"]
    assert int((B > 0).sum()) == args["pinned"]
    # a directed cycle exists iff some node reaches itself in 1..n steps
    walks = sum(np.linalg.matrix_power((A > 0).astype(int), k) for k in range(1, n + 1))
    cyclic = bool(np.any(np.diag(walks) > 0))
    assert cyclic == (args["cycles"] > 0)
    assert graph.has_cycle(A) == cyclic
    # the forest has n - pinned edges, each cycle one more
    n_edges = int((A > 0).sum())
    if args["edge_prob"] == 0.0:
        assert n_edges == n - args["pinned"] + args["cycles"]
    assert _build(args) == g  # same seed, same graph


def test_random_graph_differs_across_seeds_and_builds_a_scenario() -> None:
    graphs = {
        random_graphs.random_graph(10, np.random.default_rng(s), pinned=2, cycles=1)
        for s in range(8)
    }
    assert len(graphs) == 8
    scn = scenarios.random_scenario(10, 3, pinned=2, max_in_degree=3, cycles=2)
    assert scn.size == 10
    assert {a.kind for a in scn.agents} <= {"ugv", "wmr", "quad"}
    assert graph.has_cycle(scn.graph.adjacency)
    assert scn == scenarios.random_scenario(10, 3, pinned=2, max_in_degree=3, cycles=2)
    quads = scenarios.random_scenario(4, 0, kinds=("quad",))
    assert {a.kind for a in quads.agents} == {"quad"}


@pytest.mark.parametrize(
    ("kwargs", "exc", "pattern"),
    [
        ({"n_followers": 0}, ValueError, r"random_graph\.n_followers: must be in"),
        ({"n_followers": 2000}, ValueError, r"random_graph\.n_followers"),
        ({"pinned": 0}, ValueError, r"random_graph\.pinned: must be in \[1, 5\]"),
        ({"pinned": 6}, ValueError, r"random_graph\.pinned"),
        ({"max_in_degree": 0}, ValueError, r"random_graph\.max_in_degree: must be in"),
        ({"max_in_degree": 5}, ValueError, r"random_graph\.max_in_degree"),
        ({"cycles": -1}, ValueError, r"random_graph\.cycles"),
        ({"cycles": 1, "pinned": 5, "max_in_degree": 1}, ValueError, r"not pinned"),
        ({"cycles": 9, "max_in_degree": 1}, ValueError, r"do not fit max_in_degree"),
        ({"edge_prob": 1.5}, ValueError, r"random_graph\.edge_prob"),
        ({"weight": 0.0}, ValueError, r"random_graph\.weight"),
        ({"pinned": True}, TypeError, r"random_graph\.pinned: expected an int"),
        ({"rng": 0}, TypeError, r"random_graph\.rng: expected a numpy"),
    ],
)
def test_random_graph_checks_bounds_before_building(
    kwargs: dict, exc: type, pattern: str
) -> None:
    kw = {"n_followers": 5, "rng": np.random.default_rng(0), **kwargs}
    rng = kw.pop("rng")
    state = rng.bit_generator.state if isinstance(rng, np.random.Generator) else None
    with pytest.raises(exc, match=pattern):
        random_graphs.random_graph(kw.pop("n_followers"), rng, **kw)
    if state is not None:
        assert rng.bit_generator.state == state  # nothing drawn


def test_random_scenario_rejects_unknown_kinds() -> None:
    with pytest.raises(ValueError, match=r"random_scenario\.kinds"):
        scenarios.random_scenario(3, 0, kinds=("boat",))


def test_has_cycle_on_the_paper_graph() -> None:
    assert graph.has_cycle(paper_graph().adjacency)  # the 3 <-> 4 cycle
    A = graph.adjacency_matrix(paper_graph())
    A[2, 3] = 0.0  # cut it
    assert not graph.has_cycle(A)


def test_random_graph_gives_up_on_cycles_that_never_fit() -> None:
    # 3 followers, 2 pinned, in-degree <= 1: the one tree edge leaves room for exactly
    # one cycle (into its pinned parent) in every forest
    rng = np.random.default_rng(0)
    g = random_graphs.random_graph(3, rng, pinned=2, max_in_degree=1, cycles=1)
    assert graph.has_cycle(g.adjacency)
    with pytest.raises(ValueError, match=r"random_graph\.cycles: 2 .* did not fit"):
        random_graphs.random_graph(3, rng, pinned=2, max_in_degree=1, cycles=2)
