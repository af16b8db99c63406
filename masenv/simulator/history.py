r"""Continuous extension of the delayed states: cubic Hermite over a step history.

A delayed argument :math:`x_{j,i}(t - \tau_{j,i})` is needed at every RK4 stage time
:math:`t_k + c\,h` with :math:`c \in \{0, 1/2, 1\}` (:math:`h` = ``dt``). The history
keeps, for every delayed state and every plant step m, the state :math:`x_m`, the
step's first stage :math:`k_1^{(m)} = f(t_m^+)` (the right derivative: the actuator
output w is held per plant step, so :math:`\dot x_{j,n}` jumps at step boundaries)
and its last stage :math:`k_4^{(m)}`, an :math:`O(h^3)` estimate of the left
derivative :math:`f(t_{m+1}^-)`. On :math:`[t_m, t_{m+1}]`, with
:math:`\theta = (s - t_m)/h`,

.. math::

    x(t_m + \theta h) \approx h_{00}(\theta)\, x_m + h\, h_{10}(\theta)\, k_1^{(m)}
        + h_{01}(\theta)\, x_{m+1} + h\, h_{11}(\theta)\, k_4^{(m)},

    h_{00} = (1 + 2\theta)(1 - \theta)^2,\quad h_{10} = \theta (1 - \theta)^2,\quad
    h_{01} = \theta^2 (3 - 2\theta),\quad h_{11} = \theta^2 (\theta - 1).

This cubic is exactly the classical continuous extension of RK4 (the dense output
whose value and slope match :math:`x_m, k_1` and :math:`x_{m+1}, k_4`); its error is
:math:`O(h^4)` uniformly, so the method of steps keeps RK4's global order 4
(Bellen & Zennaro 2003, ch. 5: uniform order min(p, q + 1) with q = 3 here).
Choosing :math:`k_4` for the left derivative (rather than :math:`k_1` of the next
step with the jump of w removed) makes every interval complete at the end of its
own step, which is what delays shorter than one step need.

Symbol table:

==========  ======================  ==========  ====================================
code        symbol                  shape       meaning
==========  ======================  ==========  ====================================
``lag``     :math:`L = \tau / h`    ()          delay in plant steps (> 0)
``c``       :math:`c_s`             ()          stage time fraction: 0, 1/2 or 1
``p``       :math:`c - L`           ()          argument relative to t_k, in steps
``o``       :math:`o`               int         interval start relative to tick k
``theta``   :math:`\theta`          ()          position in the interval
``w``       weights                 (4,)        h00, h h10, h01, h h11
==========  ======================  ==========  ====================================

Cases: :math:`p \le 0` reads the completed interval :math:`o = \lfloor p \rfloor`,
:math:`\theta = p - o` (on-grid delays give :math:`\theta \in \{0, 1/2\}`, and
:math:`\theta = 0` is an exact shift). :math:`p > 0` (delays shorter than
:math:`c\,h`: the argument lies inside the step being taken) extrapolates the last
completed interval, :math:`o = -1`, :math:`\theta = 1 + p \in (1, 2)`; the
extrapolation is :math:`O(h^4)` where the solution is smooth across :math:`t_k`
and loses accuracy where w jumps (see docs/numerics.md for the measured
orders).

The constant initial history :math:`x(s) = x(0)`, :math:`s \le 0`, is a history of
identical states with zero derivatives: every slot is filled with :math:`x_0` and
both derivatives with 0 at reset.
"""

from __future__ import annotations

import math

import numpy as np

from masenv.simulator.types import FloatArray, IntArray

__all__ = ["LAG_SNAP", "RING_MARGIN", "STAGE_C", "hermite_taps", "ring_size", "taps"]

#: Stage time fractions c of the three distinct RK4 stage times.
STAGE_C = (0.0, 0.5, 1.0)
#: Lags (in plant steps) closer than this to a multiple of 1/2 snap to it, so
#: delays given in decimal seconds are exact shifts / midpoints of the history.
LAG_SNAP = 1e-9
#: Ring slots beyond the longest lag: the interval start, its end and the slot
#: written for the step in progress.
RING_MARGIN = 3


def hermite_taps(lag: float, c: float, dt: float) -> tuple[int, FloatArray]:
    """Interval offset and Hermite weights of :math:`x(t_k + c h - L h)`.

    Parameters
    ----------
    lag : float
        :math:`L = \\tau / h > 0`.
    c : float
        Stage fraction (0, 1/2 or 1).
    dt : float
        h, folded into the derivative weights.

    Returns
    -------
    o : int
        Interval start relative to the current tick (<= -1, or 0 with theta = 0).
    w : ndarray, shape (4,)
        Weights of (x_m, k1_m, x_{m+1}, k4_m).

    Examples
    --------
    >>> o, w = hermite_taps(2.0, 0.0, 0.1)  # an exact two-step shift
    >>> o, w.tolist()
    (-2, [1.0, 0.0, 0.0, 0.0])
    """
    p = c - lag
    if p <= 0.0:
        o = math.floor(p)
        theta = p - o
    else:
        o = -1
        theta = 1.0 + p
    one_m = 1.0 - theta
    w = np.array(
        [
            (1.0 + 2.0 * theta) * one_m * one_m,
            dt * theta * one_m * one_m,
            theta * theta * (3.0 - 2.0 * theta),
            dt * theta * theta * (theta - 1.0),
        ]
    )
    if theta == 0.0:
        w[:] = (1.0, 0.0, 0.0, 0.0)
    return int(o), w


def snap_lag(lag: float) -> float:
    """``lag`` snapped to the nearest multiple of 1/2 within :data:`LAG_SNAP`."""
    half = round(2.0 * lag) / 2.0
    return half if abs(lag - half) < LAG_SNAP else lag


def taps(lags: FloatArray, dt: float) -> tuple[IntArray, FloatArray]:
    """Offsets (D, 3) and weights (D, 3, 4) for lags (D,) at the three stage times."""
    d = lags.shape[0]
    offs = np.zeros((d, len(STAGE_C)), dtype=np.int64)
    wts = np.zeros((d, len(STAGE_C), 4))
    for q in range(d):
        lag = snap_lag(float(lags[q]))
        for s, c in enumerate(STAGE_C):
            offs[q, s], wts[q, s] = hermite_taps(lag, c, dt)
    return offs, wts


def ring_size(max_lag: float) -> int:
    """History slots needed for lags up to ``max_lag`` plant steps."""
    return math.ceil(max_lag - LAG_SNAP) + RING_MARGIN
