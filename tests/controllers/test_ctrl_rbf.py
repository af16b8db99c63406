"""The few-exponential RBF evaluations equal the direct Gaussian formula.

:mod:`controllers.rbf` evaluates evenly spaced Gaussians with a two-term
multiplicative recurrence started at the node nearest to the input (three
exponentials per bank) and the separable neighbour grid from its 1-D factors. Here
every node is compared with ``numpy.exp`` of the textbook expression, over input
ranges far wider than the controller sees (|z| up to 60 against centres in
[-5, 5]), every bank size, with and without lags, and for the edge cases that
could break a recurrence: inputs beyond the grid (the start node is clamped),
underflow to zero, non-finite inputs, a single node.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from controllers.rbf import (
    chain_decay,
    diagonal_centres,
    diagonal_moments,
    evenly_spaced,
    gaussian_chain,
    gaussian_chain_dot,
    gaussian_row,
    grid_adapt,
    grid_dot,
    line_moments,
    nearest_node,
    spacing,
)

#: Allowed relative error in units of eps: both formulas round the exponent E
#: (error ~ eps |E|: ~1e-13 at E ~ -400, 1e-15 near the peak), and k steps from the
#: start node the chain has multiplied k ratios that carry up to k roundings each
#: (~k^2 / 2 in all) and exponents summing to E - E* (E* at the start node), so
#: the bound is eps (fixed + a (|E| + |E - E*|) + b k^2). Regression: a grid axis
#: with x = 9.05, step 1.63, b = 0.25 (ratio exponents ~ 470) exceeded the bound
#: without the |E - E*| term.
EPS = np.finfo(float).eps
ULPS_PER_EXPONENT, ULPS_FIXED, ULPS_PER_STEP2 = 8.0, 64.0, 2.0
#: Below this both values are (sub)normal dust: compared absolutely.
TINY = 1e-290

wide = st.floats(-60.0, 60.0, allow_nan=False, allow_infinity=False)


def direct_diagonal(
    z_now: np.ndarray, z_lag: np.ndarray, dim: int, with_lag: bool, c, inv_w2
) -> np.ndarray:
    zz = np.concatenate([z_now[:dim], z_lag[:dim]]) if with_lag else z_now[:dim]
    with np.errstate(over="ignore"):  # infinite inputs: exp(-inf) = 0 wanted
        return np.exp(-((zz[None, :] - c[:, None]) ** 2).sum(1) * inv_w2)


def chain_diagonal(
    z_now: np.ndarray, z_lag: np.ndarray, dim: int, with_lag: bool, nodes, span, width
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's composition: moments of the packed inputs, then the chain."""
    c = diagonal_centres(nodes, span)
    h, inv_w2 = spacing(c), 1.0 / width**2
    row = np.concatenate([z_now, z_lag, np.full(nodes, np.nan)])  # z, then psi
    n_in = dim * (2 if with_lag else 1)
    l_star, r2, s1 = diagonal_moments(row, 0, z_now.size, dim, with_lag, c[0], h, nodes)
    start = 2 * z_now.size
    decay = chain_decay(n_in, h, inv_w2)
    gaussian_chain(row, start, nodes, l_star, r2, s1, n_in, h, inv_w2, decay)
    return row[start:], np.abs(np.arange(nodes) - l_star)


def assert_close(got: np.ndarray, want: np.ndarray, steps: np.ndarray) -> None:
    """Relative error within the bound (module constants); ``steps`` = k per node."""
    big = (want > TINY) | (got > TINY)
    w, g = want[big], got[big]
    k = steps[big]
    # the chain's ratios carry the exponent change from the start node, |E - E*|
    # (its ratio exponents all have one sign on each side), each rounded to ~eps
    # relative: far from the inputs' centre that change dwarfs |E| itself
    start = int(np.argmin(steps))
    e_start = np.log(want[start]) if want[start] > 0.0 else 0.0
    e_node = np.log(w)
    tol = EPS * (
        ULPS_FIXED
        + ULPS_PER_EXPONENT * (np.abs(e_node) + np.abs(e_node - e_start))
        + ULPS_PER_STEP2 * k * k
    )
    rel = np.abs(g - w) / w
    assert np.all(rel <= tol), (rel.max(), g[rel.argmax()], w[rel.argmax()])
    np.testing.assert_allclose(got[~big], want[~big], rtol=0.0, atol=TINY)


