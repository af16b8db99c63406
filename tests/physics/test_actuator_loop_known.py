"""Actuators inside the plant loop against references written from the equations.

One first-order follower x' = b w(u) (no drift, no delay, no noise), one plant step
per env step. The command u_k = a_k u_max is held over step k; the actuator output
is updated once at the start of the step from the held command (docs/model.md §7) and
held over it, so the plant update is exact: x_{k+1} = x_k + dt b w_k. The
references below are plain Python transcriptions of docs/model.md §3 and of the
gap schedule documented in :class:`masenv.simulator.config.ActuatorConfig`; they never
call
:mod:`masenv.simulator.actuators` or the kernels.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from masenv.scenarios.paper import identified
from masenv.simulator.config import (
    ActuatorConfig,
    AgentConfig,
    GraphConfig,
    Scenario,
    SimConfig,
)
from masenv.simulator.core import BatchedCore

DT = 2e-3
U_MAX = 10.0
GAIN = 1.7
STEPS = 3000  # 6 s
X0 = 0.25


def _command(k: int) -> float:
    """A sweep that reverses often and at several amplitudes (physical units)."""
    t = k * DT
    return 1.8 * math.sin(1.3 * t) + 0.6 * math.sin(7.1 * t + 0.4) * math.cos(0.5 * t)


def _scenario(actuator: ActuatorConfig) -> Scenario:
    agent = AgentConfig(
        name="motor",
        kind="ugv",
        order=1,
        gain=GAIN,
        drift=((),),
        delays=(0.0,),
        x0=(X0,),
        actuator=actuator,
    )
    return Scenario(
        name="actuator-known",
        agents=(agent,),
        nominal=(identified(agent),),
        graph=GraphConfig(adjacency=((0.0,),), pinning=(1.0,)),
        sim=SimConfig(dt=DT, substeps=1, horizon=STEPS * DT, u_max=U_MAX),
    )


def _run_core(actuator: ActuatorConfig) -> tuple[np.ndarray, np.ndarray]:
    core = BatchedCore(_scenario(actuator), 1)
    core.reset([0])
    w, x = [], []
    for k in range(STEPS):
        core.step(np.array([[[_command(k) / U_MAX]]]))
        w.append(core.w[0, 0])
        x.append(core.x[0, 0, 0])
    return np.array(w), np.array(x)


def _run_reference(update: Callable[[int, float], float]) -> tuple[np.ndarray, ...]:
    w_out, x_out = [], []
    x = X0
    for k in range(STEPS):
        w = update(k, _command(k))
        x = x + DT * GAIN * w
        w_out.append(w)
        x_out.append(x)
    return np.array(w_out), np.array(x_out)


# ------------------------------------------------------------ drifting backlash
def _drifting_backlash(
    m: float, b_r: float, b_l: float, drift: float, omega: float
) -> Callable[[int, float], float]:
    """Backlash of docs/model.md §3.1 with B(t_k) = B (1 + drift sin(omega t_k))."""
    state = {"w": 0.0}

    def update(k: int, u: float) -> float:
        scale = 1.0 + drift * math.sin(omega * k * DT)  # t_k: start of plant step k
        w_up = m * (u - b_r * scale)
        w_lo = m * (u - b_l * scale)
        w = state["w"]
        state["w"] = w_up if w < w_up else (w_lo if w > w_lo else w)
        return state["w"]

    return update


def test_gap_drift_follows_the_closed_form_schedule() -> None:
    m, b_r, b_l, drift, omega = 1.2, 0.4, -0.3, 0.5, 3.0
    act = ActuatorConfig(
        kind="backlash",
        slope=m,
        gap_right=b_r,
        gap_left=b_l,
        gap_drift=drift,
        gap_drift_freq=omega,
    )
    w, x = _run_core(act)
    w_ref, x_ref = _run_reference(_drifting_backlash(m, b_r, b_l, drift, omega))
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-11)
    # the schedule is visible: half the drift (or none) gives a different output
    for other in (drift / 2, 0.0):
        w_other, _ = _run_reference(_drifting_backlash(m, b_r, b_l, other, omega))
        assert np.max(np.abs(w_other - w)) > 0.05, other


# ---------------------------------------------------------- Prandtl-Ishlinskii
def _prandtl_ishlinskii(act: ActuatorConfig) -> Callable[[int, float], float]:
    """w = p0 v + sum_i p_i F_{r_i}[v], v = u - c, play states z_i(0) = 0."""
    z = [0.0] * len(act.pi_weights)

    def update(k: int, u: float) -> float:
        v = u - act.pi_center
        for i, r in enumerate(act.pi_thresholds):
            z[i] = min(max(v - r, z[i]), v + r)
        return act.pi_p0 * v + sum(
            p * zi for p, zi in zip(act.pi_weights, z, strict=True)
        )

    return update


def test_prandtl_ishlinskii_actuator_in_the_loop() -> None:
    act = ActuatorConfig(
        kind="pi",
        pi_p0=0.05,
        pi_weights=(0.10, 0.20, 0.30, 0.20, 0.15),
        pi_thresholds=(0.05, 0.10, 0.15, 0.20, 0.25),
        pi_center=0.1,
    )
    w, x = _run_core(act)
    w_ref, x_ref = _run_reference(_prandtl_ishlinskii(act))
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-11)
    assert np.ptp(w) > 1.0  # the sweep drives the operators through their loops


# ------------------------------------------------- backlash-like hysteresis
def _hysteresis_exact(act: ActuatorConfig) -> Callable[[int, float], float]:
    """docs/model.md §3.3: exact solution of w' = a|u'|(c u - w) + B1 u' per step."""
    a, c, b1 = act.hyst_alpha, act.hyst_c, act.hyst_b1
    state = {"w": act.w0, "u": 0.0}  # the held command starts at 0

    def update(k: int, u: float) -> float:
        du = u - state["u"]
        decay = math.exp(-a * abs(du))
        sign = math.copysign(1.0, du) if du != 0.0 else 0.0
        w = c * u - (c * state["u"] - state["w"]) * decay
        w += (b1 - c) / a * sign * (1.0 - decay)
        state["w"], state["u"] = w, u
        return w

    return update


