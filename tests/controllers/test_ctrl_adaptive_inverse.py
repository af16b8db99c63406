"""Adaptive backlash inverse (controllers.adaptive_inverse): equations and closed loop.

The unit tests drive the compiled compensator (``compensate`` then ``adapt``, the
two calls the ATCBAIC kernel makes per tick) and an independent plain-Python
transcription of the module docstring's equations with the same random inputs.
The closed-loop tests build a scenario whose true backlash gaps are twice the
identified ones and compare ``atcbaic-adaptive-inverse`` with ``atcbaic`` (the
fixed identified inverse) on the same seeds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from ctrl_helpers import closed_loop, design_rate

from controllers import ControlContext, make
from controllers.adaptive_inverse import AI_HI, AI_LO, AdaptiveInverseDesign
from controllers.compensator import (
    INV_STATE_SIZE,
    IS_THETA,
    adapt,
    compensate,
    inverse_params,
    inverse_reset,
)
from masenv.simulator.config import ActuatorConfig, Scenario

DT = 0.002
U_MAX = 1.0
EPS = 1e-4
IDENT = ActuatorConfig(kind="backlash", slope=0.9, gap_right=0.2, gap_left=-0.25)


class RefAdaptiveInverse:
    """Plain-Python adaptive inverse, written from the module docstring."""

    def __init__(self, act: ActuatorConfig, design: AdaptiveInverseDesign) -> None:
        m0 = act.slope
        self.theta0 = [m0, m0 * act.gap_right, m0 * act.gap_left]
        self.theta = list(self.theta0)
        s_lo, s_hi = design.slope_bounds
        g_lo, g_hi = design.gap_bounds
        # smallest box holding (m, m B_r, m B_l) for m, B in the factor bounds
        self.lo = [
            m0 * s_lo,
            self.theta0[1] * s_lo * g_lo,
            self.theta0[2] * s_hi * g_hi,
        ]
        self.hi = [
            m0 * s_hi,
            self.theta0[1] * s_hi * g_hi,
            self.theta0[2] * s_lo * g_lo,
        ]
        self.rates = [design.rate_slope, design.rate_gap, design.rate_gap]
        self.leak = design.leak
        self.w_hat = act.w0
        self.u_prev = 0.0
        self.omega = [0.0, 0.0, 0.0]

    def command(self, u_d: float) -> float:
        m, mbr, mbl = self.theta
        if u_d > self.w_hat + EPS:
            u, omega = (u_d + mbr) / m, [0.0, -1.0, 0.0]
        elif u_d < self.w_hat - EPS:
            u, omega = (u_d + mbl) / m, [0.0, 0.0, -1.0]
        else:
            u, omega = self.u_prev, [0.0, 0.0, 0.0]
        u_sat = min(max(u, -U_MAX), U_MAX)
        if u_sat != u or omega == [0.0, 0.0, 0.0]:
            omega = [0.0, 0.0, 0.0]  # hold or saturated: no line assumed, frozen
        else:
            omega[0] = u_sat
        # internal model: backlash with slope m, crossings m B / m
        lo_line, hi_line = m * u_sat - mbr, m * u_sat - mbl
        self.w_hat = min(max(self.w_hat, lo_line), hi_line)
        self.u_prev, self.omega = u_sat, omega
        return u_sat

    def update(self, eta_n: float) -> None:
        for r in range(3):
            dot = self.rates[r] * (
                self.omega[r] * eta_n - self.leak * (self.theta[r] - self.theta0[r])
            )
            th = self.theta[r] + DT * dot
            self.theta[r] = min(max(th, self.lo[r]), self.hi[r])


@pytest.mark.parametrize(
    "design",
    [
        AdaptiveInverseDesign(),
        AdaptiveInverseDesign(rate_slope=0.5, rate_gap=30.0, leak=0.2),
        AdaptiveInverseDesign(rate_slope=5.0, rate_gap=300.0, gap_bounds=(0.0, 2.0)),
    ],
)
def test_compiled_inverse_matches_reference(design: AdaptiveInverseDesign) -> None:
    """compensate + adapt equal the docstring's equations, tick by tick."""
    rng = np.random.default_rng(7)
    par = inverse_params(
        IDENT, enabled=True, eps_inv=EPS, eps_p_factor=0.05, adaptive=design
    )
    state = np.zeros(INV_STATE_SIZE)
    inverse_reset(state, par)
    ref = RefAdaptiveInverse(IDENT, design)
    t = np.arange(3000) * DT
    # a slow sweep with reversals, noise and excursions that saturate
    u_d = 1.2 * np.sin(2.0 * t) * np.sin(0.3 * t) + 0.02 * rng.standard_normal(t.size)
    eta = 0.3 * np.sin(1.3 * t + 0.4) + 0.1 * rng.standard_normal(t.size)
    box_hits = 0
    for k in range(t.size):
        got = compensate(u_d[k], U_MAX, par, 0, state, 0)
        want = ref.command(u_d[k])
        assert got == pytest.approx(want, rel=1e-12, abs=1e-14), f"tick {k}"
        adapt(eta[k], DT, par, 0, state, 0)
        ref.update(eta[k])
        np.testing.assert_allclose(
            state[IS_THETA : IS_THETA + 3], ref.theta, rtol=1e-11, atol=1e-14
        )
        th = state[IS_THETA : IS_THETA + 3]
        assert np.all(th >= np.array(ref.lo) - 1e-15)
        assert np.all(th <= np.array(ref.hi) + 1e-15)
        box_hits += int(np.any(np.isclose(th, ref.lo) | np.isclose(th, ref.hi)))
    # the run moved the estimates (and the fast design reached the box)
    assert not np.allclose(state[IS_THETA : IS_THETA + 3], ref.theta0)
    if design.rate_gap > 100.0:
        assert box_hits > 0


