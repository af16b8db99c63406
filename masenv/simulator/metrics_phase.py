r"""Sine fits, phase lag and amplitude ratio of the benchmark metrics.

Conventions, shapes and errors as in :mod:`masenv.simulator.metrics`, which
re-exports every public name: fits use absolute time (phases refer to ``t = 0``),
lags are wrapped to (-180, 180] degrees and positive when the follower lags.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from masenv.simulator.metrics_base import (
    _MIN_SAMPLES_DIFF,
    _NYQUIST_SAMPLES,
    Window,
    _amp_phase,
    _as_reference,
    _as_series,
    _check_omegas,
    _check_time,
    _fit_sines,
    _lag_from_phases,
    _period_weights,
    _quiet,
    _sample_step,
    _squeeze,
    _window_slice,
    wrap_deg,
)
from masenv.simulator.types import FloatArray

# --------------------------------------------------------------------------------
# sine fits and phase lag
# --------------------------------------------------------------------------------


@_quiet
def sinusoid_fit(
    x: npt.ArrayLike, t: npt.ArrayLike, omega: float, window: Window
) -> tuple[FloatArray, FloatArray, FloatArray]:
    r"""Least-squares fit of one sinusoid plus offset over the window.

    .. math::

        x(t) \approx a \sin\omega t + b \cos\omega t + c
             = A \sin(\omega t + \theta) + c,
        \qquad A = \sqrt{a^2 + b^2},\quad \theta = \operatorname{atan2}(b, a)

    Parameters
    ----------
    x : array_like, shape (T, N) or (T,)
        Signal(s) to fit.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s); phases refer to ``t = 0``.
    omega : float
        Angular frequency (rad/s), > 0.
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    amplitude, phase, offset : ndarray, shape (N,) or ()
        :math:`A` (unit of ``x``), :math:`\theta` (rad, in (-pi, pi]) and :math:`c`.
    """
    tt = _check_time(t)
    w = _check_omegas(omega, "omega")
    if w.shape[0] != 1:
        raise ValueError(f"omega must be a scalar; got {omega!r}")
    xx, was_1d = _as_series(x, "x", tt.shape[0])
    sl = _window_slice(tt, window)
    coef = _fit_sines(xx[sl], tt[sl], w)
    amp, phase = _amp_phase(coef)
    return (
        _squeeze(amp[0], was_1d),
        _squeeze(phase[0], was_1d),
        _squeeze(coef[-1], was_1d),
    )


@_quiet
def multisine_fit(
    x: npt.ArrayLike, t: npt.ArrayLike, omegas: npt.ArrayLike, window: Window
) -> tuple[FloatArray, FloatArray]:
    r"""Joint least-squares fit of ``M`` sinusoids plus one offset over the window.

    .. math::

        x(t) \approx \sum_{m=1}^{M} \big(a_m \sin\omega_m t + b_m \cos\omega_m t\big)
        + c, \qquad A_m = \sqrt{a_m^2 + b_m^2},\quad
        \theta_m = \operatorname{atan2}(b_m, a_m)

    All ``2 M + 1`` columns are solved in one least-squares problem, so components
    do not leak into each other when the window is not a whole number of periods.

    Parameters
    ----------
    x : array_like, shape (T, N) or (T,)
        Signal(s) to fit.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s); phases refer to ``t = 0``.
    omegas : array_like, shape (M,)
        Distinct angular frequencies (rad/s), > 0.
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    amplitude, phase : ndarray, shape (N, M) or (M,)
        :math:`A_m` (unit of ``x``) and :math:`\theta_m` (rad) per agent and component.
    """
    tt = _check_time(t)
    w = _check_omegas(omegas, "omegas")
    xx, was_1d = _as_series(x, "x", tt.shape[0])
    sl = _window_slice(tt, window)
    amp, phase = _amp_phase(_fit_sines(xx[sl], tt[sl], w))
    return _squeeze(amp.T, was_1d), _squeeze(phase.T, was_1d)


def _ref_and_follower_fits(
    y: npt.ArrayLike,
    y_ref: npt.ArrayLike,
    t: npt.ArrayLike,
    omegas: FloatArray,
    window: Window,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, bool]:
    """Amplitudes/phases ``(M, N)`` of ``y`` and ``(M, 1)`` of ``y_ref``."""
    tt = _check_time(t)
    yy, was_1d = _as_series(y, "y", tt.shape[0])
    ref = _as_reference(y_ref, "y_ref", tt.shape[0])
    sl = _window_slice(tt, window)
    amp_y, th_y = _amp_phase(_fit_sines(yy[sl], tt[sl], omegas))
    amp_r, th_r = _amp_phase(_fit_sines(ref[sl, np.newaxis], tt[sl], omegas))
    # A reference without a component at omega has no phase: report nan.
    th_r = np.where(amp_r > 0.0, th_r, np.nan)
    return amp_y, th_y, amp_r, th_r, was_1d


@_quiet
def phase_lag_deg(
    y: npt.ArrayLike,
    y_ref: npt.ArrayLike,
    t: npt.ArrayLike,
    omega: float,
    window: Window,
) -> FloatArray:
    r"""Phase lag of each follower behind the leader from least-squares sine fits.

    .. math::

        \varphi_j = -\big(\theta_{y_j} - \theta_{y_r}\big)\cdot\frac{180}{\pi},
        \quad \text{wrapped to } (-180, 180]

    with :math:`\theta` from :func:`sinusoid_fit`. A follower
    :math:`y_j(t) = y_r(t - d)` has :math:`\varphi_j = \omega d` (positive = lag,
    negative = lead).

    Parameters
    ----------
    y : array_like, shape (T, N) or (T,)
        Follower outputs.
    y_ref : array_like, shape (T,)
        Leader output.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    omega : float
        Reference angular frequency (rad/s), > 0.
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N,) or ()
        Phase lag in degrees; ``nan`` if ``y_ref`` has zero amplitude at ``omega``.
    """
    w = _check_omegas(omega, "omega")
    if w.shape[0] != 1:
        raise ValueError(f"omega must be a scalar; got {omega!r}")
    _, th_y, _, th_r, was_1d = _ref_and_follower_fits(y, y_ref, t, w, window)
    return _squeeze(_lag_from_phases(th_y[0], th_r[0]), was_1d)


@_quiet
def phase_lag_multisine_deg(
    y: npt.ArrayLike,
    y_ref: npt.ArrayLike,
    t: npt.ArrayLike,
    omegas: npt.ArrayLike,
    window: Window,
) -> FloatArray:
    r"""Per-component phase lag for a multi-sine reference (joint sine fits).

    .. math::

        \varphi_{j,m} = -\big(\theta_{y_j,m} - \theta_{y_r,m}\big)\cdot\frac{180}{\pi},
        \quad \text{wrapped to } (-180, 180]

    with :math:`\theta_{\cdot,m}` from :func:`multisine_fit`.

    Parameters
    ----------
    y : array_like, shape (T, N) or (T,)
        Follower outputs.
    y_ref : array_like, shape (T,)
        Leader output.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    omegas : array_like, shape (M,)
        Distinct angular frequencies of the reference (rad/s), > 0.
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N, M) or (M,)
        Phase lag in degrees per agent and component.
    """
    w = _check_omegas(omegas, "omegas")
    _, th_y, _, th_r, was_1d = _ref_and_follower_fits(y, y_ref, t, w, window)
    return _squeeze(_lag_from_phases(th_y, th_r).T, was_1d)


@_quiet
def amplitude_ratio_multisine(
    y: npt.ArrayLike,
    y_ref: npt.ArrayLike,
    t: npt.ArrayLike,
    omegas: npt.ArrayLike,
    window: Window,
) -> FloatArray:
    r"""Per-component amplitude ratio for a multi-sine reference (joint sine fits).

    .. math::

        \rho_{j,m} = A_{y_j,m} / A_{y_r,m}

    with :math:`A_{\cdot,m}` from :func:`multisine_fit`.

    Parameters
    ----------
    y : array_like, shape (T, N) or (T,)
        Follower outputs.
    y_ref : array_like, shape (T,)
        Leader output.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    omegas : array_like, shape (M,)
        Distinct angular frequencies of the reference (rad/s), > 0.
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N, M) or (M,)
        Ratio per agent and component; ``nan`` where the reference has no
        component at that frequency.
    """
    w = _check_omegas(omegas, "omegas")
    amp_y, _, amp_r, _, was_1d = _ref_and_follower_fits(y, y_ref, t, w, window)
    ratio = np.divide(amp_y, amp_r, out=np.full_like(amp_y, np.nan), where=amp_r > 0.0)
    return _squeeze(ratio.T, was_1d)


@_quiet
def amplitude_ratio(
    y: npt.ArrayLike,
    y_ref: npt.ArrayLike,
    t: npt.ArrayLike,
    omega: float,
    window: Window,
) -> FloatArray:
    r"""Amplitude ratio of each follower to the leader at ``omega`` (sine fits).

    .. math::

        \rho_j = A_{y_j} / A_{y_r}

    Parameters
    ----------
    y : array_like, shape (T, N) or (T,)
        Follower outputs.
    y_ref : array_like, shape (T,)
        Leader output.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    omega : float
        Reference angular frequency (rad/s), > 0.
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N,) or ()
        Dimensionless ratio; ``nan`` if ``y_ref`` has zero amplitude at ``omega``.
    """
    w = _check_omegas(omega, "omega")
    if w.shape[0] != 1:
        raise ValueError(f"omega must be a scalar; got {omega!r}")
    amp_y, _, amp_r, _, was_1d = _ref_and_follower_fits(y, y_ref, t, w, window)
    ratio = np.divide(
        amp_y[0], amp_r[0], out=np.full_like(amp_y[0], np.nan), where=amp_r[0] > 0.0
    )
    return _squeeze(ratio, was_1d)


@_quiet
def phase_lag_xcorr_deg(
    y: npt.ArrayLike,
    y_ref: npt.ArrayLike,
    t: npt.ArrayLike,
    omega: float,
    window: Window,
) -> FloatArray:
    r"""Phase lag from the peak of the cross-correlation (cross-check of the fit).

    .. math::

        c(\ell) = \int_S \tilde y_r(t)\, \tilde y_j(t + \ell)\,dt, \qquad
        \ell^\ast = \arg\max_{|\ell| \le P/2} c(\ell), \qquad
        \varphi_j = \omega \ell^\ast \cdot \frac{180}{\pi}
        \ \text{wrapped to } (-180, 180]

    where :math:`P = 2\pi/\omega`, the tilde marks signals with their window mean
    removed, and ``S`` is the central part of the window, trimmed by a bit more than
    ``P/2`` on each side (so every shifted sample stays inside the window) and then
    to exactly a whole number of periods (so the double-frequency term of the
    product cancels and :math:`c` has the same support at every lag). The integral
    is the trapezoid rule on the samples, with a fractional last step so that
    ``S`` need not be a whole number of samples; up to these endpoint weights it is
    the sum of docs/model.md §11, :math:`\sum_t y_r(t)\, y_j(t + \ell)`. The lag is
    searched symmetrically, so a lead comes out negative, and refined below one
    sample by a parabola through the peak and its two neighbours.

    Parameters
    ----------
    y : array_like, shape (T, N) or (T,)
        Follower outputs.
    y_ref : array_like, shape (T,)
        Leader output.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    omega : float
        Reference angular frequency (rad/s), > 0.
    window : tuple of float
        ``(t_start, t_end)`` in seconds; must span at least two periods.

    Returns
    -------
    ndarray, shape (N,) or ()
        Phase lag in degrees (positive = lag); ``nan`` for columns with non-finite
        samples in the window.
    """
    tt = _check_time(t)
    w = _check_omegas(omega, "omega")
    if w.shape[0] != 1:
        raise ValueError(f"omega must be a scalar; got {omega!r}")
    omega_f = float(w[0])
    yy, was_1d = _as_series(y, "y", tt.shape[0])
    ref = _as_reference(y_ref, "y_ref", tt.shape[0])
    sl = _window_slice(tt, window)
    dt = _sample_step(tt)
    samples_per_period = 2.0 * math.pi / omega_f / dt
    if samples_per_period <= _NYQUIST_SAMPLES:
        raise ValueError(
            f"omega = {omega_f:g} rad/s is at or above the Nyquist frequency "
            f"pi / dt = {math.pi / dt:g} rad/s"
        )
    half = math.ceil(samples_per_period / 2.0)
    margin = half + 1  # one more lag on each side for the parabolic refinement
    yw = yy[sl]
    rw = ref[sl]
    # S: the samples after trimming ``margin`` on each side, cut to a whole number
    # of periods; the trapezoid weights also cover the final fractional sample step.
    available = rw.shape[0] - 2 * margin
    n_periods = math.floor((available - _MIN_SAMPLES_DIFF) / samples_per_period)
    if n_periods < 1:
        raise ValueError(
            f"window {window!r} is too short for the cross-correlation at omega = "
            f"{omega_f:g} rad/s: it needs one period plus half a period on each side "
            f"(about {samples_per_period + 2 * margin + _MIN_SAMPLES_DIFF:.0f} "
            f"samples); it holds {rw.shape[0]}"
        )
    weights = _period_weights(n_periods * samples_per_period)
    start = margin + (available - weights.shape[0]) // 2
    finite = np.all(np.isfinite(yw), axis=0) & bool(np.all(np.isfinite(rw)))
    if not np.any(finite):
        return _squeeze(np.full(yw.shape[1], np.nan), was_1d)
    ym = np.where(finite, yw, 0.0)  # non-finite columns: zeros, reported as nan
    ym = ym - np.mean(ym, axis=0)
    r_seg = weights * (rw - np.mean(rw))[start : start + weights.shape[0]]
    lags = np.arange(-margin, margin + 1)
    corr = np.empty((lags.shape[0], yw.shape[1]))
    for i, k in enumerate(lags):
        corr[i] = r_seg @ ym[start + k : start + k + weights.shape[0]]
    cols = np.arange(yw.shape[1])
    peak = np.argmax(corr[1:-1], axis=0) + 1  # interior: both neighbours exist
    c_minus, c_0, c_plus = corr[peak - 1, cols], corr[peak, cols], corr[peak + 1, cols]
    curvature = c_minus - 2.0 * c_0 + c_plus
    shift = np.divide(
        0.5 * (c_minus - c_plus),
        curvature,
        out=np.zeros_like(c_0),
        where=curvature < 0.0,
    )
    lag_s = (lags[peak] + shift) * dt
    phi = wrap_deg(np.degrees(omega_f * lag_s))
    phi = np.where(finite, phi, np.nan)
    return _squeeze(phi, was_1d)
