"""Physics known answers: delay-free plant, linear agents, RK4 order (style rule 37).

Every reference here is independent of :mod:`masenv.simulator.compile` and
:mod:`masenv.simulator.kernels`: the plain-Python RK4 of ``conftest.reference_run``
evaluates
the :class:`~masenv.simulator.config.Term` lists directly (delay-free plants), the
delayed
plant is checked against the method-of-steps reference of ``dde_reference``, linear
agents use :func:`scipy.linalg.expm`, and the order study uses
:func:`scipy.integrate.solve_ivp`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from masenv.simulator.config import ActuatorConfig, Sinusoid, Term
from tests.physics.conftest import (
    actuator_ref,
    agent_rhs,
    const_actions,
    fn,
    get,
    lin,
    make_agent,
    make_scenario,
    reference_run,
    run_core,
)
from tests.physics.dde_reference import DelayedReference

#: Per-agent constant command fractions (u = fraction * u_max = 50): distinct values
#: so an agent-axis mix-up changes the answer.
NOMINAL_FRACTIONS = (0.01, -0.02, 0.015, 0.005, -0.01)


# ------------------------------------------------------- 1. delay-free plant
def test_nominal_matches_independent_rk4() -> None:
    """`nominal` (no delay, no backlash) equals a plain RK4 of eq. (1) to 1e-12.

    300 plant steps (30 env steps of 10 substeps). Both sides run RK4 on the same
    equations with the same dt, so the only admissible difference is floating-point
    rounding of reordered sums: ~1e-16 per step on |x| <= 2, i.e. < 1e-13 after
    300 steps. 1e-12 leaves margin, and any O(dt) scheme difference (e.g. terms
    frozen over the step) is ~1e-4 here. Note `nominal` keeps the paper's terms
    flagged ``delayed`` with tau = 0: x(t - 0) must be the current state.
    """
    scn = get("nominal")
    steps = 30
    acts = const_actions(scn, steps, NOMINAL_FRACTIONS)
    trace = run_core(scn, acts)
    commands = np.repeat(acts[:, 0, :, 0], scn.sim.substeps, axis=0) * scn.sim.u_max
    ref = reference_run(scn, commands)[:: scn.sim.substeps]
    err = np.abs(trace.x[:, 0] - ref).max(axis=(0, 2))
    assert np.all(err < 1e-12), f"max |x - x_ref| per agent: {err}"


def test_default_with_delays_and_backlash_matches_reference() -> None:
    """Full `default` (state delays + backlash) against the method-of-steps reference.

    The backlash is the exact discrete update once per plant step (the band clip of
    ``conftest.actuator_ref``), so its output w is held per plant step and the
    reference (DOP853 with a dense history, ``dde_reference``) integrates the same
    delay equation under that held w. 500 plant steps = 1 s > every delay (<= 0.4 s),
    so the delayed branch is exercised; piecewise-constant random commands of +-1
    (physical) engage the backlash in both directions. Measured ~1e-12; the
    frozen-argument scheme this replaced was ~1e-5 off here.
    """
    scn = get("default", substeps=5)
    steps = 100
    rng = np.random.default_rng(11)
    acts = const_actions(scn, steps, 0.0)
    acts[..., 0] = rng.uniform(-0.02, 0.02, size=acts.shape[:-1])
    trace = run_core(scn, acts)
    commands = np.repeat(acts[:, 0, :, 0], scn.sim.substeps, axis=0) * scn.sim.u_max
    w = np.zeros_like(commands)
    for j, agent in enumerate(scn.agents):
        prev = agent.actuator.w0
        for k, u in enumerate(commands[:, j]):
            prev = actuator_ref(agent.actuator, prev, float(u))
            w[k, j] = prev
    ideal = [
        dataclasses.replace(a, actuator=ActuatorConfig(kind="none")) for a in scn.agents
    ]
    ref = DelayedReference(ideal, w, scn.sim.dt, np.inf)
    err = np.abs(trace.x[:, 0] - ref.at(trace.t[:, 0])).max(axis=(0, 2))
    assert np.all(err < 1e-10), f"max |x - x_ref| per agent: {err}"
    # the commands really drove the backlash onto its right line, and off it
    m = np.array([a.actuator.slope for a in scn.agents])
    on_right = np.isclose(
        trace.w[:, 0], m * (trace.u[:, 0] - [a.actuator.gap_right for a in scn.agents])
    )
    assert on_right.any()
    assert not on_right.all()


def test_default_zero_delay_no_backlash_equals_nominal() -> None:
    """`default` with delays 0 and actuator "none" reproduces `nominal` bit for bit."""
    base = get("default")
    agents = tuple(
        dataclasses.replace(
            a, delays=(0.0,) * a.order, actuator=ActuatorConfig(kind="none")
        )
        for a in base.agents
    )
    stripped = dataclasses.replace(base, agents=agents)
    nominal = get("nominal")
    acts = const_actions(nominal, 40, NOMINAL_FRACTIONS)
    acts[::3, ..., 0] *= -1.0  # non-constant commands
    a, b = run_core(stripped, acts), run_core(nominal, acts)
    for name in ("x", "obs", "rew", "w", "y_meas"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


# ------------------------------------------------------------ 2. linear agents
def _linear_case(order: int):
    """(agent, A, b, c0): x' = A x + e_1 c0 + e_n b u in strict-feedback form."""
    if order == 2:
        a = np.array([[-1.0, 1.0], [0.6, -2.5]])
        drift = [
            [lin(-1.0, 1), Term(coef=0.3, kind="const")],
            [lin(0.6, 1), lin(-2.5, 2)],
        ]
        x0 = (0.5, -0.3)
    else:
        a = np.array([[-1.0, 1.0, 0.0], [0.5, -2.0, 1.0], [-0.4, 0.3, -3.0]])
        drift = [
            [lin(-1.0, 1), Term(coef=0.3, kind="const")],
            [lin(0.5, 1), lin(-2.0, 2)],
            [lin(-0.4, 1), lin(0.3, 2), lin(-3.0, 3)],
        ]
        x0 = (0.5, -0.3, 0.2)
    gain = 2.0
    return make_agent(drift, gain=gain, x0=x0), a, gain, 0.3


