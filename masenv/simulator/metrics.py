r"""Benchmark metrics: pure functions over sampled trajectories (docs/model.md §11).

======================  ===================================================  =====
name                    definition                                           unit
======================  ===================================================  =====
``rms``                 :math:`\sqrt{\mathrm{mean}_W\, e_j^2}`               [y]
``iae``                 :math:`\int_W |e_j|\,dt` (trapezoid; W = whole run   [y] s
                        if no window is given)
``max_abs``             :math:`\max_W |e_j|`                                 [y]
``consensus rms``       :math:`\sqrt{\mathrm{mean}_W\, D^2}` with            [y]
                        :math:`D = \sqrt{\mathrm{mean}_j (y_j - \bar y)^2}`
``pairwise_max``        :math:`\max_W \max_{j,k} |y_j - y_k|`                [y]
``phase_lag_deg``       :math:`-(\theta_{y_j} - \theta_{y_r})` from sine     deg
                        fits, wrapped to (-180, 180]
``phase_lag_xcorr_deg`` :math:`\omega \ell^\ast`, :math:`\ell^\ast` = peak   deg
                        of the cross-correlation, wrapped to (-180, 180]
``amplitude_ratio``     :math:`A_{y_j} / A_{y_r}` from sine fits             1
``<metric>@<omega>``    per-component lag / ratio of a multi-sine            deg, 1
                        reference, all components fitted jointly
``u_rms``               :math:`\sqrt{\mathrm{mean}_W\, u_j^2}`               [u]
``total_variation``     :math:`\sum_{k \in W} |u_{j,k} - u_{j,k-1}|`         [u]
``sat_fraction``        share of samples in W with                           1
                        :math:`|u_j| \ge u_{\max,j} - \mathrm{tol}`
``improvement``         :math:`1 - M_a / M_b`                                1
======================  ===================================================  =====

Here :math:`e_j = y_j - y_r` is the tracking error of follower ``j``, ``W`` is the
steady-state window and [y], [u] are the units of the output and the command.
Positive phase lag means the follower lags the leader.

Conventions
-----------
* ``t`` has shape ``(T,)``, strictly increasing and uniformly sampled (checked).
* Per-agent signals have shape ``(T, N)`` (time is axis 0, agent ``j`` is axis 1);
  a ``(T,)`` array is one agent. Per-agent results have shape ``(N,)``, or shape
  ``()`` (a 0-d array) for a ``(T,)`` input, i.e. the time axis is reduced as in a
  numpy reduction over ``axis=0``.
* The leader output ``y_ref`` has shape ``(T,)``.
* A window is ``(t_start, t_end)`` in seconds; it selects the samples with
  ``t_start <= t <= t_end`` (edges widened by a tiny fraction of the sample step, so
  that a boundary sample that is off by round-off is still included). The default
  steady-state window :func:`default_window` is the second half of the horizon,
  :math:`W = [T/2, T]` of docs/model.md §11 when ``t[0] = 0``.
* Sine fits use absolute time, so phases refer to ``t = 0``; lags are differences of
  phases and do not depend on that origin.
* Columns that contain a non-finite sample inside the window (a diverged run) give
  ``nan`` for the fit-based metrics instead of raising; the moment-based metrics
  propagate ``nan``/``inf`` as numpy does (a square or sum beyond the float64
  range is ``inf``), silently: no public function here emits numpy's overflow or
  invalid-value ``RuntimeWarning`` (a diverged run is data, not an accident).

All functions raise :class:`ValueError` naming the offending argument on wrong
shapes, empty or too-short windows and non-uniform or non-increasing ``t``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import numpy as np
import numpy.typing as npt

from masenv.simulator.types import FloatArray

__all__ = [
    "FULL_TURN_DEG",
    "HALF_TURN_DEG",
    "SAT_TOL",
    "STEADY_STATE_FRACTION",
    "UNIFORM_RTOL",
    "WINDOW_EDGE_TOL",
    "Window",
    "amplitude_ratio",
    "amplitude_ratio_multisine",
    "component_key",
    "consensus_disagreement",
    "default_window",
    "iae",
    "improvement",
    "max_abs",
    "multisine_fit",
    "phase_lag_deg",
    "phase_lag_multisine_deg",
    "phase_lag_xcorr_deg",
    "rms",
    "sat_fraction",
    "sinusoid_fit",
    "summarize",
    "total_variation",
    "u_rms",
    "wrap_deg",
]

#: A steady-state window ``(t_start, t_end)`` in seconds.
Window = tuple[float, float]

#: Fraction of the horizon (at its end) that forms the default steady-state window.
STEADY_STATE_FRACTION = 0.5
#: Largest allowed deviation of any sample step from the mean step, relative to it.
UNIFORM_RTOL = 1e-6
#: Window edges are widened by this fraction of the sample step (round-off guard).
WINDOW_EDGE_TOL = 1e-6
#: Default tolerance of :func:`sat_fraction` (same unit as ``u``).
SAT_TOL = 1e-9
#: Half and full turn in degrees (phase wrapping).
HALF_TURN_DEG = 180.0
FULL_TURN_DEG = 360.0

#: Minimum number of window samples for moment metrics, and for difference metrics.
_MIN_SAMPLES_MOMENT = 1
_MIN_SAMPLES_DIFF = 2
#: Columns of the sine design matrix per frequency (sin, cos) plus the offset column.
_COLS_PER_FREQ = 2
_OFFSET_COLS = 1
#: Length of a window pair and rank of a (T, N) array.
_WINDOW_LEN = 2
_MATRIX_NDIM = 2
#: Samples per period at the Nyquist frequency.
_NYQUIST_SAMPLES = 2.0


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _quiet(func: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``func`` without numpy's floating-point warnings (results unchanged)."""

    @functools.wraps(func)
    def run(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return func(*args, **kwargs)

    return run


# --------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------


def _check_time(t: npt.ArrayLike) -> FloatArray:
    """Return ``t`` as float64 after checking it is 1-D, increasing and uniform."""
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"t must be 1-D with shape (T,); got shape {arr.shape}")
    if arr.shape[0] < _MIN_SAMPLES_DIFF:
        raise ValueError(f"t needs at least 2 samples; got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("t must be finite")
    steps = np.diff(arr)
    if np.any(steps <= 0.0):
        raise ValueError("t must be strictly increasing")
    mean_step = (arr[-1] - arr[0]) / (arr.shape[0] - 1)
    if np.max(np.abs(steps - mean_step)) > UNIFORM_RTOL * mean_step:
        raise ValueError(
            "t must be uniformly sampled (max relative step deviation "
            f"{np.max(np.abs(steps - mean_step)) / mean_step:.3g} > {UNIFORM_RTOL:g})"
        )
    return arr


def _sample_step(t: FloatArray) -> float:
    """Mean sample step of a validated time vector."""
    return float((t[-1] - t[0]) / (t.shape[0] - 1))


def _as_series(x: npt.ArrayLike, name: str, n_t: int) -> tuple[FloatArray, bool]:
    """Return ``x`` as a ``(T, N)`` float64 array and whether it was 1-D."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim not in (1, _MATRIX_NDIM) or arr.shape[0] != n_t:
        raise ValueError(
            f"{name} must have shape (T,) or (T, N) with T = len(t) = {n_t}; "
            f"got shape {arr.shape}"
        )
    if arr.ndim == 1:
        return arr[:, np.newaxis], True
    if arr.shape[1] == 0:
        raise ValueError(f"{name} must have at least one agent column; got {arr.shape}")
    return arr, False


def _as_reference(x: npt.ArrayLike, name: str, n_t: int) -> FloatArray:
    """Return a leader signal as a ``(T,)`` float64 array."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != (n_t,):
        raise ValueError(
            f"{name} must have shape (T,) with T = len(t) = {n_t}; "
            f"got shape {arr.shape}"
        )
    return arr


def _squeeze(values: FloatArray, was_1d: bool) -> FloatArray:
    """Drop the agent axis (axis 0 of a per-agent result) for a 1-D input."""
    return np.asarray(values[0], dtype=np.float64) if was_1d else values


def _window_slice(
    t: FloatArray, window: Window | None, min_samples: int = _MIN_SAMPLES_MOMENT
) -> slice:
    """Slice of the samples of ``t`` inside ``window`` (``None``: all samples)."""
    if window is None:
        return slice(0, t.shape[0])
    try:
        bounds = np.asarray(window, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"window must be a pair (t_start, t_end); got {window!r}"
        ) from err
    if bounds.shape != (_WINDOW_LEN,):
        raise ValueError(f"window must be a pair (t_start, t_end); got {window!r}")
    t_start, t_end = float(bounds[0]), float(bounds[1])
    if not (math.isfinite(t_start) and math.isfinite(t_end)):
        raise ValueError(f"window bounds must be finite; got {window!r}")
    if t_start >= t_end:
        raise ValueError(f"window must satisfy t_start < t_end; got {window!r}")
    tol = WINDOW_EDGE_TOL * _sample_step(t)
    lo = int(np.searchsorted(t, t_start - tol, side="left"))
    hi = int(np.searchsorted(t, t_end + tol, side="right"))
    if hi - lo < min_samples:
        raise ValueError(
            f"window {window!r} holds {max(hi - lo, 0)} samples of t "
            f"(t spans [{t[0]:g}, {t[-1]:g}]); at least {min_samples} needed"
        )
    return slice(lo, hi)


def _check_omegas(omegas: npt.ArrayLike, name: str) -> FloatArray:
    """Return angular frequencies as a ``(M,)`` float64 array of positive values."""
    arr = np.atleast_1d(np.asarray(omegas, dtype=np.float64))
    if arr.ndim != 1 or arr.shape[0] == 0:
        raise ValueError(
            f"{name} must be a scalar or a 1-D array; got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"{name} must be finite and > 0 (rad/s); got {arr}")
    return arr


# --------------------------------------------------------------------------------
# small math helpers
# --------------------------------------------------------------------------------


@_quiet
def wrap_deg(angle: npt.ArrayLike) -> FloatArray:
    r"""Wrap angles in degrees to the half-open interval (-180, 180].

    .. math::

        \operatorname{wrap}(x) = 180 - \big((180 - x) \bmod 360\big)

    Parameters
    ----------
    angle : array_like
        Angles in degrees.

    Returns
    -------
    ndarray
        Wrapped angles, same shape as ``angle``.

    Examples
    --------
    >>> wrap_deg([190.0, -180.0, 180.0, 0.0]).tolist()
    [-170.0, 180.0, 180.0, 0.0]
    """
    arr = np.asarray(angle, dtype=np.float64)
    return np.asarray(
        HALF_TURN_DEG - np.mod(HALF_TURN_DEG - arr, FULL_TURN_DEG), dtype=np.float64
    )


def _trapezoid(x: FloatArray, t: FloatArray) -> FloatArray:
    """Trapezoid integral of ``x`` (axis 0) over ``t``."""
    steps = np.diff(t)[:, np.newaxis]
    return np.asarray(np.sum(0.5 * (x[1:] + x[:-1]) * steps, axis=0), dtype=np.float64)


def _fit_sines(x: FloatArray, t: FloatArray, omegas: FloatArray) -> FloatArray:
    """Joint least-squares coefficients of sines at ``omegas`` plus an offset.

    Returns an array of shape ``(2 M + 1, N)``: rows ``2 m`` / ``2 m + 1`` are the
    sine / cosine coefficients of ``omegas[m]``, the last row is the offset. Columns
    of ``x`` with a non-finite sample are ``nan``.
    """
    phase = t[:, np.newaxis] * omegas[np.newaxis, :]
    n_cols = _COLS_PER_FREQ * omegas.shape[0] + _OFFSET_COLS
    design = np.empty((t.shape[0], n_cols))
    design[:, 0:-1:_COLS_PER_FREQ] = np.sin(phase)
    design[:, 1:-1:_COLS_PER_FREQ] = np.cos(phase)
    design[:, -1] = 1.0
    if t.shape[0] < n_cols:
        raise ValueError(
            f"window holds {t.shape[0]} samples; the sine fit needs at least {n_cols}"
        )
    coef = np.full((n_cols, x.shape[1]), np.nan)
    finite = np.all(np.isfinite(x), axis=0)
    if np.any(finite):
        sol, _, rank, _ = np.linalg.lstsq(design, x[:, finite], rcond=None)
        if rank < n_cols:
            raise ValueError(
                "sine fit is rank deficient: the window is too short, or omega(s) "
                f"{omegas} are duplicated or aliased at the sample rate"
            )
        coef[:, finite] = sol
    return coef


def _period_weights(length: float) -> FloatArray:
    r"""Trapezoid weights integrating a sampled signal over ``length`` sample steps.

    With :math:`L = \lfloor \ell \rfloor` and :math:`f = \ell - L`, samples
    :math:`0..L` get the trapezoid weights (1/2, 1, ..., 1, 1/2) and the partial
    step :math:`[L, L + f]` of the linear interpolant adds :math:`f - f^2/2` to
    sample ``L`` and :math:`f^2/2` to sample ``L + 1``, so that

    .. math::

        \sum_k w_k x_k \approx \int_0^{\ell} x(s)\,ds

    for any real ``length``; the result has ``L + 2`` entries.
    """
    whole = math.floor(length)
    frac = length - whole
    weights = np.ones(whole + _MIN_SAMPLES_DIFF)
    weights[0] = 0.5
    weights[whole] = 0.5 + frac - 0.5 * frac**2
    weights[whole + 1] = 0.5 * frac**2
    return weights


def _amp_phase(coef: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Amplitudes and phases ``(M, N)`` from :func:`_fit_sines` coefficients."""
    a = coef[0:-1:_COLS_PER_FREQ]
    b = coef[1:-1:_COLS_PER_FREQ]
    return np.hypot(a, b), np.arctan2(b, a)


def _lag_from_phases(theta_y: FloatArray, theta_ref: FloatArray) -> FloatArray:
    """Phase lag in degrees, positive = lag, wrapped to (-180, 180]."""
    return wrap_deg(-np.degrees(theta_y - theta_ref))


# --------------------------------------------------------------------------------
# windows and error metrics
# --------------------------------------------------------------------------------


def default_window(t: npt.ArrayLike, fraction: float = STEADY_STATE_FRACTION) -> Window:
    r"""Default steady-state window: the last ``fraction`` of the horizon.

    .. math::

        W = [t_{\mathrm{end}} - f\,(t_{\mathrm{end}} - t_0),\; t_{\mathrm{end}}]

    With ``t[0] = 0`` and ``f = 1/2`` this is the :math:`W = [T/2, T]` of
    docs/model.md §11; with ``t[0] != 0`` it is still the second half of the
    simulated span.

    Parameters
    ----------
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    fraction : float, optional
        Share of the horizon in the window, in (0, 1].

    Returns
    -------
    tuple of float
        ``(t_start, t_end)`` in seconds.

    Examples
    --------
    >>> default_window([10.0, 20.0, 30.0, 40.0, 50.0])
    (30.0, 50.0)
    """
    tt = _check_time(t)
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1]; got {fraction}")
    t0, t_end = float(tt[0]), float(tt[-1])
    return (t_end - fraction * (t_end - t0), t_end)


@_quiet
def rms(e: npt.ArrayLike, t: npt.ArrayLike, window: Window) -> FloatArray:
    r"""Root mean square over the window samples, per agent.

    .. math::

        \mathrm{RMS}_j = \sqrt{\frac{1}{|W|} \sum_{k \in W} e_{j,k}^2}

    Parameters
    ----------
    e : array_like, shape (T, N) or (T,)
        Signal, e.g. the tracking error ``y - y_ref``.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N,) or ()
        RMS per agent, in the unit of ``e``.
    """
    tt = _check_time(t)
    x, was_1d = _as_series(e, "e", tt.shape[0])
    xw = x[_window_slice(tt, window)]
    return _squeeze(np.sqrt(np.mean(xw**2, axis=0)), was_1d)


@_quiet
def iae(e: npt.ArrayLike, t: npt.ArrayLike, window: Window | None = None) -> FloatArray:
    r"""Integral of the absolute error (trapezoid rule), per agent.

    .. math::

        \mathrm{IAE}_j = \int_W |e_j(t)|\,dt

    Parameters
    ----------
    e : array_like, shape (T, N) or (T,)
        Signal, e.g. the tracking error ``y - y_ref``.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    window : tuple of float, optional
        ``(t_start, t_end)`` in seconds; ``None`` integrates over the whole run.

    Returns
    -------
    ndarray, shape (N,) or ()
        IAE per agent, in the unit of ``e`` times seconds.
    """
    tt = _check_time(t)
    x, was_1d = _as_series(e, "e", tt.shape[0])
    sl = _window_slice(tt, window, _MIN_SAMPLES_DIFF)
    return _squeeze(_trapezoid(np.abs(x[sl]), tt[sl]), was_1d)


@_quiet
def max_abs(e: npt.ArrayLike, t: npt.ArrayLike, window: Window) -> FloatArray:
    r"""Maximum absolute value over the window, per agent.

    .. math::

        \mathrm{MAX}_j = \max_{k \in W} |e_{j,k}|

    Parameters
    ----------
    e : array_like, shape (T, N) or (T,)
        Signal, e.g. the tracking error ``y - y_ref``.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N,) or ()
        Maximum of ``|e|`` per agent.
    """
    tt = _check_time(t)
    x, was_1d = _as_series(e, "e", tt.shape[0])
    xw = x[_window_slice(tt, window)]
    return _squeeze(np.max(np.abs(xw), axis=0), was_1d)


@_quiet
def consensus_disagreement(
    y: npt.ArrayLike, t: npt.ArrayLike, window: Window
) -> dict[str, float]:
    r"""Disagreement among the follower outputs over the window.

    .. math::

        D(t) = \sqrt{\frac{1}{N} \sum_j \big(y_j(t) - \bar y(t)\big)^2},
        \qquad \bar y = \frac{1}{N} \sum_j y_j

    Parameters
    ----------
    y : array_like, shape (T, N)
        Follower outputs.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    dict
        ``"rms"``: :math:`\sqrt{\operatorname{mean}_W D^2}`; ``"pairwise_max"``:
        :math:`\max_W \max_{j,k} |y_j - y_k|` (the largest spread), both in the unit
        of ``y``.
    """
    tt = _check_time(t)
    arr = np.asarray(y, dtype=np.float64)
    if arr.ndim != _MATRIX_NDIM:
        raise ValueError(f"y must have shape (T, N); got shape {arr.shape}")
    x, _ = _as_series(arr, "y", tt.shape[0])
    xw = x[_window_slice(tt, window)]
    disagreement = np.std(xw, axis=1)
    spread = np.max(xw, axis=1) - np.min(xw, axis=1)
    return {
        "rms": float(np.sqrt(np.mean(disagreement**2))),
        "pairwise_max": float(np.max(spread)),
    }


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


# --------------------------------------------------------------------------------
# control effort
# --------------------------------------------------------------------------------


@_quiet
def u_rms(u: npt.ArrayLike, t: npt.ArrayLike, window: Window) -> FloatArray:
    r"""RMS of the command over the window, per agent.

    .. math::

        \mathrm{RMS}(u_j) = \sqrt{\frac{1}{|W|} \sum_{k \in W} u_{j,k}^2}

    Parameters
    ----------
    u : array_like, shape (T, N) or (T,)
        Commands.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N,) or ()
        RMS command per agent, in the unit of ``u``.
    """
    tt = _check_time(t)
    x, was_1d = _as_series(u, "u", tt.shape[0])
    xw = x[_window_slice(tt, window)]
    return _squeeze(np.sqrt(np.mean(xw**2, axis=0)), was_1d)


@_quiet
def total_variation(u: npt.ArrayLike, t: npt.ArrayLike, window: Window) -> FloatArray:
    r"""Total variation of the command over the window samples (chattering).

    .. math::

        \mathrm{TV}_j = \sum_{k, k-1 \in W} |u_{j,k} - u_{j,k-1}|

    Only differences between two samples inside the window count. TV depends on
    the sampling of a noisy signal: compare runs at equal ``dt``.

    Parameters
    ----------
    u : array_like, shape (T, N) or (T,)
        Commands.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    window : tuple of float
        ``(t_start, t_end)`` in seconds.

    Returns
    -------
    ndarray, shape (N,) or ()
        Total variation per agent, in the unit of ``u``.
    """
    tt = _check_time(t)
    x, was_1d = _as_series(u, "u", tt.shape[0])
    xw = x[_window_slice(tt, window, _MIN_SAMPLES_DIFF)]
    return _squeeze(np.sum(np.abs(np.diff(xw, axis=0)), axis=0), was_1d)


@_quiet
def sat_fraction(
    u: npt.ArrayLike,
    u_max: float | npt.ArrayLike,
    t: npt.ArrayLike,
    window: Window,
    tol: float = SAT_TOL,
) -> FloatArray:
    r"""Fraction of window samples at which the command is saturated.

    .. math::

        s_j = \frac{1}{|W|}\,\#\{k \in W : |u_{j,k}| \ge u_{\max,j} - \text{tol}\}

    Parameters
    ----------
    u : array_like, shape (T, N) or (T,)
        Commands.
    u_max : float or array_like, shape (N,)
        Saturation level (> 0), common or per agent.
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    window : tuple of float
        ``(t_start, t_end)`` in seconds.
    tol : float, optional
        Non-negative tolerance in the unit of ``u``.

    Returns
    -------
    ndarray, shape (N,) or ()
        Fraction in [0, 1] per agent.
    """
    tt = _check_time(t)
    x, was_1d = _as_series(u, "u", tt.shape[0])
    limit = np.asarray(u_max, dtype=np.float64)
    if limit.ndim > 1 or (limit.ndim == 1 and limit.shape[0] != x.shape[1]):
        raise ValueError(
            f"u_max must be a scalar or have shape (N,) = ({x.shape[1]},); "
            f"got shape {limit.shape}"
        )
    if not np.all(np.isfinite(limit)) or np.any(limit <= 0.0):
        raise ValueError(f"u_max must be finite and > 0; got {limit}")
    if not (math.isfinite(tol) and tol >= 0.0):
        raise ValueError(f"tol must be finite and >= 0; got {tol}")
    xw = x[_window_slice(tt, window)]
    saturated = np.abs(xw) >= limit - tol
    return _squeeze(np.mean(saturated, axis=0, dtype=np.float64), was_1d)


# --------------------------------------------------------------------------------
# comparison and summary
# --------------------------------------------------------------------------------


@_quiet
def improvement(m_a: npt.ArrayLike, m_b: npt.ArrayLike) -> FloatArray:
    r"""Relative improvement of metric ``m_a`` (proposed) over ``m_b`` (baseline).

    .. math::

        I = 1 - \frac{M_a}{M_b}

    Elementwise with broadcasting. ``I > 0`` means ``m_a`` is smaller (better for
    an error or effort metric). Where ``m_b == 0`` the ratio is undefined and the
    result is ``nan``. Pass ``abs`` of signed metrics such as the phase lag.

    Parameters
    ----------
    m_a, m_b : array_like
        Metric of the proposed method and of the baseline, broadcastable.

    Returns
    -------
    ndarray
        Improvement, broadcast shape of the inputs (0-d for scalars).

    Examples
    --------
    >>> float(improvement(1.0, 2.0))
    0.5
    """
    a = np.asarray(m_a, dtype=np.float64)
    b = np.asarray(m_b, dtype=np.float64)
    try:
        shape = np.broadcast_shapes(a.shape, b.shape)
    except ValueError as err:
        raise ValueError(
            f"m_a (shape {a.shape}) and m_b (shape {b.shape}) do not broadcast"
        ) from err
    a_b = np.broadcast_to(a, shape)
    b_b = np.broadcast_to(b, shape)
    ratio = np.divide(a_b, b_b, out=np.full(shape, np.nan), where=b_b != 0.0)
    return np.asarray(1.0 - ratio, dtype=np.float64)


def component_key(metric: str, omega: float) -> str:
    """Name of a per-component metric of a multi-sine run, e.g. ``phase_lag_deg@0.5``.

    Examples
    --------
    >>> component_key("phase_lag_deg", 1.25)
    'phase_lag_deg@1.25'
    """
    return f"{metric}@{omega:g}"


@_quiet
def summarize(
    t: npt.ArrayLike,
    y: npt.ArrayLike,
    y_ref: npt.ArrayLike,
    u: npt.ArrayLike,
    u_max: float | npt.ArrayLike,
    omega: float | npt.ArrayLike | None,
    window: Window | None = None,
) -> dict[str, FloatArray]:
    """All per-agent benchmark metrics of one run over the steady-state window.

    The tracking error is ``e = y - y_ref``. Every metric, including ``iae``, is
    evaluated over ``window``.

    Parameters
    ----------
    t : array_like, shape (T,)
        Uniformly sampled, strictly increasing time (s).
    y : array_like, shape (T, N) or (T,)
        Follower outputs.
    y_ref : array_like, shape (T,)
        Leader output.
    u : array_like, same shape as ``y``
        Commands.
    u_max : float or array_like, shape (N,)
        Saturation level (> 0), common or per agent.
    omega : float, array_like of float, or None
        Reference angular frequency (rad/s). A sequence of ``M >= 2`` distinct
        frequencies is a multi-sine reference: all components are fitted jointly
        (docs/model.md §11: one phase and amplitude per component), every
        component gets ``phase_lag_deg@<omega>`` and ``amplitude_ratio@<omega>``
        (:func:`component_key`), and ``phase_lag_deg`` / ``amplitude_ratio`` are
        those of the *first* entry (pass the dominant
        component first). ``None`` for a non-sinusoidal reference, in which case
        ``phase_lag_deg`` and ``amplitude_ratio`` are nan.
    window : tuple of float, optional
        ``(t_start, t_end)`` in seconds; default :func:`default_window`.

    Returns
    -------
    dict of str to ndarray
        Keys ``"rms"``, ``"iae"``, ``"max_abs"``, ``"phase_lag_deg"``,
        ``"amplitude_ratio"``, ``"u_rms"``, ``"u_tv"``, ``"sat_frac"`` (plus the
        per-component keys of a multi-sine run); each value has shape (N,) (or ()
        for a 1-D ``y``).
    """
    tt = _check_time(t)
    yy = np.asarray(y, dtype=np.float64)
    _, was_1d = _as_series(yy, "y", tt.shape[0])
    ref = _as_reference(y_ref, "y_ref", tt.shape[0])
    uu = np.asarray(u, dtype=np.float64)
    if uu.shape != yy.shape:
        raise ValueError(f"u must have the shape of y {yy.shape}; got {uu.shape}")
    win = default_window(tt) if window is None else window
    err = yy - (ref if was_1d else ref[:, np.newaxis])
    components: dict[str, FloatArray] = {}
    omegas = None if omega is None else np.atleast_1d(np.asarray(omega, float))
    if omegas is None:
        nan = np.full(yy.shape[1:], np.nan)
        lag, ratio = nan, nan.copy()
    elif omegas.shape[0] == 1:
        lag = phase_lag_deg(yy, ref, tt, float(omegas[0]), win)
        ratio = amplitude_ratio(yy, ref, tt, float(omegas[0]), win)
    else:
        lags = phase_lag_multisine_deg(yy, ref, tt, omegas, win)  # (..., M)
        ratios = amplitude_ratio_multisine(yy, ref, tt, omegas, win)
        lag, ratio = lags[..., 0], ratios[..., 0]
        for m, w in enumerate(omegas.tolist()):
            components[component_key("phase_lag_deg", w)] = lags[..., m]
            components[component_key("amplitude_ratio", w)] = ratios[..., m]
    return {
        "rms": rms(err, tt, win),
        "iae": iae(err, tt, win),
        "max_abs": max_abs(err, tt, win),
        "phase_lag_deg": lag,
        "amplitude_ratio": ratio,
        "u_rms": u_rms(uu, tt, win),
        "u_tv": total_variation(uu, tt, win),
        "sat_frac": sat_fraction(uu, u_max, tt, win),
        **components,
    }
