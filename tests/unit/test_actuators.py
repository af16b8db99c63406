"""Known answers and differential tests for the actuator kernels (docs/model.md §3).

The plain-Python references below are written independently of the numba kernels.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np
import pytest

from masenv.simulator.actuators import (
    backlash_step,
    hysteresis_step,
    pi_step,
    play_step,
)
from masenv.simulator.config import ActuatorConfig
from masenv.simulator.types import FloatArray

CFG = ActuatorConfig()
PI_P0 = CFG.pi_p0
PI_P = np.array(CFG.pi_weights)
PI_R = np.array(CFG.pi_thresholds)
HYST = {"alpha": CFG.hyst_alpha, "c": CFG.hyst_c, "b1": CFG.hyst_b1}


# ------------------------------------------------------------------ references
def ref_play(v_seq: Iterable[float], r: float, z0: float = 0.0) -> FloatArray:
    """Play operator as 'clip the previous state into the band [v - r, v + r]'."""
    out, z = [], z0
    for v in v_seq:
        if z < v - r:
            z = v - r
        elif z > v + r:
            z = v + r
        out.append(z)
    return np.array(out)


def ref_pi(
    u_seq: Iterable[float], p0: float, p: FloatArray, r: FloatArray, c: float
) -> FloatArray:
    v = np.fromiter(u_seq, dtype=np.float64) - c
    return p0 * v + sum(pi * ref_play(v, ri) for pi, ri in zip(p, r, strict=True))


def run_backlash(
    u_seq: Iterable[float], m: float, b_r: float, b_l: float, w0: float = 0.0
) -> FloatArray:
    out, w = [], w0
    for u in u_seq:
        w = backlash_step(w, u, m, b_r, b_l)
        out.append(w)
    return np.array(out)


def run_pi(
    u_seq: Iterable[float],
    p0: float,
    p: FloatArray,
    r: FloatArray,
    c: float,
    n_ops: int | None = None,
    pad: int = 0,
) -> FloatArray:
    n = len(p) if n_ops is None else n_ops
    z = np.zeros(len(p) + pad)
    p_arr = np.concatenate([p, np.full(pad, 7.0)])  # padding must be ignored
    r_arr = np.concatenate([r, np.full(pad, 0.5)])
    out = [pi_step(z, u, p0, p_arr, r_arr, c, n) for u in u_seq]
    if pad:
        assert np.all(z[n:] == 0.0), "pi_step touched padded play states"
    return np.array(out)


def run_hysteresis(
    u_seq: Iterable[float],
    alpha: float,
    c: float,
    b1: float,
    w0: float = 0.0,
    u0: float = 0.0,
) -> FloatArray:
    out, w, u_prev = [], w0, u0
    for u in u_seq:
        w = hysteresis_step(w, u_prev, u, alpha, c, b1)
        u_prev = u
        out.append(w)
    return np.array(out)


# -------------------------------------------------------------------- backlash
def test_backlash_hand_computed_sequence() -> None:
    # m = 2, B_r = 0.5, B_l = -0.25: right line 2(u - 0.5), left line 2(u + 0.25)
    u = [0.0, 1.0, 1.2, 1.0, 0.8, 0.6, 0.4, 0.0, 0.2]
    expected = [0.0, 1.0, 1.4, 1.4, 1.4, 1.4, 1.3, 0.5, 0.5]
    w = run_backlash(u, 2.0, 0.5, -0.25)
    np.testing.assert_allclose(w, expected, rtol=0, atol=1e-12)


def test_backlash_holds_inside_the_band() -> None:
    m, b_r, b_l = 1.5, 0.3, -0.2
    w0 = 0.1  # inside the band of every u in [-0.0..0.2]
    u = 0.1 + 0.09 * np.sin(np.linspace(0.0, 20.0, 200))
    assert np.all(m * (u - b_r) < w0)
    assert np.all(m * (u - b_l) > w0)
    w = run_backlash(u, m, b_r, b_l, w0=w0)
    assert np.all(w == w0)


def test_backlash_reversal_dead_zone_has_width_b_r_minus_b_l() -> None:
    m, b_r, b_l = 1.0, 0.3, -0.2
    up = np.linspace(0.0, 2.0, 201)
    down = np.linspace(2.0, -1.0, 301)[1:]
    w = run_backlash(np.concatenate([up, down]), m, b_r, b_l)
    w_up, w_down = w[: up.size], w[up.size :]
    np.testing.assert_allclose(w_up[up >= b_r], m * (up[up >= b_r] - b_r), atol=1e-12)
    top = m * (2.0 - b_r)
    held = down > 2.0 - (b_r - b_l) + 1e-9
    np.testing.assert_allclose(w_down[held], top, atol=1e-12)  # output stays put
    riding = down < 2.0 - (b_r - b_l) - 1e-9
    np.testing.assert_allclose(w_down[riding], m * (down[riding] - b_l), atol=1e-12)


@pytest.mark.parametrize(
    ("m", "b_r", "b_l"), [(1.0, 0.3, -0.3), (2.5, 0.5, -0.8), (0.7, 0.0, -0.4)]
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_backlash_equals_scaled_shifted_play(
    m: float, b_r: float, b_l: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.normal(0.0, 0.3, 400))  # random walk, many reversals
    r, c = (b_r - b_l) / 2, (b_r + b_l) / 2
    w = run_backlash(u, m, b_r, b_l)
    np.testing.assert_allclose(w, m * ref_play(u - c, r), rtol=0, atol=1e-12)


def test_backlash_zero_gap_is_linear() -> None:
    u = np.linspace(-2.0, 2.0, 9)
    assert np.all(run_backlash(u, 1.7, 0.0, 0.0, w0=0.3) == 1.7 * u)


# ------------------------------------------------------------------------ play
def test_play_known_answers() -> None:
    assert play_step(0.0, 1.0, 0.25) == 0.75  # pushed up
    assert play_step(0.75, 0.9, 0.25) == 0.75  # inside the band: hold
    assert play_step(0.75, 0.0, 0.25) == 0.25  # pushed down
    assert play_step(0.3, 0.3, 0.0) == 0.3  # r = 0 is the identity


@pytest.mark.parametrize("seed", [0, 1])
def test_play_matches_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = np.cumsum(rng.normal(0.0, 0.2, 300))
    z, out = 0.0, []
    for x in v:
        z = play_step(z, x, 0.35)
        out.append(z)
    np.testing.assert_array_equal(out, ref_play(v, 0.35))


# -------------------------------------------------------------------------- PI
@pytest.mark.parametrize("seed", [0, 1])
def test_pi_single_operator_without_linear_part_is_the_play(seed: int) -> None:
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.normal(0.0, 0.2, 300))
    r, c = 0.3, 0.1
    w = run_pi(u, 0.0, np.array([1.0]), np.array([r]), c)
    np.testing.assert_array_equal(w, ref_play(u - c, r))


def test_pi_initial_loading_curve() -> None:
    s = np.linspace(0.0, 0.6, 121)  # monotone increasing from 0, virgin state
    c = 0.0
    w = run_pi(s + c, PI_P0, PI_P, PI_R, c)
    phi = PI_P0 * s + np.maximum(s[:, None] - PI_R[None, :], 0.0) @ PI_P
    np.testing.assert_allclose(w, phi, rtol=0, atol=1e-12)
    # final slope s_M = p0 + sum(p) = 1.0 (docs/model.md §3.2)
    assert (w[-1] - w[-2]) / (s[-1] - s[-2]) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pi_matches_reference_and_ignores_padding(seed: int) -> None:
    rng = np.random.default_rng(seed)
    u = 0.2 + np.cumsum(rng.normal(0.0, 0.1, 300))
    w = run_pi(u, PI_P0, PI_P, PI_R, 0.2, pad=3)
    np.testing.assert_allclose(w, ref_pi(u, PI_P0, PI_P, PI_R, 0.2), atol=1e-12)


def test_pi_uses_only_first_n_ops() -> None:
    u = np.linspace(0.0, 1.0, 11)
    w = run_pi(u, PI_P0, PI_P, PI_R, 0.0, n_ops=2)
    np.testing.assert_allclose(w, ref_pi(u, PI_P0, PI_P[:2], PI_R[:2], 0.0), atol=1e-12)


# ------------------------------------------------------------------ hysteresis
def euler_hysteresis(
    u_fn: Callable[[float], float],
    du_fn: Callable[[float], float],
    t_end: float,
    n_steps: int,
    alpha: float,
    c: float,
    b1: float,
    w0: float = 0.0,
) -> FloatArray:
    """Explicit Euler on dw/dt = alpha |du/dt| (c u - w) + b1 du/dt, uniform grid."""
    h = t_end / n_steps
    w = np.empty(n_steps + 1)
    w[0] = w0
    wk = w0
    for k in range(n_steps):
        t = k * h
        du = du_fn(t)
        wk += h * (alpha * abs(du) * (c * u_fn(t) - wk) + b1 * du)
        w[k + 1] = wk
    return w


def test_hysteresis_matches_fine_euler_integration() -> None:
    def u_fn(t: float) -> float:
        return 1.2 * math.sin(t) + 0.4 * math.sin(2.7 * t + 0.5)

    def du_fn(t: float) -> float:
        return 1.2 * math.cos(t) + 1.08 * math.cos(2.7 * t + 0.5)

    t_end, n_coarse, refine = 12.0, 1200, 100
    w0 = 0.2
    w_ref = euler_hysteresis(u_fn, du_fn, t_end, n_coarse * refine, w0=w0, **HYST)
    t = np.linspace(0.0, t_end, n_coarse + 1)
    u = np.array([u_fn(x) for x in t])
    w = run_hysteresis(u[1:], w0=w0, u0=u[0], **HYST)
    err = np.abs(w - w_ref[refine::refine])
    assert err.max() < 1e-3


def test_hysteresis_step_solves_the_ode_locally() -> None:
    # (w_k - w_{k-1}) / du -> alpha sgn(du) (c u - w) + b1 as du -> 0
    alpha, c, b1 = 1.3, 3.15, 0.345
    for w_prev, u_prev, du in [(0.4, 0.2, 1e-6), (-1.0, 0.5, -1e-6), (2.0, -0.3, 1e-6)]:
        w = hysteresis_step(w_prev, u_prev, u_prev + du, alpha, c, b1)
        slope = alpha * math.copysign(1.0, du) * (c * u_prev - w_prev) + b1
        assert (w - w_prev) / du == pytest.approx(slope, abs=1e-4)


def test_hysteresis_no_motion_holds() -> None:
    assert hysteresis_step(0.123, 0.7, 0.7, **HYST) == 0.123


def test_hysteresis_asymptotes() -> None:
    # For a long monotone motion w - c u -> +-(b1 - c)/alpha (Su et al. 2000).
    alpha, c, b1 = HYST["alpha"], HYST["c"], HYST["b1"]
    offset = (b1 - c) / alpha
    up = np.linspace(0.0, 12.0, 601)
    w_up = run_hysteresis(up, **HYST)
    assert w_up[-1] - c * up[-1] == pytest.approx(offset, abs=1e-3)
    down = np.linspace(12.0, -12.0, 1201)[1:]
    w_down = run_hysteresis(down, w0=w_up[-1], u0=up[-1], **HYST)
    assert w_down[-1] - c * down[-1] == pytest.approx(-offset, abs=1e-3)
    # closed-form transient: w - c u - offset decays as exp(-alpha |u - u0|)
    k = 100
    expected = offset * (1.0 - math.exp(-alpha * up[k]))
    assert w_up[k] - c * up[k] == pytest.approx(expected, abs=1e-12)
