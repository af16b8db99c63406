"""The ATCBAIC kernel: packed layout, equations, tick stages and ``atcbaic_step``.

Everything specific to ATCBAIC that numba compiles into :func:`atcbaic_step` lives
in this one file on purpose: numba keys a cached kernel on the text of the file
that defines it, so a change to a layout constant, an equation or a stage here
recompiles the kernel. (Helpers from :mod:`controllers.rbf` and
:mod:`controllers.compensator` are compiled into it too; after editing those,
clear the numba cache.)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

from controllers.compensator import adapt, compensate
from controllers.rbf import (
    U,
    diagonal_moments,
    gaussian_chain,
    gaussian_chain_dot,
    gaussian_row,
    grid_adapt,
    grid_dot,
    line_moments,
)
from masenv.simulator.types import FloatArray, IntArray


# ============================================================ packed layout
class StateBlocks(NamedTuple):
    """Start of every block of one agent's packed state (ints, kernel side).

    The kernel addresses the flat state ``s[S.x_hat + i]`` and so on, with the
    starts shifted to the agent's row (:func:`state_blocks`). It makes no array
    view per agent: in a function this size numba keeps the two atomic
    reference-count updates of every view (measured: they were half of the
    kernel's time on the dev machine).
    """

    x_hat: int  # (n)
    varsigma: int  # (n)
    q: int  # (n)
    q_hat: int  # (1)
    theta_hat: int  # (n, M')
    theta_L: int  # (D, G)
    psi: int  # (n, M')
    z: int  # (1 + banks, n): current inputs, one lagged row per bank
    hist: int  # (n, lh) own history rings
    hist_L: int  # (D, lhl) neighbour history rings
    nu: int  # (n)
    eta: int  # (n)
    alpha: int  # (n)
    nn: int  # (n)
    signals: int  # (len(SIGNALS))
    inverse: int  # (INV_STATE_SIZE)
    grid_factors: int  # (D, G_v + G_y) 1-D factors of each neighbour's grid


class ParamBlocks(NamedTuple):
    """Start of every block of one agent's packed parameter row (ints)."""

    general: int  # the G_* scalars
    c: int  # (n)
    k: int  # (n)
    iota: int  # (n)
    lr: int  # (n)
    sigma: int  # (n)
    decay: int  # (n) chain decay of step i's own networks
    grid_y: int  # (G_y)
    grid_v: int  # (G_v)
    inverse: int  # (INV_PARAM_SIZE)


STATE_BLOCKS: tuple[str, ...] = StateBlocks._fields
PARAM_BLOCKS: tuple[str, ...] = ParamBlocks._fields

# scalar signals (block "signals")
SIGNALS = ("u_rho", "u_d", "u", "y_tilde", "H", "F_L", "yd_hat", "kappa_1")
S_URHO, S_UD, S_U, S_YTILDE, S_H, S_FL, S_YDHAT, S_KAPPA1 = range(len(SIGNALS))

# scalars of the "general" parameter block
GENERAL = (
    "order",
    "q0",
    "q_min",
    "q_max",
    "q_leak",
    "lr_L",
    "sigma_L",
    "lr_rho",
    "sigma_rho",
    "kappa_coef",
    "kappa_max",
    "inv_width2",
    "inv_width2_y",
    "inv_width2_v",
    "tau_L",
    "dt",
    "u_max",
    "message_scale",
    "centre_0",
    "centre_step",
    "grid_step_y",
    "grid_step_v",
    "grid_decay_y",
    "grid_decay_v",
)
(
    G_ORDER,
    G_Q0,
    G_QMIN,
    G_QMAX,
    G_QLEAK,
    G_LRL,
    G_SIGL,
    G_LRRHO,
    G_SIGRHO,
    G_KCOEF,
    G_KMAX,
    G_INVW2,
    G_INVWY2,
    G_INVWV2,
    G_TAUL,
    G_DT,
    G_UMAX,
    G_MSCALE,
    G_C0,
    G_CSTEP,
    G_HY,
    G_HV,
    G_KY,
    G_KV,
) = range(len(GENERAL))

# integer configuration header, then the block starts and the lag list
(
    C_NMAX,  # padded order n
    C_M,  # nodes per own bank
    C_NBANKS,  # own banks per step (>= 1)
    C_WITHLAG,  # 1 if the banks use lagged inputs
    C_LH,  # own history ring length
    C_LHL,  # neighbour history ring length
    C_LAGL,  # neighbour lag in ticks
    C_DEG,  # neighbour slots D
    C_GY,  # grid lines in y
    C_GV,  # grid lines in v
    C_GRIDEVEN,  # 1: both sets of grid lines evenly spaced (chains)
    C_MODE,  # 0 nn, 1 broadcast
    C_YHATK,  # 1: (T1.1) uses the received y_hat_k, 0: the received y_k
    C_COMP,  # command-filter compensation on
    C_LK,  # LK damping on
    C_OBSINIT,  # 1: x_hat_1(0) = y(0)
    C_OY,  # obs index of y
    C_OLW,  # obs index of B_j
    C_OYR,  # obs index of y_r
    C_OYDR,  # obs index of dy_r/dt
    C_ONB,  # obs index of the first neighbour slot
    C_OSTRIDE,  # neighbour slot stride
    C_STAB,  # start of the state block starts in cfg
    C_PTAB,  # start of the parameter block starts in cfg
    C_LAGS,  # start of the lag list (ticks, C_NBANKS entries)
    C_HEADER,
) = range(26)
MODE_NN, MODE_BROADCAST = 0, 1


@njit(cache=True)
def state_blocks(cfg: IntArray, base: int) -> StateBlocks:
    """Block starts of the state row that begins at flat offset ``base``."""
    t = cfg[C_STAB]
    return StateBlocks(
        cfg[t + 0] + base,  # x_hat
        cfg[t + 1] + base,  # varsigma
        cfg[t + 2] + base,  # q
        cfg[t + 3] + base,  # q_hat
        cfg[t + 4] + base,  # theta_hat
        cfg[t + 5] + base,  # theta_L
        cfg[t + 6] + base,  # psi
        cfg[t + 7] + base,  # z
        cfg[t + 8] + base,  # hist
        cfg[t + 9] + base,  # hist_L
        cfg[t + 10] + base,  # nu
        cfg[t + 11] + base,  # eta
        cfg[t + 12] + base,  # alpha
        cfg[t + 13] + base,  # nn
        cfg[t + 14] + base,  # signals
        cfg[t + 15] + base,  # inverse
        cfg[t + 16] + base,  # grid_factors
    )


@njit(cache=True)
def param_blocks(cfg: IntArray, base: int) -> ParamBlocks:
    """Block starts of the parameter row that begins at flat offset ``base``."""
    t = cfg[C_PTAB]
    return ParamBlocks(
        cfg[t + 0] + base,  # general
        cfg[t + 1] + base,  # c
        cfg[t + 2] + base,  # k
        cfg[t + 3] + base,  # iota
        cfg[t + 4] + base,  # lr
        cfg[t + 5] + base,  # sigma
        cfg[t + 6] + base,  # decay
        cfg[t + 7] + base,  # grid_y
        cfg[t + 8] + base,  # grid_v
        cfg[t + 9] + base,  # inverse
    )


# ============================================================== equations
@njit(cache=True, inline="always", error_model="numpy")
def consensus_error(
    H: float, sum_a_yhat: float, B_pin: float, y_hat: float, y_r: float
) -> float:
    r"""Local neighbourhood consensus error, Eq. (T1.1).

    .. math::

        \nu_{j,1} = \sum_k a_{jk}(\hat y_j - \hat y_k) + \mathcal{B}_j(\hat y_j - y_r)
                  = \mathcal{H}_j \hat y_j - \sum_k a_{jk}\hat y_k
                    - \mathcal{B}_j y_r

    Implements Eq. (T1.1) of [1]_ (``sum_a_yhat`` :math:`= \sum_k a_{jk}\hat y_k`).
    """
    return H * y_hat - sum_a_yhat - B_pin * y_r


@njit(cache=True, inline="always", error_model="numpy")
def virtual_control_1(
    H: float,
    B_pin: float,
    yd_r: float,
    F_L: float,
    c1: float,
    nu1: float,
    nn1: float,
    k1: float,
    y_tilde: float,
) -> float:
    r"""First virtual control, Eq. (T1.6) with the bracket of docs/model.md §8.11.

    .. math::

        \alpha_{j,1} = \frac{1}{\mathcal{H}_j}\bigl(\mathcal{B}_j \dot y_r
            - \hat\vartheta_{j,L}^T\psi_{j,L} - c_{j,1}\nu_{j,1}\bigr)
            - \hat\vartheta_{j,1}^T\psi_{j,1} - k_{j,1}\tilde y_j

    Implements Eq. (T1.6) of [1]_. ``F_L`` is :math:`\hat\vartheta_{j,L}^T\psi_{j,L}`
    (mode ``nn``) or the broadcast :math:`-\sum_k a_{jk}\dot{\hat y}_k`. An agent
    with :math:`\mathcal{H}_j = 0` receives nothing and gets no consensus term.
    """
    inv_H = 1.0 / H if H > 0.0 else 0.0
    return inv_H * (B_pin * yd_r - F_L - c1 * nu1) - nn1 - k1 * y_tilde


@njit(cache=True, inline="always", error_model="numpy")
def virtual_control_i(
    c_i: float,
    nu_i: float,
    nn_i: float,
    k_i: float,
    y_tilde: float,
    varsigma_dot_i: float,
    nu_prev: float,
) -> float:
    r"""Virtual control of step i >= 2, Eq. (T1.10); at i = n the control (T1.14).

    .. math::

        \alpha_{j,i} = -c_{j,i}\nu_{j,i} - \hat\vartheta_{j,i}^T\psi_{j,i}
            - k_{j,i}\tilde y_j + \dot\varsigma_{j,i} - \nu_{j,i-1}

    Implements Eqs. (T1.10) and (T1.14) of [1]_ (:math:`u_{j,\varrho}` is the same
    expression at :math:`i = n`).
    """
    return -c_i * nu_i - nn_i - k_i * y_tilde + varsigma_dot_i - nu_prev


@njit(cache=True, inline="always", error_model="numpy")
def command_filter_rate(alpha: float, varsigma: float, iota: float) -> float:
    r"""First-order command filter, Eq. (T1.5).

    .. math::

        \dot\varsigma_{j,i+1} = \frac{\alpha_{j,i} - \varsigma_{j,i+1}}{\iota_{j,i}}

    Implements Eq. (T1.5) of [1]_ (:math:`\iota\dot\varsigma + \varsigma = \alpha`).
    """
    return (alpha - varsigma) / iota


@njit(cache=True, inline="always", error_model="numpy")
def compensation_rate(
    c_i: float,
    q_i: float,
    q_next: float,
    Q_prev: float,
    varsigma_next: float,
    alpha_i: float,
) -> float:
    r"""Command-filter compensation signal, Eqs. (T1.9), (T1.12), (T1.17).

    .. math::

        \dot q_{j,i} = -c_{j,i} q_{j,i} + q_{j,i+1} - Q_{j,i-1}
            + (\varsigma_{j,i+1} - \alpha_{j,i}),
        \qquad Q_{j,1} = \mathcal{H}_j q_{j,1},\; Q_{j,i} = q_{j,i}\ (i \ge 2)

    Implements Eqs. (T1.9) (i = 1: ``Q_prev = 0``), (T1.12) and (T1.17) (i = n:
    ``q_next = 0`` and no filter term) of [1]_, with the :math:`\mathcal{H}_j`
    correction of docs/model.md §8.11.
    """
    return -c_i * q_i + q_next - Q_prev + (varsigma_next - alpha_i)


@njit(cache=True, inline="always", error_model="numpy")
def observer_rate(drive: float, nn_i: float, k_i: float, y_tilde: float) -> float:
    r"""NN state observer with output injection (docs/model.md §8.6).

    .. math::

        \dot{\hat x}_{j,i} = \hat x_{j,i+1} + \hat\vartheta_{j,i}^T\psi_{j,i}
            + k_{j,i}\tilde y_j, \qquad
        \dot{\hat x}_{j,n} = u_{j,\varrho} + \hat\vartheta_{j,n}^T\psi_{j,n}
            + k_{j,n}\tilde y_j

    ``drive`` is :math:`\hat x_{j,i+1}` (i < n) or :math:`u_{j,\varrho}` (i = n);
    the observer models the compensated channel as :math:`b w \approx u_\varrho`.
    """
    return drive + nn_i + k_i * y_tilde


@njit(cache=True, error_model="numpy")
def adapt_weights(
    row: FloatArray,
    theta: int,
    psi: int,
    count: int,
    eta: float,
    rate: float,
    sigma: float,
    dt: float,
) -> None:
    r"""Sigma-modified NN weight law, Eqs. (T1.7), (T1.8), (T1.11), (T1.15).

    .. math::

        \dot{\hat\vartheta} = \tau(\eta\,\psi - \gamma\hat\vartheta)

    One forward-Euler step, in place, of the ``count`` weights at ``row[theta:]``
    with the regressor at ``row[psi:]``. For (T1.8) ``rate`` is
    :math:`\tau_{j,L}/\mathcal{H}_j` and ``eta`` is :math:`\eta_{j,1}`.
    """
    g = dt * rate
    th, ps = U(theta), U(psi)
    for m in range(U(count)):
        row[th + m] += g * (eta * row[ps + m] - sigma * row[th + m])


@njit(cache=True, inline="always", error_model="numpy")
def inverse_gain_step(
    q_hat: float,
    eta_n: float,
    u_rho: float,
    lr_rho: float,
    sigma_rho: float,
    q_leak: float,
    q_min: float,
    q_max: float,
    dt: float,
) -> float:
    r"""Adaptive inverse gain, Eq. (T1.16) with the safeguards of docs/model.md §8.10.

    .. math::

        \dot{\hat q}_j = \tau_{j,\varrho}\bigl(-\eta_{j,n} u_{j,\varrho}
            - \gamma_{j,\varrho}(\hat q_j - q_{j,0})\bigr),
        \qquad \hat q_j \in [q_{min}, q_{max}]

    One forward-Euler step followed by the projection (clipping). The paper-literal
    law is ``q_leak = 0`` with an infinite projection set.
    """
    q = q_hat + dt * lr_rho * (-eta_n * u_rho - sigma_rho * (q_hat - q_leak))
    return min(max(q, q_min), q_max)


# typed up front: callers pass constant offsets, which would otherwise compile one
# specialisation per literal value
@njit(
    "float64(int64, int64, float64[::1], int64, float64, float64)",
    cache=True,
    error_model="numpy",
)
def lk_damping_gain(
    order: int, i: int, row: FloatArray, x_hat: int, coef: float, kappa_max: float
) -> float:
    r"""State-dependent LK damping gain of baseline (b), docs/model.md §9.2.

    .. math::

        \kappa_{j,i} = \min\Bigl(\kappa_{max},\ \frac{n_j - i + 1}{2}
            + \frac{\bar\rho_j^2}{2\varepsilon_{LK}(1 - \dot\tau_{max})}
              \sum_{l \le i}(1 + \hat x_{j,l}^2)\Bigr)

    ``coef`` is the fraction in front of the sum; ``i`` is 1-based; the observer
    states are ``row[x_hat:]``.
    """
    s = 0.0
    for m in range(i):
        s += 1.0 + row[x_hat + m] * row[x_hat + m]
    return min(kappa_max, 0.5 * (order - i + 1) + coef * s)


@njit(cache=True, error_model="numpy")
def ring_fill(row: FloatArray, start: int, size: int, value: float) -> None:
    """Constant initial history: every slot of a ring holds ``value``."""
    for m in range(size):
        row[start + m] = value


@njit(cache=True, inline="always", error_model="numpy")
def lagged_slot(slot: int, lag: int, size: int) -> int:
    """Ring slot ``lag`` ticks before ``slot`` (``0 <= lag < size``), no division."""
    past = slot - lag
    return past + size if past < 0 else past


# ================================================================ stages
# Steps of one agent's tick, inlined into atcbaic_step (same compiled code as one
# body). ``S``/``P`` are the agent's block starts, ``K`` the call's shape.
class KernelShape(NamedTuple):
    """Configuration shared by every agent of one kernel call (from ``cfg``)."""

    n_pad: int  # padded order n
    M: int  # nodes per own bank
    n_banks: int  # own banks per step
    nb_nodes: int  # M * n_banks
    with_lag: bool  # the banks use lagged inputs
    lh: int  # own history ring length
    lhl: int  # neighbour history ring length
    g_y: int  # grid lines in y
    g_v: int  # grid lines in v
    n_grid: int  # g_y * g_v
    mode: int  # MODE_NN or MODE_BROADCAST
    compensated: bool  # command-filter compensation on
    estimate: bool  # (T1.1) uses the received y_hat_k
    grid_even: bool  # both sets of grid lines evenly spaced
    lk: bool  # LK damping on


@njit(cache=True, inline="always", error_model="numpy")
def kernel_shape(cfg: IntArray) -> KernelShape:
    """The :class:`KernelShape` of configuration ``cfg``."""
    n_banks = cfg[C_NBANKS]
    return KernelShape(
        cfg[C_NMAX],
        cfg[C_M],
        n_banks,
        cfg[C_M] * n_banks,
        cfg[C_WITHLAG] != 0,
        cfg[C_LH],
        cfg[C_LHL],
        cfg[C_GY],
        cfg[C_GV],
        cfg[C_GY] * cfg[C_GV],
        cfg[C_MODE],
        cfg[C_COMP] != 0,
        cfg[C_YHATK] != 0,
        cfg[C_GRIDEVEN] != 0,
        cfg[C_LK] != 0,
    )


@njit(cache=True, inline="always", error_model="numpy")
def own_inputs(
    s: FloatArray,
    cfg: IntArray,
    K: KernelShape,
    S: StateBlocks,
    n: int,
    y: float,
    first: bool,
    slot: int,
) -> None:
    """Own history (y, x_hat_2..n) at t, then the lagged regressor inputs ``z``."""
    for i in range(n):
        value = y if i == 0 else s[S.x_hat + i]
        s[S.z + i] = value  # row 0 of z: current inputs
        ring = S.hist + i * K.lh
        if first:
            ring_fill(s, ring, K.lh, value)
        s[ring + slot] = value
    for bank in range(K.n_banks):
        past = lagged_slot(slot, cfg[cfg[C_LAGS] + bank], K.lh)
        for i in range(n):
            s[S.z + (bank + 1) * K.n_pad + i] = s[S.hist + i * K.lh + past]


@njit(cache=True, inline="always", error_model="numpy")
def neighbour_terms(
    obs: npt.NDArray[np.floating],
    b: int,
    j: int,
    s: FloatArray,
    p: FloatArray,
    cfg: IntArray,
    K: KernelShape,
    S: StateBlocks,
    P: ParamBlocks,
    B_pin: float,
    first: bool,
    slot_L: int,
) -> tuple[float, float, float]:
    """Neighbours of agent j: :math:`\\mathcal{H}_j`, sum_k a_jk y_hat_k and F_L."""
    gen = P.general
    scale = p[gen + G_MSCALE]
    H = B_pin
    sum_a_yhat = 0.0
    F_L = 0.0
    tau_L = p[gen + G_TAUL]
    past_L = lagged_slot(slot_L, cfg[C_LAGL], K.lhl)
    g_y, g_v = K.g_y, K.g_v
    h_y, h_v = p[gen + G_HY], p[gen + G_HV]
    iw_y, iw_v = p[gen + G_INVWY2], p[gen + G_INVWV2]
    k_y, k_v = p[gen + G_KY], p[gen + G_KV]
    for sl in range(cfg[C_DEG]):
        base = cfg[C_ONB] + sl * cfg[C_OSTRIDE]
        a = np.float64(obs[b, j, base])
        if a <= 0.0:
            continue
        H += a
        y_k = np.float64(obs[b, j, base + 1])
        y_hat_k = y_k  # measured output, or the neighbour's y_hat_k if it sends it
        if K.estimate and obs[b, j, base + 2] != 0.0:  # all-zero: no packet yet
            y_hat_k = np.float64(obs[b, j, base + 2]) * scale
        sum_a_yhat += a * y_hat_k
        if K.mode == MODE_BROADCAST:  # -sum_k a_jk dy_hat_k/dt (docs/model.md §8.8)
            F_L -= a * np.float64(obs[b, j, base + 3]) * scale
        else:
            ring = S.hist_L + sl * K.lhl
            if first:
                ring_fill(s, ring, K.lhl, y_k)
            s[ring + slot_L] = y_k
            v_k = (y_k - s[ring + past_L]) / tau_L
            # 1-D factors of this slot's grid, kept for the update (T1.8)
            fv = S.grid_factors + sl * (g_v + g_y)
            fy = fv + g_v
            if K.grid_even:
                l_v, e_v = line_moments(v_k, p, P.grid_v, h_v, g_v)
                gaussian_chain(s, fv, g_v, l_v, e_v * e_v, e_v, 1, h_v, iw_v, k_v)
                l_y, e_y = line_moments(y_k, p, P.grid_y, h_y, g_y)
                gaussian_chain(s, fy, g_y, l_y, e_y * e_y, e_y, 1, h_y, iw_y, k_y)
            else:
                gaussian_row(s, fv, v_k, p, P.grid_v, g_v, iw_v)
                gaussian_row(s, fy, y_k, p, P.grid_y, g_y, iw_y)
            w = S.theta_L + sl * K.n_grid
            F_L = grid_dot(F_L, s, w, fy, fv, a, g_y, g_v)  # theta_L^T psi_L
    return H, sum_a_yhat, F_L


@njit(cache=True, inline="always", error_model="numpy")
def own_networks(
    s: FloatArray, p: FloatArray, K: KernelShape, S: StateBlocks, P: ParamBlocks, n: int
) -> None:
    """Own regressors :math:`\\psi_{j,i}` and ``nn`` = theta_hat_i^T psi_i."""
    gen = P.general
    M, n_pad, nb_nodes = K.M, K.n_pad, K.nb_nodes
    c0, h, inv_w2 = p[gen + G_C0], p[gen + G_CSTEP], p[gen + G_INVW2]
    for i in range(n):
        ps = S.psi + i * nb_nodes
        th = S.theta_hat + i * nb_nodes
        n_in = (i + 1) * (2 if K.with_lag else 1)  # inputs of the bank
        acc = 0.0
        for bank in range(K.n_banks):
            l_star, r2, s1 = diagonal_moments(
                s, S.z, S.z + (bank + 1) * n_pad, i + 1, K.with_lag, c0, h, M
            )
            acc = gaussian_chain_dot(
                acc,
                s,
                ps + bank * M,
                M,
                l_star,
                r2,
                s1,
                n_in,
                h,
                inv_w2,
                p[P.decay + i],
                th + bank * M,
            )
        s[S.nn + i] = acc  # theta_hat_i^T psi_i


@njit(cache=True, inline="always", error_model="numpy")
def backstepping(
    s: FloatArray,
    p: FloatArray,
    K: KernelShape,
    S: StateBlocks,
    P: ParamBlocks,
    n: int,
    first: bool,
    errors: tuple[float, float, float, float, float, float, float],
) -> float:
    """Errors nu, virtual controls alpha, filters and eta; returns u_rho.

    ``errors`` is (H, sum_a_yhat, B_pin, y_r, yd_r, F_L, y_tilde).
    """
    H, sum_a_yhat, B_pin, y_r, yd_r, F_L, y_tilde = errors
    gen = P.general
    kappa = 0.0
    if K.lk:
        kappa = lk_damping_gain(n, 1, s, S.x_hat, p[gen + G_KCOEF], p[gen + G_KMAX])
    s[S.signals + S_KAPPA1] = kappa
    nu, alpha, eta, nn = S.nu, S.alpha, S.eta, S.nn
    x_hat, varsigma, q = S.x_hat, S.varsigma, S.q
    c, k, iota = P.c, P.k, P.iota
    s[nu] = consensus_error(H, sum_a_yhat, B_pin, s[x_hat], y_r)  # (T1.1)
    s[alpha] = virtual_control_1(  # (T1.6)
        H, B_pin, yd_r, F_L, p[c] + kappa, s[nu], s[nn], p[k], y_tilde
    )
    for i in range(1, n):
        if first:
            s[varsigma + i] = s[alpha + i - 1]  # (T1.5) initial condition
        varsigma_dot = command_filter_rate(
            s[alpha + i - 1], s[varsigma + i], p[iota + i - 1]
        )
        s[nu + i] = s[x_hat + i] - s[varsigma + i]  # (T1.2)
        if K.lk:
            kappa = lk_damping_gain(
                n, i + 1, s, x_hat, p[gen + G_KCOEF], p[gen + G_KMAX]
            )
        s[alpha + i] = virtual_control_i(  # (T1.10); (T1.14) at i = n
            p[c + i] + kappa,
            s[nu + i],
            s[nn + i],
            p[k + i],
            y_tilde,
            varsigma_dot,
            s[nu + i - 1],
        )
    u_rho = s[alpha + n - 1]

    # compensated errors (T1.3), (T1.4); DSC: eta = nu
    for i in range(n):
        s[eta + i] = s[nu + i]
    if K.compensated:
        s[eta] = s[nu] - H * s[q]
        for i in range(1, n):
            s[eta + i] = s[nu + i] - s[q + i]
    return u_rho


@njit(cache=True, inline="always", error_model="numpy")
def control(
    out: FloatArray,
    b: int,
    j: int,
    s: FloatArray,
    p: FloatArray,
    S: StateBlocks,
    P: ParamBlocks,
    n: int,
    signals: tuple[float, float, float, float],
) -> None:
    """u_d = q_hat u_rho (T1.13), inverse and saturation, message, signals.

    ``signals`` is (u_rho, y_tilde, H, F_L).
    """
    u_rho, y_tilde, H, F_L = signals
    gen = P.general
    scale = p[gen + G_MSCALE]
    x_hat, k = S.x_hat, P.k
    q_hat = s[S.q_hat]
    u_d = q_hat * u_rho
    u_max = p[gen + G_UMAX]
    u = compensate(u_d, u_max, p, P.inverse, s, S.inverse)

    # estimated output velocity (broadcast to out-neighbours)
    drive = s[x_hat + 1] if n > 1 else u_rho
    yd_hat = observer_rate(drive, s[S.nn], p[k], y_tilde)
    out[b, j, 0] = u / u_max
    for m in range(1, out.shape[2]):
        out[b, j, m] = 0.0
    if out.shape[2] >= 2:  # message: (y_hat_j, dy_hat_j/dt, 0, ...) / message_scale
        out[b, j, 1] = min(max(s[x_hat] / scale, -1.0), 1.0)
    if out.shape[2] >= 3:
        out[b, j, 2] = min(max(yd_hat / scale, -1.0), 1.0)
    sig = S.signals
    s[sig + S_URHO] = u_rho
    s[sig + S_UD] = u_d
    s[sig + S_U] = u
    s[sig + S_YTILDE] = y_tilde
    s[sig + S_H] = H
    s[sig + S_FL] = F_L
    s[sig + S_YDHAT] = yd_hat


@njit(cache=True, inline="always", error_model="numpy")
def adapt_estimates(
    obs: npt.NDArray[np.floating],
    b: int,
    j: int,
    s: FloatArray,
    p: FloatArray,
    cfg: IntArray,
    K: KernelShape,
    S: StateBlocks,
    P: ParamBlocks,
    n: int,
    H: float,
    u_rho: float,
) -> None:
    """Forward-Euler step of the adaptive laws: NN weights, q_hat, inverse."""
    gen = P.general
    dt = p[gen + G_DT]
    eta, nb_nodes = S.eta, K.nb_nodes
    # NN weights (T1.7), (T1.11), (T1.15)
    for i in range(n):
        adapt_weights(
            s,
            S.theta_hat + i * nb_nodes,
            S.psi + i * nb_nodes,
            nb_nodes,
            s[eta + i],
            p[P.lr + i],
            p[P.sigma + i],
            dt,
        )
    # neighbour NN (T1.8)
    if K.mode == MODE_NN and H > 0.0:
        g_y, g_v = K.g_y, K.g_v
        for sl in range(cfg[C_DEG]):
            a = np.float64(obs[b, j, cfg[C_ONB] + sl * cfg[C_OSTRIDE]])
            if a > 0.0:
                fv = S.grid_factors + sl * (g_v + g_y)
                grid_adapt(
                    s,
                    S.theta_L + sl * K.n_grid,
                    fv + g_v,
                    fv,
                    a,
                    g_y,
                    g_v,
                    s[eta],
                    p[gen + G_LRL] / H,
                    p[gen + G_SIGL],
                    dt,
                )
    # adaptive inverse gain (T1.16)
    eta_n = s[eta + n - 1]
    s[S.q_hat] = inverse_gain_step(
        s[S.q_hat],
        eta_n,
        u_rho,
        p[gen + G_LRRHO],
        p[gen + G_SIGRHO],
        p[gen + G_QLEAK],
        p[gen + G_QMIN],
        p[gen + G_QMAX],
        dt,
    )
    # adaptive backlash inverse (controllers.adaptive_inverse; no-op if fixed)
    adapt(eta_n, dt, p, P.inverse, s, S.inverse)


@njit(cache=True, inline="always", error_model="numpy")
def advance_filters(
    s: FloatArray,
    p: FloatArray,
    K: KernelShape,
    S: StateBlocks,
    P: ParamBlocks,
    n: int,
    H: float,
    u_rho: float,
    y_tilde: float,
) -> None:
    """Forward-Euler step of the compensation signals, observer and filters."""
    dt = p[P.general + G_DT]
    alpha, nn, x_hat, varsigma, q = S.alpha, S.nn, S.x_hat, S.varsigma, S.q
    c, k, iota = P.c, P.k, P.iota
    # compensation signals (T1.9), (T1.12), (T1.17), old values on the right
    if K.compensated:
        Q_prev = 0.0
        for i in range(n):
            if i + 1 < n:
                rate = compensation_rate(
                    p[c + i],
                    s[q + i],
                    s[q + i + 1],
                    Q_prev,
                    s[varsigma + i + 1],
                    s[alpha + i],
                )
            else:
                rate = compensation_rate(p[c + i], s[q + i], 0.0, Q_prev, 0.0, 0.0)
            Q_prev = H * s[q] if i == 0 else s[q + i]
            s[q + i] += dt * rate
    # observer (§8.6); ascending order reads x_hat_{i+1} before its update
    for i in range(n):
        drive = s[x_hat + i + 1] if i + 1 < n else u_rho
        s[x_hat + i] += dt * observer_rate(drive, s[nn + i], p[k + i], y_tilde)
    # command filters (T1.5)
    for i in range(1, n):
        s[varsigma + i] += dt * command_filter_rate(
            s[alpha + i - 1], s[varsigma + i], p[iota + i - 1]
        )


# ================================================================ kernel
@njit(cache=True, error_model="numpy")
def atcbaic_step(
    obs: npt.NDArray[np.floating],
    out: FloatArray,
    state: FloatArray,
    ticks: IntArray,
    par: FloatArray,
    cfg: IntArray,
) -> None:
    """One control tick of every agent of every env (the only kernel call of act).

    The five steps of the digital implementation for agent j of env b (read the
    observation, observer error and regressors, backstepping, control, forward-Euler
    updates), one stage function each, all inlined: the compiled body is one
    function. The body makes no array views:
    the state and parameters are addressed flat through the block starts, so numba
    emits no atomic reference counting inside the loops (a view per agent would
    cost two atomic updates per array; see :class:`StateBlocks`).

    Parameters
    ----------
    obs : ndarray, shape (B, N, obs_dim)
        Observations (layout :class:`masenv.simulator.layout.ObsLayout`).
    out : ndarray, shape (B, N, 1 + message_dim)
        Actions, overwritten.
    state : ndarray, shape (B, N, S)
        Packed controller state, advanced in place.
    ticks : ndarray, shape (B,)
        Ticks since reset per env, incremented.
    par : ndarray, shape (N, P)
        Packed per-agent parameters.
    cfg : ndarray, int64
        Configuration header, block starts and lag list.
    """
    s = state.reshape(state.size)  # flat views, made once per call
    p = par.reshape(par.size)
    n_agents, s_size, p_size = state.shape[1], state.shape[2], par.shape[1]
    K = kernel_shape(cfg)  # configuration shared by every agent
    for b in range(obs.shape[0]):
        tick = ticks[b]
        first = tick == 0
        slot, slot_L = tick % K.lh, tick % K.lhl
        for j in range(n_agents):
            # agent j of env b: its blocks in the flat state and parameters
            S = state_blocks(cfg, (b * n_agents + j) * s_size)
            P = param_blocks(cfg, j * p_size)
            n = int(p[P.general + G_ORDER])

            # -- 1. read the observation, own history, neighbours ----------------------
            y = np.float64(obs[b, j, cfg[C_OY]])
            B_pin = np.float64(obs[b, j, cfg[C_OLW]])
            y_r = np.float64(obs[b, j, cfg[C_OYR]])
            yd_r = np.float64(obs[b, j, cfg[C_OYDR]])
            if first and cfg[C_OBSINIT] == 1:
                s[S.x_hat] = y
            own_inputs(s, cfg, K, S, n, y, first, slot)
            H, sum_a_yhat, F_L = neighbour_terms(
                obs, b, j, s, p, cfg, K, S, P, B_pin, first, slot_L
            )
            # -- 2. observer error and own regressors ----------------------------------
            y_tilde = y - s[S.x_hat]
            own_networks(s, p, K, S, P, n)
            # -- 3. backstepping: nu, alpha, filters, u_rho ----------------------------
            errors = (H, sum_a_yhat, B_pin, y_r, yd_r, F_L, y_tilde)
            u_rho = backstepping(s, p, K, S, P, n, first, errors)
            # -- 4. control: u_d = q_hat u_rho (T1.13), inverse and saturation ---------
            control(out, b, j, s, p, S, P, n, (u_rho, y_tilde, H, F_L))
            # -- 5. forward-Euler updates ----------------------------------------------
            adapt_estimates(obs, b, j, s, p, cfg, K, S, P, n, H, u_rho)
            advance_filters(s, p, K, S, P, n, H, u_rho, y_tilde)
        ticks[b] = tick + 1
