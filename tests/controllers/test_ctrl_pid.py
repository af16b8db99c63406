"""The consensus PID against answers derived from its continuous definition.

Independent of the kernel's own arithmetic: the dirty derivative is checked
against the analytic step response of the first-order filter
:math:`T_f \\dot e_f = e - e_f` (so a wrong filter rate shows), and the whole law
against a plain-Python consensus PID on a non-symmetric 4-agent graph whose
filter is integrated numerically (scipy) rather than by its closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate

from controllers import ControlContext
from controllers.pid import Pid, PidParams
from masenv.simulator.config import ActuatorConfig, NominalAgent
from masenv.simulator.layout import ObsLayout

DT = 2e-3
U_MAX = 50.0
#: receives-from lists and weights a_jk, pinning b_j of a non-symmetric graph
RECEIVES = {0: [], 1: [0], 2: [1, 3], 3: [0, 2]}
WEIGHTS = {(1, 0): 1.0, (2, 1): 0.7, (2, 3): 1.3, (3, 0): 1.0, (3, 2): 2.0}
PINNED = {0: 1.0, 3: 0.5}
#: a plain-Python float64 reference against float32 observations
RTOL, ATOL = 1e-9, 1e-9


def _context(orders: tuple[int, ...]) -> ControlContext:
    act = ActuatorConfig(kind="none")
    nominal = tuple(
        NominalAgent(kind="ugv", order=n, gain=1.0, actuator=act) for n in orders
    )
    return ControlContext(
        nominal=nominal,
        layout=ObsLayout(max_in_degree=2, message_dim=0),
        dt=DT,
        u_max=U_MAX,
        message_dim=0,
        message_scale=1.0,
    )


def _obs(layout: ObsLayout, y: np.ndarray, y_r: float) -> np.ndarray:
    o = np.zeros((1, y.size, layout.size), dtype=np.float32)
    for j in range(y.size):
        o[0, j, layout.Y] = y[j]
        if j in PINNED:
            o[0, j, layout.LEADER_WEIGHT] = PINNED[j]
            o[0, j, layout.Y_REF] = y_r
        for s, k in enumerate(RECEIVES.get(j, [])):
            o[0, j, layout.neighbour(s)] = WEIGHTS[(j, k)]
            o[0, j, layout.neighbour(s) + 1] = y[k]
    return o


@pytest.mark.parametrize("t_f", [0.05, 0.01])
def test_dirty_derivative_decays_at_the_filter_rate(t_f: float) -> None:
    """A step of size E in e at tick 1: the D term is K_d E exp(-t / T_f) / T_f."""
    params = PidParams(t_f=t_f, backlash_compensation=False)
    ctx = _context((2,))
    ctrl = Pid(ctx, params)
    ctrl.reset(1)
    kp, ki, kd = params.kp[1], params.ki[1], params.kd[1]
    step = 0.25  # e = b_0 (y_r - y) with y_r = 0.25, b_0 = 1, y = 0 after tick 0
    ctrl.act(_obs(ctx.layout, np.zeros(1), 0.0))
    assert ctrl.signal("u_d")[0, 0] == 0.0
    for k in range(1, 150):
        ctrl.act(_obs(ctx.layout, np.zeros(1), step))
        t = (k - 1) * DT  # time since the step reached the filter
        want = kp * step + ki * step * t + kd * step * math.exp(-t / t_f) / t_f
        assert ctrl.signal("u_d")[0, 0] == pytest.approx(want, rel=RTOL, abs=ATOL)


def _f32(v: float) -> float:
    """``v`` as the observation carries it (float32)."""
    return float(np.float32(v))


def _filtered(e_f: float, e: float, t_f: float) -> float:
    """One controller period of T_f de_f/dt = e - e_f, e held: numerically."""
    sol = scipy.integrate.solve_ivp(
        lambda _t, v: (e - v) / t_f, (0.0, DT), [e_f], rtol=1e-12, atol=1e-14
    )
    return float(sol.y[0, -1])


def test_pid_equals_a_plain_reference_on_a_graph() -> None:
    """Orders 1-4 (the gains per order), neighbours, pinning, leader, u = sat(u_d)."""
    orders = (1, 2, 3, 4)
    params = PidParams(backlash_compensation=False)
    ctx = _context(orders)
    ctrl = Pid(ctx, params)
    ctrl.reset(1)
    integral, e_f = np.zeros(4), np.zeros(4)
    for k in range(200):
        t = k * DT
        y = np.sin(0.5 * t + 0.3 * np.arange(4)) + 0.05 * np.arange(4)
        y_r = math.sin(0.5 * t)
        obs = _obs(ctx.layout, y, y_r)
        ctrl.act(obs)
        y32 = obs[0, :, ctx.layout.Y].astype(np.float64)
        yr32 = float(np.float32(y_r))
        for j, n in enumerate(orders):
            xi = _f32(PINNED.get(j, 0.0)) * (y32[j] - yr32)
            xi += sum(_f32(WEIGHTS[(j, m)]) * (y32[j] - y32[m]) for m in RECEIVES[j])
            e = -xi
            if k == 0:
                e_f[j] = e  # no derivative kick at the first tick
            i = n - 1
            u_d = (
                params.kp[i] * e
                + params.ki[i] * integral[j]
                + params.kd[i] * (e - e_f[j]) / params.t_f
            )
            assert ctrl.signal("e")[0, j] == pytest.approx(e, rel=RTOL, abs=ATOL)
            assert ctrl.signal("u_d")[0, j] == pytest.approx(u_d, rel=1e-7, abs=1e-9)
            want_u = min(max(u_d, -U_MAX), U_MAX)
            assert ctrl.signal("u")[0, j] == pytest.approx(want_u, rel=1e-7, abs=1e-9)
            integral[j] += DT * e
            e_f[j] = _filtered(e_f[j], e, params.t_f)


@pytest.mark.parametrize(
    ("kp", "message"),
    [
        ("8844", "expected a sequence of numbers, got '8844'"),  # was (8, 8, 4, 4)
        (8844, "expected a sequence of numbers, got 8844"),
        ((True, 1, 1, 1), "expected numbers, got True"),
        ((10**400, 1, 1, 1), "a value beyond the float range"),
    ],
)
def test_gains_that_are_not_numbers_are_named(kp: object, message: str) -> None:
    """Regression: a string of digits became four gains, anything else a bare
    ``float()`` / ``iter()`` error naming no field."""
    with pytest.raises(ValueError, match=rf"^PidParams\.kp: {message}"):
        PidParams(kp=kp)  # type: ignore[arg-type]
