"""State-delay buffer and the frozen-argument method of steps (method-spec 2.1, 6)."""

from __future__ import annotations

import bisect
import itertools

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from masenv.core import BatchedCore
from masenv.kernels import ring_read
from tests.physics.conftest import (
    const_actions,
    lin,
    make_agent,
    make_scenario,
    run_core,
)

#: A power-of-two plant step: d * DT_EXACT is exact in binary, so tau / dt == d.
DT_EXACT = 2.0**-9


# ------------------------------------------------------------ ring buffer itself
def _hand_ring(size: int = 7, tick: int = 12) -> np.ndarray:
    """Ring (B=2, H=size, N=2, n=3) with slot (t % H) holding v(t) for t <= tick."""
    ring = np.full((2, size, 2, 3), np.nan)
    for t in range(tick - size + 1, tick + 1):
        for b in range(2):
            for j in range(2):
                for i in range(3):
                    ring[b, t % size, j, i] = _v(t, b, j, i)
    return ring


def _v(t: int, b: int, j: int, i: int) -> float:
    """Small integers, so interpolation with binary fractions is exact."""
    return float(t * t + 10 * b + 100 * j + 1000 * i)


@pytest.mark.parametrize("lag", [0, 1, 3, 6])
def test_ring_read_integer_lag_is_exact_shift(lag: int) -> None:
    ring, tick = _hand_ring(), 12
    for b in range(2):
        for j in range(2):
            for i in range(3):
                assert ring_read(ring, b, tick, float(lag), j, i) == _v(
                    tick - lag, b, j, i
                )


def test_ring_read_wraps_around_slot_zero() -> None:
    """tick - lag < 0 must wrap modulo H (Python % semantics inside numba)."""
    size, tick = 5, 2
    ring = _hand_ring(size=size, tick=tick)
    for lag in range(size):
        assert ring_read(ring, 1, tick, float(lag), 1, 2) == _v(tick - lag, 1, 1, 2)


@pytest.mark.parametrize("lag", [0.25, 0.5, 2.75, 5.5])
def test_ring_read_fractional_lag_interpolates_linearly(lag: float) -> None:
    """x(t_k - l dt) = (1 - phi) x_{k - floor(l)} + phi x_{k - floor(l) - 1}.

    With integer samples and binary fractions phi the answer is exact.
    """
    ring, tick = _hand_ring(), 12
    whole, phi = int(lag), lag - int(lag)
    for i in range(3):
        want = (1 - phi) * _v(tick - whole, 0, 1, i) + phi * _v(
            tick - whole - 1, 0, 1, i
        )
        assert ring_read(ring, 0, tick, lag, 1, i) == want


def test_ring_read_of_a_linear_signal_is_exact_at_any_lag() -> None:
    """Linear interpolation reproduces a ramp exactly (to rounding) at any lag."""
    size, tick = 9, 40
    ring = np.zeros((1, size, 1, 1))
    for t in range(tick - size + 1, tick + 1):
        ring[0, t % size, 0, 0] = 3.0 * t + 1.0
    for lag in np.linspace(0.0, size - 2.0, 37):
        got = ring_read(ring, 0, tick, float(lag), 0, 0)
        assert got == pytest.approx(3.0 * (tick - lag) + 1.0, rel=1e-14, abs=1e-13)


# ------------------------------------------------------ delay inside the plant
def _delayed_scalar(tau: float, dt: float, c: float = -2.0, gain: float = 1.5):
    """Order 1: x' = b w + c x(t - tau); the RHS does not depend on the current x."""
    agent = make_agent([[lin(c, 1, delayed=True)]], gain=gain, delays=(tau,), x0=(0.7,))
    return make_scenario([agent], dt=dt, substeps=1, horizon=10.0, state_delay_max=0.5)


def _method_of_steps(x0, c, gain, u, lag, steps, dt=DT_EXACT) -> np.ndarray:
    """x_{k+1} = x_k + dt (b u + c xd_k), xd_k = x at grid index k - lag (interpolated).

    RK4 of an RHS that is constant over the step is exactly this Euler-like update.
    The history before t = 0 is the constant x0.
    """
    xs = [x0]
    for k in range(steps):
        pos = k - lag
        if pos <= 0:
            xd = x0
        else:
            lo = int(np.floor(pos))
            phi = pos - lo
            xd = xs[lo] if phi == 0 else (1 - phi) * xs[lo] + phi * xs[lo + 1]
        xs.append(xs[-1] + dt * (gain * u + c * xd))
    return np.array(xs)


DT = DT_EXACT


@pytest.mark.parametrize("lag", [37.0, 37.25, 0.5, 200.0])
def test_plant_delay_matches_discrete_method_of_steps(lag: float) -> None:
    """x' = b u + c x(t - tau) reproduces the frozen-argument recursion.

    Same arithmetic up to the order of the RK4 stage sum, so only rounding separates
    the two: a few ulp per step, |x| < 3, 400 steps -> < 1e-13; 1e-12 is the bound.
    A one-step shift of the delay would change x by ~1e-3.
    """
    c, gain, u = -2.0, 1.5, 1.0
    scn = _delayed_scalar(lag * DT, DT, c, gain)
    steps = 400
    trace = run_core(scn, const_actions(scn, steps, u / scn.sim.u_max))
    ref = _method_of_steps(0.7, c, gain, u, lag, steps)
    assert np.abs(trace.x[:, 0, 0, 0] - ref).max() < 1e-12
    shifted = _method_of_steps(0.7, c, gain, u, lag + 1.0, steps)
    assert np.abs(ref - shifted).max() > 1e-6  # the test can see a one-step slip


