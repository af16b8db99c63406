"""Design parameters of ATCBAIC and of its kernel-flag baselines.

:class:`AtcbaicParams` is validated on construction; the controller
(:mod:`controllers.atcbaic.controller`) turns it into the kernel's packed
parameter rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.adaptive_inverse import (
    DEFAULT_DESIGN,
    AdaptiveInverseDesign,
    check_bounds,
)
from controllers.base import check_nonneg, check_positive, float_tuple
from controllers.inverse import SHARED_EPS_INV
from masenv.simulator.config import ActuatorConfig

__all__ = [
    "CONSENSUS_SIGNALS",
    "LAG_TOL",
    "MAX_LAGS",
    "NEIGHBOUR_MODES",
    "OBSERVER_INITS",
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
LAG_TOL = 1e-6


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
    inverse_slope, inverse_gap_right, inverse_gap_left : tuple of float
        Per agent (in agent order) the backlash the fixed inverse is built from,
        instead of the designer's identified actuator: slope > 0, right crossing
        >= 0, left crossing <= 0 (command units). ``()`` (default) keeps the
        designer's; otherwise all three hold one entry per agent (checked when
        the controller is built). Row ``atcbaic-ars-inverse`` sets them from an
        identification run (``masenv tune inverse``).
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
    inverse_slope: tuple[float, ...] = ()
    inverse_gap_right: tuple[float, ...] = ()
    inverse_gap_left: tuple[float, ...] = ()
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
        lags = float_tuple(o, "regressor_lags", self.regressor_lags)
        object.__setattr__(self, "regressor_lags", lags)
        if len(lags) > MAX_LAGS:
            raise ValueError(f"{o}.regressor_lags: at most {MAX_LAGS} lags")
        for v in lags:
            check_nonneg(o, "regressor_lags", v)
        for name in ("grid_y", "grid_v"):
            vals = float_tuple(o, name, getattr(self, name))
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
        self._check_inverse_override()

    def _check_inverse_override(self) -> None:
        """Validate (and normalise to float tuples) the per-agent inverse backlash."""
        o = "AtcbaicParams"
        names = ("inverse_slope", "inverse_gap_right", "inverse_gap_left")
        vals = {n: float_tuple(o, n, getattr(self, n)) for n in names}
        if len({len(v) for v in vals.values()}) != 1:
            raise ValueError(
                f"{o}.inverse_gap_right: inverse_slope, inverse_gap_right and "
                "inverse_gap_left need one entry per agent each (or all empty), got "
                + "/".join(str(len(v)) for v in vals.values())
            )
        rules = (  # field, allowed range of its entries
            ("inverse_slope", "> 0", lambda v: v > 0),
            ("inverse_gap_right", ">= 0", lambda v: v >= 0),
            ("inverse_gap_left", "<= 0", lambda v: v <= 0),
        )
        for n, need, fits in rules:
            vs = vals[n]
            if not all(math.isfinite(v) and fits(v) for v in vs):
                raise ValueError(f"{o}.{n}: finite values {need}, got {vs!r}")
            object.__setattr__(self, n, vs)

    def inverse_actuator(self, agent: int, nominal: ActuatorConfig) -> ActuatorConfig:
        """Actuator agent ``agent``'s fixed inverse is built from.

        The designer's ``nominal`` actuator unless the ``inverse_*`` fields are
        set, then a plain backlash with their entries (initial output kept from a
        nominal backlash, else 0).
        """
        if not self.inverse_slope:
            return nominal
        return ActuatorConfig(
            kind="backlash",
            slope=self.inverse_slope[agent],
            gap_right=self.inverse_gap_right[agent],
            gap_left=self.inverse_gap_left[agent],
            w0=nominal.w0 if nominal.kind == "backlash" else 0.0,
        )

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
