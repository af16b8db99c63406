"""The ATCBAIC controller: validates the design and packs the kernel's arrays.

:class:`Atcbaic` turns :class:`~controllers.atcbaic.params.AtcbaicParams` and a
:class:`~controllers.base.ControlContext` into the packed state layout, the
per-agent parameter rows and the integer configuration that
:func:`~controllers.atcbaic.kernel.atcbaic_step` reads.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from controllers.adaptive_inverse import AdaptiveInverseDesign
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
    PARAM_BLOCKS,
    SIGNALS,
    STATE_BLOCKS,
    atcbaic_step,
)
from controllers.atcbaic.params import (
    LAG_TOL,
    NEIGHBOUR_MODES,
    OBSERVER_INITS,
    AtcbaicParams,
)
from controllers.base import BlockLayout, ControlContext, PackedController
from controllers.compensator import (
    INV_PARAM_SIZE,
    INV_STATE_SIZE,
    inverse_params,
    inverse_reset,
)
from controllers.rbf import (
    chain_decay,
    diagonal_centres,
    evenly_spaced,
    spacing,
)
from masenv.simulator.types import FloatArray, IntArray

__all__ = ["Atcbaic"]


class _Sizes(NamedTuple):
    """Sizes of the packed arrays that follow from the design and the context."""

    n_pad: int  # largest order
    M: int  # nodes per own bank
    lag_ticks: tuple[int, ...]  # design lags in ticks (one bank each, >= 1 bank)
    with_lag: bool  # the banks use lagged inputs
    lag_L: int  # neighbour lag in ticks
    deg: int  # neighbour slots
    g_y: int  # grid lines in y
    g_v: int  # grid lines in v
    lh: int  # own history ring length
    lhl: int  # neighbour history ring length

    @property
    def n_banks(self) -> int:
        """Own banks per step."""
        return len(self.lag_ticks)

    @property
    def nb_nodes(self) -> int:
        """Own-network nodes per step (all banks)."""
        return self.M * self.n_banks

    @property
    def n_grid(self) -> int:
        """Grid nodes per neighbour."""
        return self.g_y * self.g_v


def _sizes(ctx: ControlContext, prm: AtcbaicParams) -> _Sizes:
    """Array sizes of the design (ValueError for lags that are not whole ticks)."""
    dt = ctx.dt
    lag_ticks = [_ticks("regressor_lags", v, dt) for v in prm.regressor_lags]
    with_lag = bool(lag_ticks)
    if not with_lag:
        lag_ticks = [0]
    lag_L = _ticks("neighbour_lag", prm.neighbour_lag, dt)
    if lag_L < 1:
        raise ValueError("AtcbaicParams.neighbour_lag: must be >= one period")
    return _Sizes(
        n_pad=ctx.max_order,
        M=prm.rbf_nodes,
        lag_ticks=tuple(lag_ticks),
        with_lag=with_lag,
        lag_L=lag_L,
        deg=ctx.layout.max_in_degree,
        g_y=len(prm.grid_y),
        g_v=len(prm.grid_v),
        lh=max(lag_ticks) + 1,
        lhl=lag_L + 1 if prm.neighbour == "nn" else 1,
    )


def _state_layout(z: _Sizes) -> BlockLayout:
    """Blocks of one agent's packed state (order of :class:`StateBlocks`)."""
    n_pad, nb_nodes, deg = z.n_pad, z.nb_nodes, z.deg
    return BlockLayout(
        STATE_BLOCKS,
        (
            n_pad,  # x_hat
            n_pad,  # varsigma
            n_pad,  # q
            1,  # q_hat
            n_pad * nb_nodes,  # theta_hat
            deg * z.n_grid,  # theta_L
            n_pad * nb_nodes,  # psi
            (1 + z.n_banks) * n_pad,  # z: current row, one lagged row per bank
            n_pad * z.lh,  # hist
            deg * z.lhl,  # hist_L
            n_pad,  # nu
            n_pad,  # eta
            n_pad,  # alpha
            n_pad,  # nn
            len(SIGNALS),  # signals
            INV_STATE_SIZE,  # inverse
            deg * (z.g_v + z.g_y),  # grid_factors
        ),
    )


