r"""Actuator nonlinearities between the motor command u and the actuator output w.

Scalar, float64-in/float64-out numba kernels, called once per plant step inside the
simulator's compiled step kernel (docs/model.md §3). Every update is the *exact*
discrete solution for an input that moves monotonically (linearly) between two
samples, so all four models are rate independent: refining the input path by
inserting samples on the straight line between two samples leaves the outputs at the
original samples unchanged.

Classic backlash (``backlash_step``), slope m, crossings B_l <= 0 <= B_r::

                      w
                      ^   left line  w = m (u - B_l)
                      |    /                     /   right line  w = m (u - B_r)
                      |   /                     /
                      |  /-------------------->/     u rising: hold, then ride up
                      | /<--------------------/      u falling: hold, then ride down
                      |/                     /
                      /                     /
    -----------------/+--------------------/-------------------> u
                    / |                   /
                   /  |                  /

The left line crosses the u axis at B_l, the right line at B_r. Between them
(m (u - B_r) <= w <= m (u - B_l)) the output holds; it moves only when the input
pushes it along the right line (u increasing) or the left line (u decreasing).

Symbol table:

============  ======================  =========  ===================================
code          paper / model symbol    shape      equation / section
============  ======================  =========  ===================================
``u``         u_j                     scalar     motor command (input), §3.1
``u_prev``    u_{k-1}                 scalar     previous command, §3.3 (hysteresis)
``w``         w_j = B_j(u_j)          scalar     actuator output, §3.1-§3.3
``w_prev``    w_{k-1}                 scalar     previous actuator output
``m``         m                       scalar     backlash slope, §3.1
``b_r``       B_r                     scalar     right crossing (>= 0), §3.1
``b_l``       B_l                     scalar     left crossing (<= 0), §3.1
``z``         F_{r_i}[v]              (M,)+      play-operator states, §3.2
``v``         v = u - c               scalar     shifted PI input, §3.2
``r``         r, r_i                  (M,)+      play thresholds, §3.2
``p0``        p_0                     scalar     linear PI weight, §3.2
``p``         p_i                     (M,)+      play weights, §3.2
``c``         c                       scalar     PI centre (§3.2) / hysteresis slope
``alpha``     \alpha                  scalar     hysteresis rate, §3.3 (Su et al.)
``b1``        B_1                     scalar     hysteresis coefficient, §3.3
``n_ops``     M                       scalar     number of play operators used
============  ======================  =========  ===================================

``(M,)+`` means a float64 array of length at least M (padded arrays are allowed; only
the first ``n_ops`` entries are read or written).

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
.. [2] G. Tao and P. V. Kokotovic, "Adaptive control of systems with backlash",
   Automatica 29(2):323-335, 1993.
.. [3] P. Krejci and K. Kuhnen, "Inverse control of systems with hysteresis and
   creep", IEE Proc. Control Theory Appl. 148(3):185-192, 2001.
.. [4] C.-Y. Su, Y. Stepanenko, J. Svoboda and T. P. Leung, "Robust adaptive control
   of a class of nonlinear systems with unknown backlash-like hysteresis", IEEE Trans.
   Autom. Control 45(12):2427-2432, 2000.
"""

from __future__ import annotations

import math

from numba import njit

from masenv.simulator.types import FloatArray

__all__ = ["backlash_step", "hysteresis_step", "pi_step", "play_step"]


@njit(cache=True)
def backlash_step(w_prev: float, u: float, m: float, b_r: float, b_l: float) -> float:
    r"""Advance a classic backlash by one sample (exact for a ZOH/linear input).

    .. math::

        w_k = \begin{cases}
            m (u_k - B_r) & \text{if } w_{k-1} < m (u_k - B_r), \\
            m (u_k - B_l) & \text{if } w_{k-1} > m (u_k - B_l), \\
            w_{k-1}       & \text{otherwise.}
        \end{cases}

    Implements the discrete backlash of docs/model.md §3.1 ([2]_). It equals the scaled,
    shifted play :math:`w = m F_r[u - c]` with :math:`r = (B_r - B_l)/2`,
    :math:`c = (B_r + B_l)/2`.

    Parameters
    ----------
    w_prev : float
        Previous output :math:`w_{k-1}`.
    u : float
        Current input :math:`u_k`.
    m : float
        Slope, > 0.
    b_r, b_l : float
        Right and left crossings, ``b_r >= 0 >= b_l``.

    Returns
    -------
    float
        Output :math:`w_k`, always inside the band
        :math:`m(u_k - B_r) \le w_k \le m(u_k - B_l)`.

    Examples
    --------
    >>> backlash_step(0.0, 1.0, 1.0, 0.3, -0.3)
    0.7
    >>> backlash_step(0.7, 0.9, 1.0, 0.3, -0.3)  # reversal inside the gap: hold
    0.7
    """
    w_up = m * (u - b_r)  # right line, reached when driving up
    w_lo = m * (u - b_l)  # left line, reached when driving down
    if w_prev < w_up:
        return w_up
    if w_prev > w_lo:
        return w_lo
    return w_prev


