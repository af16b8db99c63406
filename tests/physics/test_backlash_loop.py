"""Backlash inside the simulator loop (docs/model.md §3.1, style rule 38)."""

from __future__ import annotations

import dataclasses

import numpy as np

from masenv.simulator.config import ActuatorConfig
from tests.physics.conftest import actuator_ref, get, run_core

STEPS = 200  # 4 s at 0.02 s per env step: more than one period of the command


def _sine_commands(scn, amp: float = 1.2, omega: float = 2.0) -> np.ndarray:
    """Slowly varying u_j(t) = amp sin(omega t + j) (physical), held per env step."""
    t = np.arange(STEPS) * scn.sim.env_dt
    u = amp * np.sin(omega * t[:, None] + np.arange(scn.size)[None, :])
    acts = np.zeros((STEPS, 1, scn.size, 1))
    acts[:, 0, :, 0] = u / scn.sim.u_max
    return acts


def test_backlash_output_stays_in_band_and_matches_reference() -> None:
    """m(u - B_r) <= w <= m(u - B_l) every step, and w follows the band-clip reference.

    The kernel and this check form the band lines with the same float operations
    on the same held u, so the inequality must hold exactly (tolerance 1e-12 only
    guards against a compiler reassociation). The reference clip of the previous
    output into the band is the exact discrete backlash; it must agree exactly
    because each output is one of the two lines or the held value.
    """
    scn = get("default")
    trace = run_core(scn, _sine_commands(scn))
    u, w = trace.u[:, 0], trace.w[:, 0]
    m = np.array([a.actuator.slope for a in scn.agents])
    b_r = np.array([a.actuator.gap_right for a in scn.agents])
    b_l = np.array([a.actuator.gap_left for a in scn.agents])
    lo, hi = m * (u - b_r), m * (u - b_l)
    assert np.all(lo <= w + 1e-12)
    assert np.all(w <= hi + 1e-12)
    for j, agent in enumerate(scn.agents):
        w_ref, prev = [], agent.actuator.w0
        for uk in u[:, j]:
            prev = actuator_ref(agent.actuator, prev, uk)
            w_ref.append(prev)
        np.testing.assert_array_equal(w[:, j], w_ref)
    # the sinusoid exercised every branch: both lines and the dead band (holding)
    on_lo, on_hi = np.isclose(w, lo, atol=1e-12), np.isclose(w, hi, atol=1e-12)
    inside = ~on_lo & ~on_hi
    assert on_lo.any()
    assert on_hi.any()
    assert inside.any()


def test_zero_gap_backlash_is_the_linear_gain() -> None:
    """B_r = B_l = 0: w = m u exactly, at every step."""
    scn = get("default")
    agents = tuple(
        dataclasses.replace(
            a,
            actuator=ActuatorConfig(
                kind="backlash", slope=a.actuator.slope, gap_right=0.0, gap_left=0.0
            ),
        )
        for a in scn.agents
    )
    scn = dataclasses.replace(scn, agents=agents)
    trace = run_core(scn, _sine_commands(scn))
    m = np.array([a.actuator.slope for a in scn.agents])
    assert np.array_equal(trace.w[:, 0], m * trace.u[:, 0])
    assert np.any(m != 1.0)  # UGV-B has m = 0.9: the slope is really applied


def _play(z: float, v: float, r: float) -> float:
    return min(max(v - r, z), v + r)


def test_pi_actuator_in_the_loop_follows_the_equations() -> None:
    """pi-actuator scenario: w_k = p0 v_k + sum_i p_i F_{r_i}[v]_k, v = u - c, each
    play operator advanced once per plant step from the held command (written here
    from docs/model.md §3.2, not from masenv.simulator.actuators)."""
    scn = get("pi-actuator", substeps=3)
    trace = run_core(scn, _sine_commands(scn))
    u = trace.u[:, 0]
    for j, agent in enumerate(scn.agents):
        act = agent.actuator
        z = [0.0] * len(act.pi_weights)
        want = []
        for uk in u[:, j]:
            v = uk - act.pi_center
            for _ in range(scn.sim.substeps):
                z = [
                    _play(zi, v, r) for zi, r in zip(z, act.pi_thresholds, strict=True)
                ]
            want.append(
                act.pi_p0 * v
                + sum(p * zi for p, zi in zip(act.pi_weights, z, strict=True))
            )
        np.testing.assert_allclose(trace.w[:, 0, j], want, rtol=0, atol=1e-14)
    assert np.ptp(trace.w) > 0.5  # the operators moved


def test_hysteresis_actuator_in_the_loop_follows_the_equations() -> None:
    """Su et al. hysteresis, exact per-step solution for a monotone input segment:
    w_k = c u_k - (c u_{k-1} - w_{k-1}) e^{-a|du|} + (B1 - c)/a sgn(du)(1 - e^{-a|du|}).
    """
    base = get("default", substeps=2)
    agents = tuple(
        dataclasses.replace(a, actuator=ActuatorConfig(kind="hysteresis"))
        for a in base.agents
    )
    scn = dataclasses.replace(base, agents=agents)
    trace = run_core(scn, _sine_commands(scn))
    u = trace.u[:, 0]
    for j, agent in enumerate(scn.agents):
        act = agent.actuator
        w, u_prev, want = act.w0, 0.0, []
        for uk in u[:, j]:
            for _ in range(scn.sim.substeps):
                du = uk - u_prev
                if du != 0.0:
                    e = np.exp(-act.hyst_alpha * abs(du))
                    w = (
                        act.hyst_c * uk
                        - (act.hyst_c * u_prev - w) * e
                        + (act.hyst_b1 - act.hyst_c)
                        / act.hyst_alpha
                        * np.sign(du)
                        * (1 - e)
                    )
                u_prev = uk
            want.append(w)
        np.testing.assert_allclose(trace.w[:, 0, j], want, rtol=1e-12, atol=1e-12)
