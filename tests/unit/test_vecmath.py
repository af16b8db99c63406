"""The kernels' vecmath against the C library, over wide ranges and with hypothesis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from masenv.simulator.vecmath import (
    TRIG_LIMIT,
    cos_row,
    cos_v,
    expm1_v,
    sin_row,
    sin_v,
    tanh_v,
)

FUNCS = {0: ("sin", math.sin), 1: ("cos", math.cos), 2: ("tanh", math.tanh)}


@njit(error_model="numpy")
def _apply(which: int, x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):  # the loop the kernels vectorise
        v = x[i]
        if which == 0:
            out[i] = sin_v(v)
        elif which == 1:
            out[i] = cos_v(v)
        elif which == 2:
            out[i] = tanh_v(v)
        else:
            out[i] = expm1_v(v)


@njit(error_model="numpy")
def _rows(x: np.ndarray, s: np.ndarray, c: np.ndarray) -> None:
    sin_row(x, s, x.shape[0])
    cos_row(x, c, x.shape[0])


def _ulps(got: np.ndarray, want: np.ndarray) -> float:
    scale = np.spacing(np.maximum(np.abs(want), np.finfo(float).tiny))
    return float(np.max(np.abs(got - want) / scale))


@pytest.mark.parametrize(
    ("which", "lo", "hi", "max_ulp"),
    [
        (0, -1e3, 1e3, 1),  # states of the paper scenarios live here
        (0, -TRIG_LIMIT, TRIG_LIMIT, 2),
        (1, -1e3, 1e3, 1),
        (1, -TRIG_LIMIT, TRIG_LIMIT, 2),
        (2, -30.0, 30.0, 3),
        (2, -1e-3, 1e-3, 3),
        (3, -40.0, 40.0, 2),
        (3, -1e-6, 1e-6, 1),
    ],
)
def test_within_a_few_ulp_of_libm(which: int, lo: float, hi: float, max_ulp: int):
    x = np.random.default_rng(which).uniform(lo, hi, 200_000)
    out = np.empty_like(x)
    _apply(which, x, out)
    ref = {0: np.sin, 1: np.cos, 2: np.tanh, 3: np.expm1}[which](x)
    assert _ulps(out, ref) <= max_ulp


def test_special_points_exact() -> None:
    x = np.array([0.0, -0.0, 1e-300, -1e-300, 25.0, -25.0, 1e300])
    out = np.empty_like(x)
    _apply(2, x, out)
    assert out.tolist()[:4] == [0.0, 0.0, 1e-300, -1e-300]
    assert out.tolist()[4:] == [1.0, -1.0, 1.0]
    _apply(0, x[:2], out[:2])
    assert out[:2].tolist() == [0.0, 0.0]


def test_rows_fall_back_to_libm_past_the_reduction_limit() -> None:
    """Arguments beyond TRIG_LIMIT (and inf/NaN) take libm's answer exactly."""
    x = np.array([0.5, 2e6, -3e15, 1e300, np.inf, np.nan, -0.25])
    s, c = np.empty_like(x), np.empty_like(x)
    _rows(x, s, c)
    for v, sv, cv in zip(x, s, c, strict=True):
        if math.isfinite(v):
            assert abs(sv - math.sin(v)) <= 2 * np.spacing(abs(math.sin(v)))
            assert abs(cv - math.cos(v)) <= 2 * np.spacing(abs(math.cos(v)))
        else:
            assert math.isnan(sv)
            assert math.isnan(cv)


def test_vector_lanes_equal_scalar_calls() -> None:
    """The batch == single-env guarantee: a lane of the SIMD loop gives the same
    bits as the function applied to one value (here: array of one element)."""
    x = np.random.default_rng(7).uniform(-50.0, 50.0, 1027)
    for which in range(4):
        full = np.empty_like(x)
        _apply(which, x, full)
        for i in (0, 1, 511, 1026):
            one = np.empty(1)
            _apply(which, x[i : i + 1], one)
            assert one[0] == full[i]


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.floats(min_value=-TRIG_LIMIT, max_value=TRIG_LIMIT, allow_nan=False))
def test_hypothesis_sin_cos(v: float) -> None:
    x = np.array([v])
    out = np.empty(1)
    for which, (_, ref) in list(FUNCS.items())[:2]:
        _apply(which, x, out)
        want = ref(v)
        assert abs(out[0] - want) <= 2 * np.spacing(max(abs(want), 1e-300))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_hypothesis_tanh(v: float) -> None:
    out = np.empty(1)
    _apply(2, np.array([v]), out)
    want = math.tanh(v)
    assert abs(out[0] - want) <= 3 * np.spacing(max(abs(want), 1e-300))
