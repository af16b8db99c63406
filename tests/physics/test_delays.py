"""State delays at fourth order: Hermite history, method of steps, breaking points.

The reference is :class:`tests.physics.dde_reference.DelayedReference` (scipy DOP853
with the method of steps and a dense history, written from the term lists); the
simulator runs with the input held on the same 2 ms grid at every dt, so all runs
integrate the same delay differential equation and the reference serves all of them.
Measured numbers quoted below come from these tests on the dev machine.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from masenv import scenarios
from masenv.simulator.core import BatchedCore
from masenv.simulator.history import hermite_taps, ring_size, snap_lag, taps
from tests.physics.conftest import agent_rhs, fn, lin, make_agent, make_scenario
from tests.physics.dde_reference import DelayedReference

#: Hold period of the input, the coarsest plant step of every order study (s).
HOLD = 2e-3
DTS = (2e-3, 1e-3, 5e-4)


def _held_sine(n_agents: int, steps: int, amp: float = 1.0) -> np.ndarray:
    """Smooth commands u_j(t_k) = A_j sin(omega_j t_k + 0.3) on the hold grid."""
    t = np.arange(steps) * HOLD
    a = amp * np.array([1.0, -0.8, 0.6, 0.5, -0.7])[:n_agents]
    om = np.array([0.7, 1.1, 0.5, 1.3, 0.9])[:n_agents]
    return a[None, :] * np.sin(om[None, :] * t[:, None] + 0.3)


def _simulate(scn, commands: np.ndarray, dt: float, seed: int = 0):
    """Run ``scn`` at plant step ``dt`` (substeps 1), the command held per HOLD.

    Returns the core and the states (K, N, n) / times (K,) at the hold grid.
    """
    rep = round(HOLD / dt)
    assert abs(rep * dt - HOLD) < 1e-15
    run = scn.replace(
        sim=dataclasses.replace(
            scn.sim, dt=dt, substeps=1, horizon=HOLD * len(commands)
        )
    )
    core = BatchedCore(run, 1)
    core.reset([seed])
    xs, ts = [], []
    act = np.zeros((1, run.size, 1))
    for u in commands:
        act[0, :, 0] = u / run.sim.u_max
        for _ in range(rep):
            core.step(act)
        xs.append(core.x[0].copy())
        ts.append(core.t[0])
    return core, np.array(xs), np.array(ts)


def _errors(agents, commands, u_max=50.0, delays=None, break_level=4, scn=None):
    """Max |x - x_ref| at DTS for a scenario of ``agents`` (or ``scn``)."""
    if scn is None:
        scn = make_scenario(agents, dt=HOLD, substeps=1, horizon=1.0)
    ref = DelayedReference(
        scn.agents, commands, HOLD, u_max, delays=delays, break_level=break_level
    )
    errs = []
    for dt in DTS:
        _, xs, ts = _simulate(scn, commands, dt)
        errs.append(np.abs(xs - ref.at(ts)).max())
    errs = np.array(errs)
    return errs, np.log2(errs[:-1] / errs[1:])


# ----------------------------------------------------------- history weights
@pytest.mark.parametrize(
    ("lag", "c", "theta", "offset"),
    [
        (37.0, 0.0, 0.0, -37),  # on the grid: an exact shift
        (37.0, 0.5, 0.5, -37),  # midpoint of a stored interval
        (37.0, 1.0, 0.0, -36),
        (37.25, 0.0, 0.75, -38),
        (0.3, 0.0, 0.7, -1),  # sub-step: the last completed interval ...
        (0.3, 1.0, 1.7, -1),  # ... extrapolated into the step being taken
    ],
)
def test_hermite_taps_reproduce_any_cubic(
    lag: float, c: float, theta: float, offset: int
) -> None:
    """Cubic Hermite weights are exact for cubics, inside and beyond the interval.

    x(s) = 1 - 2 s + 0.5 s^2 + 0.3 s^3 sampled on a grid of step h with exact
    derivatives: the weighted sum must equal x(t_k + c h - L h) to rounding.
    """
    h, k = 0.1, 50

    def x(s: float) -> float:
        return 1.0 - 2.0 * s + 0.5 * s * s + 0.3 * s**3

    def dx(s: float) -> float:
        return -2.0 + s + 0.9 * s * s

    o, w = hermite_taps(lag, c, h)
    assert o == offset
    m = k + o
    got = w @ [x(m * h), dx(m * h), x((m + 1) * h), dx(m * h + h)]
    assert got == pytest.approx(x((k + c - lag) * h), rel=1e-13, abs=1e-13)
    assert (got - x(m * h)) != 0.0 or theta == 0.0
    if theta == 0.0:
        assert w.tolist() == [1.0, 0.0, 0.0, 0.0]


def test_decimal_delays_snap_to_the_grid() -> None:
    """tau = 0.043 s at dt = 1e-3 is 42.99999... steps in binary: a shift of 43."""
    assert snap_lag(0.043 / 1e-3) == 43.0
    assert snap_lag(37.5 + 1e-12) == 37.5
    assert snap_lag(37.3) == 37.3
    offs, wts = taps(np.array([0.043 / 1e-3]), 1e-3)
    assert offs.tolist() == [[-43, -43, -42]]
    assert wts[0, 0].tolist() == [1.0, 0.0, 0.0, 0.0]
    assert ring_size(43.0) == 46


def test_history_holds_states_and_one_sided_derivatives() -> None:
    """Slot m holds x_m, the step's k1 = f(t_m^+) and k4 (~ f(t_{m+1}^-)).

    Agent x' = b w + c x(t - tau), on-grid tau: k1 of step m is b w_m + c x_{m-L}
    and k4 is b w_m + c x_{m+1-L}, both exactly (computed here from the recorded
    states, not from the kernel).
    """
    dt, lag, b, c = 2.0**-9, 20, 1.5, -2.0
    agent = make_agent(
        [[lin(c, 1, delayed=True)]], gain=b, delays=(lag * dt,), x0=(0.7,)
    )
    scn = make_scenario([agent], dt=dt, substeps=1, horizon=10.0)
    core = BatchedCore(scn, 1)
    core.reset([0])
    size = core.hist.shape[0]
    assert size == ring_size(lag)
    xs, us, ticks = [0.7], [], []
    rng = np.random.default_rng(3)
    for _ in range(3 * size):
        u = rng.uniform(-0.05, 0.05)
        ticks.append(core.tick)
        core.step(np.full((1, 1, 1), u))
        xs.append(core.x[0, 0, 0])
        us.append(u * scn.sim.u_max)
    hd0, hd1 = core._env_major(core._hd0), core._env_major(core._hd1)
    for m in range(len(us) - size + 2, len(us)):
        slot = ticks[m] % size
        assert core.hist[(ticks[m] + 1) % size, 0, 0] == xs[m + 1]
        past = xs[m - lag] if m >= lag else 0.7
        assert hd0[slot, 0, 0] == pytest.approx(b * us[m] + c * past, rel=1e-15)
        # k4 = f(t_{m+1}^-): exact here, since f reads only the delayed state
        left = b * us[m] + c * (xs[m + 1 - lag] if m + 1 >= lag else 0.7)
        assert hd1[slot, 0, 0] == pytest.approx(left, rel=1e-15)


# ------------------------------------------------- fourth order on the grid
@pytest.fixture(scope="module")
def no_backlash_10s():
    """`no-backlash` (paper delays 0.1-0.4 s, on every grid), 10 s, reference.

    Takes ~30 s: 5000 DOP853 segments (the input changes every 2 ms).
    """
    scn = scenarios.get("no-backlash")
    commands = _held_sine(scn.size, round(10.0 / HOLD))
    ref = DelayedReference(scn.agents, commands, HOLD, scn.sim.u_max)
    errs = []
    for dt in DTS:
        _, xs, ts = _simulate(scn, commands, dt)
        errs.append(np.abs(xs - ref.at(ts)).max(axis=(0, 2)))
    return np.array(errs)  # (dt, agent)


def test_no_backlash_state_error_below_1e8(no_backlash_10s) -> None:
    """Accuracy target: max |x_env - x_ref| <= 1e-8 over 10 s at dt = 2 ms.

    Measured 2.5e-11 (QUAD-A; the frozen-argument scheme this replaces: 3.4e-4).
    """
    err = no_backlash_10s[0]
    assert err.max() <= 1e-8, err


def test_no_backlash_converges_at_fourth_order(no_backlash_10s) -> None:
    """Error ratio per halving of dt >= 2^3.5 (measured 16.1 and 15.9: order 4.0).

    The max over agents is dominated by the quadrotor channels; UGV-A/B carry
    x|x| terms, only C^1 where x_2 changes sign, so RK4 loses order there (their
    errors stay below the quadrotors' at every dt).
    """
    worst = no_backlash_10s.max(axis=1)
    orders = np.log2(worst[:-1] / worst[1:])
    assert np.all(orders >= 3.5), (worst, orders)


def test_scalar_delay_on_grid_matches_reference() -> None:
    """Two states, delays on every grid: rounding-level agreement at each dt."""
    agent = make_agent(
        [
            [fn("sin", 0.5, 1, True)],
            [lin(-1.0, 2), lin(0.6, 2, True), fn("tanh", 0.4, 1, True)],
        ],
        gain=2.0,
        delays=(0.3, 0.2),
        x0=(0.4, -0.2),
    )
    errs, _ = _errors([agent], _held_sine(1, 1000))
    assert errs.max() < 1e-12, errs


# ---------------------------------------------- off the grid, sub-step, spread
def _two_state(d1: float, d2: float):
    return make_agent(
        [
            [fn("sin", 0.5, 1, True)],
            [lin(-1.0, 2), lin(0.6, 2, True), fn("tanh", 0.4, 1, True)],
        ],
        gain=2.0,
        delays=(d1, d2),
        x0=(0.4, -0.2),
    )


def test_off_grid_delays_second_order_from_the_breaking_points() -> None:
    """tau off the grid: the RK4 step that contains t = tau integrates a kinked
    right-hand side (the constant initial history makes dx/dt jump at t = 0), a
    local O(dt^2) error that the scheme does not remove (steps are not split).

    Measured errors 1.5e-8, 6.6e-9, 4.6e-9 at 2, 1, 0.5 ms: the kink's position in
    its step changes with dt, so the ratios scatter around the O(dt^2) trend. The
    error appears at t = tau and stays flat afterwards (checked by the reference).
    Bounds: 3e-8 at 2 ms, and no growth as dt halves.
    """
    errs, _ = _errors([_two_state(0.2071, 0.1313)], _held_sine(1, 1000))
    assert errs[0] < 3e-8, errs
    assert np.all(errs[1:] <= errs[:-1]), errs


def test_sub_step_delays_extrapolate_the_last_interval() -> None:
    """0 < tau < dt: stage arguments inside the current step come from the last
    completed interval, extrapolated. Where the actuator output jumps (every plant
    step here) the extrapolation of x_n carries that jump: measured 2.2e-6, 3.7e-7,
    3.0e-8 (orders 2.6, 3.6) for a sub-step delay on the last state, 7.6e-9,
    1.5e-9, 1.3e-10 (orders 2.4, 3.5) on the first state.
    """
    last, o_last = _errors([_two_state(0.2, 0.0003)], _held_sine(1, 1000))
    first, o_first = _errors([_two_state(0.0003, 0.2)], _held_sine(1, 1000))
    assert last[0] < 5e-6, last
    assert first[0] < 2e-8, first
    assert np.all(o_last > 2.0), (last, o_last)
    assert np.all(o_first > 2.0), (first, o_first)


def test_delay_spread_uses_each_envs_realised_delays() -> None:
    """delay_spread > 0: every env follows the reference at its own delays."""
    agent = _two_state(0.3, 0.2)
    scn = make_scenario([agent], dt=HOLD, substeps=1, horizon=1.0, delay_spread=0.4)
    commands = _held_sine(1, 250)
    seeds = [5, 6, 7]
    core = BatchedCore(scn, len(seeds))
    core.reset(seeds)
    act = np.zeros((len(seeds), 1, 1))
    xs = []
    for u in commands:
        act[:, 0, 0] = u[0] / scn.sim.u_max
        core.step(act)
        xs.append(core.x.copy())
    xs = np.array(xs)
    lags = core.lags
    assert len({tuple(r) for r in lags}) == len(seeds)  # distinct realisations
    for b in range(len(seeds)):
        delays = [tuple(lags[b] * scn.sim.dt)]
        assert np.all(np.abs(lags[b] / [150.0, 100.0] - 1.0) <= 0.4)
        ref = DelayedReference(scn.agents, commands, HOLD, 50.0, delays=delays)
        err = np.abs(xs[:, b] - ref.at(np.arange(1, len(commands) + 1) * HOLD))
        assert err.max() < 3e-8, (b, err.max())


def test_zero_delay_reads_the_current_stage_state() -> None:
    """A factor flagged delayed with tau = 0 is the delay-free ODE at every stage."""
    agent = make_agent(
        [[fn("sin", 0.5, 1, True)], [lin(-1.0, 2), lin(0.6, 2, True)]],
        gain=2.0,
        delays=(0.0, 0.0),
        x0=(0.4, -0.2),
    )
    free = dataclasses.replace(
        agent, drift=([fn("sin", 0.5, 1)], [lin(-1.0, 2), lin(0.6, 2)])
    )
    commands = _held_sine(1, 200)
    scn_a = make_scenario([agent], dt=HOLD, substeps=1, horizon=1.0)
    scn_b = make_scenario([free], dt=HOLD, substeps=1, horizon=1.0)
    _, xa, _ = _simulate(scn_a, commands, HOLD)
    _, xb, _ = _simulate(scn_b, commands, HOLD)
    assert np.array_equal(xa, xb)
    core = BatchedCore(scn_a, 1)
    assert core.hist.shape[1] == 0  # no state needs a history


def test_reference_itself_resolves_the_delays() -> None:
    """Guard: the reference differs from the same plant without delays by >> 1e-8,
    and its right-hand side is the term list's (a sanity check of the harness)."""
    agent = _two_state(0.3, 0.2)
    commands = _held_sine(1, 250)
    ref = DelayedReference([agent], commands, HOLD, 50.0)
    none = DelayedReference(
        [dataclasses.replace(agent, delays=(0.0, 0.0))], commands, HOLD, 50.0
    )
    t = np.array([0.5])
    assert np.abs(ref.at(t) - none.at(t)).max() > 1e-3
    x = np.array([0.1, 0.2])
    f = agent_rhs(agent, x, x, 1.0, 0.0)
    assert f[1] == pytest.approx(-0.2 + 0.6 * 0.2 + 0.4 * np.tanh(0.1) + 2.0)
