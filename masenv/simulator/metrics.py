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

import math

import numpy as np
import numpy.typing as npt

from masenv.simulator.metrics_base import (
    _MATRIX_NDIM,
    _MIN_SAMPLES_DIFF,
    FULL_TURN_DEG,
    HALF_TURN_DEG,
    SAT_TOL,
    STEADY_STATE_FRACTION,
    UNIFORM_RTOL,
    WINDOW_EDGE_TOL,
    Window,
    _as_reference,
    _as_series,
    _check_time,
    _quiet,
    _squeeze,
    _trapezoid,
    _window_slice,
    wrap_deg,
)
from masenv.simulator.metrics_phase import (
    amplitude_ratio,
    amplitude_ratio_multisine,
    multisine_fit,
    phase_lag_deg,
    phase_lag_multisine_deg,
    phase_lag_xcorr_deg,
    sinusoid_fit,
)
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
# control effort
# --------------------------------------------------------------------------------


@_quiet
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