@njit(cache=True)
def play_step(z_prev: float, v: float, r: float) -> float:
    r"""Advance a play (backlash) operator with threshold r by one sample.

    .. math::

        z_k = \min\bigl(\max(v_k - r,\; z_{k-1}),\; v_k + r\bigr)

    Implements the discrete play of docs/model.md §3.2 ([3]_).

    Parameters
    ----------
    z_prev : float
        Previous play output :math:`z_{k-1}`.
    v : float
        Current input :math:`v_k`.
    r : float
        Threshold, >= 0.

    Returns
    -------
    float
        Play output :math:`z_k`.

    Examples
    --------
    >>> play_step(0.0, 1.0, 0.25)
    0.75
    """
    return min(max(v - r, z_prev), v + r)


@njit(cache=True)
def pi_step(
    z: FloatArray,
    u: float,
    p0: float,
    p: FloatArray,
    r: FloatArray,
    c: float,
    n_ops: int,
) -> float:
    r"""Advance a Prandtl-Ishlinskii operator by one sample.

    .. math::

        w_k = p_0 v_k + \sum_{i=1}^{M} p_i F_{r_i}[v]_k, \qquad v_k = u_k - c

    Implements the PI model of docs/model.md §3.2 ([3]_). A classic backlash is the
    special case M = 1, :math:`p_0 = 0`.

    Parameters
    ----------
    z : ndarray, shape (>= n_ops,)
        Play states :math:`F_{r_i}[v]_{k-1}`, updated **in place** to step k. The
        simulator starts them at zero.
    u : float
        Current input :math:`u_k`.
    p0 : float
        Linear weight :math:`p_0 \ge 0`.
    p : ndarray, shape (>= n_ops,)
        Play weights :math:`p_i`.
    r : ndarray, shape (>= n_ops,)
        Play thresholds :math:`r_i`.
    c : float
        Input centre :math:`c`.
    n_ops : int
        Number M of play operators used (leading entries of ``z``, ``p``, ``r``).

    Returns
    -------
    float
        Output :math:`w_k`.
    """
    v = u - c
    w = p0 * v
    for i in range(n_ops):
        z[i] = play_step(z[i], v, r[i])
        w += p[i] * z[i]
    return w


@njit(cache=True)
def hysteresis_step(
    w_prev: float, u_prev: float, u: float, alpha: float, c: float, b1: float
) -> float:
    r"""Advance backlash-like hysteresis (Su et al. 2000) by one sample, exactly.

    The model :math:`\dot w = \alpha |\dot u| (c u - w) + B_1 \dot u` is rate
    independent: for u moving monotonically from :math:`u_{k-1}` to :math:`u_k`,
    :math:`s = \operatorname{sgn}(\Delta u)` is constant and
    :math:`\mathrm{d}w/\mathrm{d}u = \alpha s (c u - w) + B_1`. With
    :math:`e = w - c u` this is the linear ODE
    :math:`\mathrm{d}e/\mathrm{d}u = -\alpha s e + (B_1 - c)`, whose solution gives

    .. math::

        w_k = c u_k - (c u_{k-1} - w_{k-1}) e^{-\alpha |\Delta u|}
              + \frac{B_1 - c}{\alpha} \operatorname{sgn}(\Delta u)
                \bigl(1 - e^{-\alpha |\Delta u|}\bigr),
        \qquad \Delta u = u_k - u_{k-1}.

    Implements the per-step solution (M3.4) of docs/model.md §3.3 ([4]_); the
    derivation above confirms it (no correction needed). :math:`1 - e^{-x}` is
    evaluated as ``-expm1(-x)`` for accuracy at small steps.

    Parameters
    ----------
    w_prev : float
        Previous output :math:`w_{k-1}`.
    u_prev, u : float
        Previous and current input :math:`u_{k-1}`, :math:`u_k`.
    alpha : float
        Rate :math:`\alpha > 0`.
    c : float
        Slope :math:`c > 0` of the linear part.
    b1 : float
        Coefficient :math:`B_1`.

    Returns
    -------
    float
        Output :math:`w_k` (``w_prev`` if the input did not move).

    Examples
    --------
    >>> hysteresis_step(0.5, 1.0, 1.0, 1.0, 3.15, 0.345)
    0.5
    """
    du = u - u_prev
    if du == 0.0:
        return w_prev
    x = alpha * abs(du)
    decay = math.exp(-x)
    rise = -math.expm1(-x)  # 1 - exp(-alpha |du|)
    sign = 1.0 if du > 0.0 else -1.0
    return c * u - (c * u_prev - w_prev) * decay + ((b1 - c) / alpha) * sign * rise
