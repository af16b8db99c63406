"""Hypothesis properties of the actuator kernels (style guide rule 38)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from masenv.simulator.actuators import (
    backlash_step,
    hysteresis_step,
    pi_step,
    play_step,
)
from masenv.simulator.types import FloatArray

#: (p0, p, r, c) of a PI operator.
PIParams = tuple[float, FloatArray, FloatArray, float]

SETTINGS = settings(max_examples=200, deadline=None)

value = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
inputs = st.lists(value, min_size=1, max_size=30)
slope = st.floats(0.1, 5.0)
gap_right = st.floats(0.0, 1.0)
gap_left = st.floats(-1.0, 0.0)
threshold = st.floats(0.0, 1.0)


@st.composite
def pi_params(draw: st.DrawFn) -> PIParams:
    n = draw(st.integers(1, 6))
    p0 = draw(st.floats(0.0, 1.0))
    p = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n)))
    r = np.sort(draw(st.lists(threshold, min_size=n, max_size=n)))
    c = draw(st.floats(-0.5, 0.5))
    return p0, p, r, c


# refinement: for each gap between consecutive samples, fractions in (0, 1)
refinements = st.lists(
    st.lists(st.floats(0.0, 1.0, exclude_min=True, exclude_max=True), max_size=4),
    min_size=30,
    max_size=30,
)


def refine(
    u: list[float], fracs: list[list[float]], u_start: float = 0.0
) -> tuple[list[float], list[int]]:
    """Insert samples on the straight line before each sample; return path, indices.

    The first segment runs from ``u_start``, an input consistent with the initial
    state of the element under test.
    """
    path, keep, prev = [], [], u_start
    for k, x in enumerate(u):
        lo, hi = min(prev, x), max(prev, x)
        for t in sorted(fracs[k]):  # moving from prev towards x
            path.append(min(max(prev + t * (x - prev), lo), hi))
        path.append(x)
        keep.append(len(path) - 1)
        prev = x
    return path, keep


def backlash_path(
    u: list[float], m: float, b_r: float, b_l: float, w0: float = 0.0
) -> list[float]:
    out, w = [], w0
    for x in u:
        w = backlash_step(w, x, m, b_r, b_l)
        out.append(w)
    return out


def play_path(v: list[float], r: float) -> list[float]:
    out, z = [], 0.0
    for x in v:
        z = play_step(z, x, r)
        out.append(z)
    return out


def pi_path(
    u: list[float], p0: float, p: FloatArray, r: FloatArray, c: float
) -> list[float]:
    z = np.zeros(p.size)
    return [pi_step(z, x, p0, p, r, c, p.size) for x in u]


def hysteresis_path(
    u: list[float],
    alpha: float,
    c: float,
    b1: float,
    w0: float = 0.0,
    u0: float = 0.0,
) -> list[float]:
    out, w, u_prev = [], w0, u0
    for x in u:
        w = hysteresis_step(w, u_prev, x, alpha, c, b1)
        u_prev = x
        out.append(w)
    return out


def non_decreasing(x: list[float]) -> bool:
    return all(b >= a for a, b in itertools.pairwise(x))


# ------------------------------------------------------------------ band
@SETTINGS
@given(inputs, slope, gap_right, gap_left, value)
def test_backlash_output_stays_in_band(
    u: list[float], m: float, b_r: float, b_l: float, w0: float
) -> None:
    for x, w in zip(u, backlash_path(u, m, b_r, b_l, w0), strict=True):
        assert m * (x - b_r) <= w <= m * (x - b_l)


@SETTINGS
@given(inputs, slope, value)
def test_backlash_zero_gap_is_linear(u: list[float], m: float, w0: float) -> None:
    assert backlash_path(u, m, 0.0, 0.0, w0) == [m * x for x in u]


# ---------------------------------------------------- monotone in, monotone out
@SETTINGS
@given(inputs, slope, gap_right, gap_left, st.booleans())
def test_backlash_monotone(
    u: list[float], m: float, b_r: float, b_l: float, rising: bool
) -> None:
    u = sorted(u, reverse=not rising)
    w = backlash_path(u, m, b_r, b_l)
    assert non_decreasing(w if rising else w[::-1])


@SETTINGS
@given(inputs, threshold, st.booleans())
def test_play_monotone(v: list[float], r: float, rising: bool) -> None:
    v = sorted(v, reverse=not rising)
    z = play_path(v, r)
    assert non_decreasing(z if rising else z[::-1])


@SETTINGS
@given(inputs, pi_params(), st.booleans())
def test_pi_monotone(u: list[float], params: PIParams, rising: bool) -> None:
    u = sorted(u, reverse=not rising)
    w = pi_path(u, *params)
    assert non_decreasing(w if rising else w[::-1])


# ------------------------------------------------------------ rate independence
@SETTINGS
@given(inputs, refinements, slope, gap_right, gap_left)
def test_backlash_rate_independent(
    u: list[float], fracs: list[list[float]], m: float, b_r: float, b_l: float
) -> None:
    path, keep = refine(u, fracs)
    fine = backlash_path(path, m, b_r, b_l)
    assert [fine[k] for k in keep] == backlash_path(u, m, b_r, b_l)


@SETTINGS
@given(inputs, refinements, threshold)
def test_play_rate_independent(
    v: list[float], fracs: list[list[float]], r: float
) -> None:
    path, keep = refine(v, fracs)
    fine = play_path(path, r)
    assert [fine[k] for k in keep] == play_path(v, r)


@SETTINGS
@given(inputs, refinements, pi_params())
def test_pi_rate_independent(
    u: list[float], fracs: list[list[float]], params: PIParams
) -> None:
    # zero play states are consistent with v = u - c = 0: the path starts at u = c
    path, keep = refine(u, fracs, u_start=params[3])
    fine = pi_path(path, *params)
    assert [fine[k] for k in keep] == pi_path(u, *params)


@SETTINGS
@given(
    inputs,
    refinements,
    st.floats(0.1, 5.0),
    st.floats(0.5, 5.0),
    st.floats(-1.0, 1.0),
    value,
)
def test_hysteresis_rate_independent(
    u: list[float],
    fracs: list[list[float]],
    alpha: float,
    c: float,
    b1: float,
    w0: float,
) -> None:
    path, keep = refine(u, fracs)
    fine = hysteresis_path(path, alpha, c, b1, w0)
    coarse = hysteresis_path(u, alpha, c, b1, w0)
    np.testing.assert_allclose([fine[k] for k in keep], coarse, rtol=0, atol=1e-9)
