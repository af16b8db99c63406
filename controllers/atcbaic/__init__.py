r"""ATCBAIC: observer-based adaptive consensus control with backlash compensation.

The controller of Li et al. [1]_, Fig. 1(a), equations (T1.1)-(T1.17), as restated
and corrected in docs/model.md §8.11 (consistency corrections: (T1.5) is the filter
:math:`\iota \dot\varsigma + \varsigma = \alpha`; ":math:`\mathcal{B}_j \hat y_r`" in
(T1.6) is :math:`\mathcal{B}_j \dot y_r`; :math:`c_{j,1}\nu_{j,1}` sits inside the
:math:`1/\mathcal{H}_j` bracket; the :math:`q_{j,1}` entering (T1.12)/(T1.17) is
:math:`Q_{j,1} = \mathcal{H}_j q_{j,1}`; (T1.16) leaks to the nominal :math:`q_0`
and is projected), with the NN state observer of docs/model.md §8.6, the RBF
regressors of 4.4 and the approximate inverse compensators of 3.3. One numba kernel
call per tick computes every agent of every environment; state arrays carry
leading (B, N) axes. Orders 1..4 are padded to the largest order with masks.

The baselines of docs/model.md §9.1-§9.3 are flags of the same kernel
(:class:`AtcbaicParams`): ``backlash_compensation=False`` (identity inverse),
``lk_damping=True`` with ``regressor_lags=()`` (LK-style), ``compensation=False``
(DSC: :math:`q \equiv 0`, :math:`\eta \equiv \nu`).

Symbol table (index i is 1-based in the paper and stored at position ``i - 1``;
``(B, N, n)`` means padded to the largest order n):

===============  ===========================  =============  =====================
code             paper symbol                 shape          equation
===============  ===========================  =============  =====================
``x_hat``        \hat x_{j,i}                 (B, N, n)      observer, §8.6
``y_tilde``      \tilde y_j = y_j - \hat y_j  (B, N)         (T1.6), (T1.10)
``nu``           \nu_{j,i}                    (B, N, n)      (T1.1), (T1.2)
``eta``          \eta_{j,i}                   (B, N, n)      (T1.3), (T1.4)
``varsigma``     \varsigma_{j,i}, i >= 2      (B, N, n)      (T1.5)
``alpha``        \alpha_{j,i}; last = u_rho   (B, N, n)      (T1.6), (T1.10)
``u_rho``        u_{j,\varrho}                (B, N)         (T1.14)
``u_d``          u_{j,d} = \hat q_j u_rho     (B, N)         (T1.13)
``u``            u_j = sat(B^-1[u_d])         (B, N)         (T1.13), §8.9
``q``            q_{j,i}                      (B, N, n)      (T1.9), (T1.12), (T1.17)
``q_hat``        \hat q_j                     (B, N)         (T1.16)
``q0``           q_{j,0} = 1 / \hat b_j       (N,)           §8.10
``theta_hat``    \hat\vartheta_{j,i}          (B, N, n, M')  (T1.7), (T1.11), (T1.15)
``theta_L``      \hat\vartheta_{j,L}          (B, N, D, G)   (T1.8)
``psi``          \psi_{j,i}                   (B, N, n, M')  §8.7
``psi_L``        \psi_{j,L} = (a f^y) f^v     (B, N, D, G)   §8.8, not stored
``nn``           \hat\vartheta^T \psi         (B, N, n)      (T1.6), (T1.10)
``F_L``          -sum_k a_jk \dot{\hat y}_k   (B, N)         (T1.6), §8.8
``H``            \mathcal{H}_j                (B, N)         sum_k a_jk + B_j
``B_pin``        \mathcal{B}_j                (B, N)         (T1.1), from obs
``c``            c_{j,i}                      (N, n)         (T1.6)-(T1.17)
``k``            k_{j,i}                      (N, n)         observer gains, §8.6
``iota``         \iota_{j,i}                  (N, n)         (T1.5)
``lr``           \tau_{j,i} (adaptation)      (N, n)         (T1.7), (T1.11), (T1.15)
``sigma``        \gamma_{j,i} (sigma-mod.)    (N, n)         (T1.7), (T1.11), (T1.15)
``lr_L``         \tau_{j,L}                   scalar         (T1.8)
``sigma_L``      \gamma_{j,L}                 scalar         (T1.8)
``lr_rho``       \tau_{j,\varrho}             scalar         (T1.16)
``sigma_rho``    \gamma_{j,\varrho}           scalar         (T1.16)
``kappa``        \kappa_{j,i}(\hat x)         scalar         LK damping, §9.2
===============  ===========================  =============  =====================

M' = M x (number of design lags, at least 1) own-network nodes per step; D = number
of neighbour slots, G = grid nodes per neighbour. The paper's adaptation rates
:math:`\tau_{j,i}` are called ``lr`` to keep :math:`\tau` for delays.

The package: :mod:`controllers.atcbaic.params` holds :class:`AtcbaicParams`;
:mod:`controllers.atcbaic.kernel` the packed layout, the equations (one function
each), the stages of one tick and :func:`atcbaic_step`, in one file because numba
keys its cache on the defining file's text; :mod:`controllers.atcbaic.controller`
holds :class:`Atcbaic`, which packs the design and the context for the kernel.

Notes
-----
Decisions where the paper and its reconstruction (docs/model.md) are silent:

* **Digital implementation** (§8.12): forward Euler at ``ctx.dt``; every rate is
  evaluated with the values of the current tick, then all states are advanced.
  The controller refuses periods slower than :math:`\iota/5` or with
  :math:`dt\,\omega_o > 0.05` (§8.12): run it with ``sim.substeps = 1``.
* **Neighbour outputs in (T1.1)**: the paper's :math:`\hat y_k` needs
  communication; with a message channel the neighbours send
  :math:`(\hat y_k, \dot{\hat y}_k)/` ``message_scale`` and (T1.1) uses
  :math:`\hat y_k`; without one the received :math:`y_k` replaces it
  (``consensus_signal``). An all-zero message means "no packet yet".
* **Regressors**: the first entry of :math:`\hat z_{j,i}` is the measured
  :math:`y_j` (§8.7); histories start constant at the first sample. Design
  lags are whole numbers of periods.
* **Order 1**: :math:`u_{j,\varrho}` is the (T1.6) expression; :math:`q_{j,1}`
  obeys :math:`\dot q_{j,1} = -c_{j,1} q_{j,1}` (stays 0).
* **LK damping** (baseline b) enters like :math:`c_{j,i}`, i.e. inside the
  :math:`1/\mathcal{H}_j` bracket at step 1, so every step gets
  :math:`-\kappa_{j,i}\nu_{j,i}` in its error dynamics; the compensation signals
  keep :math:`c_{j,i}`.
* **Saturation**: the backlash inverse's internal model is advanced with the
  saturated command. :math:`\mathcal{H}_j = 0` (no information) drops the
  consensus terms instead of dividing by zero.
* Observations (float32 in the simulator) are converted to float64 on reading.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
.. [2] J. A. Farrell, M. Polycarpou, M. Sharma and W. Dong, "Command filtered
   backstepping", IEEE Trans. Autom. Control 54(6):1391-1395, 2009.
.. [3] D. Swaroop, J. K. Hedrick, P. P. Yip and J. C. Gerdes, "Dynamic surface
   control for a class of nonlinear systems", IEEE Trans. Autom. Control
   45(10):1893-1899, 2000.
"""

