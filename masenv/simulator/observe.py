r"""Observation and reward of one env (layout: ``ObsLayout``).

Both are computed once per env step, per env (scalar code). They never produce NaN
or inf from a valid configuration: every observed entry is clipped to a finite
bound no larger than the float32 maximum before the float32 cast, and the reward is
evaluated term by term so that a zero weight times an overflowed term contributes
zero (not ``0 * inf = NaN``), then clipped to ``[-reward_clip, 0]``:

.. math::

    r_j = -\min\Bigl(\varepsilon_j^2 + \lambda_c \sum_k a_{jk}(y_j - y_k)^2
           + \lambda_u u_j^2 + \lambda_\Delta (\Delta u_j)^2,\ r_{\max}\Bigr),
    \qquad \varepsilon_j = y_j - y_r.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from masenv.simulator.arrays import Params, State
from masenv.simulator.leader import leader_eval
from masenv.simulator.plant import AG_U, AG_ULAST, AG_YMEAS, EV_STEP

__all__ = ["FLOAT32_MAX", "observe", "reward"]

#: Largest finite float32: observation entries are clipped to it before the cast.
FLOAT32_MAX = float(np.finfo(np.float32).max)


@njit(cache=True, inline="always")
def _clip(v: float, lim: float) -> float:
    return min(max(v, -lim), lim)


@njit(cache=True, inline="always", error_model="numpy")
def observe(P: Params, S: State, b: int, out: np.ndarray) -> None:
    """Write the observation of every agent of env ``b`` into ``out[b]``."""
    t = S.ev[EV_STEP, b] * P.dt
    clip = min(P.obs_clip, FLOAT32_MAX)
    umax = P.u_max
    md = P.message_dim
    y_r, yd_r, _ = leader_eval(
        P.leader,
        P.l_amps,
        P.l_freqs,
        P.l_phases,
        P.l_offset,
        P.l_t0,
        P.l_rise,
        P.l_slope,
        t,
    )
    y_r = _clip(y_r, clip)
    yd_r = _clip(yd_r, clip)
    nb_i, nb_w = P.nb_i, P.nb_w
    n_slots = nb_i.shape[1]
    stride = 2 + md
    kind0 = 5 + n_slots * stride
    tfeat = min(t / P.horizon, 1.0)
    for j in range(P.n_agents):
        o = out[b, j]
        o[0] = _clip(S.ag[AG_YMEAS, j, b], clip)
        o[1] = _clip(S.ag[AG_U, j, b] / umax, 1.0)
        pin = P.pin[j]
        o[2] = min(pin, FLOAT32_MAX)
        o[3] = y_r if pin > 0.0 else 0.0
        o[4] = yd_r if pin > 0.0 else 0.0
        for s in range(n_slots):
            base = 5 + s * stride
            e = nb_i[j, s]
            if e < 0:
                for m in range(stride):
                    o[base + m] = 0.0
                continue
            o[base] = min(nb_w[j, s], FLOAT32_MAX)
            o[base + 1] = _clip(S.recv[b, e, 0], clip)
            for m in range(md):
                o[base + 2 + m] = _clip(S.recv[b, e, 1 + m], 1.0)
        for c in range(P.n_kinds):
            o[kind0 + c] = 1.0 if P.kind[j] == c else 0.0
        o[kind0 + P.n_kinds] = tfeat


@njit(cache=True, inline="always", error_model="numpy")
def _weighted(lam: float, v: float) -> float:
    """lam * v with 0 * inf = 0 (a zero weight switches the term off)."""
    return lam * v if lam != 0.0 else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def reward(P: Params, S: State, b: int, out: np.ndarray) -> None:
    r"""Per-agent reward of env ``b`` (see ``RewardConfig``)."""
    t = S.ev[EV_STEP, b] * P.dt
    y_r, _, _ = leader_eval(
        P.leader,
        P.l_amps,
        P.l_freqs,
        P.l_phases,
        P.l_offset,
        P.l_t0,
        P.l_rise,
        P.l_slope,
        t,
    )
    clip = P.reward_clip
    nb_i, nb_w = P.nb_i, P.nb_w
    for j in range(P.n_agents):
        yj = S.x[j, 0, b]
        eps = yj - y_r
        dis = 0.0
        for s in range(nb_i.shape[1]):
            e = nb_i[j, s]
            if e >= 0:
                dy = yj - S.x[P.edge_i[e, 1], 0, b]
                dis += nb_w[j, s] * (dy * dy)
        u = S.ag[AG_U, j, b]
        du = u - S.ag[AG_ULAST, j, b]
        cost = (
            eps * eps
            + _weighted(P.lambda_c, dis)
            + _weighted(P.lambda_u, u * u)
            + _weighted(P.lambda_du, du * du)
        )
        # every part is >= 0 or +inf, so cost is never NaN; clip it anyway
        out[b, j] = -clip if not cost <= clip else -cost
