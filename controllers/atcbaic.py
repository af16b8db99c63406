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

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

from controllers.adaptive_inverse import (
    DEFAULT_DESIGN,
    AdaptiveInverseDesign,
    check_bounds,
)
from controllers.base import (
    BlockLayout,
    ControlContext,
    PackedController,
    check_nonneg,
    check_positive,
)
from controllers.compensator import (
    INV_PARAM_SIZE,
    INV_STATE_SIZE,
    adapt,
    compensate,
    inverse_params,
    inverse_reset,
)
from controllers.inverse import SHARED_EPS_INV
from controllers.rbf import (
    U,
    chain_decay,
    diagonal_centres,
    diagonal_moments,
    evenly_spaced,
    gaussian_chain,
    gaussian_chain_dot,
    gaussian_row,
    grid_adapt,
    grid_dot,
    line_moments,
    spacing,
)
from masenv.simulator.types import FloatArray, IntArray

__all__ = [
    "CONSENSUS_SIGNALS",
    "NEIGHBOUR_MODES",
    "OBSERVER_INITS",
    "Atcbaic",
    "AtcbaicParams",
]

#: Neighbour-term modes of docs/model.md §8.8.
NEIGHBOUR_MODES: tuple[str, ...] = ("nn", "broadcast")
#: What (T1.1) uses for the neighbour outputs: the neighbours' estimates y_hat_k
#: when they send them ("estimate", "auto" if message_dim >= 1) or the received
#: measured y_k ("measured", "auto" without a message channel).
CONSENSUS_SIGNALS: tuple[str, ...] = ("auto", "estimate", "measured")
#: Observer initial conditions: x_hat(0) = 0 (§8.13) or x_hat_1(0) = y(0).
OBSERVER_INITS: tuple[str, ...] = ("zero", "measured")
#: Most design lags of the own regressors (finite-cover banks).
MAX_LAGS = 8
#: Tolerance when checking that a lag is a whole number of controller periods.
_LAG_TOL = 1e-6