def test_exact_estimates_make_the_inverse_exact() -> None:
    """With theta_hat = true theta the inverse cancels the true backlash (no drift)."""
    par = inverse_params(
        IDENT,
        enabled=True,
        eps_inv=EPS,
        eps_p_factor=0.05,
        adaptive=AdaptiveInverseDesign(),
    )
    state = np.zeros(INV_STATE_SIZE)
    inverse_reset(state, par)
    w = IDENT.w0
    m, b_r, b_l = IDENT.slope, IDENT.gap_right, IDENT.gap_left
    for k in range(2000):
        u_d = 0.6 * np.sin(2.0 * np.pi * k * DT)
        u = compensate(u_d, U_MAX, par, 0, state, 0)
        w_up, w_lo = m * (u - b_r), m * (u - b_l)
        w = w_up if w < w_up else (w_lo if w > w_lo else w)
        assert abs(w - u_d) <= EPS + 1e-12, f"tick {k}"


def test_design_rejects_bad_bounds() -> None:
    with pytest.raises(ValueError, match="slope_bounds"):
        AdaptiveInverseDesign(slope_bounds=(0.0, 2.0))
    with pytest.raises(ValueError, match="gap_bounds"):
        AdaptiveInverseDesign(gap_bounds=(1.5, 2.0))
    with pytest.raises(ValueError, match="rate_gap"):
        AdaptiveInverseDesign(rate_gap=-1.0)


# ------------------------------------------------------------------ closed loop
SEEDS = [0, 1, 2]
SECONDS = 20.0
#: Adaptive inverse within 5 % of the fixed one with exact identified parameters.
EXACT_MARGIN = 1.05


def _gaps_scaled(factor: float) -> Scenario:
    """``default`` at controller rate, true gaps ``factor`` times the identified."""
    scn = design_rate("default", horizon=SECONDS)
    agents = tuple(
        dataclasses.replace(a, actuator=a.actuator.scaled(gap_factor=factor))
        for a in scn.agents
    )
    return scn.replace(agents=agents)


def _exact(scn: Scenario) -> Scenario:
    """``scn`` with the identified actuators equal to the true ones."""
    nominal = tuple(
        dataclasses.replace(nom, actuator=a.actuator)
        for a, nom in zip(scn.agents, scn.nominal, strict=True)
    )
    return scn.replace(nominal=nominal)


def test_wide_gaps_adaptive_beats_fixed_and_stays_in_box() -> None:
    scn = _gaps_scaled(2.0)
    fixed = closed_loop(scn, "atcbaic", SEEDS, SECONDS)
    adaptive = closed_loop(scn, "atcbaic-adaptive-inverse", SEEDS, SECONDS)
    assert adaptive.finite
    assert not adaptive.diverged.any()
    rms_fixed = fixed.rms(SECONDS / 2).mean()
    rms_adaptive = adaptive.rms(SECONDS / 2).mean()
    assert rms_adaptive < rms_fixed, (rms_adaptive, rms_fixed)
    # estimates inside the projection box built from the identified actuators
    ctx = ControlContext.from_scenario(scn)
    ctrl = adaptive.controller
    theta = ctrl.view("inverse")[:, :, IS_THETA : IS_THETA + 3]  # (B, N, 3)
    design = ctrl.adaptive_inverse_design
    for j, nom in enumerate(ctx.nominal):
        box = design.pack(nom.actuator)
        lo, hi = box[AI_LO : AI_LO + 3], box[AI_HI : AI_HI + 3]
        assert np.all(theta[:, j] >= lo - 1e-12)
        assert np.all(theta[:, j] <= hi + 1e-12)
    # (the law cancels the Lyapunov cross term; it does not identify the gaps, so
    # the estimates need not approach the true ones without excitation)


def test_exact_parameters_not_worse_than_fixed() -> None:
    scn = _exact(_gaps_scaled(1.0))
    fixed = closed_loop(scn, "atcbaic", SEEDS, SECONDS)
    adaptive = closed_loop(scn, "atcbaic-adaptive-inverse", SEEDS, SECONDS)
    rms_fixed = fixed.rms(SECONDS / 2).mean()
    rms_adaptive = adaptive.rms(SECONDS / 2).mean()
    assert rms_adaptive <= EXACT_MARGIN * rms_fixed, (rms_adaptive, rms_fixed)


def test_registry_builds_the_adaptive_inverse() -> None:
    ctx = ControlContext.from_scenario(design_rate("default"))
    ctrl = make("atcbaic-adaptive-inverse", ctx)
    assert ctrl.adaptive_inverse_design is not None
    assert make("atcbaic", ctx).adaptive_inverse_design is None
