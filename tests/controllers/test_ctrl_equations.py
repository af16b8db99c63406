"""Known answers for the pieces of the ATCBAIC kernel (T1.x algebra on hand cases)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.atcbaic import (
    AtcbaicParams,
    adapt_weights,
    command_filter_rate,
    compensation_rate,
    consensus_error,
    inverse_gain_step,
    lk_damping_gain,
    observer_rate,
    virtual_control_1,
    virtual_control_i,
)
from controllers.base import BlockLayout
from controllers.compensator import (
    INV_STATE_SIZE,
    compensate,
    inverse_params,
    inverse_reset,
)
from masenv.simulator.actuators import backlash_step
from masenv.simulator.config import ActuatorConfig

finite = st.floats(-50, 50, allow_nan=False)


def test_consensus_error_t1_1() -> None:
    # agent with neighbours y_hat_k = (0.5, -1.0), weights (1, 2), pinned B = 1
    y_hat, y_r = 0.3, 0.2
    H = 1.0 + 2.0 + 1.0
    direct = 1.0 * (y_hat - 0.5) + 2.0 * (y_hat + 1.0) + 1.0 * (y_hat - y_r)
    got = consensus_error(H, 1.0 * 0.5 + 2.0 * -1.0, 1.0, y_hat, y_r)
    assert got == pytest.approx(direct)


def test_virtual_control_1_bracket_t1_6() -> None:
    # c_1 nu_1 is divided by H (docs/model.md §8.11 correction)
    H, B, yd_r, F, c1, nu1, nn1, k1, yt = 2.0, 1.0, 0.5, 0.3, 4.0, 0.1, 0.05, 30.0, 1e-3
    want = (B * yd_r - F - c1 * nu1) / H - nn1 - k1 * yt
    assert virtual_control_1(H, B, yd_r, F, c1, nu1, nn1, k1, yt) == pytest.approx(want)
    # an agent that receives nothing gets no consensus term
    assert virtual_control_1(0.0, 0.0, 0.0, 0.0, c1, 5.0, nn1, k1, yt) == pytest.approx(
        -nn1 - k1 * yt
    )


def test_virtual_control_i_t1_10() -> None:
    got = virtual_control_i(4.0, 0.2, 0.1, 300.0, 1e-3, 2.0, 0.05)
    assert got == pytest.approx(-4.0 * 0.2 - 0.1 - 0.3 + 2.0 - 0.05)


def test_compensated_error_dynamics_cancel() -> None:
    """With (T1.9)/(T1.12)/(T1.17) and the H-correction, eta obeys docs/model.md §8.4.

    Build the nominal eta-dynamics of an n = 3 agent from nu-dynamics and q-rates
    at a random point and check eta_1' = -c eta_1 + H eta_2,
    eta_2' = -c eta_2 + eta_3 - eta_1, eta_3' = -c eta_3 - eta_2.
    """
    rng = np.random.default_rng(3)
    c, H = 4.0, 2.0
    nu = rng.normal(size=3)
    q = rng.normal(size=3)
    vs = rng.normal(size=3)  # varsigma_2, varsigma_3 at positions 1, 2
    alpha = rng.normal(size=3)  # alpha_1, alpha_2 at positions 0, 1
    # nominal nu-dynamics implied by alpha_1 (T1.6) and alpha_2, u_rho (T1.10/14)
    nu1_dot = -c * nu[0] + H * (nu[1] + vs[1] - alpha[0])
    nu2_dot = -c * nu[1] - nu[0] + nu[2] + vs[2] - alpha[1]
    nu3_dot = -c * nu[2] - nu[1]
    q1_dot = compensation_rate(c, q[0], q[1], 0.0, vs[1], alpha[0])
    q2_dot = compensation_rate(c, q[1], q[2], H * q[0], vs[2], alpha[1])
    q3_dot = compensation_rate(c, q[2], 0.0, q[1], 0.0, 0.0)
    eta = np.array([nu[0] - H * q[0], nu[1] - q[1], nu[2] - q[2]])
    eta_dot = np.array([nu1_dot - H * q1_dot, nu2_dot - q2_dot, nu3_dot - q3_dot])
    want = np.array(
        [
            -c * eta[0] + H * eta[1],
            -c * eta[1] + eta[2] - eta[0],
            -c * eta[2] - eta[1],
        ]
    )
    np.testing.assert_allclose(eta_dot, want, atol=1e-12)
    # V = eta_1^2 / (2H) + (eta_2^2 + eta_3^2) / 2 has no cross terms
    v_dot = eta[0] * eta_dot[0] / H + eta[1] * eta_dot[1] + eta[2] * eta_dot[2]
    assert v_dot == pytest.approx(-c * (eta[0] ** 2 / H + eta[1] ** 2 + eta[2] ** 2))


def test_command_filter_step_response() -> None:
    """Euler-discretised T1.5 tracks a step like 1 - exp(-t / iota)."""
    iota, dt = 0.02, 2e-3
    vs, out = 0.0, []
    for _ in range(200):
        vs += dt * command_filter_rate(1.0, vs, iota)
        out.append(vs)
    t = dt * np.arange(1, 201)
    # Euler: (1 - dt/iota)^k; exact: exp(-t/iota); both within 2.5 % of the step
    np.testing.assert_allclose(
        out, 1 - (1 - dt / iota) ** np.arange(1, 201), atol=1e-12
    )
    np.testing.assert_allclose(out, 1 - np.exp(-t / iota), atol=0.025)
    assert out[-1] == pytest.approx(1.0, abs=1e-8)


def test_command_filter_tracks_a_ramp_with_lag_iota() -> None:
    iota, dt, slope = 0.02, 2e-3, 3.0
    vs = 0.0
    for k in range(1000):
        vs += dt * command_filter_rate(slope * k * dt, vs, iota)
    # steady ramp-following error of a first-order lag: slope * iota
    assert slope * 999 * dt - vs == pytest.approx(slope * (iota - dt), rel=1e-6)


@given(
    q=st.floats(0.01, 10),
    eta=finite,
    u=finite,
    lr=st.floats(0, 10),
)
@settings(max_examples=200, deadline=None)
def test_q_hat_stays_in_projection(q: float, eta: float, u: float, lr: float) -> None:
    q0 = 0.5
    lo, hi = q0 / 3, 3 * q0
    got = inverse_gain_step(min(max(q, lo), hi), eta, u, lr, 0.1, q0, lo, hi, 2e-3)
    assert lo <= got <= hi


def test_q_hat_law_t1_16() -> None:
    got = inverse_gain_step(0.4, 0.1, -2.0, 0.02, 0.1, 0.5, -math.inf, math.inf, 1e-3)
    assert got == pytest.approx(0.4 + 1e-3 * 0.02 * (0.2 - 0.1 * (0.4 - 0.5)))


def test_adapt_weights_t1_7() -> None:
    # weights at row[3:5], regressor at row[0:2] (a packed row, other entries kept)
    row = np.array([0.1, 0.9, 7.0, 0.5, -0.2, 8.0])
    adapt_weights(row, 3, 0, 2, 2.0, 5.0, 0.05, 1e-3)
    psi, theta0 = np.array([0.1, 0.9]), np.array([0.5, -0.2])
    want = theta0 + 5e-3 * (2.0 * psi - 0.05 * theta0)
    np.testing.assert_allclose(row[3:5], want)
    np.testing.assert_array_equal(row[[0, 1, 2, 5]], [0.1, 0.9, 7.0, 8.0])


def test_observer_rate() -> None:
    assert observer_rate(1.0, 0.5, 20.0, 0.01) == pytest.approx(1.7)


def test_lk_gain_cap() -> None:
    x = np.array([9.0, 0.0, 0.0, 0.0])  # x_hat at offset 1
    assert lk_damping_gain(3, 1, x, 1, 0.25, 10.0) == pytest.approx(1.5 + 0.25)
    big = np.array([9.0, 100.0, 0.0, 0.0])
    assert lk_damping_gain(3, 2, big, 1, 0.25, 10.0) == 10.0


def test_observer_gains_are_binomial() -> None:
    p = AtcbaicParams()
    assert p.observer_gains(2) == (20.0, 100.0)
    assert p.observer_gains(3) == (30.0, 300.0, 1000.0)
    # (s + w)^n characteristic polynomial: all roots at -w
    roots = np.roots([1.0, *p.observer_gains(4)])
    np.testing.assert_allclose(roots.real, -10.0, atol=1e-2)


def test_block_layout() -> None:
    lay = BlockLayout(("a", "b", "c"), (2, 0, 3))
    assert lay.size == 5
    assert lay.table().tolist() == [[0, 2], [2, 2], [2, 5]]
    with pytest.raises(ValueError, match="unique"):
        BlockLayout(("a", "a"), (1, 1))


def _run_compensator(
    act: ActuatorConfig, u_d: np.ndarray, enabled: bool = True
) -> np.ndarray:
    par = inverse_params(act, enabled=enabled, eps_inv=1e-4, eps_p_factor=0.05)
    state = np.zeros(INV_STATE_SIZE)
    inverse_reset(state, par)
    return np.array([compensate(float(v), 50.0, par, 0, state, 0) for v in u_d])


def test_exact_backlash_inverse_cancels_backlash() -> None:
    """Exact identified parameters: w = u_d after the first move (to 1e-9)."""
    act = ActuatorConfig(kind="backlash", slope=0.9, gap_right=0.4, gap_left=-0.35)
    t = np.arange(0, 10, 2e-3)
    u_d = 1.5 * np.sin(0.7 * t) + 0.3 * np.sin(2.3 * t)
    u = _run_compensator(act, u_d)
    w, out = 0.0, []
    for v in u:
        w = backlash_step(w, v, 0.9, 0.4, -0.35)
        out.append(w)
    np.testing.assert_allclose(np.array(out)[1:], u_d[1:], atol=1e-4 + 1e-9)


def test_compensator_saturates_and_identity_when_disabled() -> None:
    act = ActuatorConfig(kind="backlash", slope=0.85, gap_right=0.3, gap_left=-0.3)
    u = _run_compensator(act, np.array([0.0, 10.0, 100.0, -100.0]))
    assert np.all(np.abs(u) <= 50.0)
    u_id = _run_compensator(act, np.array([0.2, -70.0]), enabled=False)
    np.testing.assert_allclose(u_id, [0.2, -50.0])


def test_pi_compensator_inverts_identified_pi() -> None:
    from masenv.simulator.actuators import pi_step

    act = ActuatorConfig(kind="pi")
    t = np.arange(0, 10, 2e-3)
    u_d = 0.8 * np.sin(0.9 * t)
    u = _run_compensator(act, u_d)
    z = np.zeros(len(act.pi_weights))
    w = [
        pi_step(
            z,
            float(v),
            act.pi_p0,
            np.array(act.pi_weights),
            np.array(act.pi_thresholds),
            act.pi_center,
            len(act.pi_weights),
        )
        for v in u
    ]
    np.testing.assert_allclose(w, u_d, atol=1e-12)
