"""Known-answer tests of :mod:`masenv.simulator.metrics`."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st

from masenv.simulator import metrics
from masenv.simulator.types import FloatArray

OMEGA = math.pi  # rad/s, period 2 s
PERIOD = 2.0 * math.pi / OMEGA
DT_FINE = 1e-3
DT_COARSE = 1e-2
HORIZON = 40.0
LS_TOL_DEG = 0.01
XCORR_TOL_DEG = 0.1
EXACT = 1e-9


def _time(dt: float = DT_FINE, horizon: float = HORIZON, t0: float = 0.0) -> FloatArray:
    n = round(horizon / dt)
    return np.asarray(t0 + np.arange(n + 1) * dt, dtype=np.float64)


def _delayed(
    t: npt.ArrayLike,
    delay: float,
    omega: float = OMEGA,
    amp: float = 1.0,
    offset: float = 0.0,
) -> FloatArray:
    tt = np.asarray(t, dtype=np.float64)
    return np.asarray(amp * np.sin(omega * (tt - delay)) + offset, dtype=np.float64)


def _lag_deg(omega: float, delay: float) -> float:
    return math.degrees(omega * delay)


# --------------------------------------------------------------------------------
# phase lag and amplitude ratio
# --------------------------------------------------------------------------------


@pytest.mark.parametrize("delay", [0.0523, 0.25, -0.2, 0.9])
def test_phase_lag_ls_of_delayed_sinusoid(delay: float) -> None:
    t = _time()
    ref = np.sin(OMEGA * t)
    y = _delayed(t, delay, amp=0.7, offset=0.3)
    lag = metrics.phase_lag_deg(y, ref, t, OMEGA, metrics.default_window(t))
    assert lag.shape == ()
    assert float(lag) == pytest.approx(_lag_deg(OMEGA, delay), abs=LS_TOL_DEG)


@pytest.mark.parametrize("dt", [DT_FINE, DT_COARSE])
@pytest.mark.parametrize("delay", [0.0523, 0.25, -0.2, 0.9])
def test_phase_lag_xcorr_of_delayed_sinusoid(delay: float, dt: float) -> None:
    t = _time(dt)
    ref = np.sin(OMEGA * t) + 0.2
    y = _delayed(t, delay, amp=0.4, offset=-1.0)
    lag = metrics.phase_lag_xcorr_deg(y, ref, t, OMEGA, metrics.default_window(t))
    assert float(lag) == pytest.approx(_lag_deg(OMEGA, delay), abs=XCORR_TOL_DEG)


def test_lead_gives_negative_lag_both_methods() -> None:
    t = _time()
    ref = np.sin(OMEGA * t)
    lead = 0.1  # y(t) = y_ref(t + 0.1): a lead of 18 deg
    y = _delayed(t, -lead)
    win = metrics.default_window(t)
    expected = -_lag_deg(OMEGA, lead)
    ls = float(metrics.phase_lag_deg(y, ref, t, OMEGA, win))
    xc = float(metrics.phase_lag_xcorr_deg(y, ref, t, OMEGA, win))
    assert ls < 0.0
    assert xc < 0.0
    assert ls == pytest.approx(expected, abs=LS_TOL_DEG)
    assert xc == pytest.approx(expected, abs=XCORR_TOL_DEG)


def test_phase_lag_per_agent_columns_not_mixed() -> None:
    t = _time(DT_COARSE)
    ref = np.sin(OMEGA * t)
    delays = np.array([0.05, 0.3, -0.15])
    y = np.column_stack([_delayed(t, d, amp=1.0 + j) for j, d in enumerate(delays)])
    win = metrics.default_window(t)
    expected = np.degrees(OMEGA * delays)
    ls = metrics.phase_lag_deg(y, ref, t, OMEGA, win)
    xc = metrics.phase_lag_xcorr_deg(y, ref, t, OMEGA, win)
    assert ls.shape == (3,)
    np.testing.assert_allclose(ls, expected, atol=LS_TOL_DEG)
    np.testing.assert_allclose(xc, expected, atol=XCORR_TOL_DEG)


def test_phase_lag_half_period_wraps_to_plus_180() -> None:
    t = _time(DT_COARSE)
    ref = np.sin(OMEGA * t)
    lag = metrics.phase_lag_deg(-ref, ref, t, OMEGA, metrics.default_window(t))
    assert float(lag) == pytest.approx(metrics.HALF_TURN_DEG, abs=EXACT)


def test_phase_lag_independent_of_time_origin() -> None:
    t = _time(DT_COARSE, t0=123.4)
    ref = np.sin(OMEGA * t + 0.3)
    y = np.sin(OMEGA * (t - 0.1) + 0.3)
    win = metrics.default_window(t)
    assert win == pytest.approx((123.4 + HORIZON / 2, 123.4 + HORIZON))
    for fn in (metrics.phase_lag_deg, metrics.phase_lag_xcorr_deg):
        assert float(fn(y, ref, t, OMEGA, win)) == pytest.approx(
            _lag_deg(OMEGA, 0.1), abs=LS_TOL_DEG
        )


def test_xcorr_agrees_with_fit_on_noisy_signal() -> None:
    rng = np.random.default_rng(7)
    t = _time()
    ref = np.sin(OMEGA * t)
    noise_std = 0.05
    y = _delayed(t, 0.07, amp=0.8) + noise_std * rng.standard_normal(t.shape)
    win = metrics.default_window(t)
    ls = float(metrics.phase_lag_deg(y, ref, t, OMEGA, win))
    xc = float(metrics.phase_lag_xcorr_deg(y, ref, t, OMEGA, win))
    assert ls == pytest.approx(_lag_deg(OMEGA, 0.07), abs=0.2)
    assert xc == pytest.approx(ls, abs=0.5)


def test_amplitude_ratio_of_half_sine_is_half() -> None:
    t = _time(DT_COARSE)
    ref = 2.0 * np.sin(OMEGA * t) + 1.0
    y = np.column_stack([_delayed(t, 0.3, amp=1.0, offset=-4.0), 2.0 * ref])
    ratio = metrics.amplitude_ratio(y, ref, t, OMEGA, metrics.default_window(t))
    np.testing.assert_allclose(ratio, [0.5, 2.0], rtol=EXACT)


def test_zero_reference_gives_nan_ratio_and_lag() -> None:
    t = _time(DT_COARSE)
    y = np.sin(OMEGA * t)
    win = metrics.default_window(t)
    zero = np.zeros_like(t)
    assert np.isnan(metrics.amplitude_ratio(y, zero, t, OMEGA, win))
    assert np.isnan(metrics.phase_lag_deg(y, zero, t, OMEGA, win))


def test_nonfinite_column_gives_nan_only_there() -> None:
    t = _time(DT_COARSE)
    ref = np.sin(OMEGA * t)
    y = np.column_stack([_delayed(t, 0.1), _delayed(t, 0.2)])
    y[-5, 0] = np.nan
    win = metrics.default_window(t)
    for fn in (metrics.phase_lag_deg, metrics.phase_lag_xcorr_deg):
        lag = fn(y, ref, t, OMEGA, win)
        assert np.isnan(lag[0])
        assert lag[1] == pytest.approx(_lag_deg(OMEGA, 0.2), abs=XCORR_TOL_DEG)


# --------------------------------------------------------------------------------
# sine fits
# --------------------------------------------------------------------------------


def test_sinusoid_fit_known_parameters() -> None:
    t = _time(DT_COARSE)
    amp, phase, offset = 1.7, -2.1, 0.4
    x = amp * np.sin(OMEGA * t + phase) + offset
    a, p, c = metrics.sinusoid_fit(x, t, OMEGA, metrics.default_window(t))
    assert (float(a), float(p), float(c)) == pytest.approx(
        (amp, phase, offset), abs=EXACT
    )


def test_multisine_recovers_each_component_delay() -> None:
    t = _time(DT_COARSE, horizon=30.0)
    omegas = np.array([1.3, 3.1, 7.7])  # not commensurate with the window
    amps = np.array([1.0, 0.5, 0.2])
    delays = np.array([0.1, -0.05, 0.02])
    ref = sum(a * np.sin(w * t) for a, w in zip(amps, omegas, strict=True))
    gains = np.array([0.9, 0.6, 0.3])
    y = sum(
        g * a * np.sin(w * (t - d))
        for g, a, w, d in zip(gains, amps, omegas, delays, strict=True)
    )
    win = (7.3, 30.0)
    lags = metrics.phase_lag_multisine_deg(
        np.column_stack([y, ref]), ref, t, omegas, win
    )
    assert lags.shape == (2, 3)
    np.testing.assert_allclose(lags[0], np.degrees(omegas * delays), atol=LS_TOL_DEG)
    np.testing.assert_allclose(lags[1], 0.0, atol=LS_TOL_DEG)
    amp_fit, _ = metrics.multisine_fit(y, t, omegas, win)
    np.testing.assert_allclose(amp_fit, gains * amps, rtol=EXACT)
    # the joint fit matters: a single-frequency fit of the same data leaks
    single, _, _ = metrics.sinusoid_fit(y, t, float(omegas[0]), win)
    assert abs(float(single) - gains[0] * amps[0]) > 1e-4


# --------------------------------------------------------------------------------
# error and effort metrics
# --------------------------------------------------------------------------------


def test_rms_and_max_of_constants() -> None:
    t = _time(DT_COARSE)
    consts = np.array([-2.5, 0.0, 3.0])
    e = np.tile(consts, (t.shape[0], 1))
    win = metrics.default_window(t)
    np.testing.assert_allclose(metrics.rms(e, t, win), np.abs(consts), rtol=EXACT)
    np.testing.assert_allclose(metrics.max_abs(e, t, win), np.abs(consts), rtol=EXACT)
    np.testing.assert_allclose(metrics.u_rms(e, t, win), np.abs(consts), rtol=EXACT)


def test_rms_of_sine_over_whole_periods() -> None:
    samples_per_period, n_periods, amp = 200, 5, 3.0
    dt = PERIOD / samples_per_period
    t = np.arange(2 * n_periods * samples_per_period + 1) * dt
    e = amp * np.sin(OMEGA * t)
    win = (0.0, n_periods * PERIOD)  # both edges are samples (edge round-off)
    n = n_periods * samples_per_period  # window holds n + 1 samples, sum sin^2 = n/2
    exact_discrete = amp * math.sqrt(n / 2 / (n + 1))
    got = float(metrics.rms(e, t, win))
    assert got == pytest.approx(exact_discrete, rel=1e-12)
    assert got == pytest.approx(amp / math.sqrt(2.0), rel=1e-3)


def test_max_abs_picks_peak_in_window_only() -> None:
    t = _time(DT_COARSE)
    e = np.zeros_like(t)
    e[10] = -9.0  # outside the window
    e[-10] = -4.0
    assert float(metrics.max_abs(e, t, metrics.default_window(t))) == 4.0


def test_iae_of_abs_sine_over_one_period() -> None:
    amp = 2.0
    t = np.arange(4001) * (PERIOD / 4000)
    e = amp * np.sin(OMEGA * t)
    assert float(metrics.iae(e, t)) == pytest.approx(4.0 * amp / OMEGA, rel=1e-6)
    half = float(metrics.iae(e, t, (0.0, PERIOD / 2)))
    assert half == pytest.approx(2.0 * amp / OMEGA, rel=1e-6)


def test_iae_matches_scipy_trapezoid() -> None:
    rng = np.random.default_rng(3)
    t = _time(DT_COARSE, horizon=5.0)
    e = rng.standard_normal((t.shape[0], 2))
    win = (1.0, 4.0)
    mask = (t >= 1.0 - 1e-9) & (t <= 4.0 + 1e-9)
    expected = scipy.integrate.trapezoid(np.abs(e[mask]), t[mask], axis=0)
    np.testing.assert_allclose(metrics.iae(e, t, win), expected, rtol=1e-12)


def test_total_variation_of_triangle_wave() -> None:
    amp, samples_per_period, n_periods = 1.5, 400, 3
    dt = PERIOD / samples_per_period  # peaks at P/4 + m P/2 fall on samples
    t = np.arange(2 * n_periods * samples_per_period + 1) * dt
    tri = amp * (2.0 / math.pi) * np.arcsin(np.sin(OMEGA * t))
    u = np.column_stack([tri, 2.0 * tri])
    tv = metrics.total_variation(u, t, (0.0, n_periods * PERIOD))
    np.testing.assert_allclose(tv, [4 * amp * n_periods, 8 * amp * n_periods])


def test_total_variation_ignores_jumps_outside_window() -> None:
    t = _time(DT_COARSE, horizon=10.0)
    u = np.where(t < 2.0, 5.0, 1.0)
    u[t > 8.0] = -1.0
    assert float(metrics.total_variation(u, t, (3.0, 10.0))) == pytest.approx(2.0)


def test_sat_fraction_known_counts() -> None:
    u = np.clip(np.linspace(-2.0, 2.0, 401), -1.0, 1.0)  # 101 at -1, 101 at +1
    t = np.arange(401) * DT_COARSE
    win = (t[0], t[-1])
    assert float(metrics.sat_fraction(u, 1.0, t, win)) == pytest.approx(202 / 401)
    two = np.column_stack([u, 0.5 * u])
    np.testing.assert_allclose(
        metrics.sat_fraction(two, np.array([1.0, 0.5]), t, win), [202 / 401] * 2
    )
    assert float(metrics.sat_fraction(two[:, 1], 1.0, t, win)) == 0.0


def test_sat_fraction_tolerance() -> None:
    t = np.arange(4) * DT_COARSE
    u = np.array([1.0 - 1e-12, 1.0 - 1e-6, -1.0, 0.0])
    win = (t[0], t[-1])
    assert float(metrics.sat_fraction(u, 1.0, t, win)) == pytest.approx(0.5)
    assert float(metrics.sat_fraction(u, 1.0, t, win, tol=1e-5)) == pytest.approx(0.75)


# --------------------------------------------------------------------------------
# consensus, improvement, windows
# --------------------------------------------------------------------------------


def test_consensus_disagreement_identical_outputs_is_zero() -> None:
    t = _time(DT_COARSE)
    y = np.tile(np.sin(OMEGA * t)[:, None], (1, 4))
    out = metrics.consensus_disagreement(y, t, metrics.default_window(t))
    assert out == {"rms": 0.0, "pairwise_max": 0.0}


def test_consensus_disagreement_of_plus_minus_a() -> None:
    t = _time(DT_COARSE)
    a = 0.7
    base = np.sin(OMEGA * t)
    y = np.column_stack([base + a, base - a])
    out = metrics.consensus_disagreement(y, t, metrics.default_window(t))
    assert out["rms"] == pytest.approx(a, rel=1e-12)
    assert out["pairwise_max"] == pytest.approx(2 * a, rel=1e-12)


def test_consensus_disagreement_three_agents() -> None:
    t = _time(DT_COARSE)
    y = np.tile([0.0, 0.0, 3.0], (t.shape[0], 1))  # mean 1, deviations -1, -1, 2
    out = metrics.consensus_disagreement(y, t, metrics.default_window(t))
    assert out["rms"] == pytest.approx(math.sqrt(2.0), rel=1e-12)
    assert out["pairwise_max"] == pytest.approx(3.0)


def test_improvement() -> None:
    assert float(metrics.improvement(1.0, 2.0)) == 0.5
    np.testing.assert_allclose(
        metrics.improvement([1.0, 3.0, 2.0], [2.0, 2.0, 0.0]), [0.5, -0.5, np.nan]
    )
    np.testing.assert_allclose(metrics.improvement([1.0, 4.0], 4.0), [0.75, 0.0])


def test_default_window() -> None:
    assert metrics.default_window(_time(DT_COARSE)) == pytest.approx((20.0, 40.0))
    t = np.linspace(10.0, 50.0, 41)
    assert metrics.default_window(t) == pytest.approx((30.0, 50.0))
    assert metrics.default_window(t, fraction=0.25) == pytest.approx((40.0, 50.0))


def test_one_dimensional_input_gives_scalar_result() -> None:
    t = _time(DT_COARSE)
    e = np.full_like(t, -2.0)
    out = metrics.rms(e, t, metrics.default_window(t))
    assert out.shape == ()
    assert float(out) == pytest.approx(2.0)


# --------------------------------------------------------------------------------
# summarize
# --------------------------------------------------------------------------------

SUMMARY_KEYS = {
    "rms",
    "iae",
    "max_abs",
    "phase_lag_deg",
    "amplitude_ratio",
    "u_rms",
    "u_tv",
    "sat_frac",
}


def _summary_case() -> tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
]:
    t = _time(DT_COARSE)
    ref = np.sin(OMEGA * t)
    offsets = np.array([0.1, -0.2])
    y = ref[:, None] + offsets
    u = np.column_stack([np.full_like(t, 0.5), np.where(ref >= 0.0, 2.0, -2.0)])
    return t, y, ref, u, offsets


def test_summarize_known_values() -> None:
    t, y, ref, u, offsets = _summary_case()
    out = metrics.summarize(t, y, ref, u, u_max=2.0, omega=OMEGA)
    assert set(out) == SUMMARY_KEYS
    assert all(v.shape == (2,) for v in out.values())
    win_len = HORIZON / 2
    np.testing.assert_allclose(out["rms"], np.abs(offsets), rtol=EXACT)
    np.testing.assert_allclose(out["iae"], np.abs(offsets) * win_len, rtol=EXACT)
    np.testing.assert_allclose(out["max_abs"], np.abs(offsets), rtol=EXACT)
    np.testing.assert_allclose(out["phase_lag_deg"], 0.0, atol=EXACT)
    np.testing.assert_allclose(out["amplitude_ratio"], 1.0, rtol=EXACT)
    np.testing.assert_allclose(out["u_rms"], [0.5, 2.0], rtol=EXACT)
    assert out["u_tv"][0] == 0.0
    # TV of a +-2 square wave: 4 per switch, switches counted on the window samples
    in_win = t >= HORIZON / 2 - 1e-9
    switches = int(np.count_nonzero(np.diff(u[in_win, 1])))
    assert switches == pytest.approx(2 * (HORIZON / 2 / PERIOD), abs=1)
    assert out["u_tv"][1] == pytest.approx(4.0 * switches, rel=1e-12)
    np.testing.assert_allclose(out["sat_frac"], [0.0, 1.0])


def test_summarize_multisine_reports_every_component() -> None:
    # y_j(t) = y_r(t - d_j) exactly: the lag of component m is omega_m d_j and every
    # amplitude ratio is 1 (docs/model.md §11: each omega_m fitted, jointly here)
    t = _time(DT_COARSE)
    omegas = (0.5, 1.3, 2.9)  # dominant component first
    amps = (1.0, 0.4, 0.2)
    delays = np.array([0.05, 0.3])

    def leader(tt: FloatArray) -> FloatArray:
        return sum(a * np.sin(w * tt) for a, w in zip(amps, omegas, strict=True))

    ref = leader(t)
    y = np.column_stack([leader(t - d) for d in delays])
    u = np.zeros_like(y)
    out = metrics.summarize(t, y, ref, u, u_max=1.0, omega=omegas)
    for w in omegas:
        lag = out[metrics.component_key("phase_lag_deg", w)]
        np.testing.assert_allclose(lag, np.degrees(w * delays), atol=LS_TOL_DEG)
        ratio = out[metrics.component_key("amplitude_ratio", w)]
        np.testing.assert_allclose(ratio, 1.0, rtol=1e-6)
    assert set(out) == SUMMARY_KEYS | {
        metrics.component_key(m, w)
        for m in ("phase_lag_deg", "amplitude_ratio")
        for w in omegas
    }
    np.testing.assert_array_equal(out["phase_lag_deg"], out["phase_lag_deg@0.5"])
    # a single-frequency fit at the dominant component alone is biased by the others
    single = metrics.phase_lag_deg(y, ref, t, omegas[0], metrics.default_window(t))
    assert np.max(np.abs(single - np.degrees(omegas[0] * delays))) > LS_TOL_DEG


def test_summarize_without_omega_gives_nan_phase() -> None:
    t, y, ref, u, _ = _summary_case()
    out = metrics.summarize(t, y, ref, u, u_max=2.0, omega=None, window=(5.0, 10.0))
    assert np.all(np.isnan(out["phase_lag_deg"]))
    assert np.all(np.isnan(out["amplitude_ratio"]))
    assert np.all(np.isfinite(out["rms"]))


# --------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------

_T = np.arange(101) * 0.1
_Y = np.sin(OMEGA * _T)
_Y2 = np.column_stack([_Y, _Y])
_W = (2.0, 10.0)

ERROR_CASES: dict[str, tuple[Callable[[], object], str]] = {
    "t 2-D": (lambda: metrics.rms(_Y, _T[:, None], _W), "t must be 1-D"),
    "t decreasing": (lambda: metrics.rms(_Y, _T[::-1], _W), "t must be strictly"),
    "t repeated": (
        lambda: metrics.rms(_Y, np.r_[_T[:50], _T[49:99]], _W),
        "t must be strictly",
    ),
    "t non-uniform": (lambda: metrics.rms(_Y, _T**2, _W), "t must be uniformly"),
    "t too short": (lambda: metrics.rms(_Y[:1], _T[:1], _W), "t needs at least 2"),
    "t nan": (lambda: metrics.rms(_Y, np.r_[_T[:-1], np.nan], _W), "t must be finite"),
    "e length": (lambda: metrics.rms(_Y[:-1], _T, _W), "e must have shape"),
    "e 3-D": (lambda: metrics.max_abs(_Y2[:, :, None], _T, _W), "e must have shape"),
    "e no columns": (lambda: metrics.iae(np.empty((101, 0)), _T), "at least one agent"),
    "window empty": (lambda: metrics.rms(_Y, _T, (20.0, 30.0)), "holds 0 samples"),
    "window reversed": (lambda: metrics.rms(_Y, _T, (5.0, 2.0)), "t_start < t_end"),
    "window triple": (
        lambda: metrics.rms(_Y, _T, (1.0, 2.0, 3.0)),  # type: ignore[arg-type]
        "window must be",
    ),
    "window nan": (lambda: metrics.rms(_Y, _T, (np.nan, 2.0)), "window bounds"),
    "iae one sample": (lambda: metrics.iae(_Y, _T, (1.95, 2.05)), "at least 2"),
    "tv one sample": (
        lambda: metrics.total_variation(_Y, _T, (2.0, 2.05)),
        "at least 2 needed",
    ),
    "u length": (lambda: metrics.u_rms(_Y2[:-2], _T, _W), "u must have shape"),
    "omega zero": (lambda: metrics.sinusoid_fit(_Y, _T, 0.0, _W), "omega must be"),
    "omega vector": (
        lambda: metrics.sinusoid_fit(_Y, _T, [1.0, 2.0], _W),  # type: ignore[arg-type]
        "omega must be a scalar",
    ),
    "omegas duplicate": (
        lambda: metrics.multisine_fit(_Y, _T, [1.0, 1.0], _W),
        "rank deficient",
    ),
    "omegas empty": (lambda: metrics.multisine_fit(_Y, _T, [], _W), "omegas must be"),
    "x length": (lambda: metrics.sinusoid_fit(_Y[1:], _T, OMEGA, _W), "x must have"),
    "y_ref 2-D": (
        lambda: metrics.phase_lag_deg(_Y2, _Y2, _T, OMEGA, _W),
        "y_ref must have shape",
    ),
    "y length": (
        lambda: metrics.amplitude_ratio(_Y[:-1], _Y, _T, OMEGA, _W),
        "y must have shape",
    ),
    "xcorr short window": (
        lambda: metrics.phase_lag_xcorr_deg(_Y, _Y, _T, OMEGA, (2.0, 5.0)),
        "too short",
    ),
    "xcorr nyquist": (
        lambda: metrics.phase_lag_xcorr_deg(_Y, _Y, _T, 40.0, _W),
        "Nyquist",
    ),
    "consensus 1-D": (
        lambda: metrics.consensus_disagreement(_Y, _T, _W),
        "y must have shape",
    ),
    "u_max shape": (
        lambda: metrics.sat_fraction(_Y2, [1.0, 1.0, 1.0], _T, _W),
        "u_max must",
    ),
    "u_max negative": (lambda: metrics.sat_fraction(_Y, -1.0, _T, _W), "u_max must"),
    "tol negative": (
        lambda: metrics.sat_fraction(_Y, 1.0, _T, _W, tol=-1.0),
        "tol must",
    ),
    "improvement shapes": (
        lambda: metrics.improvement([1.0, 2.0], [1.0, 2.0, 3.0]),
        "m_a",
    ),
    "summarize u shape": (
        lambda: metrics.summarize(_T, _Y2, _Y, _Y, 1.0, OMEGA),
        "u must have the shape of y",
    ),
    "default fraction": (
        lambda: metrics.default_window(_T, fraction=0.0),
        "fraction",
    ),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_invalid_input_raises_value_error(case: str) -> None:
    call, message = ERROR_CASES[case]
    with pytest.raises(ValueError, match=message):
        call()


# --------------------------------------------------------------------------------
# properties
# --------------------------------------------------------------------------------

_T_PROP = _time(DT_COARSE)
_WIN_PROP = metrics.default_window(_T_PROP)


@settings(max_examples=30, deadline=None)
@given(
    omega=st.floats(1.5, 6.0),
    delay_frac=st.floats(-0.4, 0.4),
    amp=st.floats(0.1, 10.0),
    offset=st.floats(-5.0, 5.0),
)
def test_property_phase_lag_recovered(
    omega: float, delay_frac: float, amp: float, offset: float
) -> None:
    delay = delay_frac * 2.0 * math.pi / omega
    ref = np.sin(omega * _T_PROP)
    y = _delayed(_T_PROP, delay, omega=omega, amp=amp, offset=offset)
    expected = _lag_deg(omega, delay)
    ls = float(metrics.phase_lag_deg(y, ref, _T_PROP, omega, _WIN_PROP))
    xc = float(metrics.phase_lag_xcorr_deg(y, ref, _T_PROP, omega, _WIN_PROP))
    ratio = float(metrics.amplitude_ratio(y, ref, _T_PROP, omega, _WIN_PROP))
    assert ls == pytest.approx(expected, abs=LS_TOL_DEG)
    assert xc == pytest.approx(expected, abs=XCORR_TOL_DEG)
    assert ratio == pytest.approx(amp, rel=1e-9)


@given(st.floats(-1e4, 1e4))
def test_property_wrap_deg_range_and_congruence(angle: float) -> None:
    wrapped = float(metrics.wrap_deg(angle))
    assert -metrics.HALF_TURN_DEG < wrapped <= metrics.HALF_TURN_DEG
    turns = (angle - wrapped) / metrics.FULL_TURN_DEG
    assert turns == pytest.approx(round(turns), abs=1e-9)


def test_xcorr_short_window_fractional_period() -> None:
    # 2.5 periods in the window and 300.6 samples per period: the correlation
    # support must be exactly one period, not a whole number of samples
    omega, dt = 1.0912, 0.01914
    t = np.arange(1500) * dt
    ref = np.sin(omega * t)
    win = (t[750], t[-1])
    for delay in (0.3, -1.1, 2.0):
        y = _delayed(t, delay, omega=omega)
        lag = float(metrics.phase_lag_xcorr_deg(y, ref, t, omega, win))
        assert lag == pytest.approx(_lag_deg(omega, delay), abs=LS_TOL_DEG)


def test_xcorr_removes_means_before_correlating() -> None:
    # a reference offset times a drifting follower would tilt c(lag) and move its
    # peak by about 1.8 deg if the means were not removed
    t = _time(DT_COARSE)
    ref = np.sin(OMEGA * t) + 5.0
    drift = 0.01  # 1/s
    y = _delayed(t, 0.13) + drift * t
    lag = float(
        metrics.phase_lag_xcorr_deg(y, ref, t, OMEGA, metrics.default_window(t))
    )
    assert lag == pytest.approx(_lag_deg(OMEGA, 0.13), abs=XCORR_TOL_DEG)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_phase_lag_near_half_period(sign: float) -> None:
    t = _time(DT_COARSE)
    ref = np.sin(OMEGA * t)
    delay = sign * 0.499 * PERIOD
    y = _delayed(t, delay)
    win = metrics.default_window(t)
    expected = _lag_deg(OMEGA, delay)
    for fn in (metrics.phase_lag_deg, metrics.phase_lag_xcorr_deg):
        lag = float(fn(y, ref, t, OMEGA, win))
        assert float(metrics.wrap_deg(lag - expected)) == pytest.approx(
            0.0, abs=XCORR_TOL_DEG
        )
        assert np.sign(lag) == sign


def test_sat_fraction_counts_exact_limit_with_zero_tol() -> None:
    t = np.arange(4) * DT_COARSE
    u = np.array([2.0, -2.0, 1.999, 0.0])
    got = float(metrics.sat_fraction(u, 2.0, t, (t[0], t[-1]), tol=0.0))
    assert got == pytest.approx(0.5)


def test_window_edge_round_off_includes_boundary_sample() -> None:
    t = np.arange(11) * 0.1  # t[7] = 0.7000000000000001 > 0.7
    e = np.zeros_like(t)
    e[7] = 10.0
    assert float(metrics.max_abs(e, t, (0.0, 0.7))) == 10.0
    assert float(metrics.max_abs(e, t, (0.75, 1.0))) == 0.0


def _huge_signals(n: int) -> list[FloatArray]:
    """Signals whose squares, differences or sums leave the float64 range."""
    with np.errstate(all="ignore"):
        spread = np.linspace(1e308, -1e308, n)  # [nan, -inf, ..., -1e308]
    alternating = np.where(np.arange(n) % 2, 1e308, -1e308)
    return [spread, alternating, np.full(n, 1e308)]


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("case", range(3))
def test_metrics_of_out_of_range_signals_warn_nothing(case: int) -> None:
    """Overflow and NaN propagate as values (inf/nan), never as RuntimeWarnings."""
    n = 41
    t = np.linspace(0.0, 4.0, n)
    x = _huge_signals(n)[case]
    ref = np.sin(t)
    win = metrics.default_window(t, 1.0)
    two = np.stack([x, -x], axis=1)
    assert np.isinf(metrics.rms(np.full(n, 1e308), t, win))
    assert np.isinf(metrics.total_variation(_huge_signals(n)[1], t, win))
    for value in (
        metrics.rms(x, t, win),
        metrics.u_rms(x, t, win),
        metrics.iae(x, t, win),
        metrics.total_variation(x, t, win),
        metrics.wrap_deg(x),
        metrics.improvement(x, x[::-1]),
        metrics.amplitude_ratio_multisine(x, ref, t, [1.0, 2.0], win),
        *metrics.consensus_disagreement(two, t, win).values(),
        *metrics.summarize(t, two, ref, two, 50.0, 1.0).values(),
    ):
        assert np.asarray(value).dtype.kind == "f"
