r"""Actuator compensators: map a desired actuator output u_d to a motor command u.

docs/model.md §8.9. The compensator runs in the controller and only knows *identified*
(hatted) actuator parameters; composed with the true actuator of
:mod:`masenv.simulator.actuators` it gives :math:`w = (\mathcal{B} \circ
\hat{\mathcal{B}}^{-1})
[u_d] \approx u_d` with a bounded residual.

Symbol table:

================  =====================  =========  ================================
code              paper / model symbol   shape      equation / section
================  =====================  =========  ================================
``u_d``           u_{j,d}                scalar     desired actuator output, (T1.13)
``u``             u_j                    scalar     motor command (output), §8.9.1
``u_prev``        u_{j}(k-1)             scalar     previous command (held in band)
``w_hat``         \hat{w}                scalar     internal backlash model output
``m_hat``         \hat{m}                scalar     identified slope, §8.9.2
``b_r_hat``       \hat{B}_r              scalar     identified right crossing
``b_l_hat``       \hat{B}_l              scalar     identified left crossing
``eps``           \varepsilon_{inv}      scalar     direction dead-band, §8.9.1
``p0``, ``p``     p_0, p_i               -, (M,)    PI weights, §3.2
``r``             r_i                    (M,)       PI thresholds, §3.2
``s``             s_i                    (M,)       loading-curve slopes, §3.2
``p0_hat``        \hat{p}_0              scalar     inverse linear weight, §8.9.3
``p_hat``         \hat{p}_i              (M,)+      inverse play weights (<= 0)
``r_hat``         \varphi(r_i)           (M,)+      inverse play thresholds
``z``             F_{\hat{r}_i}[u_d]     (M,)+      inverse play states
``c``             c                      scalar     PI centre / hysteresis slope
================  =====================  =========  ================================

``(M,)+`` means a float64 array of length at least M (padded arrays are allowed; only
the first ``n_ops`` entries are used).

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
.. [2] G. Tao and P. V. Kokotovic, "Adaptive control of systems with backlash",
   Automatica 29(2):323-335, 1993.
.. [3] P. Krejci and K. Kuhnen, "Inverse control of systems with hysteresis and
   creep", IEE Proc. Control Theory Appl. 148(3):185-192, 2001.
.. [4] K. Kuhnen, "Modeling, identification and compensation of complex hysteretic
   nonlinearities: a modified Prandtl-Ishlinskii approach", Eur. J. Control
   9(4):407-418, 2003.
.. [5] C.-Y. Su, Y. Stepanenko, J. Svoboda and T. P. Leung, "Robust adaptive control
   of a class of nonlinear systems with unknown backlash-like hysteresis", IEEE Trans.
   Autom. Control 45(12):2427-2432, 2000.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from masenv.simulator.actuators import backlash_step, play_step
from masenv.simulator.types import FloatArray

__all__ = [
    "EPS_INV",
    "EPS_P_FACTOR",
    "SHARED_EPS_INV",
    "backlash_inverse_command",
    "backlash_inverse_step",
    "hysteresis_inverse",
    "model_backlash_step",
    "model_play_step",
    "pi_inverse_params",
    "pi_inverse_step",
]

#: Direction dead-band of the discrete backlash inverse (docs/model.md §8.9.1).
EPS_INV = 1e-4
#: Direction dead-band shared by every row that runs the identified inverse on
#: float32 observations: ATCBAIC's default and the learner view of new learned
#: rows. The observations round y to ~6e-8 m; differentiating controllers and
#: feature filters turn that into ~5e-3 command units of noise on u_d, and a band
#: below it lets the command flip across the backlash gap on noise alone. 1e-2
#: sits above that floor and far below the gaps (0.1-0.5 command units).
SHARED_EPS_INV = 1e-2
#: p_0 regularisation for a PI model without linear part, as a fraction of the
#: final slope sum(p_i) (docs/model.md §8.9.3: epsilon_p = 0.05 m_hat).
EPS_P_FACTOR = 0.05


@njit(cache=True)
def backlash_inverse_step(
    u_d: float,
    w_hat_prev: float,
    u_prev: float,
    m_hat: float,
    b_r_hat: float,
    b_l_hat: float,
    eps: float = EPS_INV,
) -> tuple[float, float]:
    r"""One step of the discrete backlash right-inverse with an internal model.

    .. math::

        u_k = \begin{cases}
            u_{d,k} / \hat{m} + \hat{B}_r & \text{if } u_{d,k} > \hat{w}_{k-1}
                + \varepsilon_{inv}, \\
            u_{d,k} / \hat{m} + \hat{B}_l & \text{if } u_{d,k} < \hat{w}_{k-1}
                - \varepsilon_{inv}, \\
            u_{k-1} & \text{otherwise (hold inside the gap),}
        \end{cases}

    then :math:`\hat{w}_k = \hat{\mathcal{B}}(\hat{w}_{k-1}, u_k)` with the
    backlash update :func:`masenv.simulator.actuators.backlash_step` and the identified
    parameters. Implements docs/model.md §8.9.1-§8.9.2 ([2]_).

    With exact parameters and :math:`\hat{w}_0 = w_0`, the true backlash output is
    :math:`w_k = \hat{w}_k` and :math:`|w_k - u_{d,k}| \le \varepsilon_{inv}` (equality
    :math:`w_k = u_{d,k}` whenever the command moves). With identified parameters
    and :math:`w_0 = \hat{w}_0 = 0` the residual obeys (derived and tested in
    ``tests/unit/test_inverse.py``)

    .. math::

        |w_k - u_{d,k}| \le m \max(|B_r - \hat{B}_r|, |B_l - \hat{B}_l|)
            + \frac{|m - \hat{m}|}{\hat{m}} (|u_{d,k}| + \varepsilon_{inv})
            + \varepsilon_{inv}.

    Parameters
    ----------
    u_d : float
        Desired actuator output :math:`u_{d,k}`.
    w_hat_prev : float
        Internal model output :math:`\hat{w}_{k-1}` (start at the identified
        :math:`w_0`, usually 0).
    u_prev : float
        Previous command :math:`u_{k-1}` (held when ``u_d`` stays in the dead-band).
    m_hat : float
        Identified slope, > 0.
    b_r_hat, b_l_hat : float
        Identified crossings, ``b_r_hat >= 0 >= b_l_hat``.
    eps : float, optional
        Direction dead-band :math:`\varepsilon_{inv}`, default :data:`EPS_INV`.

    Returns
    -------
    u : float
        Motor command :math:`u_k`.
    w_hat : float
        Updated internal model output :math:`\hat{w}_k`.
    """
    u = backlash_inverse_command(u_d, w_hat_prev, u_prev, m_hat, b_r_hat, b_l_hat, eps)
    w_hat = backlash_step(w_hat_prev, u, m_hat, b_r_hat, b_l_hat)
    return u, w_hat


@njit(cache=True, inline="always")
def backlash_inverse_command(
    u_d: float,
    w_hat_prev: float,
    u_prev: float,
    m_hat: float,
    b_r_hat: float,
    b_l_hat: float,
    eps: float,
) -> float:
    """The command of :func:`backlash_inverse_step` (before its model update)."""
    if u_d > w_hat_prev + eps:
        return u_d / m_hat + b_r_hat  # drive up along the right line
    if u_d < w_hat_prev - eps:
        return u_d / m_hat + b_l_hat  # drive down along the left line
    return u_prev  # inside the dead-band: hold


@njit(cache=True, inline="always")
def model_backlash_step(
    w_prev: float, u: float, m: float, b_r: float, b_l: float
) -> float:
    """The compensator's backlash model (the plant's ``backlash_step``).

    The same update, written here so that numba inlines it into the compensator
    (a call to another compiled function would make the compensator keep two
    atomic reference-count updates per array argument per tick); tested equal to
    the simulator's.
    """
    w_up = m * (u - b_r)
    w_lo = m * (u - b_l)
    if w_prev < w_up:
        return w_up
    if w_prev > w_lo:
        return w_lo
    return w_prev


@njit(cache=True, inline="always")
def model_play_step(z_prev: float, v: float, r: float) -> float:
    """Inlinable copy of :func:`masenv.simulator.actuators.play_step` (see
    :func:`model_backlash_step`)."""
    return min(max(v - r, z_prev), v + r)


def pi_inverse_params(
    p0: float,
    weights: npt.ArrayLike,
    thresholds: npt.ArrayLike,
    eps_p_factor: float = EPS_P_FACTOR,
) -> tuple[float, FloatArray, FloatArray]:
    r"""Parameters of the analytic inverse of a Prandtl-Ishlinskii operator.

    .. math::

        \hat{p}_0 = \frac{1}{p_0}, \qquad
        \hat{r}_i = \varphi(r_i) = p_0 r_i + \sum_{l < i} p_l (r_i - r_l), \qquad
        \hat{p}_i = -\frac{p_i}{s_i s_{i-1}},

    with :math:`s_i = p_0 + \sum_{l \le i} p_l` and :math:`s_0 = p_0`. Implements
    docs/model.md §8.9.3 ([3]_, [4]_). Then
    :math:`\Pi^{-1}[u_d] = c + \hat{p}_0 u_d + \sum_i \hat{p}_i F_{\hat{r}_i}[u_d]`
    satisfies :math:`\Pi[\Pi^{-1}[u_d]] = u_d` when all play states start at zero.

    Parameters
    ----------
    p0 : float
        Linear weight :math:`p_0 \ge 0`.
    weights : array_like, shape (M,)
        Play weights :math:`p_i \ge 0`.
    thresholds : array_like, shape (M,)
        Play thresholds :math:`0 \le r_1 \le \dots \le r_M`.
    eps_p_factor : float, optional
        Regularisation used when ``p0 == 0``, default :data:`EPS_P_FACTOR`.

    Returns
    -------
    p0_hat : float
        Inverse linear weight.
    p_hat : ndarray, shape (M,)
        Inverse play weights (non-positive).
    r_hat : ndarray, shape (M,)
        Inverse play thresholds (non-decreasing).

    Raises
    ------
    ValueError
        On negative or mismatched weights, decreasing or negative thresholds, a
        non-positive ``eps_p_factor``, or a PI operator that is identically zero.

    Notes
    -----
    A PI operator with :math:`p_0 = 0` (e.g. a classic backlash) has a flat initial
    segment and no inverse. We then invert the nearby operator with
    :math:`p_0 := \varepsilon_p = \text{eps\_p\_factor} \cdot \sum_i p_i`, i.e. a
    fraction of the final slope :math:`s_M` (docs/model.md §8.9.3,
    :math:`\varepsilon_p = 0.05 \hat{m}`). The composition with the true operator
    then leaves the residual :math:`-\varepsilon_p (u - c)`, small and proportional
    to the command, which the adaptive gain absorbs.

    Examples
    --------
    >>> p0_hat, p_hat, r_hat = pi_inverse_params(0.5, [0.5], [0.2])
    >>> p0_hat, p_hat.tolist(), r_hat.tolist()
    (2.0, [-1.0], [0.1])
    """
    p = np.asarray(weights, dtype=np.float64).reshape(-1)
    r = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    if p.shape != r.shape:
        raise ValueError(
            f"weights and thresholds differ in length: {p.size} != {r.size}"
        )
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError(f"weights must be finite and >= 0, got {p.tolist()}")
    if not np.all(np.isfinite(r)) or np.any(r < 0) or np.any(np.diff(r) < 0):
        raise ValueError(
            f"thresholds must be >= 0 and non-decreasing, got {r.tolist()}"
        )
    if not (np.isfinite(p0) and p0 >= 0):
        raise ValueError(f"p0 must be finite and >= 0, got {p0!r}")
    if not eps_p_factor > 0:
        raise ValueError(f"eps_p_factor must be > 0, got {eps_p_factor!r}")
    p0_eff = float(p0)
    if p0_eff == 0.0:
        p0_eff = eps_p_factor * float(p.sum())  # regularised linear part, see Notes
        if p0_eff <= 0.0:
            raise ValueError("PI operator is identically zero (p0 = 0, sum(p) = 0)")
    s = p0_eff + np.cumsum(p)  # s_i, i = 1..M
    s_prev = np.concatenate(([p0_eff], s[:-1]))  # s_{i-1}, s_0 = p0
    # phi(r_i) = p0 r_i + sum_{l<i} p_l (r_i - r_l): strictly lower triangle of l < i
    gaps = np.tril(r[:, None] - r[None, :], k=-1)
    r_hat = p0_eff * r + gaps @ p
    p_hat = -p / (s * s_prev)
    return 1.0 / p0_eff, p_hat, r_hat


@njit(cache=True)
def pi_inverse_step(
    z: FloatArray,
    u_d: float,
    p0_hat: float,
    p_hat: FloatArray,
    r_hat: FloatArray,
    c: float,
    n_ops: int,
) -> float:
    r"""One step of the inverse Prandtl-Ishlinskii compensator.

    .. math::

        u_k = c + \hat{p}_0 u_{d,k} + \sum_{i=1}^{M} \hat{p}_i F_{\hat{r}_i}[u_d]_k

    Implements docs/model.md §8.9.3 ([3]_) with the parameters of
    :func:`pi_inverse_params`.

    Parameters
    ----------
    z : ndarray, shape (>= n_ops,)
        Inverse play states :math:`F_{\hat{r}_i}[u_d]_{k-1}`, updated **in place**;
        start at zero.
    u_d : float
        Desired actuator output :math:`u_{d,k}`.
    p0_hat : float
        Inverse linear weight.
    p_hat, r_hat : ndarray, shape (>= n_ops,)
        Inverse play weights and thresholds.
    c : float
        Centre of the actuator's PI model.
    n_ops : int
        Number M of play operators used.

    Returns
    -------
    float
        Motor command :math:`u_k`.
    """
    u = c + p0_hat * u_d
    for i in range(n_ops):
        z[i] = play_step(z[i], u_d, r_hat[i])
        u += p_hat[i] * z[i]
    return u


@njit(cache=True, inline="always")
def hysteresis_inverse(u_d: float, c: float) -> float:
    r"""Invert the linear part of backlash-like hysteresis.

    .. math::

        u = \frac{u_d}{c}

    Su et al.'s model ([5]_) splits the output as :math:`w = c u + d(u)` with
    :math:`|d(u)|` bounded; this compensator only inverts the linear part. The
    bounded hysteretic part :math:`d(u)` is left to the controller's adaptive law
    (robust / adaptive bound), docs/model.md §8.9.

    Parameters
    ----------
    u_d : float
        Desired actuator output.
    c : float
        Slope of the linear part, > 0.

    Returns
    -------
    float
        Motor command u.

    Examples
    --------
    >>> hysteresis_inverse(6.3, 3.15)
    2.0
    """
    return u_d / c