def _hysteresis_ode(act: ActuatorConfig, n: int = 64) -> Callable[[int, float], float]:
    """The same ODE integrated in u (rate-independent: dw/du = a s (c u - w) + B1,
    s = sign(du)) by RK4 with n sub-steps along each step's straight command path."""
    a, c, b1 = act.hyst_alpha, act.hyst_c, act.hyst_b1
    state = {"w": act.w0, "u": 0.0}

    def update(k: int, u: float) -> float:
        u0, w = state["u"], state["w"]
        h = (u - u0) / n
        s = math.copysign(1.0, h) if h != 0.0 else 0.0

        def f(uu: float, ww: float) -> float:
            return a * s * (c * uu - ww) + b1

        for i in range(n):
            ui = u0 + i * h
            k1 = f(ui, w)
            k2 = f(ui + h / 2, w + h / 2 * k1)
            k3 = f(ui + h / 2, w + h / 2 * k2)
            k4 = f(ui + h, w + h * k3)
            w += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        state["w"], state["u"] = w, u
        return w

    return update


@pytest.mark.parametrize("w0", [0.0, 0.2])
def test_hysteresis_actuator_in_the_loop(w0: float) -> None:
    act = ActuatorConfig(
        kind="hysteresis", hyst_alpha=1.0, hyst_c=3.15, hyst_b1=0.345, w0=w0
    )
    w, x = _run_core(act)
    w_ref, x_ref = _run_reference(_hysteresis_exact(act))
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-10)
    # the closed form itself agrees with integrating the differential equation
    w_ode, _ = _run_reference(_hysteresis_ode(act))
    np.testing.assert_allclose(w, w_ode, rtol=0, atol=1e-9)
    assert np.ptp(w) > 1.0
