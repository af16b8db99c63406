"""Shared pieces of the benchmark metrics: constants, argument checks, fits.

The time, series and window checks every metric of :mod:`masenv.simulator.metrics`
runs (each raises ValueError naming the argument), the least-squares sine fit and
phase helpers, and the tolerances with their reasons. Public names are re-exported
by :mod:`masenv.simulator.metrics`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import numpy as np
import numpy.typing as npt

from masenv.simulator.types import FloatArray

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


# --------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _quiet(func: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``func`` without numpy's floating-point warnings (results unchanged)."""

    @functools.wraps(func)
    def run(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return func(*args, **kwargs)

    return run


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