@given(
    z=st.lists(wide, min_size=8, max_size=8),
    dim=st.integers(1, 4),
    with_lag=st.booleans(),
    nodes=st.integers(1, 21),
    span=st.floats(0.5, 8.0),
    width=st.floats(0.5, 4.0),
)
@settings(max_examples=1500, deadline=None)
def test_diagonal_chain_equals_direct_formula(
    z: list[float], dim: int, with_lag: bool, nodes: int, span: float, width: float
) -> None:
    z_now, z_lag = np.array(z[:4]), np.array(z[4:])
    got, steps = chain_diagonal(z_now, z_lag, dim, with_lag, nodes, span, width)
    c = diagonal_centres(nodes, span)
    want = direct_diagonal(z_now, z_lag, dim, with_lag, c, 1.0 / width**2)
    assert_close(got, want, steps)


@given(
    z=st.lists(st.floats(-6.0, 6.0), min_size=8, max_size=8),
    dim=st.integers(1, 4),
    with_lag=st.booleans(),
)
@settings(max_examples=500, deadline=None)
def test_diagonal_chain_in_the_operating_range(
    z: list[float], dim: int, with_lag: bool
) -> None:
    """The paper's bank (M = 11 on [-5, 5], b = 2): nodes >= e^-10 to 1e-14.

    The nodes that carry weight (exponent >= -10) agree to 1e-14 relative; all
    nodes within the exponent-scaled bound.
    """
    z_now, z_lag = np.array(z[:4]), np.array(z[4:])
    got, steps = chain_diagonal(z_now, z_lag, dim, with_lag, 11, 5.0, 2.0)
    c = diagonal_centres(11, 5.0)
    want = direct_diagonal(z_now, z_lag, dim, with_lag, c, 0.25)
    assert_close(got, want, steps)
    heavy = want >= math.exp(-10.0)
    np.testing.assert_allclose(got[heavy], want[heavy], rtol=1e-14, atol=0.0)


def test_chain_ratios_never_exceed_one() -> None:
    """From the nearest node the chain only shrinks: no overflow for any input."""
    for x in (-1e6, -7.3, -5.0, -0.49, 0.0, 0.51, 4.999, 5.0, 123.0, 1e300):
        row = np.array([x, x, 0.0] + [np.nan] * 11)
        l_star, r2, s1 = diagonal_moments(row, 0, 1, 1, True, -5.0, 1.0, 11)
        gaussian_chain(
            row, 3, 11, l_star, r2, s1, 2, 1.0, 0.25, chain_decay(2, 1, 0.25)
        )
        psi = row[3:]
        assert np.isfinite(psi).all()
        assert psi.max() == psi[l_star] <= 1.0
        assert np.all(np.diff(psi[l_star:]) <= 0)
        assert np.all(np.diff(psi[: l_star + 1]) >= 0)


def test_underflow_and_non_finite_inputs_give_zeros_not_nans() -> None:
    c = diagonal_centres(11, 5.0)
    for x in (1e200, -1e200, math.inf, -math.inf):
        z = np.array([x, 0.0, 0.0, 0.0])
        got, _ = chain_diagonal(z, z, 1, True, 11, 5.0, 2.0)
        np.testing.assert_array_equal(got, direct_diagonal(z, z, 1, True, c, 0.25))
        assert np.all(got == 0.0)
    # +inf and -inf together: the mean is undefined, every node is still 0
    z = np.array([math.inf, -math.inf, 0.0, 0.0])
    got, _ = chain_diagonal(z, z, 2, False, 11, 5.0, 2.0)
    np.testing.assert_array_equal(got, np.zeros(11))


def test_nearest_node_is_clamped_and_rounds_half_up() -> None:
    assert nearest_node(-100.0, -5.0, 1.0, 11) == 0
    assert nearest_node(100.0, -5.0, 1.0, 11) == 10
    assert nearest_node(-4.6, -5.0, 1.0, 11) == 0
    assert nearest_node(-4.4, -5.0, 1.0, 11) == 1
    assert nearest_node(math.nan, -5.0, 1.0, 11) == 0
    assert nearest_node(3.0, -5.0, 1.0, 1) == 0


