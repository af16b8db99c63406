r"""Leader reference :math:`y_r(t)` with exact first and second derivatives.

The leader is a signal, not an agent (docs/model.md §4.2). One numba kernel,
:func:`leader_eval`, evaluates it; the simulator's compiled kernels call it every
plant step, and :func:`reference` loops the same kernel over a time grid, so both
agree bit for bit.

=============  ============================  ====================================  =====
code           symbol                        meaning                               shape
=============  ============================  ====================================  =====
``y``          :math:`y_r(t)`                leader output                         ()
``yd``         :math:`\dot y_r(t)`           first derivative                      ()
``ydd``        :math:`\ddot y_r(t)`          second derivative                     ()
``amps``       :math:`A_m`                   sinusoid amplitudes; step height [0]  (M,)
``freqs``      :math:`\omega_m`              angular frequencies (rad/s)           (M,)
``phases``     :math:`\phi_m`                phases (rad)                          (M,)
``offset``     :math:`c`                     constant offset                       ()
``t0``         :math:`t_0`                   start of the step / ramp (s)          ()
``rise``       :math:`T_r`                   blend (rise) time (s)                 ()
``slope``      :math:`m_r`                   final ramp slope                      ()
``tau``        :math:`\tau`                  (t - t0) / rise, clipped to [0, 1]    ()
``s``          :math:`s(\tau)`               quintic smooth-step profile           ()
``S``          :math:`S(\tau)`               :math:`\int_0^\tau s`                 ()
``half``       :math:`h`                     half period of a step train (s)       ()
``k``          :math:`k`                     index of the current edge             ()
=============  ============================  ====================================  =====

The smooth step is the minimum-jerk quintic

.. math::

    s(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5, \qquad
    s'(\tau) = 30\tau^2(1-\tau)^2, \qquad s''(\tau) = 60\tau(1-\tau)(1-2\tau),

with :math:`s(0)=0`, :math:`s(1)=1` and :math:`s'=s''=0` at both ends, so the step,
the ramp and the step train are :math:`C^2`. The step train (``steps``) has one edge
every half period :math:`h = \pi/\omega_0` from :math:`t_0`; edge :math:`k` starts
at :math:`t_0 + k h` and rises (even :math:`k`) or falls (odd :math:`k`) by
:math:`A_0`, so between edges the output rests at :math:`c` or :math:`c + A_0`.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from masenv.simulator.config import LEADER_KINDS, LeaderConfig
from masenv.simulator.types import FloatArray

__all__ = [
    "KIND_MULTISINE",
    "KIND_RAMP",
    "KIND_SINE",
    "KIND_STEP",
    "KIND_STEPS",
    "LeaderParams",
    "leader_eval",
    "leader_params",
    "reference",
    "reference_freqs",
]

#: Integer codes of :data:`masenv.simulator.config.LEADER_KINDS` used by the kernels.
KIND_SINE = LEADER_KINDS.index("sine")
KIND_MULTISINE = LEADER_KINDS.index("multisine")
KIND_STEP = LEADER_KINDS.index("step")
KIND_RAMP = LEADER_KINDS.index("ramp")
KIND_STEPS = LEADER_KINDS.index("steps")

# Coefficients of s(tau) = C3 tau^3 + C4 tau^4 + C5 tau^5 (minimum-jerk quintic).
_C3 = 10.0
_C4 = -15.0
_C5 = 6.0


class LeaderParams(NamedTuple):
    """Arguments of :func:`leader_eval` (without ``t``) derived from a config."""

    kind: int
    amps: FloatArray
    freqs: FloatArray
    phases: FloatArray
    offset: float
    t0: float
    rise: float
    slope: float


#: Bound of every leader output and partial sum: products that overflow are clamped
#: here, so sums of components never meet inf - inf (NaN).
_BIG = 1e300


@numba.njit(cache=True, inline="always")
def _prod(a: float, b: float) -> float:
    """a * b clamped to +-_BIG, and exactly 0 if either factor is 0 (no 0 * inf)."""
    if a == 0.0 or b == 0.0:
        return 0.0
    return min(max(a * b, -_BIG), _BIG)


@numba.njit(cache=True, error_model="numpy")
def _steps_eval(
    height: float, omega: float, offset: float, t0: float, rise: float, t: float
) -> tuple[float, float, float]:
    """The step train: edge k = floor((t - t0) / half) up (even) or down (odd).

    ``omega > 0`` and ``0 < rise <= pi / omega`` (checked by the configuration).
    """
    elapsed = t - t0
    if not elapsed > 0.0:  # before the first edge (and t = nan): the rest level
        return min(max(offset, -_BIG), _BIG), 0.0, 0.0
    half = math.pi / omega
    k = np.floor(elapsed / half)  # a float (math.floor gives an int in numba)
    if not math.isfinite(k):  # beyond every representable edge: hold the level
        return min(max(offset, -_BIG), _BIG), 0.0, 0.0
    tau = min(max((elapsed - k * half) / rise, 0.0), 1.0)
    sq = tau * tau
    s = sq * tau * (_C3 + tau * (_C4 + tau * _C5))
    ds = sq * (3.0 * _C3 + tau * (4.0 * _C4 + tau * 5.0 * _C5))
    dds = tau * (6.0 * _C3 + tau * (12.0 * _C4 + tau * 20.0 * _C5))
    sign = 1.0
    if k - 2.0 * np.floor(0.5 * k) != 0.0:  # odd k: a falling edge
        s = 1.0 - s
        sign = -1.0
    y = min(max(offset + _prod(height, s), -_BIG), _BIG)
    return y, _prod(sign * height, ds / rise), _prod(sign * height, dds / rise / rise)


@numba.njit(cache=True, error_model="numpy")
def leader_eval(
    kind: int,
    amps: FloatArray,
    freqs: FloatArray,
    phases: FloatArray,
    offset: float,
    t0: float,
    rise: float,
    slope: float,
    t: float,
) -> tuple[float, float, float]:
    r"""Leader output and its first two derivatives at time ``t``.

    .. math::

        \text{sine/multisine:}\quad
        y_r = c + \sum_m A_m \sin(\omega_m t + \phi_m), \quad
        \dot y_r = \sum_m A_m \omega_m \cos(\cdot), \quad
        \ddot y_r = -\sum_m A_m \omega_m^2 \sin(\cdot)

        \text{step:}\quad y_r = c + A_0\, s(\tau), \quad
        \dot y_r = A_0 s'(\tau) / T_r, \quad \ddot y_r = A_0 s''(\tau) / T_r^2

        \text{ramp:}\quad y_r = c + m_r T_r S(\tau'), \quad
        \dot y_r = m_r\, s(\tau), \quad \ddot y_r = m_r s'(\tau) / T_r

        \text{steps:}\quad y_r = c + A_0 \sigma_k(\tau_k), \quad
        \dot y_r = \pm A_0 s'(\tau_k) / T_r, \quad
        \ddot y_r = \pm A_0 s''(\tau_k) / T_r^2

    with :math:`\tau' = (t - t_0)/T_r`, :math:`\tau = \mathrm{clip}(\tau', 0, 1)`,
    :math:`S(\tau') = \int_0^{\tau} s + \max(\tau' - 1, 0)` and
    :math:`S(1) = 1/2`. For ``steps``, :math:`k = \lfloor (t - t_0)/h \rfloor`
    with :math:`h = \pi/\omega_0`, :math:`\tau_k = \mathrm{clip}((t - t_0 - k h)
    / T_r, 0, 1)`, :math:`\sigma_k = s` and the sign + for even :math:`k`,
    :math:`\sigma_k = 1 - s` and the sign - for odd :math:`k`; before :math:`t_0`
    the output is :math:`c`. The ``sine`` kind uses only the first component.

    Parameters
    ----------
    kind : int
        Index of the kind in :data:`masenv.simulator.config.LEADER_KINDS`.
    amps, freqs, phases : ndarray of float64, shape (M,)
        Sinusoid components; ``amps[0]`` is the step height.
    offset, t0, rise, slope : float
        See :class:`masenv.simulator.config.LeaderConfig` (``rise`` is ``rise_time``).
    t : float
        Time (s).

    Returns
    -------
    y, yd, ydd : float
        :math:`y_r(t)`, :math:`\dot y_r(t)`, :math:`\ddot y_r(t)`.
    """
    if kind in (KIND_SINE, KIND_MULTISINE):
        n = 1 if kind == KIND_SINE else amps.shape[0]
        y = 0.0
        yd = 0.0
        ydd = 0.0
        scale = _BIG / (n + 1)  # partial sums stay finite
        for m in range(n):
            a = amps[m]
            w = freqs[m]
            arg = w * t + phases[m]
            sn = math.sin(arg) if math.isfinite(arg) else 0.0
            cs = math.cos(arg) if math.isfinite(arg) else 1.0
            y += min(max(_prod(a, sn), -scale), scale)
            yd += min(max(_prod(_prod(a, w), cs), -scale), scale)
            ydd -= min(max(_prod(_prod(_prod(a, w), w), sn), -scale), scale)
        return min(max(offset + y, -_BIG), _BIG), yd, ydd
    if kind == KIND_STEPS:
        return _steps_eval(amps[0], freqs[0], offset, t0, rise, t)
    # rise > 0: (t - t0) / rise is finite or +-inf, and tau is clipped to [0, 1]
    tau_raw = (t - t0) / rise
    tau = min(max(tau_raw, 0.0), 1.0)
    sq = tau * tau
    s = sq * tau * (_C3 + tau * (_C4 + tau * _C5))
    ds = sq * (3.0 * _C3 + tau * (4.0 * _C4 + tau * 5.0 * _C5))
    if kind == KIND_STEP:
        dds = tau * (6.0 * _C3 + tau * (12.0 * _C4 + tau * 20.0 * _C5))
        h = amps[0]
        # ds / rise / rise: no underflow of rise * rise to 0 (0 / 0 = NaN)
        y = min(max(offset + _prod(h, s), -_BIG), _BIG)
        return y, _prod(h, ds / rise), _prod(h, dds / rise / rise)
    # ramp: integral of the smooth step, then unit slope (in tau) after the blend
    big_s = sq * sq * (_C3 / 4.0 + tau * (_C4 / 5.0 + tau * _C5 / 6.0))
    big_s += min(max(tau_raw - 1.0, 0.0), _BIG)
    y = min(max(offset + _prod(slope, _prod(rise, big_s)), -_BIG), _BIG)
    return y, _prod(slope, s), _prod(slope, ds / rise)


@numba.njit(cache=True, error_model="numpy")
def _eval_many(
    kind: int,
    amps: FloatArray,
    freqs: FloatArray,
    phases: FloatArray,
    offset: float,
    t0: float,
    rise: float,
    slope: float,
    t: FloatArray,
    y: FloatArray,
    yd: FloatArray,
    ydd: FloatArray,
) -> None:
    for i in range(t.shape[0]):
        y[i], yd[i], ydd[i] = leader_eval(
            kind, amps, freqs, phases, offset, t0, rise, slope, t[i]
        )


def leader_params(cfg: LeaderConfig) -> LeaderParams:
    """Kernel arguments of a leader configuration.

    Parameters
    ----------
    cfg : LeaderConfig
        Validated leader configuration.

    Returns
    -------
    LeaderParams
        ``leader_eval(*leader_params(cfg), t)`` evaluates the reference.
    """
    return LeaderParams(
        kind=LEADER_KINDS.index(cfg.kind),
        amps=np.array(cfg.amplitudes, dtype=np.float64),
        freqs=np.array(cfg.freqs, dtype=np.float64),
        phases=np.array(cfg.phases, dtype=np.float64),
        offset=float(cfg.offset),
        t0=float(cfg.t0),
        rise=float(cfg.rise_time),
        slope=float(cfg.slope),
    )


def reference(
    cfg: LeaderConfig, t: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Leader reference and derivatives on a time grid (plots, metrics).

    Loops :func:`leader_eval` over ``t``, so it agrees with the kernels exactly.

    Parameters
    ----------
    cfg : LeaderConfig
        Leader configuration.
    t : array_like
        Times (s), any shape.

    Returns
    -------
    y, yd, ydd : ndarray, same shape as ``t``
        :math:`y_r`, :math:`\\dot y_r`, :math:`\\ddot y_r`.

    Examples
    --------
    >>> y, yd, ydd = reference(LeaderConfig(kind="step", amplitudes=(2.0,),
    ...                                     freqs=(0.0,), phases=(0.0,)), [0.0, 9.0])
    >>> y.tolist(), yd.tolist()
    ([0.0, 2.0], [0.0, 0.0])
    """
    times = np.asarray(t, dtype=np.float64)
    flat = np.ascontiguousarray(times.ravel())
    y = np.empty_like(flat)
    yd = np.empty_like(flat)
    ydd = np.empty_like(flat)
    _eval_many(*leader_params(cfg), flat, y, yd, ydd)
    return y.reshape(times.shape), yd.reshape(times.shape), ydd.reshape(times.shape)


def reference_freqs(cfg: LeaderConfig) -> tuple[float, ...] | None:
    """Angular frequencies of a sinusoidal reference (phase-lag metrics).

    Parameters
    ----------
    cfg : LeaderConfig
        Leader configuration.

    Returns
    -------
    tuple of float or None
        ``(freqs[0],)`` for ``sine``; every component frequency for ``multisine``,
        in configuration order, skipping components with zero amplitude or zero
        frequency (they are constants); ``None`` for ``step``/``ramp``/``steps``
        (not sinusoidal) or when no component oscillates.
    """
    if cfg.kind == "sine":
        comps = list(zip(cfg.amplitudes[:1], cfg.freqs[:1], strict=True))
    elif cfg.kind == "multisine":
        comps = list(zip(cfg.amplitudes, cfg.freqs, strict=True))
    else:
        return None
    out = tuple(w for a, w in comps if a != 0.0 and w > 0.0)
    return out or None