# ============================================================== parameters
@dataclass(frozen=True, slots=True, kw_only=True)
class AtcbaicParams:
    """Design parameters of ATCBAIC and its kernel-flag baselines.

    Defaults are docs/model.md §8.13 (checked stable on the default scenario). Gains are
    common to all agents; the observer gains follow each agent's order.

    Parameters
    ----------
    c : float
        Backstepping gain :math:`c_{j,i}`, all i (§8.13: 4.0).
    observer_bandwidth : float
        :math:`\\omega_o`: observer gains :math:`k_{j,i}` are the coefficients of
        :math:`(s + \\omega_o)^{n_j}` (§8.6: 10 rad/s, i.e. (20, 100) for n = 2,
        (30, 300, 1000) for n = 3).
    iota : float
        Command-filter time constant :math:`\\iota_{j,i}` (§8.13: 0.02 s, must be
        <= 0.02 here).
    lr, sigma : float
        Own-network adaptation rate :math:`\\tau_{j,i}` and sigma-modification
        :math:`\\gamma_{j,i}` (§8.13: 5.0, 0.05).
    lr_L, sigma_L : float
        Neighbour-network rate :math:`\\tau_{j,L}` and :math:`\\gamma_{j,L}`
        (§8.13: 50.0, 0.05).
    lr_rho, sigma_rho : float
        Inverse-gain rate :math:`\\tau_{j,\\varrho}` and leakage
        :math:`\\gamma_{j,\\varrho}` (§8.13: 0.02, 0.1).
    q_hat_safeguards : bool
        True (§8.10): :math:`\\hat q` leaks to :math:`q_0` and is projected on
        ``[q_hat_lower q0, q_hat_upper q0]``. False: (T1.16) as printed, leakage
        to 0 and no projection.
    q_hat_lower, q_hat_upper : float
        Projection set as factors of :math:`q_0` (§8.10: 1/3 and 3).
    rbf_nodes : int
        M, nodes per own-network bank (§8.7: 11).
    rbf_span : float
        Diagonal centres evenly spaced in ``[-rbf_span, rbf_span]`` (§8.7: 5).
    rbf_width : float
        Gaussian width b of the own networks (§8.7: 2).
    regressor_lags : tuple of float
        Design lags :math:`\\bar\\tau` (s) of the own regressors, one bank each
        (§8.7: (0.2,)); ``()`` = current states only.
    neighbour : {"nn", "broadcast"}
        Neighbour term (§8.8): ``nn`` learns :math:`F_{j,L}` on a grid over each
        neighbour's received output; ``broadcast`` receives the neighbours'
        :math:`\\hat y_k, \\dot{\\hat y}_k` as messages and uses
        :math:`F_{j,L} = -\\sum_k a_{jk}\\dot{\\hat y}_k` exactly.
    neighbour_lag : float
        :math:`\\bar\\tau_L` (s) of the grid's velocity input (§8.8: 0.1).
    grid_y, grid_v : tuple of float
        Grid lines in y and in velocity (§8.8: {-2..2} and {-1, -0.5, 0, 0.5, 1}).
    grid_width_y, grid_width_v : float
        Grid widths (§8.8: 1.0, 0.5).
    backlash_compensation : bool
        False gives baseline (a), §9.1: identity inverse.
    eps_inv : float
        Direction dead-band of the backlash inverse. docs/model.md §8.9.1 has 1e-4 with
        float64 measurements; the environment observes float32 (y rounded to
        ~6e-8 m), which the observer chain amplifies by k_1/iota^2 ~ 7.5e4 into
        ~5e-3 of noise on u_d, so a 1e-4 band lets the command flip across the
        gap (TV(u) x100 on the third-order agents). 0.01 sits above that noise
        floor at unchanged RMS (measured: TV 26/3/19 vs 3250/180/940 on WMR,
        QUAD-A, QUAD-B; RMS within 1 %). Default
        :data:`controllers.inverse.SHARED_EPS_INV`, the band new learned rows use.
    pi_eps_factor : float
        PI inverse regularisation for :math:`p_0 = 0` (§8.9.3: 0.05).
    compensation : bool
        False gives baseline (c), §9.3 (DSC): :math:`q \\equiv 0`,
        :math:`\\eta \\equiv \\nu`.
    lk_damping : bool
        True adds the LK damping :math:`-\\kappa_{j,i}\\nu_{j,i}` of baseline (b).
    lk_rho_bar, lk_eps, lk_tau_dot_max, lk_kappa_max : float
        LK constants of §9.2: assumed Lipschitz bound :math:`\\bar\\rho` (0.5),
        Young constant (0.5), :math:`\\dot\\tau_{max}` (0) and the cap (10).
    consensus_signal : {"auto", "estimate", "measured"}
        Neighbour outputs in (T1.1): ``estimate`` is the paper's
        :math:`\\hat y_k`, received as message entry 0 (needs a message channel);
        ``measured`` the received :math:`y_k`; ``auto`` picks ``estimate`` when
        ``ctx.message_dim >= 1``. Until a neighbour's first packet arrives
        (all-zero message) its :math:`y_k` is used.
    adaptive_inverse : bool
        True replaces the fixed backlash inverse of every agent with an identified
        backlash by the adaptive inverse of :mod:`controllers.adaptive_inverse`
        (Tao-Kokotovic parameterisation, estimates driven by :math:`\\eta_{j,n}`,
        projected): registry name ``atcbaic-adaptive-inverse``.
    inv_rate_slope, inv_rate_gap, inv_leak : float
        Its rates :math:`\\Gamma_{11}` (slope) and :math:`\\Gamma_{22} =
        \\Gamma_{33}` (gaps) and its leakage towards the identified parameters
        (:class:`controllers.adaptive_inverse.AdaptiveInverseDesign`).
    inv_slope_bounds, inv_gap_bounds : tuple of float
        Its projection box, as factors of the identified slope and gaps (what the
        designer knows about how wrong the identification can be).
    observer_init : {"zero", "measured"}
        ``measured`` (default): :math:`\\hat x_1(0) = y(0)`, the rest 0 -- the
        only measured state starts at its measurement. ``zero``:
        :math:`\\hat x(0) = 0` as in docs/model.md §8.13 (paper-literal reading); on
        ``default`` it makes the initial observer error as large as y(0), which the
        high-gain chain turns into a 7 m overshoot and ~3 s of bang-bang
        saturation, for no steady-state gain (measured over 3 seeds: RMS within
        +-10 %, saturated share 4.7 % vs 0.2 %).
    """

    c: float = 4.0
    observer_bandwidth: float = 10.0
    iota: float = 0.02
    lr: float = 5.0
    sigma: float = 0.05
    lr_L: float = 50.0
    sigma_L: float = 0.05
    lr_rho: float = 0.02
    sigma_rho: float = 0.1
    q_hat_safeguards: bool = True
    q_hat_lower: float = 1.0 / 3.0
    q_hat_upper: float = 3.0
    rbf_nodes: int = 11
    rbf_span: float = 5.0
    rbf_width: float = 2.0
    regressor_lags: tuple[float, ...] = (0.2,)
    neighbour: str = "nn"
    neighbour_lag: float = 0.1
    grid_y: tuple[float, ...] = (-2.0, -1.0, 0.0, 1.0, 2.0)
    grid_v: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    grid_width_y: float = 1.0
    grid_width_v: float = 0.5
    backlash_compensation: bool = True
    eps_inv: float = SHARED_EPS_INV
    pi_eps_factor: float = 0.05
    compensation: bool = True
    lk_damping: bool = False
    lk_rho_bar: float = 0.5
    lk_eps: float = 0.5
    lk_tau_dot_max: float = 0.0
    lk_kappa_max: float = 10.0
    adaptive_inverse: bool = False
    inv_rate_slope: float = DEFAULT_DESIGN.rate_slope
    inv_rate_gap: float = DEFAULT_DESIGN.rate_gap
    inv_leak: float = DEFAULT_DESIGN.leak
    inv_slope_bounds: tuple[float, float] = DEFAULT_DESIGN.slope_bounds
    inv_gap_bounds: tuple[float, float] = DEFAULT_DESIGN.gap_bounds
    observer_init: str = "measured"
    consensus_signal: str = "auto"

    def __post_init__(self) -> None:
        o = "AtcbaicParams"
        for name in (
            "c",
            "observer_bandwidth",
            "iota",
            "rbf_span",
            "rbf_width",
            "neighbour_lag",
            "grid_width_y",
            "grid_width_v",
            "eps_inv",
            "pi_eps_factor",
            "lk_eps",
            "lk_kappa_max",
            "q_hat_lower",
            "q_hat_upper",
        ):
            check_positive(o, name, getattr(self, name))
        for name in ("lr", "sigma", "lr_L", "sigma_L", "lr_rho", "sigma_rho"):
            check_nonneg(o, name, getattr(self, name))
        check_nonneg(o, "lk_rho_bar", self.lk_rho_bar)
        check_nonneg(o, "lk_tau_dot_max", self.lk_tau_dot_max)
        if self.lk_tau_dot_max >= 1.0:
            raise ValueError(f"{o}.lk_tau_dot_max: must be < 1 (LK assumption)")
        if not self.q_hat_lower < 1.0 < self.q_hat_upper:
            raise ValueError(
                f"{o}.q_hat_lower: need q_hat_lower < 1 < q_hat_upper so q0 is inside"
            )
        if not isinstance(self.rbf_nodes, int) or self.rbf_nodes < 1:
            raise ValueError(f"{o}.rbf_nodes: must be an int >= 1")
        lags = tuple(float(v) for v in self.regressor_lags)
        object.__setattr__(self, "regressor_lags", lags)
        if len(lags) > MAX_LAGS:
            raise ValueError(f"{o}.regressor_lags: at most {MAX_LAGS} lags")
        for v in lags:
            check_nonneg(o, "regressor_lags", v)
        for name in ("grid_y", "grid_v"):
            vals = tuple(float(v) for v in getattr(self, name))
            object.__setattr__(self, name, vals)
            if not vals or not all(math.isfinite(v) for v in vals):
                raise ValueError(f"{o}.{name}: needs >= 1 finite grid line")
        if self.neighbour not in NEIGHBOUR_MODES:
            raise ValueError(
                f"{o}.neighbour: {self.neighbour!r} not in {NEIGHBOUR_MODES}"
            )
        if self.consensus_signal not in CONSENSUS_SIGNALS:
            raise ValueError(
                f"{o}.consensus_signal: {self.consensus_signal!r} not in "
                f"{CONSENSUS_SIGNALS}"
            )
        if self.observer_init not in OBSERVER_INITS:
            raise ValueError(
                f"{o}.observer_init: {self.observer_init!r} not in {OBSERVER_INITS}"
            )
        for name in ("inv_rate_slope", "inv_rate_gap", "inv_leak"):
            check_nonneg(o, name, getattr(self, name))
        for name in ("inv_slope_bounds", "inv_gap_bounds"):
            vals = check_bounds(o, name, getattr(self, name), name == "inv_gap_bounds")
            object.__setattr__(self, name, vals)

    def adaptive_inverse_design(self) -> AdaptiveInverseDesign:
        """The adaptive inverse's constants (used when ``adaptive_inverse``)."""
        return AdaptiveInverseDesign(
            rate_slope=self.inv_rate_slope,
            rate_gap=self.inv_rate_gap,
            leak=self.inv_leak,
            slope_bounds=self.inv_slope_bounds,
            gap_bounds=self.inv_gap_bounds,
        )

    def observer_gains(self, order: int) -> tuple[float, ...]:
        """Gains k_1..k_n: coefficients of :math:`(s + \\omega_o)^n` (§8.6).

        Examples
        --------
        >>> AtcbaicParams().observer_gains(3)
        (30.0, 300.0, 1000.0)
        """
        w = self.observer_bandwidth
        return tuple(float(math.comb(order, i) * w**i) for i in range(1, order + 1))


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


