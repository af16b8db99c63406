r"""Communication graph algebra: adjacency, Laplacian, pinning, reachability.

Pure numpy functions over a :class:`~masenv.simulator.config.GraphConfig` or over its
arrays
(docs/model.md §4.1). Followers are indexed ``0 .. N-1`` here (the paper's ``1 .. N``
minus one).

==========  =======================  ===========================================  ======
code        paper                    meaning                                      shape
==========  =======================  ===========================================  ======
``A``       :math:`\mathcal{A}`      adjacency, ``A[j, k] = a_jk`` > 0 iff j      (N, N)
                                     receives from k (edge k -> j), zero diagonal
``B``       :math:`\mathcal{B}`      leader pinning weights, ``B[j] = B_j``        (N,)
``D``       :math:`\mathcal{D}`      in-degree matrix, diag of row sums of A      (N, N)
``L``       :math:`\mathcal{L}`      Laplacian ``D - A``                          (N, N)
``H``       :math:`\mathcal{H}_j`    ``sum_k a_jk + B_j``                         (N,)
==========  =======================  ===========================================  ======

The leader reaches every follower through a directed path (a spanning tree rooted at
the leader) iff every eigenvalue of :math:`\mathcal{L} + \mathcal{B}` has a positive
real part; :func:`unreachable` names the followers that break this.
:func:`has_cycle` tells whether the followers' graph has a directed cycle; random
leader-rooted graphs are built in :mod:`masenv.simulator.random_graphs`.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt

from masenv.simulator.types import FloatArray, IntArray

__all__ = [
    "adjacency_matrix",
    "h_gain",
    "has_cycle",
    "in_degree",
    "in_neighbours",
    "laplacian",
    "leader_rooted",
    "max_in_degree",
    "neighbour_table",
    "pinned_laplacian_eigs",
    "pinning_vector",
    "unreachable",
]

#: Index that marks an empty neighbour slot in :func:`neighbour_table`.
PAD_INDEX = -1

ComplexArray = npt.NDArray[np.complex128]


class GraphLike(Protocol):
    """What the matrix builders read of a graph (a ``GraphConfig`` is one)."""

    @property
    def size(self) -> int:
        """Number of followers N."""
        ...

    @property
    def adjacency(self) -> tuple[float, ...]:
        """Row-major adjacency weights, N * N entries."""
        ...

    @property
    def pinning(self) -> tuple[float, ...]:
        """Leader pinning weights, N entries."""
        ...


def _adjacency(A: npt.ArrayLike) -> FloatArray:
    out = np.asarray(A, dtype=np.float64)
    if out.ndim != 2 or out.shape[0] != out.shape[1]:
        raise ValueError(
            f"adjacency must be a square (N, N) array, got shape {out.shape}"
        )
    return out


def _pinning(B: npt.ArrayLike, n: int) -> FloatArray:
    out = np.asarray(B, dtype=np.float64)
    if out.shape != (n,):
        raise ValueError(f"pinning must have shape ({n},), got {out.shape}")
    return out


def adjacency_matrix(graph: GraphLike) -> FloatArray:
    """Adjacency matrix of a graph configuration.

    Parameters
    ----------
    graph : GraphConfig
        Validated graph (anything with ``size``, ``adjacency``, ``pinning``).

    Returns
    -------
    A : ndarray, shape (N, N)
        ``A[j, k] = a_jk``, the weight of edge k -> j.
    """
    return np.array(graph.adjacency, dtype=np.float64).reshape(graph.size, graph.size)


def pinning_vector(graph: GraphLike) -> FloatArray:
    """Leader pinning weights of a graph configuration.

    Parameters
    ----------
    graph : GraphConfig
        Validated graph (anything with ``size``, ``adjacency``, ``pinning``).

    Returns
    -------
    B : ndarray, shape (N,)
        ``B[j] > 0`` iff follower j receives the leader.
    """
    return np.array(graph.pinning, dtype=np.float64)


def laplacian(A: npt.ArrayLike) -> FloatArray:
    r"""Graph Laplacian of a weighted digraph.

    .. math::

        \mathcal{L} = \mathcal{D} - \mathcal{A}, \qquad
        \mathcal{D} = \operatorname{diag}\Big(\sum_k a_{jk}\Big)

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix with zero diagonal.

    Returns
    -------
    L : ndarray, shape (N, N)
        Laplacian; every row sums to zero.

    Examples
    --------
    >>> laplacian([[0.0, 0.0], [2.0, 0.0]]).tolist()
    [[0.0, 0.0], [-2.0, 2.0]]
    """
    adj = _adjacency(A)
    return np.diag(adj.sum(axis=1)) - adj


def in_degree(A: npt.ArrayLike) -> IntArray:
    """Number of in-neighbours of every follower (edges with ``a_jk > 0``).

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.

    Returns
    -------
    ndarray of int64, shape (N,)
        ``#{k : a_jk > 0}`` per follower j (unweighted; see :func:`h_gain` for the
        weighted degree).
    """
    return (_adjacency(A) > 0).sum(axis=1).astype(np.int64)


def max_in_degree(A: npt.ArrayLike) -> int:
    """Largest in-degree, i.e. the number of neighbour slots in an observation.

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.

    Returns
    -------
    int
        ``max_j #{k : a_jk > 0}`` (0 for a graph without edges).
    """
    return int(in_degree(A).max(initial=0))


def in_neighbours(A: npt.ArrayLike) -> list[list[int]]:
    """In-neighbours of every follower, in ascending order.

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.

    Returns
    -------
    list of list of int
        Entry j lists every k with ``a_jk > 0``, ascending.

    Examples
    --------
    >>> in_neighbours([[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    [[], [0], [0, 1]]
    """
    adj = _adjacency(A)
    return [np.flatnonzero(row > 0).tolist() for row in adj]


def neighbour_table(
    A: npt.ArrayLike, max_deg: int | None = None
) -> tuple[IntArray, FloatArray]:
    """Padded in-neighbour index and weight tables for the compiled kernels.

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.
    max_deg : int, optional
        Number of slots per follower; defaults to :func:`max_in_degree`.

    Returns
    -------
    idx : ndarray of int64, shape (N, max_deg)
        ``idx[j, s]`` is the s-th in-neighbour of j (ascending), ``-1`` when empty.
    weight : ndarray of float64, shape (N, max_deg)
        ``weight[j, s] = a_{j, idx[j, s]}``, 0 when empty.

    Raises
    ------
    ValueError
        If ``max_deg`` is negative or smaller than some follower's in-degree.
    """
    adj = _adjacency(A)
    n = adj.shape[0]
    deg = max_in_degree(adj) if max_deg is None else int(max_deg)
    if deg < 0:
        raise ValueError(f"max_deg must be >= 0, got {deg}")
    idx = np.full((n, deg), PAD_INDEX, dtype=np.int64)
    weight = np.zeros((n, deg), dtype=np.float64)
    for j, nbrs in enumerate(in_neighbours(adj)):
        if len(nbrs) > deg:
            raise ValueError(
                f"follower {j} has {len(nbrs)} in-neighbours > max_deg {deg}"
            )
        idx[j, : len(nbrs)] = nbrs
        weight[j, : len(nbrs)] = adj[j, nbrs]
    return idx, weight


def h_gain(A: npt.ArrayLike, B: npt.ArrayLike) -> FloatArray:
    r"""Weighted in-degree plus pinning of every follower.

    .. math::

        \mathcal{H}_j = \sum_k a_{jk} + \mathcal{B}_j

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.
    B : array_like, shape (N,)
        Pinning weights.

    Returns
    -------
    H : ndarray, shape (N,)
        The paper's :math:`\mathcal{H}_j`.
    """
    adj = _adjacency(A)
    return adj.sum(axis=1) + _pinning(B, adj.shape[0])


def unreachable(A: npt.ArrayLike, B: npt.ArrayLike) -> list[int]:
    """Followers with no directed path from the leader.

    Breadth-first search from the pinned followers along edges k -> j.

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.
    B : array_like, shape (N,)
        Pinning weights.

    Returns
    -------
    list of int
        Ascending indices of unreachable followers (empty iff leader-rooted).

    Examples
    --------
    >>> unreachable([[0, 0, 0], [1, 0, 0], [0, 0, 0]], [1, 0, 0])
    [2]
    """
    adj = _adjacency(A)
    seen = _pinning(B, adj.shape[0]) > 0
    frontier = np.flatnonzero(seen).tolist()
    while frontier:
        k = frontier.pop()
        new = (adj[:, k] > 0) & ~seen
        seen |= new
        frontier.extend(np.flatnonzero(new).tolist())
    return np.flatnonzero(~seen).tolist()


def leader_rooted(A: npt.ArrayLike, B: npt.ArrayLike) -> bool:
    """Whether the leader reaches every follower (a spanning tree rooted at it).

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.
    B : array_like, shape (N,)
        Pinning weights.

    Returns
    -------
    bool
        ``True`` iff :func:`unreachable` is empty.
    """
    return not unreachable(A, B)


def pinned_laplacian_eigs(A: npt.ArrayLike, B: npt.ArrayLike) -> ComplexArray:
    r"""Eigenvalues of the pinned Laplacian.

    .. math::

        \operatorname{eig}\big(\mathcal{L} + \operatorname{diag}(\mathcal{B})\big)

    All have positive real part iff the graph is leader-rooted.

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix.
    B : array_like, shape (N,)
        Pinning weights.

    Returns
    -------
    ndarray of complex128, shape (N,)
        Eigenvalues sorted by real part, then imaginary part.
    """
    adj = _adjacency(A)
    pinned = laplacian(adj) + np.diag(_pinning(B, adj.shape[0]))
    return np.sort_complex(np.linalg.eigvals(pinned).astype(np.complex128))


def has_cycle(A: npt.ArrayLike) -> bool:
    """Whether the followers' digraph has a directed cycle (Kahn's algorithm).

    Parameters
    ----------
    A : array_like, shape (N, N)
        Adjacency matrix (edge k -> j iff ``A[j, k] > 0``).

    Returns
    -------
    bool
        ``True`` iff some follower can reach itself along edges.

    Examples
    --------
    >>> has_cycle([[0, 0], [1, 0]]), has_cycle([[0, 1], [1, 0]])
    (False, True)
    """
    edges = _adjacency(A) > 0
    indeg = edges.sum(axis=1)
    ready = np.flatnonzero(indeg == 0).tolist()
    removed = 0
    while ready:
        k = ready.pop()
        removed += 1
        for j in np.flatnonzero(edges[:, k]).tolist():
            indeg[j] -= 1
            if indeg[j] == 0:
                ready.append(j)
    return removed < edges.shape[0]
