r"""Compensators composed with the true actuators (docs/model.md §8.9).

Approximate backlash inverse: the bound tested here
------------------------------------------------------
Write each backlash as a scaled, shifted play, w = m z with
z_k = clip(z_{k-1}, u_k - B_r, u_k - B_l), i.e. z = F_r[u - c], r = (B_r - B_l)/2,
c = (B_r + B_l)/2, and likewise w_hat = m_hat z_hat for the compensator's internal
model. Both are driven by the same command u and start at z_0 = z_hat_0 = 0.

1. clip(a, lo, hi) is 1-Lipschitz in (a, lo, hi) jointly in the max-norm, so by
   induction |z_k - z_hat_k| <= |c - c_hat| + |r - r_hat|
   = max(|B_r - B_r_hat|, |B_l - B_l_hat|) =: delta_B.
2. The compensator makes its own model exact up to the dead-band:
   |w_hat_k - u_d,k| <= eps, hence |z_hat_k| <= (|u_d,k| + eps) / m_hat.
3. w - u_d = m (z - z_hat) + (m - m_hat) z_hat + (w_hat - u_d), so

       |w_k - u_d,k| <= m delta_B + |m - m_hat| (|u_d,k| + eps) / m_hat + eps.

The reconstruction's rough form m|B_r - B_r_hat| + |m - m_hat||u| is missing the term
|m - m_hat| max(B_r_hat, -B_l_hat) (z_hat lies in [u - B_r_hat, u - B_l_hat], not at
u); ``test_spec_bound_in_terms_of_u_needs_the_gap_term`` shows the difference.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.inverse import (
    EPS_INV,
    EPS_P_FACTOR,
    backlash_inverse_step,
    hysteresis_inverse,
    pi_inverse_params,
    pi_inverse_step,
)
from masenv.simulator.actuators import backlash_step, hysteresis_step, pi_step
from masenv.simulator.config import ActuatorConfig
from masenv.simulator.types import FloatArray

CFG = ActuatorConfig()
PI_P0 = CFG.pi_p0
PI_P = np.array(CFG.pi_weights)
PI_R = np.array(CFG.pi_thresholds)
N_OPS = PI_P.size

T = np.arange(0.0, 30.0, 0.01)
#: Identification error of slope and gaps (docs/model.md §8.9.2, e = 0.15).
E_ID = 0.15


def close_backlash_loop(
    u_d: FloatArray,
    m: float,
    b_r: float,
    b_l: float,
    m_hat: float,
    b_r_hat: float,
    b_l_hat: float,
    eps: float,
    w0: float = 0.0,
) -> FloatArray:
    """Return (u, w, w_hat) for the compensator followed by the true backlash."""
    u = w_hat = 0.0
    w = w0
    out = np.empty((3, len(u_d)))
    for k, x in enumerate(u_d):
        u, w_hat = backlash_inverse_step(x, w_hat, u, m_hat, b_r_hat, b_l_hat, eps)
        w = backlash_step(w, u, m, b_r, b_l)
        out[:, k] = (u, w, w_hat)
    return out


def close_pi_loop(
    u_d: FloatArray,
    inv_params: tuple[float, FloatArray, FloatArray],
    p0: float,
    p: FloatArray,
    r: FloatArray,
    c: float = 0.0,
) -> FloatArray:
    p0_hat, p_hat, r_hat = inv_params
    z_inv, z_act = np.zeros(N_OPS), np.zeros(N_OPS)
    w = np.empty(len(u_d))
    for k, x in enumerate(u_d):
        u = pi_inverse_step(z_inv, x, p0_hat, p_hat, r_hat, c, N_OPS)
        w[k] = pi_step(z_act, u, p0, p, r, c, N_OPS)
    return w


def smooth_input(seed: int, amplitude: float = 1.5) -> FloatArray:
    """Random sum of three sinusoids with peak amplitude <= ``amplitude``."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.2, 1.0, 3)
    a *= amplitude / a.sum()
    omega = rng.uniform(0.3, 3.0, 3)
    phase = rng.uniform(0.0, 2 * np.pi, 3)
    return (a[:, None] * np.sin(omega[:, None] * T + phase[:, None])).sum(axis=0)


# ---------------------------------------------------------------- backlash
@pytest.mark.parametrize(("m", "b_r", "b_l"), [(1.0, 0.3, -0.3), (1.3, 0.5, -0.2)])
def test_exact_backlash_inverse_reproduces_u_d(
    m: float, b_r: float, b_l: float
) -> None:
    u_d = 1.2 * np.sin(0.8 * T) + 0.3
    # dead-band 0: exact at every sample
    _, w, w_hat = close_backlash_loop(u_d, m, b_r, b_l, m, b_r, b_l, eps=0.0)
    np.testing.assert_array_equal(w, w_hat)  # same model, same command
    np.testing.assert_allclose(w, u_d, rtol=0, atol=1e-9)
    # default dead-band: the only error is the hold inside +-eps near reversals
    _, w, _ = close_backlash_loop(u_d, m, b_r, b_l, m, b_r, b_l, eps=EPS_INV)
    assert np.abs(w - u_d).max() <= EPS_INV + 1e-12