_STATE_BLOCKS: tuple[str, ...] = StateBlocks._fields
_PARAM_BLOCKS: tuple[str, ...] = ParamBlocks._fields

# scalar signals (block "signals")
_SIGNALS = ("u_rho", "u_d", "u", "y_tilde", "H", "F_L", "yd_hat", "kappa_1")
S_URHO, S_UD, S_U, S_YTILDE, S_H, S_FL, S_YDHAT, S_KAPPA1 = range(len(_SIGNALS))

# scalars of the "general" parameter block
_GENERAL = (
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
) = range(len(_GENERAL))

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


@njit(cache=True, error_model="numpy")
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

    docs/model.md §8.12 steps 1-5 for agent j of env b, written out in the loop body:
    the body calls only leaf functions (no array passed on) and makes no array
    views, so numba emits no atomic reference counting inside the loops (an
    agent-level function taking the arrays would cost two atomic updates per
    array per call; see :class:`StateBlocks`).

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
    # configuration shared by every agent
    n_pad = cfg[C_NMAX]
    M = cfg[C_M]
    n_banks = cfg[C_NBANKS]
    nb_nodes = M * n_banks
    with_lag = cfg[C_WITHLAG] != 0
    lh, lhl = cfg[C_LH], cfg[C_LHL]
    g_y, g_v = cfg[C_GY], cfg[C_GV]
    n_grid = g_y * g_v
    mode = cfg[C_MODE]
    compensated = cfg[C_COMP] != 0
    estimate = cfg[C_YHATK] != 0
    grid_even = cfg[C_GRIDEVEN] != 0
    lk = cfg[C_LK] != 0
    for b in range(obs.shape[0]):
        tick = ticks[b]
        first = tick == 0
        slot, slot_L = tick % lh, tick % lhl
        for j in range(n_agents):
            # agent j of env b: its blocks in the flat state and parameters
            S = state_blocks(cfg, (b * n_agents + j) * s_size)
            P = param_blocks(cfg, j * p_size)
            gen = P.general
            n = int(p[gen + G_ORDER])
            dt = p[gen + G_DT]
            scale = p[gen + G_MSCALE]

            # -- 1. read the observation -----------------------------------------------
            y = np.float64(obs[b, j, cfg[C_OY]])
            B_pin = np.float64(obs[b, j, cfg[C_OLW]])
            y_r = np.float64(obs[b, j, cfg[C_OYR]])
            yd_r = np.float64(obs[b, j, cfg[C_OYDR]])
            if first and cfg[C_OBSINIT] == 1:
                s[S.x_hat] = y

            # -- own history (y, x_hat_2..n) at t, then lagged regressor inputs --------
            for i in range(n):
                value = y if i == 0 else s[S.x_hat + i]
                s[S.z + i] = value  # row 0 of z: current inputs
                ring = S.hist + i * lh
                if first:
                    ring_fill(s, ring, lh, value)
                s[ring + slot] = value
            for bank in range(n_banks):
                past = lagged_slot(slot, cfg[cfg[C_LAGS] + bank], lh)
                for i in range(n):
                    s[S.z + (bank + 1) * n_pad + i] = s[S.hist + i * lh + past]

            # -- neighbours: H_j, sum_k a_jk y_hat_k, F_L ------------------------------
            H = B_pin
            sum_a_yhat = 0.0
            F_L = 0.0
            tau_L = p[gen + G_TAUL]
            past_L = lagged_slot(slot_L, cfg[C_LAGL], lhl)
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
                y_hat_k = (
                    y_k  # measured output, or the neighbour's y_hat_k if it sends it
                )
                if (
                    estimate and obs[b, j, base + 2] != 0.0
                ):  # an all-zero message: no packet yet
                    y_hat_k = np.float64(obs[b, j, base + 2]) * scale
                sum_a_yhat += a * y_hat_k
                if mode == MODE_BROADCAST:
                    F_L -= (
                        a * np.float64(obs[b, j, base + 3]) * scale
                    )  # -sum_k a_jk dy_hat_k/dt (§8.8)
                else:
                    ring = S.hist_L + sl * lhl
                    if first:
                        ring_fill(s, ring, lhl, y_k)
                    s[ring + slot_L] = y_k
                    v_k = (y_k - s[ring + past_L]) / tau_L
                    # 1-D factors of this slot's grid, kept for the update (T1.8)
                    fv = S.grid_factors + sl * (g_v + g_y)
                    fy = fv + g_v
                    if grid_even:
                        l_v, e_v = line_moments(v_k, p, P.grid_v, h_v, g_v)
                        gaussian_chain(
                            s, fv, g_v, l_v, e_v * e_v, e_v, 1, h_v, iw_v, k_v
                        )
                        l_y, e_y = line_moments(y_k, p, P.grid_y, h_y, g_y)
                        gaussian_chain(
                            s, fy, g_y, l_y, e_y * e_y, e_y, 1, h_y, iw_y, k_y
                        )
                    else:
                        gaussian_row(s, fv, v_k, p, P.grid_v, g_v, iw_v)
                        gaussian_row(s, fy, y_k, p, P.grid_y, g_y, iw_y)
                    w = S.theta_L + sl * n_grid
                    F_L = grid_dot(F_L, s, w, fy, fv, a, g_y, g_v)  # theta_L^T psi_L

            # -- 2. observer error and own regressors ----------------------------------
            y_tilde = y - s[S.x_hat]
            c0, h, inv_w2 = p[gen + G_C0], p[gen + G_CSTEP], p[gen + G_INVW2]
            for i in range(n):
                ps = S.psi + i * nb_nodes
                th = S.theta_hat + i * nb_nodes
                n_in = (i + 1) * (2 if with_lag else 1)  # inputs of the bank
                acc = 0.0
                for bank in range(n_banks):
                    l_star, r2, s1 = diagonal_moments(
                        s, S.z, S.z + (bank + 1) * n_pad, i + 1, with_lag, c0, h, M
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

            # -- 3. backstepping: nu, alpha, filters, u_rho ----------------------------
            kappa = 0.0
            if lk:
                kappa = lk_damping_gain(
                    n, 1, s, S.x_hat, p[gen + G_KCOEF], p[gen + G_KMAX]
                )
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
                if lk:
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
            if compensated:
                s[eta] = s[nu] - H * s[q]
                for i in range(1, n):
                    s[eta + i] = s[nu + i] - s[q + i]

            # -- 4. control: u_d = q_hat u_rho (T1.13), inverse and saturation ---------
            q_hat = s[S.q_hat]
            u_d = q_hat * u_rho
            u_max = p[gen + G_UMAX]
            u = compensate(u_d, u_max, p, P.inverse, s, S.inverse)

            # estimated output velocity (broadcast to out-neighbours)
            drive = s[x_hat + 1] if n > 1 else u_rho
            yd_hat = observer_rate(drive, s[nn], p[k], y_tilde)
            out[b, j, 0] = u / u_max
            for m in range(1, out.shape[2]):
                out[b, j, m] = 0.0
            if (
                out.shape[2] >= 2
            ):  # message: (y_hat_j, dy_hat_j/dt, 0, ...) / message_scale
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

            # -- 5. forward-Euler updates ----------------------------------------------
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
            if mode == MODE_NN and H > 0.0:
                for sl in range(cfg[C_DEG]):
                    a = np.float64(obs[b, j, cfg[C_ONB] + sl * cfg[C_OSTRIDE]])
                    if a > 0.0:
                        fv = S.grid_factors + sl * (g_v + g_y)
                        grid_adapt(
                            s,
                            S.theta_L + sl * n_grid,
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
                q_hat,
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
            # compensation signals (T1.9), (T1.12), (T1.17), old values on the right
            if compensated:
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
                        rate = compensation_rate(
                            p[c + i], s[q + i], 0.0, Q_prev, 0.0, 0.0
                        )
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
        ticks[b] = tick + 1


# ============================================================ controller
class Atcbaic(PackedController):
    """ATCBAIC scripted controller, batched over environments and agents.

    Parameters
    ----------
    ctx : ControlContext
        What the controller may know (never the true plant).
    params : AtcbaicParams, optional
        Design parameters; defaults of docs/model.md §8.13.
    name : str, optional
        Registry name (variants share this class).

    Raises
    ------
    ValueError
        If the controller period is too slow for the design (docs/model.md §8.12:
        :math:`dt \\le \\iota/5` and :math:`dt\\,\\omega_o \\le 0.05`), a lag is not a
        whole number of periods, or ``neighbour="broadcast"`` without a 2-entry
        message channel.

    Examples
    --------
    >>> from masenv.scenarios import get
    >>> from dataclasses import replace
    >>> scn = get("default")
    >>> scn = scn.replace(sim=replace(scn.sim, substeps=1))
    >>> ctrl = Atcbaic(ControlContext.from_scenario(scn))
    >>> ctrl.reset(2)
    >>> import numpy as np
    >>> ctrl.act(np.zeros((2, 5, ctrl.ctx.layout.size), np.float32)).shape
    (2, 5, 1)
    """

    #: Rule of docs/model.md §8.12: dt <= iota / DT_IOTA_RATIO.
    DT_IOTA_RATIO: ClassVar[float] = 5.0
    #: Rule of docs/model.md §8.12: dt * omega_o <= DT_OBSERVER_MAX.
    DT_OBSERVER_MAX: ClassVar[float] = 0.05

    def __init__(
        self,
        ctx: ControlContext,
        params: AtcbaicParams | None = None,
        name: str = "atcbaic",
    ) -> None:
        self.ctx = ctx
        self.params = AtcbaicParams() if params is None else params
        prm = self.params
        dt = ctx.dt
        if dt > prm.iota / self.DT_IOTA_RATIO * (1 + _LAG_TOL):
            raise ValueError(
                f"ATCBAIC: controller period ctx.dt = {dt} s > iota/5 = "
                f"{prm.iota / self.DT_IOTA_RATIO} s (docs/model.md §8.12); run it at "
                "its design rate, e.g. a scenario with sim.substeps = 1"
            )
        if dt * prm.observer_bandwidth > self.DT_OBSERVER_MAX * (1 + _LAG_TOL):
            raise ValueError(
                f"ATCBAIC: ctx.dt * observer_bandwidth = {dt * prm.observer_bandwidth}"
                f" > {self.DT_OBSERVER_MAX} (docs/model.md §8.12)"
            )
        if prm.consensus_signal == "estimate" and ctx.message_dim < 1:
            raise ValueError(
                "AtcbaicParams.consensus_signal: 'estimate' needs ctx.message_dim >= 1"
            )
        if prm.neighbour == "broadcast" and ctx.message_dim < 2:
            raise ValueError(
                "AtcbaicParams.neighbour: 'broadcast' needs ctx.message_dim >= 2 "
                f"(y_hat and its rate), got {ctx.message_dim}"
            )
        lay = ctx.layout
        n_pad = ctx.max_order
        M = prm.rbf_nodes
        lag_ticks = [_ticks("regressor_lags", v, dt) for v in prm.regressor_lags]
        with_lag = bool(lag_ticks)
        if not with_lag:
            lag_ticks = [0]
        n_banks = len(lag_ticks)
        lag_L = _ticks("neighbour_lag", prm.neighbour_lag, dt)
        if lag_L < 1:
            raise ValueError("AtcbaicParams.neighbour_lag: must be >= one period")
        deg = lay.max_in_degree
        n_grid = len(prm.grid_y) * len(prm.grid_v)
        lh = max(lag_ticks) + 1
        lhl = lag_L + 1 if prm.neighbour == "nn" else 1
        nb_nodes = M * n_banks

        g_y, g_v = len(prm.grid_y), len(prm.grid_v)
        self.state_layout = BlockLayout(
            _STATE_BLOCKS,
            (
                n_pad,  # x_hat
                n_pad,  # varsigma
                n_pad,  # q
                1,  # q_hat
                n_pad * nb_nodes,  # theta_hat
                deg * n_grid,  # theta_L
                n_pad * nb_nodes,  # psi
                (1 + n_banks) * n_pad,  # z: current row, one lagged row per bank
                n_pad * lh,  # hist
                deg * lhl,  # hist_L
                n_pad,  # nu
                n_pad,  # eta
                n_pad,  # alpha
                n_pad,  # nn
                len(_SIGNALS),  # signals
                INV_STATE_SIZE,  # inverse
                deg * (g_v + g_y),  # grid_factors
            ),
        )
        self.param_layout = BlockLayout(
            _PARAM_BLOCKS,
            (
                len(_GENERAL),
                n_pad,  # c
                n_pad,  # k
                n_pad,  # iota
                n_pad,  # lr
                n_pad,  # sigma
                n_pad,  # decay
                g_y,
                g_v,
                INV_PARAM_SIZE,
            ),
        )
        starts_s = self.state_layout.table()[:, 0]
        starts_p = self.param_layout.table()[:, 0]
        cfg = np.zeros(C_HEADER + starts_s.size + starts_p.size + n_banks, np.int64)
        cfg[C_NMAX] = n_pad
        cfg[C_M] = M
        cfg[C_NBANKS] = n_banks
        cfg[C_WITHLAG] = int(with_lag)
        cfg[C_LH] = lh
        cfg[C_LHL] = lhl
        cfg[C_LAGL] = lag_L
        cfg[C_DEG] = deg
        cfg[C_GY], cfg[C_GV] = g_y, g_v
        cfg[C_GRIDEVEN] = int(evenly_spaced(prm.grid_y) and evenly_spaced(prm.grid_v))
        cfg[C_MODE] = NEIGHBOUR_MODES.index(prm.neighbour)
        cfg[C_YHATK] = int(self.uses_neighbour_estimates)
        cfg[C_COMP] = int(prm.compensation)
        cfg[C_LK] = int(prm.lk_damping)
        cfg[C_OBSINIT] = OBSERVER_INITS.index(prm.observer_init)
        cfg[C_OY] = lay.Y
        cfg[C_OLW] = lay.LEADER_WEIGHT
        cfg[C_OYR] = lay.Y_REF
        cfg[C_OYDR] = lay.YD_REF
        cfg[C_ONB] = lay.NEIGHBOURS
        cfg[C_OSTRIDE] = lay.neighbour_stride
        cfg[C_STAB] = C_HEADER
        cfg[C_PTAB] = C_HEADER + starts_s.size
        cfg[C_LAGS] = C_HEADER + starts_s.size + starts_p.size
        cfg[cfg[C_STAB] : cfg[C_PTAB]] = starts_s
        cfg[cfg[C_PTAB] : cfg[C_LAGS]] = starts_p
        cfg[cfg[C_LAGS] : cfg[C_LAGS] + n_banks] = lag_ticks

        self.q0 = np.array([1.0 / nom.gain for nom in ctx.nominal])
        par = np.zeros((ctx.num_agents, self.param_layout.size))
        pl = self.param_layout
        kappa_coef = prm.lk_rho_bar**2 / (2.0 * prm.lk_eps * (1.0 - prm.lk_tau_dot_max))
        centres = diagonal_centres(M, prm.rbf_span)
        c_step = spacing(centres)
        inv_w2 = 1.0 / prm.rbf_width**2
        inputs_per_state = 2 if with_lag else 1
        decay = np.array(
            [
                chain_decay(inputs_per_state * i, c_step, inv_w2)
                for i in range(1, n_pad + 1)
            ]
        )
        inv_wy2 = 1.0 / prm.grid_width_y**2
        inv_wv2 = 1.0 / prm.grid_width_v**2
        h_y, h_v = spacing(prm.grid_y), spacing(prm.grid_v)
        adaptive = self.adaptive_inverse_design
        for j, nom in enumerate(ctx.nominal):
            row = par[j]
            g = row[pl.slice("general")]
            g[G_ORDER] = nom.order
            q0 = self.q0[j]
            g[G_Q0] = q0
            if prm.q_hat_safeguards:
                g[G_QMIN], g[G_QMAX], g[G_QLEAK] = (
                    prm.q_hat_lower * q0,
                    prm.q_hat_upper * q0,
                    q0,
                )
            else:  # (T1.16) as printed: leakage to 0, no projection
                g[G_QMIN], g[G_QMAX], g[G_QLEAK] = -np.inf, np.inf, 0.0
            g[G_LRL], g[G_SIGL] = prm.lr_L, prm.sigma_L
            g[G_LRRHO], g[G_SIGRHO] = prm.lr_rho, prm.sigma_rho
            g[G_KCOEF], g[G_KMAX] = kappa_coef, prm.lk_kappa_max
            g[G_INVW2] = inv_w2
            g[G_INVWY2] = inv_wy2
            g[G_INVWV2] = inv_wv2
            g[G_TAUL] = lag_L * dt
            g[G_DT], g[G_UMAX], g[G_MSCALE] = dt, ctx.u_max, ctx.message_scale
            g[G_C0], g[G_CSTEP] = centres[0], c_step
            g[G_HY], g[G_HV] = h_y, h_v
            g[G_KY] = chain_decay(1, h_y, inv_wy2)
            g[G_KV] = chain_decay(1, h_v, inv_wv2)
            row[pl.slice("c")] = prm.c
            kk = np.zeros(n_pad)
            kk[: nom.order] = prm.observer_gains(nom.order)
            row[pl.slice("k")] = kk
            row[pl.slice("iota")] = prm.iota
            row[pl.slice("lr")] = prm.lr
            row[pl.slice("sigma")] = prm.sigma
            row[pl.slice("decay")] = decay
            row[pl.slice("grid_y")] = prm.grid_y
            row[pl.slice("grid_v")] = prm.grid_v
            row[pl.slice("inverse")] = inverse_params(
                nom.actuator,
                enabled=prm.backlash_compensation,
                eps_inv=prm.eps_inv,
                eps_p_factor=prm.pi_eps_factor,
                adaptive=adaptive,
            )
        sl = self.state_layout
        initial = np.zeros((ctx.num_agents, sl.size))
        for j in range(ctx.num_agents):
            initial[j, sl.slice("q_hat")] = self.q0[j]  # q_hat(0) = q0 (3.4)
            inverse_reset(initial[j, sl.slice("inverse")], par[j, pl.slice("inverse")])
        super().__init__(ctx, name, atcbaic_step, sl, initial, par, cfg)

    @property
    def adaptive_inverse_design(self) -> AdaptiveInverseDesign | None:
        """The adaptive backlash inverse's design, or None for the fixed inverse."""
        if not (self.params.adaptive_inverse and self.params.backlash_compensation):
            return None
        return self.params.adaptive_inverse_design()

    @property
    def uses_neighbour_estimates(self) -> bool:
        """Whether (T1.1) uses the neighbours' transmitted :math:`\\hat y_k`."""
        sig = self.params.consensus_signal
        return sig == "estimate" or (sig == "auto" and self.ctx.message_dim >= 1)

    # ------------------------------------------------------------- diagnostics
    def signal(self, name: str) -> FloatArray:
        """Scalar signal (B, N) of the last tick: one of ``SIGNALS``.

        u_rho, u_d, u, y_tilde, H, F_L, yd_hat (the broadcast rate) and kappa_1.
        """
        return self.view("signals")[:, :, _SIGNALS.index(name)]

    SIGNALS: ClassVar[tuple[str, ...]] = _SIGNALS


def _ticks(field: str, seconds: float, dt: float) -> int:
    """Whole number of controller periods in ``seconds`` (ValueError otherwise)."""
    steps = seconds / dt
    n = round(steps)
    if abs(steps - n) > _LAG_TOL * max(1.0, steps):
        raise ValueError(
            f"AtcbaicParams.{field}: {seconds} s is not a whole number of controller "
            f"periods ({dt} s)"
        )
    return n
