r"""Consensus PID with feed-forward of the received consensus velocity (``pid-ff``).

The consensus PID of :mod:`controllers.pid` plus a feed-forward of what the agent
can measure about where its neighbours and the leader are heading:

.. math::

    u_{j,d} = K_p e_j + K_i \int e_j\,dt + K_d \dot e_j^{f}
        + \frac{1}{\hat b_j}\bigl(K_v\,v^*_j + K_a\,a^*_j\bigr),

    v^*_j = \frac{\sum_k a_{jk}\,\dot y^f_k + b_j\,\dot y_r}{\sum_k a_{jk} + b_j},
    \qquad a^*_j = \dot v^{*f}_j,

with :math:`\dot y^f_k` the low-pass-filtered backward difference (time constant
:math:`T_r`) of each received neighbour output, :math:`\dot y_r` the leader
velocity a pinned agent receives, :math:`a^*_j` the same filter applied to
:math:`v^*_j` and :math:`\hat b_j` the identified channel gain. Filter step, for a
signal :math:`s` sampled every :math:`\Delta t`:

.. math::

    \dot s^f \leftarrow \dot s^f + \lambda_r\Bigl(\frac{s_n - s_{n-1}}{\Delta t}
        - \dot s^f\Bigr), \qquad \lambda_r = 1 - e^{-\Delta t / T_r},

started at 0 on the first tick. Then the identified inverse and saturation of
:func:`controllers.compensator.compensate`. No observer, no adaptation: only the
measured output, the received neighbour outputs and the received leader signals.

Symbol table:

=============  ================================  ==========  =======================
code           symbol                            shape       source
=============  ================================  ==========  =======================
``e``          e_j (consensus error)             (B, N)      as :mod:`controllers.pid`
``integral``   \int e_j dt                       (B, N)
``e_f``        derivative filter state           (B, N)      dirty derivative, T_f
``v_star``     v^*_j                             (B, N)      received rates
``a_star``     a^*_j                             (B, N)      filtered rate of v^*
``u_d``        u_{j,d}                           (B, N)      desired actuator output
``u``          u_j = sat(B^-1[u_d])              (B, N)      identified inverse
=============  ================================  ==========  =======================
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
)
from controllers.compensator import (
    INV_PARAM_SIZE,
    INV_STATE_SIZE,
    compensate,
    inverse_params,
    inverse_reset,
)
from controllers.inverse import SHARED_EPS_INV
from controllers.pid import PidParams, consensus_output_error, pid_law
from masenv.simulator.config import MAX_ORDER
from masenv.simulator.consensus import consensus_velocity
from masenv.simulator.types import FloatArray, IntArray

__all__ = ["PidFf", "PidFfParams"]

_PID = PidParams()
#: Default feed-forward gains per order: the plain inverse-gain feed-forward.
_UNIT = (1.0,) * MAX_ORDER


@dataclass(frozen=True, slots=True, kw_only=True)
class PidFfParams:
    """Gains of the consensus PID with feed-forward, per order (index = order - 1).

    Parameters
    ----------
    kp, ki, kd : tuple of float, length 4
        PID gains for orders 1..4 (defaults: those of :class:`PidParams`).
    kv, ka : tuple of float, length 4
        Feed-forward gains of :math:`v^*_j` and :math:`a^*_j` (times
        :math:`1/\\hat b_j`); default 1.
    t_f : float
        Dirty-derivative time constant of the consensus error (s).
    t_rate : float
        Time constant :math:`T_r` of the received-rate filters (s).
    backlash_compensation : bool
        Use the identified inverse.
    eps_inv, pi_eps_factor : float
        Compensator constants (default the band shared by every row that uses the
        identified inverse).
    """

    kp: tuple[float, ...] = _PID.kp
    ki: tuple[float, ...] = _PID.ki
    kd: tuple[float, ...] = _PID.kd
    kv: tuple[float, ...] = _UNIT
    ka: tuple[float, ...] = _UNIT
    t_f: float = _PID.t_f
    t_rate: float = 0.05
    backlash_compensation: bool = True
    eps_inv: float = SHARED_EPS_INV
    pi_eps_factor: float = _PID.pi_eps_factor

    def __post_init__(self) -> None:
        o = "PidFfParams"
        for name in ("kp", "ki", "kd", "kv", "ka"):
            vals = tuple(float(v) for v in getattr(self, name))
            object.__setattr__(self, name, vals)
            if len(vals) != MAX_ORDER:
                raise ValueError(f"{o}.{name}: needs one gain per order 1..{MAX_ORDER}")
            for v in vals:
                check_nonneg(o, name, v)
        for name in ("t_f", "t_rate", "eps_inv", "pi_eps_factor"):
            check_positive(o, name, getattr(self, name))


_STATE_BLOCKS = ("signals", "rates", "inverse")
_SIGNALS = ("e", "integral", "e_f", "v_star", "v_prev", "a_star", "u_d", "u")
S_E, S_INT, S_EF, S_V, S_VP, S_A, S_UD, S_U = range(len(_SIGNALS))
_PARAMS: tuple[str, ...] = ("kp", "ki", "kd", "kv", "ka", "t_f", "filter_gain")
_PARAMS += ("rate_gain", "dt", "u_max", "inv_gain")
P_KP, P_KI, P_KD, P_KV, P_KA, P_TF, P_LAMBDA, P_RATE, P_DT, P_UMAX, P_IG = range(
    len(_PARAMS)
)
P_INV = len(_PARAMS)
#: Entries of the "rates" block per neighbour slot: last received y_k, its rate.
RATE_SLOT = 2
# cfg: obs indices, then the start of each state block
C_OY, C_OLW, C_OYR, C_OYDR, C_ONB, C_OSTRIDE, C_DEG, C_STAB = range(8)


@njit(cache=True, inline="always")
def filtered_rate(rate: float, new: float, old: float, gain: float, dt: float) -> float:
    """One step of the low-pass filter of the backward difference (module doc)."""
    return rate + gain * ((new - old) / dt - rate)


@njit(cache=True)
def pid_ff_step(
    obs: npt.NDArray[np.floating],
    out: FloatArray,
    state: FloatArray,
    ticks: IntArray,
    par: FloatArray,
    cfg: IntArray,
) -> None:
    """One tick of the consensus PID with feed-forward for every agent of every env."""
    sig = cfg[C_STAB]  # start of the "signals" state block
    rts = cfg[C_STAB + 1]  # start of the "rates" state block
    inv = cfg[C_STAB + 2]  # start of the "inverse" state block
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
            num = B_pin * np.float64(o[cfg[C_OYDR]])
            for sl in range(cfg[C_DEG]):
                base = cfg[C_ONB] + sl * cfg[C_OSTRIDE]
                a = np.float64(o[base])
                if a > 0.0:
                    y_k = np.float64(o[base + 1])
                    r = rts + RATE_SLOT * sl
                    if first:
                        s[r + 1] = 0.0
                    else:
                        s[r + 1] = filtered_rate(
                            s[r + 1], y_k, s[r], p[P_RATE], p[P_DT]
                        )
                    s[r] = y_k
                    H += a
                    sum_a_y += a * y_k
                    num += a * s[r + 1]
            v = consensus_velocity(num, H)
            if first:
                s[sig + S_A] = 0.0
            else:
                s[sig + S_A] = filtered_rate(
                    s[sig + S_A], v, s[sig + S_VP], p[P_RATE], p[P_DT]
                )
            s[sig + S_V], s[sig + S_VP] = v, v
            e = consensus_output_error(H, sum_a_y, B_pin, y, np.float64(o[cfg[C_OYR]]))
            if first:
                s[sig + S_EF] = e  # no derivative kick at t = 0
            u_d = pid_law(
                e, s[sig + S_INT], s[sig + S_EF], p[P_KP], p[P_KI], p[P_KD], p[P_TF]
            ) + p[P_IG] * (p[P_KV] * v + p[P_KA] * s[sig + S_A])
            u = compensate(u_d, p[P_UMAX], p, P_INV, s, inv)
            act = out[b, j]
            act[0] = u / p[P_UMAX]
            for m in range(1, act.size):
                act[m] = 0.0
            s[sig + S_E], s[sig + S_UD], s[sig + S_U] = e, u_d, u
            s[sig + S_INT] += p[P_DT] * e
            s[sig + S_EF] += p[P_LAMBDA] * (e - s[sig + S_EF])  # exact ZOH filter step
        ticks[b] += 1


class PidFf(PackedController):
    """Consensus PID with received-rate feed-forward, batched over envs and agents.

    Parameters
    ----------
    ctx : ControlContext
        What the controller may know.
    params : PidFfParams, optional
        Gains (defaults: :class:`PidFfParams`).
    name : str, optional
        Registry name.
    """

    def __init__(
        self,
        ctx: ControlContext,
        params: PidFfParams | None = None,
        name: str = "pid-ff",
    ) -> None:
        self.params = PidFfParams() if params is None else params
        prm = self.params
        lay = ctx.layout
        slots = max(lay.max_in_degree, 1)
        sl = BlockLayout(
            _STATE_BLOCKS, (len(_SIGNALS), RATE_SLOT * slots, INV_STATE_SIZE)
        )
        starts = sl.table()[:, 0]
        cfg = np.zeros(C_STAB + starts.size, dtype=np.int64)
        cfg[C_OY], cfg[C_OLW], cfg[C_OYR] = lay.Y, lay.LEADER_WEIGHT, lay.Y_REF
        cfg[C_OYDR] = lay.YD_REF
        cfg[C_ONB], cfg[C_OSTRIDE] = lay.NEIGHBOURS, lay.neighbour_stride
        cfg[C_DEG] = lay.max_in_degree
        cfg[C_STAB:] = starts  # "signals", "rates", "inverse"
        par = np.zeros((ctx.num_agents, P_INV + INV_PARAM_SIZE))
        for j, nom in enumerate(ctx.nominal):
            i = nom.order - 1
            par[j, P_KP], par[j, P_KI], par[j, P_KD] = prm.kp[i], prm.ki[i], prm.kd[i]
            par[j, P_KV], par[j, P_KA] = prm.kv[i], prm.ka[i]
            par[j, P_TF] = prm.t_f
            par[j, P_LAMBDA] = -math.expm1(-ctx.dt / prm.t_f)  # 1 - exp(-dt / T_f)
            par[j, P_RATE] = -math.expm1(-ctx.dt / prm.t_rate)
            par[j, P_DT], par[j, P_UMAX] = ctx.dt, ctx.u_max
            par[j, P_IG] = 1.0 / nom.gain
            par[j, P_INV:] = inverse_params(
                nom.actuator,
                enabled=prm.backlash_compensation,
                eps_inv=prm.eps_inv,
                eps_p_factor=prm.pi_eps_factor,
            )
        initial = np.zeros((ctx.num_agents, sl.size))
        for j in range(ctx.num_agents):
            inverse_reset(initial[j, sl.slice("inverse")], par[j, P_INV:])
        super().__init__(ctx, name, pid_ff_step, sl, initial, par, cfg)

    def signal(self, name: str) -> FloatArray:
        """Signal (B, N) of the last tick: one of ``e, integral, e_f, v_star,
        v_prev, a_star, u_d, u``."""
        return self.view("signals")[:, :, _SIGNALS.index(name)]