def test_exact_backlash_inverse_synchronises_after_first_reversal() -> None:
    m, b_r, b_l = 1.0, 0.3, -0.3
    u_d = np.sin(T)
    # true output starts at 0.2, the compensator believes 0
    _, w, _ = close_backlash_loop(u_d, m, b_r, b_l, m, b_r, b_l, eps=0.0, w0=0.2)
    first_peak = int(np.argmax(u_d[: int(np.pi / 0.01)]))
    assert abs(w[0] - u_d[0]) > 0.1  # out of sync at the start
    np.testing.assert_allclose(w[first_peak:], u_d[first_peak:], rtol=0, atol=1e-9)


def test_backlash_inverse_commands() -> None:
    m_hat, b_r_hat, b_l_hat = 2.0, 0.4, -0.3
    u, w_hat = backlash_inverse_step(1.0, 0.0, 0.0, m_hat, b_r_hat, b_l_hat, EPS_INV)
    assert u == pytest.approx(1.0 / 2.0 + 0.4)
    assert w_hat == pytest.approx(1.0)
    u, w_hat = backlash_inverse_step(0.2, 1.0, u, m_hat, b_r_hat, b_l_hat, EPS_INV)
    assert u == pytest.approx(0.2 / 2.0 - 0.3)
    assert w_hat == pytest.approx(0.2)
    u2, w_hat2 = backlash_inverse_step(
        0.2 + 0.5 * EPS_INV, w_hat, u, m_hat, b_r_hat, b_l_hat, EPS_INV
    )
    assert u2 == u  # inside the dead-band: hold
    assert w_hat2 == w_hat
    assert backlash_inverse_step(1.0, 0.0, 0.0, 2.0, 0.4, -0.3) == (
        backlash_inverse_step(1.0, 0.0, 0.0, 2.0, 0.4, -0.3, EPS_INV)
    )  # default dead-band


def _approx_bound(
    u_d: FloatArray,
    m: float,
    b_r: float,
    b_l: float,
    m_hat: float,
    b_r_hat: float,
    b_l_hat: float,
    eps: float,
) -> FloatArray:
    delta_b = max(abs(b_r - b_r_hat), abs(b_l - b_l_hat))
    return m * delta_b + abs(m - m_hat) * (np.abs(u_d) + eps) / m_hat + eps


