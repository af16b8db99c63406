r"""Linear consensus PID on measured outputs, baseline (d) of docs/model.md §9.4.

.. math::

    e_j = -\Bigl[\sum_k a_{jk}(y_j - y_k) + \mathcal{B}_j (y_j - y_r)\Bigr], \qquad
    u_{j,d} = K_p e_j + K_i \int e_j\,dt + K_d \dot e_j^{f},

with the dirty derivative :math:`\dot e^f = (e - e_f)/T_f`,
:math:`T_f \dot e_f = e - e_f`, followed by the same approximate inverse and
saturation as ATCBAIC (:func:`controllers.compensator.compensate`). It uses only
measured outputs: no observer, no adaptation, no leader derivative.

Symbol table:

=============  ================================  ==========  =======================
code           symbol                            shape       source
=============  ================================  ==========  =======================
``e``          e_j (consensus error)             (B, N)      §9.4
``integral``   \int e_j dt                       (B, N)      §9.4
``e_f``        e_f (derivative filter state)     (B, N)      dirty derivative, T_f
``u_d``        u_{j,d}                           (B, N)      desired actuator output
``u``          u_j = sat(B^-1[u_d])              (B, N)      §8.9
=============  ================================  ==========  =======================

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from controllers.base import (
    BlockLayout,
    ControlContext,
    PackedController,
    check_nonneg,
    check_positive,
    float_tuple,
)
from controllers.compensator import (
    INV_PARAM_SIZE,
    INV_STATE_SIZE,
    compensate,
    inverse_params,
    inverse_reset,
)
from masenv.simulator.config import MAX_ORDER
from masenv.simulator.types import FloatArray, IntArray

__all__ = ["Pid", "PidParams"]


@dataclass(frozen=True, slots=True, kw_only=True)
class PidParams:
    """Gains of the consensus PID, per agent order (index = order - 1).

    Parameters
    ----------
    kp, ki, kd : tuple of float, length 4
        Gains for orders 1..4. Orders 2 and 3 are docs/model.md §9.4: (8, 2, 4)
        and (4, 0.5, 3). Orders 1 and 4 are the project's own: (8, 2, 0) (a PI
        loop of the same bandwidth as order 2) and the order-3 gains halved,
        (2, 0.25, 1.5); neither is tuned.
    t_f : float
        Dirty-derivative time constant :math:`T_f` (§9.4: 0.05 s).
    backlash_compensation : bool
        Use the identified inverse (§9.4 "with the same approximate
        inverse"); False is the "PID, no inverse" row of §12.
    eps_inv, pi_eps_factor : float
        Compensator constants, as in :class:`controllers.atcbaic.AtcbaicParams`.
    """

    kp: tuple[float, ...] = (8.0, 8.0, 4.0, 2.0)
    ki: tuple[float, ...] = (2.0, 2.0, 0.5, 0.25)
    kd: tuple[float, ...] = (0.0, 4.0, 3.0, 1.5)
    t_f: float = 0.05
    backlash_compensation: bool = True
    eps_inv: float = 1e-4
    pi_eps_factor: float = 0.05

    def __post_init__(self) -> None:
        o = "PidParams"
        for name in ("kp", "ki", "kd"):
            vals = float_tuple(o, name, getattr(self, name))
            object.__setattr__(self, name, vals)
            if len(vals) != MAX_ORDER:
                raise ValueError(f"{o}.{name}: needs one gain per order 1..{MAX_ORDER}")
            for v in vals:
                check_nonneg(o, name, v)
        check_positive(o, "t_f", self.t_f)
        check_positive(o, "eps_inv", self.eps_inv)
        check_positive(o, "pi_eps_factor", self.pi_eps_factor)


_STATE_BLOCKS = ("signals", "inverse")
S_BLK, INV_BLK = 0, 1
_SIGNALS = ("e", "integral", "e_f", "u_d", "u")
S_E, S_INT, S_EF, S_UD, S_U = range(len(_SIGNALS))
_PARAMS = ("kp", "ki", "kd", "t_f", "filter_gain", "dt", "u_max")
P_KP, P_KI, P_KD, P_TF, P_LAMBDA, P_DT, P_UMAX = range(len(_PARAMS))
P_INV = len(_PARAMS)
# cfg: obs indices, then the start of each state block
C_OY, C_OLW, C_OYR, C_ONB, C_OSTRIDE, C_DEG, C_STAB = range(7)


@njit(cache=True)
def consensus_output_error(
    H: float, sum_a_y: float, B_pin: float, y: float, y_r: float
) -> float:
    r"""Consensus error on measured outputs, docs/model.md §9.4.

    .. math::

        e_j = -\Bigl[\sum_k a_{jk}(y_j - y_k) + \mathcal{B}_j(y_j - y_r)\Bigr]
    """
    return -(H * y - sum_a_y - B_pin * y_r)


@njit(cache=True)
def pid_law(
    e: float, integral: float, e_f: float, kp: float, ki: float, kd: float, t_f: float
) -> float:
    r"""PID with dirty derivative: :math:`K_p e + K_i\int e + K_d (e - e_f)/T_f`."""
    return kp * e + ki * integral + kd * (e - e_f) / t_f


@njit(cache=True)
def pid_step(
    obs: npt.NDArray[np.floating],
    out: FloatArray,
    state: FloatArray,
    ticks: IntArray,
    par: FloatArray,
    cfg: IntArray,
) -> None:
    """One tick of the consensus PID for every agent of every env."""
    sig = cfg[C_STAB]  # start of the "signals" state block
    inv = cfg[C_STAB + 1]  # start of the "inverse" state block
    for b in range(obs.shape[0]):
        first = ticks[b] == 0
        for j in range(obs.shape[1]):
            o = obs[b, j]
            p = par[j]
            s = state[b, j]
            y = np.float64(o[cfg[C_OY]])
            B_pin = np.float64(o[cfg[C_OLW]])
            H = B_pin
            sum_a_y = 0.0
            for sl in range(cfg[C_DEG]):
                base = cfg[C_ONB] + sl * cfg[C_OSTRIDE]
                a = np.float64(o[base])
                if a > 0.0:
                    H += a
                    sum_a_y += a * np.float64(o[base + 1])
            e = consensus_output_error(H, sum_a_y, B_pin, y, np.float64(o[cfg[C_OYR]]))
            if first:
                s[sig + S_EF] = e  # no derivative kick at t = 0
            u_d = pid_law(
                e, s[sig + S_INT], s[sig + S_EF], p[P_KP], p[P_KI], p[P_KD], p[P_TF]
            )
            u = compensate(u_d, p[P_UMAX], p, P_INV, s, inv)
            act = out[b, j]
            act[0] = u / p[P_UMAX]
            for m in range(1, act.size):
                act[m] = 0.0
            s[sig + S_E], s[sig + S_UD], s[sig + S_U] = e, u_d, u
            s[sig + S_INT] += p[P_DT] * e
            s[sig + S_EF] += p[P_LAMBDA] * (e - s[sig + S_EF])  # exact ZOH filter step
        ticks[b] += 1


class Pid(PackedController):
    """Consensus PID baseline (docs/model.md §9.4), batched over envs and agents.

    Parameters
    ----------
    ctx : ControlContext
        What the controller may know.
    params : PidParams, optional
        Gains; defaults of docs/model.md §9.4.
    name : str, optional
        Registry name.
    """

    def __init__(
        self, ctx: ControlContext, params: PidParams | None = None, name: str = "pid"
    ) -> None:
        self.params = PidParams() if params is None else params
        prm = self.params
        lay = ctx.layout
        sl = BlockLayout(_STATE_BLOCKS, (len(_SIGNALS), INV_STATE_SIZE))
        starts = sl.table()[:, 0]
        cfg = np.zeros(C_STAB + starts.size, dtype=np.int64)
        cfg[C_OY], cfg[C_OLW], cfg[C_OYR] = lay.Y, lay.LEADER_WEIGHT, lay.Y_REF
        cfg[C_ONB], cfg[C_OSTRIDE] = lay.NEIGHBOURS, lay.neighbour_stride
        cfg[C_DEG] = lay.max_in_degree
        cfg[C_STAB:] = starts  # "signals", "inverse"
        par = np.zeros((ctx.num_agents, P_INV + INV_PARAM_SIZE))
        for j, nom in enumerate(ctx.nominal):
            i = nom.order - 1
            par[j, P_KP], par[j, P_KI], par[j, P_KD] = prm.kp[i], prm.ki[i], prm.kd[i]
            par[j, P_TF] = prm.t_f
            par[j, P_LAMBDA] = -math.expm1(-ctx.dt / prm.t_f)  # 1 - exp(-dt / T_f)
            par[j, P_DT], par[j, P_UMAX] = ctx.dt, ctx.u_max
            par[j, P_INV:] = inverse_params(
                nom.actuator,
                enabled=prm.backlash_compensation,
                eps_inv=prm.eps_inv,
                eps_p_factor=prm.pi_eps_factor,
            )
        initial = np.zeros((ctx.num_agents, sl.size))
        for j in range(ctx.num_agents):
            inverse_reset(initial[j, sl.slice("inverse")], par[j, P_INV:])
        super().__init__(ctx, name, pid_step, sl, initial, par, cfg)

    def signal(self, name: str) -> FloatArray:
        """Signal (B, N) of the last tick: e, integral, e_f, u_d or u."""
        return self.view("signals")[:, :, _SIGNALS.index(name)]