from __future__ import annotations

from controllers.atcbaic.controller import Atcbaic
from controllers.atcbaic.kernel import (
    C_COMP,
    C_DEG,
    C_GRIDEVEN,
    C_GV,
    C_GY,
    C_HEADER,
    C_LAGL,
    C_LAGS,
    C_LH,
    C_LHL,
    C_LK,
    C_M,
    C_MODE,
    C_NBANKS,
    C_NMAX,
    C_OBSINIT,
    C_OLW,
    C_ONB,
    C_OSTRIDE,
    C_OY,
    C_OYDR,
    C_OYR,
    C_PTAB,
    C_STAB,
    C_WITHLAG,
    C_YHATK,
    G_C0,
    G_CSTEP,
    G_DT,
    G_HV,
    G_HY,
    G_INVW2,
    G_INVWV2,
    G_INVWY2,
    G_KCOEF,
    G_KMAX,
    G_KV,
    G_KY,
    G_LRL,
    G_LRRHO,
    G_MSCALE,
    G_ORDER,
    G_Q0,
    G_QLEAK,
    G_QMAX,
    G_QMIN,
    G_SIGL,
    G_SIGRHO,
    G_TAUL,
    G_UMAX,
    GENERAL,
    MODE_BROADCAST,
    MODE_NN,
    PARAM_BLOCKS,
    S_FL,
    S_H,
    S_KAPPA1,
    S_U,
    S_UD,
    S_URHO,
    S_YDHAT,
    S_YTILDE,
    SIGNALS,
    STATE_BLOCKS,
    KernelShape,
    ParamBlocks,
    StateBlocks,
    adapt_estimates,
    adapt_weights,
    advance_filters,
    atcbaic_step,
    backstepping,
    command_filter_rate,
    compensation_rate,
    consensus_error,
    control,
    inverse_gain_step,
    kernel_shape,
    lagged_slot,
    lk_damping_gain,
    neighbour_terms,
    observer_rate,
    own_inputs,
    own_networks,
    param_blocks,
    ring_fill,
    state_blocks,
    virtual_control_1,
    virtual_control_i,
)
from controllers.atcbaic.params import (
    CONSENSUS_SIGNALS,
    LAG_TOL,
    MAX_LAGS,
    NEIGHBOUR_MODES,
    OBSERVER_INITS,
    AtcbaicParams,
)