def _expm_solution(a, gain, c0, x0, u, ts, sinusoid=None):
    """exp(M t) z0 with z = [x, u, 1, sin(wt + phi), cos(wt + phi)] (exact)."""
    n = a.shape[0]
    m = np.zeros((n + 4, n + 4))
    m[:n, :n] = a
    m[n - 1, n] = gain  # b u on the last equation
    m[0, n + 1] = c0  # constant term on equation 1
    z0 = np.concatenate([x0, [u, 1.0, 0.0, 1.0]])
    if sinusoid is not None:
        amp, om, ph, state = sinusoid
        m[state - 1, n + 2] = amp
        m[n + 2, n + 3] = om  # d/dt sin = w cos
        m[n + 3, n + 2] = -om  # d/dt cos = -w sin
        z0[n + 2 :] = (math.sin(ph), math.cos(ph))
    return np.array([expm(m * t) @ z0 for t in ts])[:, :n]


@pytest.mark.parametrize("order", [2, 3])
def test_linear_agent_matches_expm(order: int) -> None:
    """Linear agent, constant input: RK4 equals exp(M t) z0 to 1e-9 over 2 s.

    RK4's global error for x' = M x is ~ T dt^4 |lambda|^5 / 120 with |lambda| <= 3.5,
    dt = 2e-3: ~1e-10 at worst (measured ~1e-12); a first-order slip anywhere (input
    gain, constant term, stage weights) would be >= 1e-6.
    """
    agent, a, gain, c0 = _linear_case(order)
    scn = make_scenario([agent], dt=2e-3, substeps=10, horizon=2.0)
    u = 1.0
    trace = run_core(scn, const_actions(scn, 100, u / scn.sim.u_max))
    ref = _expm_solution(a, gain, c0, np.array(agent.x0), u, trace.t[:, 0])
    err = np.abs(trace.x[:, 0, 0, :order] - ref).max()
    assert err < 1e-9