def test_decimal_delay_is_a_shift_to_rounding() -> None:
    """tau = 0.043 s at dt = 1e-3: tau/dt = 42.999... in binary, still x_{k-43}.

    The kernel interpolates with phi ~ 1 - 1e-14, i.e. a 1e-14 relative weight on
    the neighbour sample: indistinguishable from the exact shift at 1e-12.
    """
    c, gain, u = -2.0, 1.5, 1.0
    scn = _delayed_scalar(0.043, 1e-3, c, gain)
    trace = run_core(scn, const_actions(scn, 300, u / scn.sim.u_max))
    ref = _method_of_steps(0.7, c, gain, u, 43.0, 300, dt=1e-3)
    assert np.abs(trace.x[:, 0, 0, 0] - ref).max() < 1e-12


def test_history_ring_holds_the_last_states() -> None:
    """After each plant step, ring slot (tick - m) % H holds the state m steps ago."""
    scn = _delayed_scalar(37 * DT, DT)
    core = BatchedCore(scn, 1)
    core.reset(seeds=[0])
    size = core.hist.shape[1]
    xs = [core.x[0, 0, 0]]
    for _ in range(size + 5):
        core.step(np.full((1, 1, 1), 0.02))
        xs.append(core.x[0, 0, 0])
    for m in range(size):
        assert core.hist[0, (core.tick - m) % size, 0, 0] == xs[-1 - m]


def test_realized_spread_delay_is_used() -> None:
    """With delay_spread > 0 the plant follows the recursion at the realized delay."""
    c, gain, u = -2.0, 1.5, 1.0
    tau = 100 * DT
    agent = make_agent([[lin(c, 1, delayed=True)]], gain=gain, delays=(tau,), x0=(0.7,))
    scn = make_scenario([agent], dt=DT, substeps=1, horizon=10.0, delay_spread=0.5)
    core = BatchedCore(scn, 1)
    trace = run_core(
        scn, const_actions(scn, 400, u / scn.sim.u_max), seeds=[5], core=core
    )
    lag = float(core.dly[0, 0, 0])
    assert 50.0 <= lag <= 150.0
    assert lag != 100.0
    ref = _method_of_steps(0.7, c, gain, u, lag, 400)
    assert np.abs(trace.x[:, 0, 0, 0] - ref).max() < 1e-12


# --------------------------------------------------- continuous-time reference
A1, TAU1 = -0.5, 0.3  # x1' = x2 + A1 x1(t - TAU1)
B2, C2, TAU2 = -1.0, -0.6, 0.2  # x2' = b u + B2 x2 + C2 x2(t - TAU2)
GAIN, U, X0 = 1.0, 1.0, (0.5, -0.2)
HORIZON = 3.0


def _dde_reference():
    """Method of steps with solve_ivp between breakpoints m TAU1 + n TAU2.

    Segments are <= 0.1 s <= min(tau), so every delayed argument lies in an
    already-solved segment (or the constant history x0); derivative kinks of the
    solution sit on segment ends, so DOP853 converges at full order in each piece.
    """
    bps = sorted(
        {
            round(m * TAU1 + n * TAU2, 12)
            for m in range(int(HORIZON / TAU1) + 1)
            for n in range(int(HORIZON / TAU2) + 1)
            if m * TAU1 + n * TAU2 <= HORIZON
        }
        | {HORIZON}
    )
    starts: list[float] = []
    sols = []

    def hist(t: float) -> np.ndarray:
        if t <= 0.0:
            return np.array(X0)
        s = max(bisect.bisect_right(starts, t) - 1, 0)
        return sols[s].sol(t)

    def rhs(t, x):
        x1d = hist(t - TAU1)[0]
        x2d = hist(t - TAU2)[1]
        return [x[1] + A1 * x1d, GAIN * U + B2 * x[1] + C2 * x2d]

    x = np.array(X0)
    for t0, t1 in itertools.pairwise(bps):
        sol = solve_ivp(
            rhs, (t0, t1), x, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True
        )
        assert sol.success
        starts.append(t0)
        sols.append(sol)
        x = sol.y[:, -1]
    return hist


def _sim_delayed_linear(dt: float):
    agent = make_agent(
        [[lin(A1, 1, delayed=True)], [lin(B2, 2), lin(C2, 2, delayed=True)]],
        gain=GAIN,
        delays=(TAU1, TAU2),
        x0=X0,
    )
    scn = make_scenario([agent], dt=dt, substeps=10, horizon=HORIZON)
    steps = round(HORIZON / (10 * dt))
    return run_core(scn, const_actions(scn, steps, U / scn.sim.u_max))


@pytest.fixture(scope="module")
def dde_hist():
    return _dde_reference()


def test_delayed_linear_matches_solve_ivp_and_converges_first_order(dde_hist) -> None:
    """Frozen-delay RK4 vs. a tight continuous method-of-steps solution.

    Freezing x(t - tau) over a step is an O(dt) scheme: the per-step error is
    ~ dt^2/2 |a x'(t - tau)|, so the global error ~ T dt/2 max|a x'| ~ 3 * 5e-4 * 0.5
    ~ 1e-3 of max|x| at dt = 1e-3 (measured 1.5e-4); 5e-3 relative bounds it. The
    error must halve with dt (ratio 2 for first order; [1.6, 2.6] allows the
    higher-order remainder). A scheme that ignored the delay would be off by O(1).
    """
    errs = []
    scale = 0.0
    for dt in (2e-3, 1e-3, 5e-4):
        trace = _sim_delayed_linear(dt)
        ref = np.array([dde_hist(t) for t in trace.t[:, 0]])
        scale = max(scale, np.abs(ref).max())
        errs.append(np.abs(trace.x[:, 0, 0, :2] - ref).max())
    errs = np.array(errs)
    assert errs[1] / scale < 5e-3, errs
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios >= 1.6) & (ratios <= 2.6)), (errs, ratios)
