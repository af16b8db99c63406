r"""Gaussian radial-basis regressors of the ATCBAIC networks (docs/model.md §8.7).

Two node arrangements, both :math:`\psi_l(z) = \exp(-\|(z - c_l) \oslash b\|^2)`:

* **own networks** :math:`\psi_{j,i}` on
  :math:`\hat z_{j,i} = [\bar x_{j,i}(t), \bar x_{j,i}(t - \bar\tau)]`: centres on the
  diagonal, :math:`c_l = c_l \mathbb{1}` with :math:`c_l` evenly spaced in
  :math:`[-5, 5]`, one isotropic width (:func:`diagonal_moments`,
  :func:`gaussian_chain_dot`); one bank of M nodes per design lag :math:`\bar\tau`
  (the finite-cover reading of docs/model.md §8.7);
* **neighbour network** :math:`\psi_{j,L}`: for each in-neighbour k a
  tensor grid on :math:`(y_k, (y_k - y_k(t - \bar\tau_L)) / \bar\tau_L)`, weighted by
  :math:`a_{jk}` (:func:`grid_dot`, :func:`grid_adapt`).

Both are evaluated with few exponentials, by exact algebra (no approximation):

* **Chain over evenly spaced centres.** With :math:`c_l = c_0 + l h` and a
  D-dimensional input :math:`z`, the exponent
  :math:`E_l = -\|z - c_l \mathbb{1}\|^2 / b^2` is a quadratic in l, so

  .. math::

      \psi_{l+1} = \psi_l\, r_l, \qquad r_{l+1} = r_l\, \kappa, \qquad
      \kappa = e^{-2 D h^2 / b^2},

      r_{l^*} = \exp\Bigl(\frac{h\,(2 s_1 - D h)}{b^2}\Bigr)
      \text{ upwards}, \qquad
      r'_{l^*} = \exp\Bigl(-\frac{h\,(2 s_1 + D h)}{b^2}\Bigr)
      \text{ downwards}, \qquad r_{l^*} r'_{l^*} = \kappa,

  with :math:`s_1 = \sum_d (z_d - c_{l^*})`. Starting at the node :math:`l^*`
  nearest to the mean of z (the vertex of the parabola, clamped to the grid), every
  ratio is at most 1: the chain only ever shrinks, so it cannot overflow, and a
  node that underflows takes the (smaller) nodes beyond it to zero, as the direct
  formula does. Two exponentials and a division per bank instead of M
  exponentials (:func:`gaussian_chain`).
* **Separable grid.** The tensor-grid Gaussian is a product of 1-D Gaussians:
  :math:`G_y + G_v` factors instead of :math:`G_y G_v` exponentials, each axis a
  chain when its lines are evenly spaced (:func:`line_moments`), else one
  exponential per line (:func:`gaussian_row`).

The functions read and write flat float64 rows at offsets (``out[start + l]``), so
the controller kernel passes its packed state without making array views, and
every function that takes an array is a *leaf* (it passes no array on): numba keeps
an atomic reference-count increment and decrement for each array argument of a
function that calls another with arrays, and those were half of the kernel's time.
The kernel composes them (moments, then chain; factors, then the grid sums).

Symbol table:

=============  =======================  =========  ===============================
code           symbol                   shape      equation
=============  =======================  =========  ===============================
``z``          \hat z_{j,i}             (D,)       own-network input, §8.7
``c0``, ``h``  c_0, h                   scalar     first centre and spacing
``inv_w2``     1 / b^2                  scalar     width
``l_star``     l^*                      int        node nearest to mean(z)
``r2``         \|z - c_{l^*}\|^2        scalar     squared distance at l^*
``s1``         \sum_d (z_d - c_{l^*})   scalar     first moment at l^*
``decay``      \kappa                   scalar     ratio of successive ratios
=============  =======================  =========  ===============================

References
----------
.. [1] R. M. Sanner and J.-J. E. Slotine, "Gaussian networks for direct adaptive
   control", IEEE Trans. Neural Netw. 3(6):837-863, 1992.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from masenv.simulator.types import FloatArray

__all__ = [
    "chain_decay",
    "diagonal_centres",
    "diagonal_moments",
    "evenly_spaced",
    "gaussian_chain",
    "gaussian_chain_dot",
    "gaussian_row",
    "grid_adapt",
    "grid_dot",
    "line_moments",
    "nearest_node",
    "spacing",
]

#: Relative tolerance of :func:`evenly_spaced` (grid lines given in decimals).
EVEN_TOL = 1e-12
#: Index type inside the kernels' loops: numba wraps negative signed indices on
#: every access (a compare and a select each, and no vectorisation); unsigned
#: offsets skip that (measured: 4x fewer instructions in :func:`grid_dot`).
U = np.uint64
ONE = np.uint64(1)
#: Below this the decay and the first up-ratio are too coarse to divide.
CHAIN_RATIO_FLOOR = 1e-280


def diagonal_centres(nodes: int, span: float) -> FloatArray:
    """Scalar node positions evenly spaced in ``[-span, span]`` (M = ``nodes``).

    Examples
    --------
    >>> diagonal_centres(11, 5.0).tolist()[:3]
    [-5.0, -4.0, -3.0]
    """
    if nodes == 1:
        return np.zeros(1)
    return np.linspace(-span, span, nodes)


def evenly_spaced(lines: tuple[float, ...] | FloatArray) -> bool:
    """Whether grid lines are strictly increasing with a constant spacing.

    Examples
    --------
    >>> evenly_spaced((-1.0, -0.5, 0.0, 0.5, 1.0)), evenly_spaced((0.0, 1.0, 3.0))
    (True, False)
    """
    c = np.asarray(lines, dtype=np.float64)
    if c.size == 1:
        return True
    d = np.diff(c)
    h = (c[-1] - c[0]) / (c.size - 1)
    return bool(h > 0 and np.all(np.abs(d - h) <= EVEN_TOL * max(1.0, abs(h))))


def spacing(lines: tuple[float, ...] | FloatArray) -> float:
    """Mean spacing of grid lines (0 for a single line)."""
    c = np.asarray(lines, dtype=np.float64)
    return 0.0 if c.size == 1 else float((c[-1] - c[0]) / (c.size - 1))


@njit(cache=True)
def chain_decay(dim: int, h: float, inv_w2: float) -> float:
    r""":math:`\kappa = e^{-2 D h^2 / b^2}`: ratio of successive chain ratios."""
    return math.exp(-2.0 * dim * h * h * inv_w2)


@njit(cache=True, inline="always")
def nearest_node(x: float, c0: float, h: float, count: int) -> int:
    """Index of the evenly spaced node ``c0 + l h`` nearest to ``x`` (clamped).

    NaN and infinite inputs give a valid index (0 or ``count - 1``).
    """
    if count == 1:
        return 0
    pos = (x - c0) / h
    if not pos > 0.0:  # also NaN
        return 0
    if pos >= count - 1:
        return count - 1
    return int(pos + 0.5)


# typed up front: callers pass constant offsets, which would otherwise compile one
# specialisation per literal value
@njit(
    "void(float64[::1], int64, int64, int64, float64, float64, int64, float64, float64,"
    " float64)",
    cache=True,
)
def gaussian_chain(
    out: FloatArray,
    start: int,
    count: int,
    l_star: int,
    r2: float,
    s1: float,
    dim: int,
    h: float,
    inv_w2: float,
    decay: float,
) -> None:
    r"""Evenly spaced isotropic Gaussians by the two-term recurrence (module doc).

    Writes :math:`\psi_l = \exp(-\|z - c_l\mathbb{1}\|^2 / b^2)`, l = 0..count-1,
    to ``out[start + l]`` from the values at the node :math:`l^*` nearest to
    mean(z): :math:`r_2 = \|z - c_{l^*}\mathbb{1}\|^2` and
    :math:`s_1 = \sum_d (z_d - c_{l^*})`. Two exponentials (the peak and the
    first up-ratio; the first down-ratio is the decay divided by it).

    Parameters
    ----------
    out : ndarray
        Flat output row, written at ``start .. start + count - 1``.
    start, count : int
        Offset of node 0 and number of nodes.
    l_star : int
        Start node, from :func:`nearest_node` of mean(z).
    r2, s1 : float
        Squared distance and first moment of z about :math:`c_{l^*}`.
    dim : int
        Input dimension D.
    h : float
        Centre spacing.
    inv_w2 : float
        :math:`1 / b^2`.
    decay : float
        :func:`chain_decay` of ``(dim, h, inv_w2)``.
    """
    o, n, top = U(start), U(count), U(l_star)
    peak = math.exp(-r2 * inv_w2)
    out[o + top] = peak
    if peak == 0.0:  # every other node is smaller still
        for m in range(n):
            out[o + m] = 0.0
        return
    up = math.exp(inv_w2 * h * (2.0 * s1 - dim * h))
    ratio = up
    value = peak
    for m in range(top + ONE, n):
        value *= ratio
        out[o + m] = value
        ratio *= decay
    # the first ratios up and down multiply to the decay (exponents sum to
    # -2 D h^2 / b^2): one exponential saved, unless either is (nearly) subnormal
    if up > CHAIN_RATIO_FLOOR and decay > CHAIN_RATIO_FLOOR:
        ratio = decay / up
    else:
        ratio = math.exp(-inv_w2 * h * (2.0 * s1 + dim * h))
    value = peak
    node = top
    for _ in range(top):  # nodes top - 1 down to 0
        node -= ONE
        value *= ratio
        out[o + node] = value
        ratio *= decay


@njit(cache=True)
def gaussian_chain_dot(
    acc: float,
    out: FloatArray,
    start: int,
    count: int,
    l_star: int,
    r2: float,
    s1: float,
    dim: int,
    h: float,
    inv_w2: float,
    decay: float,
    weights: int,
) -> float:
    r""":func:`gaussian_chain`, then ``acc`` plus the output :math:`\theta^T\psi`.

    The weights are ``out[weights : weights + count]`` (the same packed row); they
    are summed in ascending node order, so a bank split over several calls sums
    exactly like one loop over all of them.
    """
    gaussian_chain(out, start, count, l_star, r2, s1, dim, h, inv_w2, decay)
    o, w = U(start), U(weights)
    for m in range(U(count)):
        acc += out[w + m] * out[o + m]
    return acc


@njit(cache=True)
def diagonal_moments(
    z: FloatArray,
    z_now: int,
    z_lag: int,
    dim: int,
    with_lag: bool,
    c0: float,
    h: float,
    count: int,
) -> tuple[int, float, float]:
    r"""Start node and moments of one diagonal-centre bank (:func:`gaussian_chain`).

    The bank's input is :math:`\hat z = [z_d(t), z_d(t - \bar\tau)]_{d < i}`, i.e.
    ``z[z_now : z_now + dim]`` and, if ``with_lag``, ``z[z_lag : z_lag + dim]``
    (:math:`[y, \hat x_2, \dots]`, the step index i = ``dim``). The regressor is

    .. math::

        \psi_l = \exp\Bigl(-\frac{\sum_{d < i}(z_d(t) - c_l)^2
                 + \sum_{d < i}(z_d(t - \bar\tau) - c_l)^2}{b^2}\Bigr),
        \qquad c_l = c_0 + l h,\ l = 0..M-1,

    (the lagged sum omitted without ``with_lag``: current-state regressor, the LK
    baseline of docs/model.md §9.2), evaluated by :func:`gaussian_chain` from the
    returned values.

    Returns
    -------
    l_star : int
        Node nearest to the mean input.
    r2, s1 : float
        :math:`\|\hat z - c_{l^*}\mathbb{1}\|^2` and
        :math:`\sum_d (\hat z_d - c_{l^*})`.
    """
    now, lag, n = U(z_now), U(z_lag), U(dim)
    total = 0.0
    for d in range(n):
        total += z[now + d]
    n_in = dim
    if with_lag:
        for d in range(n):
            total += z[lag + d]
        n_in = 2 * dim
    l_star = nearest_node(total / n_in, c0, h, count)
    c = c0 + l_star * h
    r2 = 0.0
    s1 = 0.0
    for d in range(n):
        e = z[now + d] - c
        r2 += e * e
        s1 += e
    if with_lag:
        for d in range(n):
            e = z[lag + d] - c
            r2 += e * e
            s1 += e
    return l_star, r2, s1


@njit(cache=True)
def line_moments(
    x: float, lines: FloatArray, first: int, h: float, count: int
) -> tuple[int, float]:
    """Start node and offset of a 1-D row on evenly spaced grid lines.

    ``lines[first : first + count]`` are the lines (spacing ``h``); returns the
    nearest line's index :math:`l^*` and :math:`x - c_{l^*}` (its r2 and s1 in
    :func:`gaussian_chain` are the square and the value).
    """
    l_star = nearest_node(x, lines[U(first)], h, count)
    return l_star, x - lines[U(first) + U(l_star)]


@njit(cache=True)
def gaussian_row(
    out: FloatArray,
    start: int,
    x: float,
    lines: FloatArray,
    first: int,
    count: int,
    inv_w2: float,
) -> None:
    r"""1-D Gaussians :math:`\exp(-(x - c_g)^2 / b^2)`, one exponential per line.

    For grid lines that are not evenly spaced (else :func:`line_moments` and
    :func:`gaussian_chain`); ``lines[first : first + count]`` are the
    :math:`c_g`, the values go to ``out[start:]``.
    """
    o, f = U(start), U(first)
    for g in range(U(count)):
        e = x - lines[f + g]
        out[o + g] = math.exp(-e * e * inv_w2)


@njit(cache=True)
def grid_dot(
    acc: float,
    row: FloatArray,
    weights: int,
    factors_y: int,
    factors_v: int,
    a: float,
    g_y: int,
    g_v: int,
) -> float:
    r"""``acc`` plus :math:`\theta_{j,L,k}^T\psi_{j,L,k}` of one neighbour's grid.

    .. math::

        \psi_{g G_v + h} = a_{jk}
            \exp\Bigl(-\frac{(y_k - c^y_g)^2}{b_y^2}\Bigr)
            \exp\Bigl(-\frac{(v_k - c^v_h)^2}{b_v^2}\Bigr)
            = (a_{jk} f^y_g) f^v_h

    The Gaussian separates, so only the :math:`G_y + G_v` factors are evaluated
    (:func:`gaussian_chain` / :func:`gaussian_row`, into ``row[factors_y:]`` and
    ``row[factors_v:]``); the grid itself is never stored: this sum and the weight
    update (:func:`grid_adapt`) form :math:`\psi` from the factors, in row-major
    node order. The weights are ``row[weights : weights + G_y G_v]``.
    """
    fy, fv, nv = U(factors_y), U(factors_v), U(g_v)
    for g in range(U(g_y)):
        ay = a * row[fy + g]
        w = U(weights) + g * nv
        for m in range(nv):
            acc += row[w + m] * (ay * row[fv + m])
    return acc


@njit(cache=True)
def grid_adapt(
    row: FloatArray,
    weights: int,
    factors_y: int,
    factors_v: int,
    a: float,
    g_y: int,
    g_v: int,
    eta: float,
    rate: float,
    sigma: float,
    dt: float,
) -> None:
    r"""Sigma-modified weight law (T1.8) on one neighbour's grid, from its factors.

    .. math::

        \hat\vartheta \leftarrow \hat\vartheta
            + dt\,\tau\,(\eta\,\psi - \gamma\hat\vartheta),
        \qquad \psi_{g G_v + h} = (a_{jk} f^y_g) f^v_h

    (see :func:`grid_dot`); ``rate`` is :math:`\tau_{j,L}/\mathcal{H}_j`.
    """
    gain = dt * rate
    fy, fv, nv = U(factors_y), U(factors_v), U(g_v)
    for g in range(U(g_y)):
        ay = a * row[fy + g]
        w = U(weights) + g * nv
        for m in range(nv):
            psi = ay * row[fv + m]
            row[w + m] += gain * (eta * psi - sigma * row[w + m])