def test_sinusoidal_disturbance_on_state_two_matches_expm() -> None:
    """A single Sinusoid on x_2 of a linear 3rd-order agent equals the expm answer.

    The disturbance is an exact linear oscillator appended to the state, so the
    reference is exact; tolerance as in the linear test. A disturbance applied to
    the wrong state, with the wrong phase, or sampled at the wrong RK4 stage times
    (an O(dt) error ~1e-4 here) fails.
    """
    agent, a, gain, c0 = _linear_case(3)
    amp, om, ph = 0.4, 3.0, 0.7
    agent = dataclasses.replace(
        agent, disturbances=(Sinusoid(state=2, amplitude=amp, freq=om, phase=ph),)
    )
    scn = make_scenario([agent], dt=2e-3, substeps=10, horizon=2.0)
    u = -0.5
    trace = run_core(scn, const_actions(scn, 100, u / scn.sim.u_max))
    ts = trace.t[:, 0]
    ref = _expm_solution(a, gain, c0, np.array(agent.x0), u, ts, (amp, om, ph, 2))
    assert np.abs(trace.x[:, 0, 0, :3] - ref).max() < 1e-9
    undisturbed = _expm_solution(a, gain, c0, np.array(agent.x0), u, ts)
    assert np.abs(ref - undisturbed).max() > 1e-2  # the disturbance matters


# ------------------------------------------------------------------ 3. RK4 order
def _smooth_agent(flag_delayed: bool):
    """Smooth nonlinear 3rd-order agent; ``flag_delayed``: factors delayed, tau = 0."""
    d = flag_delayed
    return make_agent(
        [
            [fn("sin", 0.5, 1, d)],
            [lin(-0.8, 2), fn("xabsx", -0.3, 2), fn("tanh", 0.6, 1, d)],
            [
                lin(-2.0, 3),
                Term(coef=0.4, kind="sin", state=1, kind2="tanh", state2=3, delayed2=d),
                fn("cos", 0.3, 2, d),
            ],
        ],
        gain=3.0,
        x0=(0.2, 0.5, -0.3),
        disturbances=(Sinusoid(state=2, amplitude=0.5, freq=3.0, phase=0.2),),
    )


def _order_ratios(agent, horizon=2.0, dts=(0.04, 0.02, 0.01, 0.005)):
    u = 1.0

    def f(t, x):
        return agent_rhs(agent, x, x, u, t)

    sol = solve_ivp(
        f, (0.0, horizon), np.array(agent.x0), method="DOP853", rtol=1e-13, atol=1e-14
    )
    assert sol.success
    errs = []
    for dt in dts:
        scn = make_scenario([agent], dt=dt, substeps=1, horizon=horizon)
        steps = round(horizon / dt)
        trace = run_core(scn, const_actions(scn, steps, u / scn.sim.u_max))
        assert trace.t[-1, 0] == pytest.approx(horizon)
        # x|x| is only C^1 at 0: the order study needs x_2 > 0 throughout
        assert trace.x[:, 0, 0, 1].min() > 0.1
        errs.append(np.abs(trace.x[-1, 0, 0] - sol.y[:, -1]).max())
    errs = np.array(errs)
    return errs, errs[:-1] / errs[1:]


def test_rk4_error_falls_16x_per_halving() -> None:
    """Smooth delay-free agent (sin/tanh/x|x|/product terms, t-dependent disturbance).

    Global RK4 error ~ C dt^4: ratio 16 per halving, [12, 20] allows the
    pre-asymptotic drift (measured 16.1-16.3). Errors span 1e-7 .. 2e-11, all far
    above the DOP853 reference error (~1e-13). A disturbance sampled at the wrong
    stage time or a wrong stage weight degrades the ratio to ~2-4.
    """
    errs, ratios = _order_ratios(_smooth_agent(flag_delayed=False))
    assert errs[-1] > 1e-12, errs  # still above the reference's own error
    assert np.all((ratios >= 12) & (ratios <= 20)), (errs, ratios)


def test_rk4_order_with_zero_delay_terms() -> None:
    """The same agent with its factors flagged ``delayed`` but tau = 0 is the same ODE.

    x(t - 0) = x(t), so the plant must still be fourth-order accurate. (Freezing a
    zero-delay argument over the RK4 step makes it first order: ratio ~2.)
    """
    errs, ratios = _order_ratios(_smooth_agent(flag_delayed=True))
    assert np.all((ratios >= 12) & (ratios <= 20)), (errs, ratios)