def _param_layout(z: _Sizes) -> BlockLayout:
    """Blocks of one agent's packed parameter row (order of :class:`ParamBlocks`)."""
    n_pad = z.n_pad
    return BlockLayout(
        PARAM_BLOCKS,
        (
            len(GENERAL),
            n_pad,  # c
            n_pad,  # k
            n_pad,  # iota
            n_pad,  # lr
            n_pad,  # sigma
            n_pad,  # decay
            z.g_y,
            z.g_v,
            INV_PARAM_SIZE,
        ),
    )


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
        self._check_design()
        z = _sizes(ctx, self.params)
        self.state_layout = _state_layout(z)
        self.param_layout = _param_layout(z)
        self.q0 = np.array([1.0 / nom.gain for nom in ctx.nominal])
        cfg = self._config(z)
        par = self._parameters(z)
        sl, pl = self.state_layout, self.param_layout
        initial = np.zeros((ctx.num_agents, sl.size))
        for j in range(ctx.num_agents):
            initial[j, sl.slice("q_hat")] = self.q0[j]  # q_hat(0) = q0 (3.4)
            inverse_reset(initial[j, sl.slice("inverse")], par[j, pl.slice("inverse")])
        super().__init__(ctx, name, atcbaic_step, sl, initial, par, cfg)

    def _check_design(self) -> None:
        """Raise ValueError if the period or the message channel does not fit."""
        prm, ctx = self.params, self.ctx
        dt = ctx.dt
        if dt > prm.iota / self.DT_IOTA_RATIO * (1 + LAG_TOL):
            raise ValueError(
                f"ATCBAIC: controller period ctx.dt = {dt} s > iota/5 = "
                f"{prm.iota / self.DT_IOTA_RATIO} s (docs/model.md §8.12); run it at "
                "its design rate, e.g. a scenario with sim.substeps = 1"
            )
        if dt * prm.observer_bandwidth > self.DT_OBSERVER_MAX * (1 + LAG_TOL):
            raise ValueError(
                f"ATCBAIC: ctx.dt * observer_bandwidth = {dt * prm.observer_bandwidth}"
                f" > {self.DT_OBSERVER_MAX} (docs/model.md §8.12)"
            )
        if prm.consensus_signal == "estimate" and ctx.message_dim < 1:
            raise ValueError(
                "AtcbaicParams.consensus_signal: 'estimate' needs ctx.message_dim >= 1"
            )
        if prm.inverse_slope and len(prm.inverse_slope) != ctx.num_agents:
            raise ValueError(
                f"AtcbaicParams.inverse_slope: one entry per agent "
                f"({ctx.num_agents}), got {len(prm.inverse_slope)}"
            )
        if prm.neighbour == "broadcast" and ctx.message_dim < 2:
            raise ValueError(
                "AtcbaicParams.neighbour: 'broadcast' needs ctx.message_dim >= 2 "
                f"(y_hat and its rate), got {ctx.message_dim}"
            )

    def _config(self, z: _Sizes) -> IntArray:
        """Integer configuration: header, block starts and the lag list."""
        prm, lay = self.params, self.ctx.layout
        starts_s = self.state_layout.table()[:, 0]
        starts_p = self.param_layout.table()[:, 0]
        n_banks = z.n_banks
        cfg = np.zeros(C_HEADER + starts_s.size + starts_p.size + n_banks, np.int64)
        cfg[C_NMAX] = z.n_pad
        cfg[C_M] = z.M
        cfg[C_NBANKS] = n_banks
        cfg[C_WITHLAG] = int(z.with_lag)
        cfg[C_LH] = z.lh
        cfg[C_LHL] = z.lhl
        cfg[C_LAGL] = z.lag_L
        cfg[C_DEG] = z.deg
        cfg[C_GY], cfg[C_GV] = z.g_y, z.g_v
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
        cfg[cfg[C_LAGS] : cfg[C_LAGS] + n_banks] = z.lag_ticks
        return cfg

    def _parameters(self, z: _Sizes) -> FloatArray:
        """Packed parameter rows (N, P), one per agent."""
        prm, ctx = self.params, self.ctx
        dt, n_pad = ctx.dt, z.n_pad
        par = np.zeros((ctx.num_agents, self.param_layout.size))
        pl = self.param_layout
        kappa_coef = prm.lk_rho_bar**2 / (2.0 * prm.lk_eps * (1.0 - prm.lk_tau_dot_max))
        centres = diagonal_centres(z.M, prm.rbf_span)
        c_step = spacing(centres)
        inv_w2 = 1.0 / prm.rbf_width**2
        inputs_per_state = 2 if z.with_lag else 1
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
            g[G_TAUL] = z.lag_L * dt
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
                prm.inverse_actuator(j, nom.actuator),
                enabled=prm.backlash_compensation,
                eps_inv=prm.eps_inv,
                eps_p_factor=prm.pi_eps_factor,
                adaptive=adaptive,
            )
        return par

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
        return self.view("signals")[:, :, SIGNALS.index(name)]

    SIGNALS: ClassVar[tuple[str, ...]] = SIGNALS


def _ticks(field: str, seconds: float, dt: float) -> int:
    """Whole number of controller periods in ``seconds`` (ValueError otherwise)."""
    steps = seconds / dt
    n = round(steps)
    if abs(steps - n) > LAG_TOL * max(1.0, steps):
        raise ValueError(
            f"AtcbaicParams.{field}: {seconds} s is not a whole number of controller "
            f"periods ({dt} s)"
        )
    return n