__all__ = [
    "CONSENSUS_SIGNALS",
    "C_COMP",
    "C_DEG",
    "C_GRIDEVEN",
    "C_GV",
    "C_GY",
    "C_HEADER",
    "C_LAGL",
    "C_LAGS",
    "C_LH",
    "C_LHL",
    "C_LK",
    "C_M",
    "C_MODE",
    "C_NBANKS",
    "C_NMAX",
    "C_OBSINIT",
    "C_OLW",
    "C_ONB",
    "C_OSTRIDE",
    "C_OY",
    "C_OYDR",
    "C_OYR",
    "C_PTAB",
    "C_STAB",
    "C_WITHLAG",
    "C_YHATK",
    "GENERAL",
    "G_C0",
    "G_CSTEP",
    "G_DT",
    "G_HV",
    "G_HY",
    "G_INVW2",
    "G_INVWV2",
    "G_INVWY2",
    "G_KCOEF",
    "G_KMAX",
    "G_KV",
    "G_KY",
    "G_LRL",
    "G_LRRHO",
    "G_MSCALE",
    "G_ORDER",
    "G_Q0",
    "G_QLEAK",
    "G_QMAX",
    "G_QMIN",
    "G_SIGL",
    "G_SIGRHO",
    "G_TAUL",
    "G_UMAX",
    "LAG_TOL",
    "MAX_LAGS",
    "MODE_BROADCAST",
    "MODE_NN",
    "NEIGHBOUR_MODES",
    "OBSERVER_INITS",
    "PARAM_BLOCKS",
    "SIGNALS",
    "STATE_BLOCKS",
    "S_FL",
    "S_H",
    "S_KAPPA1",
    "S_U",
    "S_UD",
    "S_URHO",
    "S_YDHAT",
    "S_YTILDE",
    "Atcbaic",
    "AtcbaicParams",
    "KernelShape",
    "ParamBlocks",
    "StateBlocks",
    "adapt_estimates",
    "adapt_weights",
    "advance_filters",
    "atcbaic_step",
    "backstepping",
    "command_filter_rate",
    "compensation_rate",
    "consensus_error",
    "control",
    "inverse_gain_step",
    "kernel_shape",
    "lagged_slot",
    "lk_damping_gain",
    "neighbour_terms",
    "observer_rate",
    "own_inputs",
    "own_networks",
    "param_blocks",
    "ring_fill",
    "state_blocks",
    "virtual_control_1",
    "virtual_control_i",
]