@pytest.mark.parametrize(("m", "b_r", "b_l"), [(1.0, 0.3, -0.3), (1.3, 0.3, -0.2)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_approximate_backlash_inverse_residual_bound(
    m: float, b_r: float, b_l: float, seed: int
) -> None:
    m_hat, b_r_hat, b_l_hat = m * (1 - E_ID), b_r * (1 - E_ID), b_l * (1 - E_ID)
    u_d = smooth_input(seed)
    _, w, _ = close_backlash_loop(u_d, m, b_r, b_l, m_hat, b_r_hat, b_l_hat, EPS_INV)
    res = np.abs(w - u_d)
    bound = _approx_bound(u_d, m, b_r, b_l, m_hat, b_r_hat, b_l_hat, EPS_INV)
    assert np.all(res <= bound + 1e-9)
    assert (res / bound).max() > 0.8  # and it is nearly attained (not vacuous)


def test_spec_bound_in_terms_of_u_needs_the_gap_term() -> None:
    m, b_r, b_l = 1.3, 0.3, -0.2
    m_hat, b_r_hat, b_l_hat = m * (1 - E_ID), b_r * (1 - E_ID), b_l * (1 - E_ID)
    u_d = 1.5 * np.sin(T)
    u, w, _ = close_backlash_loop(u_d, m, b_r, b_l, m_hat, b_r_hat, b_l_hat, EPS_INV)
    res = np.abs(w - u_d)
    delta_b = max(abs(b_r - b_r_hat), abs(b_l - b_l_hat))
    spec = m * abs(b_r - b_r_hat) + abs(m - m_hat) * np.abs(u)
    corrected = (
        spec
        + abs(m - m_hat) * max(b_r_hat, -b_l_hat)
        + m * (delta_b - abs(b_r - b_r_hat))
    )
    assert res.max() > (res - spec).max() > 0.0  # the rough form is exceeded
    assert np.all(res <= corrected + 2 * EPS_INV)


# ---------------------------------------------------------------------- PI
def test_pi_inverse_params_known_values() -> None:
    p0_hat, p_hat, r_hat = pi_inverse_params(PI_P0, PI_P, PI_R)
    s = PI_P0 + np.cumsum(PI_P)
    assert p0_hat == pytest.approx(1 / PI_P0)
    # inverse loading curve has slopes 1/s_i: partial sums of p0_hat, p_hat
    np.testing.assert_allclose(p0_hat + np.cumsum(p_hat), 1 / s, rtol=1e-12)
    # thresholds are the loading curve at r_i
    phi = PI_P0 * PI_R + np.maximum(PI_R[:, None] - PI_R[None, :], 0.0) @ PI_P
    np.testing.assert_allclose(r_hat, phi, rtol=1e-12)
    assert r_hat[0] == pytest.approx(PI_P0 * PI_R[0])
    assert np.all(p_hat < 0)


def test_pi_inverse_params_regularises_zero_p0() -> None:
    p0_hat, _, r_hat = pi_inverse_params(0.0, PI_P, PI_R)
    eps_p = EPS_P_FACTOR * PI_P.sum()
    assert p0_hat == pytest.approx(1 / eps_p)
    assert r_hat[0] == pytest.approx(eps_p * PI_R[0])


@pytest.mark.parametrize(
    ("p0", "weights", "thresholds"),
    [
        (-0.1, PI_P, PI_R),
        (PI_P0, -PI_P, PI_R),
        (PI_P0, PI_P, PI_R[::-1]),
        (PI_P0, PI_P[:3], PI_R),
        (0.0, np.zeros(5), PI_R),
    ],
)
def test_pi_inverse_params_rejects_bad_input(
    p0: float, weights: FloatArray, thresholds: FloatArray
) -> None:
    with pytest.raises(ValueError, match=r"p0|weights|thresholds|zero"):
        pi_inverse_params(p0, weights, thresholds)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("c", [0.0, 0.25])
def test_exact_pi_inverse_reproduces_u_d(seed: int, c: float) -> None:
    u_d = smooth_input(seed)
    w = close_pi_loop(u_d, pi_inverse_params(PI_P0, PI_P, PI_R), PI_P0, PI_P, PI_R, c)
    np.testing.assert_allclose(w, u_d, rtol=0, atol=1e-12)


def test_uniformly_scaled_pi_inverse_gives_pure_gain_error() -> None:
    # Pi_hat = f Pi  =>  Pi[Pi_hat^{-1}[u_d]] = u_d / f exactly (same thresholds).
    f = 1.15
    u_d = smooth_input(7)
    params = pi_inverse_params(f * PI_P0, f * PI_P, PI_R)
    w = close_pi_loop(u_d, params, PI_P0, PI_P, PI_R)
    np.testing.assert_allclose(w, u_d / f, rtol=0, atol=1e-12)


#: +-15 % weight errors with alternating sign, on p0 and each p_i.
WEIGHT_ERRORS = {
    "alt+": np.array([1.15, 0.85, 1.15, 0.85, 1.15]),
    "alt-": np.array([0.85, 1.15, 0.85, 1.15, 0.85]),
}
#: Threshold error of the identified model (-10 %).
THRESHOLD_FACTOR = 0.9


@pytest.mark.parametrize("pattern", sorted(WEIGHT_ERRORS))
@pytest.mark.parametrize("p0_factor", [0.85, 1.0, 1.15])
def test_approximate_pi_inverse_residual_is_small(
    pattern: str, p0_factor: float
) -> None:
    params = pi_inverse_params(
        p0_factor * PI_P0, WEIGHT_ERRORS[pattern] * PI_P, THRESHOLD_FACTOR * PI_R
    )
    worst_max, worst_rms = 0.0, 0.0
    for seed in range(5):
        u_d = smooth_input(seed)  # |u_d| <= 1.5
        res = close_pi_loop(u_d, params, PI_P0, PI_P, PI_R) - u_d
        worst_max = max(worst_max, float(np.abs(res).max()))
        worst_rms = max(worst_rms, float(np.sqrt(np.mean(res**2))))
    # measured: max 0.036-0.058, rms 0.016-0.029 (4 % of |u_d|_max)
    assert worst_max < 0.08
    assert worst_rms < 0.04
    assert worst_max > 1e-3  # the errors really perturb the composition


# -------------------------------------------------------------- hysteresis
def test_hysteresis_inverse_cancels_the_linear_part() -> None:
    c = CFG.hyst_c
    assert hysteresis_inverse(6.3, 3.15) == pytest.approx(2.0)
    # residual w - u_d stays bounded by the hysteretic part |(b1 - c)/alpha| + |w0|
    alpha, b1 = CFG.hyst_alpha, CFG.hyst_b1
    u_d = smooth_input(3, amplitude=4.0)
    w, u_prev = 0.0, 0.0
    res = []
    for x in u_d:
        u = hysteresis_inverse(x, c)
        w = hysteresis_step(w, u_prev, u, alpha, c, b1)
        u_prev = u
        res.append(w - x)
    assert np.abs(res).max() <= abs(b1 - c) / alpha + 1e-12