@given(
    x=wide,
    first=st.floats(-3.0, 0.0),
    step=st.floats(0.1, 2.0),
    count=st.integers(1, 9),
    width=st.floats(0.2, 3.0),
)
@example(x=9.049404127476024, first=0.0, step=1.6295655168535048, count=7, width=0.25)
@settings(max_examples=800, deadline=None)
def test_grid_axis_chain_equals_direct(
    x: float, first: float, step: float, count: int, width: float
) -> None:
    lines = first + step * np.arange(count)
    inv_w2 = 1.0 / width**2
    h = spacing(lines)
    row = np.full(count, np.nan)
    l_star, e = line_moments(x, lines, 0, h, count)
    gaussian_chain(
        row, 0, count, l_star, e * e, e, 1, h, inv_w2, chain_decay(1, h, inv_w2)
    )
    steps = np.abs(np.arange(count) - l_star)
    assert_close(row, np.exp(-((x - lines) ** 2) * inv_w2), steps)
    direct = np.full(count, np.nan)
    gaussian_row(direct, 0, x, lines, 0, count, inv_w2)
    assert_close(direct, np.exp(-((x - lines) ** 2) * inv_w2), steps * 0)


@given(y=wide, v=wide, a=st.floats(0.1, 3.0), eta=st.floats(-2.0, 2.0))
@example(y=1.3593051537769736, v=0.0, a=1.359375, eta=1.359375)
@settings(max_examples=300, deadline=None)
def test_separable_grid_equals_tensor_formula(
    y: float, v: float, a: float, eta: float
) -> None:
    """Non-square grid (5 x 6) catches an axis swap: factors, then the grid sums.

    The network output and the (T1.8) step computed from the 1-D factors equal
    the same computed from the full tensor-grid regressor.
    """
    cy = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
    cv = np.array([-1.0, -0.5, 0.0, 0.5, 1.0, 1.5])
    lines = np.concatenate([cy, cv])
    wy, wv = 1.0, 4.0  # 1 / b^2
    rng = np.random.default_rng(7)
    theta = rng.normal(size=30)
    row = np.concatenate([theta, np.full(11, np.nan)])  # weights, 6 + 5 factors
    fv, fy = 30, 36
    for x, first, count, inv_w2, f in ((v, 5, 6, wv, fv), (y, 0, 5, wy, fy)):
        h = spacing(lines[first : first + count])
        l_star, e = line_moments(x, lines, first, h, count)
        decay = chain_decay(1, h, inv_w2)
        gaussian_chain(row, f, count, l_star, e * e, e, 1, h, inv_w2, decay)
    psi = a * np.exp(-wy * (y - cy[:, None]) ** 2 - wv * (v - cv[None, :]) ** 2)
    psi = psi.reshape(-1)
    got = grid_dot(0.5, row, 0, fy, fv, a, 5, 6)
    want = 0.5 + theta @ psi
    assert abs(got - want) <= 1e-12 * (1.0 + np.abs(theta) @ psi)
    grid_adapt(row, 0, fy, fv, a, 5, 6, eta, 50.0, 0.05, 2e-3)
    # relative to the terms' sizes: theta and the step can cancel to ~0
    # (regression: y=1.3593, v=0, a=eta=1.359375 left 1.7e-5 from O(1) terms)
    want_row = theta + 0.1 * (eta * psi - 0.05 * theta)
    scale = np.abs(theta) + 0.1 * (np.abs(eta * psi) + 0.05 * np.abs(theta))
    assert np.all(np.abs(row[:30] - want_row) <= 1e-13 * scale + 1e-300)


def test_chain_dot_sums_in_node_order() -> None:
    """The fused dot product is the ascending-order sum over the bank."""
    z = np.array([0.3, -1.2, 0.1, -1.0])
    theta = np.linspace(-1.0, 2.0, 11)
    row = np.concatenate([z, theta, np.zeros(11)])
    h, inv_w2 = 1.0, 0.25
    l_star, r2, s1 = diagonal_moments(row, 0, 2, 2, True, -5.0, h, 11)
    decay = chain_decay(4, h, inv_w2)
    got = gaussian_chain_dot(0.25, row, 15, 11, l_star, r2, s1, 4, h, inv_w2, decay, 4)
    acc = 0.25
    for m in range(11):
        acc += row[4 + m] * row[15 + m]
    assert got == acc  # same operations in the same order


def test_evenly_spaced_detects_grids() -> None:
    assert evenly_spaced((-2.0, -1.0, 0.0, 1.0, 2.0))
    assert evenly_spaced((-1.0, -0.5, 0.0, 0.5, 1.0))
    assert evenly_spaced((0.1, 0.2, 0.3))  # decimal lines, float spacing
    assert evenly_spaced((3.0,))
    assert not evenly_spaced((0.0, 1.0, 3.0))
    assert not evenly_spaced((1.0, 0.0, -1.0))  # decreasing
