r"""RK4 plant step of a chunk of envs: actuators, delayed arguments, eq. (1).

The plant of follower j is eq. (1) of [1]_:

.. math::

    \dot x_{j,i} &= x_{j,i+1} + f_{j,i}(\bar x_{j,i}, \bar x_{j,i\tau}) + d_{j,i}(t),
    \quad i < n_j \\
    \dot x_{j,n} &= b_{j,0}\, w_j + f_{j,n}(\bar x_{j,n}, \bar x_{j,n\tau})
                    + d_{j,n}(t)

with :math:`f_{j,i} = \sum_q c_q\, g_{q,1}(\cdot)\, g_{q,2}(\cdot)` (terms of
:class:`masenv.simulator.config.Term`) and :math:`d_{j,i}` a sum of sinusoids. Numerics:
classic RK4 at ``dt`` (stage times :math:`t_k + c h`, :math:`c = 0, 1/2, 1/2, 1`);
every delayed argument is evaluated at its own stage time from the cubic Hermite
history of :mod:`masenv.simulator.history`; the actuator output w is updated once per
plant
step from the held command (zero-order hold) and held over the four stages.

The per-term helpers (:func:`_acc_g` and friends) are compiled once and called,
not inlined: one copy of each vectorised loop keeps the step's code small enough
for the instruction cache (and the compile time short); a call costs a few ns
against a pass over 64 envs.

Layout and loops (the reason for this module's shape): the state is
struct-of-arrays with the env axis last, and a step processes one chunk of envs at
a time. Loops over agents, stages and terms are outside; the innermost loop runs
over the envs of the chunk, with no per-env branching (divergence is a mask, not an
early return), so it compiles to SIMD code. Transcendentals come from
:mod:`masenv.simulator.vecmath` for the same reason. Per-env time differs only after
partial
resets: fixed disturbance sinusoids are evaluated once per chunk when every env of
the chunk shares its time.

Symbol table (one agent j, chunk work rows ``W[row, b]``):

============  =====================  =============  ==============================
code          symbol                 rows           meaning
============  =====================  =============  ==============================
``R_XS``      :math:`X_s`            n              stage state
``R_ACC``     :math:`k_1 + 2k_2 + 2k_3` n           RK4 weighted sum so far
``R_RHS``     :math:`k_s`            n              stage derivative f(t_s, X_s)
``R_BASE``    --                     n              frozen terms + d(t_s)
``R_XD``      :math:`x(t_s - \tau)`  D_j            delayed arguments at stage s
``R_TMP``     --                     1              one term's value
``R_GV``      --                     1              g(v) of one factor
``R_TIME``    :math:`t`              1              per-env time
``R_OK``      --                     1              1.0 if the env is not diverged
``R_XN``      :math:`x_{k+1}`        N * 4          new states (committed if finite)
``R_PRE``     --                     live terms     delayed-factor products
============  =====================  =============  ==============================

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import math
import types
from typing import Any

import numpy as np
from numba import njit

from masenv.simulator.actuators import hysteresis_step
from masenv.simulator.arrays import Params, State
from masenv.simulator.compile import (
    R_ACC,
    R_BASE,
    R_GV,
    R_OK,
    R_RHS,
    R_TIME,
    R_TMP,
    R_XD,
    R_XN,
    R_XS,
)
from masenv.simulator.config import MAX_ORDER
from masenv.simulator.vecmath import TRIG_LIMIT, cos_v, sin_v, tanh_v

__all__ = ["plant_step", "plant_step_single"]

# rows of State.ag: per-agent signals
AG_W = 0  # actuator output w(u)
AG_U = 1  # command held over the current env step
AG_ULAST = 2  # command of the previous env step
AG_YMEAS = 3  # measured output
AG_UACT = 4  # actuator's previous input (hysteresis)
AG_SIZE = 5
# rows of State.ev: per-env integers
EV_STEP = 0  # plant steps since reset
EV_DIVERGED = 1
EV_CTR = 2  # random counter
EV_KEY = 3  # random key (uint64 bits)
EV_SIZE = 4
# actuator kinds (index into config.ACTUATOR_KINDS)
ACT_NONE = 0
ACT_BACKLASH = 1
ACT_PI = 2
ACT_HYST = 3
# term kinds (index into config.TERM_KINDS)
G_CONST = 0
G_LINEAR = 1
G_SIN = 2
G_COS = 3
G_TANH = 4
G_XABSX = 5
G_SQUARE = 6
#: Stage-time index (into history.STAGE_C) of each RK4 stage.
_STAGE_TIME = (0, 1, 1, 2)
#: Signatures of the row helpers, given up front: their call sites pass constant
#: rows and kinds, and without a signature numba compiles one specialisation per
#: combination of literal arguments (five of ``_acc_g``, each as costly as the
#: generic one). ``W`` is a chunk's scratch block (C-contiguous rows).
_ROW_OP = "void(int64, float64[:, ::1], int64, int64, int64)"
_ROW_ACC = "void(int64, float64[:, ::1], int64, int64, float64, int64, int64)"


@njit(cache=True, inline="always", error_model="numpy")
def sin_scalar(v: float) -> float:
    """The per-lane result of ``vecmath.sin_row`` for one value."""
    return sin_v(v) if abs(v) <= TRIG_LIMIT else math.sin(v)


@njit(_ROW_OP, cache=True, error_model="numpy")
def _g_into(kind: int, W: np.ndarray, src: int, dst: int, nc: int) -> None:
    """``W[dst] = g(W[src])`` for the elementary function ``kind``."""
    if kind == G_LINEAR:
        for b in range(nc):
            W[dst, b] = W[src, b]
    elif kind in (G_SIN, G_COS):
        shift = 0 if kind == G_SIN else 1
        bad = 0
        for b in range(nc):
            v = W[src, b]
            W[dst, b] = sin_v(v) if shift == 0 else cos_v(v)
            bad += 0 if abs(v) <= TRIG_LIMIT else 1
        if bad:  # libm for arguments past the exact reduction
            for b in range(nc):
                v = W[src, b]
                if not abs(v) <= TRIG_LIMIT:
                    W[dst, b] = math.sin(v) if shift == 0 else math.cos(v)
    elif kind == G_TANH:
        for b in range(nc):
            W[dst, b] = tanh_v(W[src, b])
    elif kind == G_XABSX:
        for b in range(nc):
            v = W[src, b]
            W[dst, b] = v * abs(v)
    elif kind == G_SQUARE:
        for b in range(nc):
            v = W[src, b]
            W[dst, b] = v * v
    else:
        for b in range(nc):
            W[dst, b] = 1.0


@njit(_ROW_OP, cache=True, error_model="numpy")
def _mul_g(kind: int, W: np.ndarray, src: int, dst: int, nc: int) -> None:
    """``W[dst] *= g(W[src])`` (linear, x|x| and x^2 in one pass)."""
    if kind == G_LINEAR:
        for b in range(nc):
            W[dst, b] *= W[src, b]
    elif kind == G_XABSX:
        for b in range(nc):
            v = W[src, b]
            W[dst, b] *= v * abs(v)
    elif kind == G_SQUARE:
        for b in range(nc):
            v = W[src, b]
            W[dst, b] *= v * v
    elif kind != G_CONST:
        _g_into(kind, W, src, R_GV, nc)
        for b in range(nc):
            W[dst, b] *= W[R_GV, b]


@njit(cache=True, inline="always", error_model="numpy")
def _trig_lane(v: float, shift: int) -> float:
    """sin (shift 0) or cos (shift 1) of v; 0 past TRIG_LIMIT (fixed up by libm)."""
    g = sin_v(v) if shift == 0 else cos_v(v)
    return g if abs(v) <= TRIG_LIMIT else 0.0


@njit(_ROW_ACC, cache=True, error_model="numpy")
def _acc_g(
    kind: int, W: np.ndarray, src: int, dst: int, coef: float, pre: int, nc: int
) -> None:
    """``W[dst] += m g(W[src])`` in one pass, m = ``coef`` or row ``pre`` (>= 0).

    sin/cos lanes past :data:`TRIG_LIMIT` contribute 0 in the vector pass and get
    ``m libm(v)`` added afterwards: the same sum, the same bits.
    """
    if kind == G_LINEAR:
        if pre < 0:
            for b in range(nc):
                W[dst, b] += coef * W[src, b]
        else:
            for b in range(nc):
                W[dst, b] += W[pre, b] * W[src, b]
    elif kind in (G_SIN, G_COS):
        shift = 0 if kind == G_SIN else 1
        bad = 0
        if pre < 0:
            for b in range(nc):
                v = W[src, b]
                W[dst, b] += coef * _trig_lane(v, shift)
                bad += 0 if abs(v) <= TRIG_LIMIT else 1
        else:
            for b in range(nc):
                v = W[src, b]
                W[dst, b] += W[pre, b] * _trig_lane(v, shift)
                bad += 0 if abs(v) <= TRIG_LIMIT else 1
        if bad:
            for b in range(nc):
                v = W[src, b]
                if not abs(v) <= TRIG_LIMIT:
                    m = coef if pre < 0 else W[pre, b]
                    W[dst, b] += m * (math.sin(v) if shift == 0 else math.cos(v))
    elif kind == G_TANH:
        for b in range(nc):
            m = coef if pre < 0 else W[pre, b]
            W[dst, b] += m * tanh_v(W[src, b])
    elif kind == G_XABSX:
        for b in range(nc):
            m = coef if pre < 0 else W[pre, b]
            v = W[src, b]
            W[dst, b] += m * (v * abs(v))
    elif kind == G_SQUARE:
        for b in range(nc):
            m = coef if pre < 0 else W[pre, b]
            v = W[src, b]
            W[dst, b] += m * (v * v)
    else:  # constant factor
        for b in range(nc):
            W[dst, b] += coef if pre < 0 else W[pre, b]


@njit(cache=True, inline="always", error_model="numpy")
def _acc_g_lane(
    kind: int, W: np.ndarray, src: int, dst: int, coef: float, pre: int
) -> None:
    """:func:`_acc_g` on a chunk of one env: the same operations on lane 0, without
    the loop machinery and the call (inlined into :data:`plant_step_single`)."""
    m = coef if pre < 0 else W[pre, 0]
    if kind == G_LINEAR:
        W[dst, 0] += m * W[src, 0]
    elif kind in (G_SIN, G_COS):
        shift = 0 if kind == G_SIN else 1
        v = W[src, 0]
        W[dst, 0] += m * _trig_lane(v, shift)
        v = W[src, 0]
        if not abs(v) <= TRIG_LIMIT:  # libm past the exact reduction, as _acc_g
            m = coef if pre < 0 else W[pre, 0]
            W[dst, 0] += m * (math.sin(v) if shift == 0 else math.cos(v))
    elif kind == G_TANH:
        W[dst, 0] += m * tanh_v(W[src, 0])
    elif kind == G_XABSX:
        v = W[src, 0]
        W[dst, 0] += m * (v * abs(v))
    elif kind == G_SQUARE:
        v = W[src, 0]
        W[dst, 0] += m * (v * v)
    else:  # constant factor
        W[dst, 0] += m


@njit(cache=True, inline="always", error_model="numpy")
def _acc_g_one(
    kind: int, W: np.ndarray, src: int, dst: int, coef: float, pre: int, nc: int
) -> None:
    """:func:`_acc_g`'s stand-in in :data:`plant_step_single` (``nc`` is 1)."""
    _acc_g_lane(kind, W, src, dst, coef, pre)


@njit(cache=True, inline="always", error_model="numpy")
def _add_term(
    W: np.ndarray,
    coef: float,
    pre: int,
    k1: int,
    src1: int,
    k2: int,
    src2: int,
    dst: int,
    nc: int,
) -> None:
    """``W[dst] += coef g1(W[src1]) g2(W[src2])``; ``pre >= 0``: coef is row ``pre``.

    A factor with ``src < 0`` is skipped (it is folded into ``pre``). One pass for a
    single factor; a product of two read factors goes through ``R_TMP``.
    """
    f1 = src1 >= 0 and k1 != G_CONST
    f2 = src2 >= 0 and k2 > 0
    kind, src, c, p = G_CONST, 0, coef, pre  # no read factor: the coefficient
    if f1 and f2:
        if pre >= 0:
            for b in range(nc):
                W[R_TMP, b] = W[pre, b]
        else:
            for b in range(nc):
                W[R_TMP, b] = coef
        _mul_g(k1, W, src1, R_TMP, nc)
        kind, src, c, p = k2, src2, 0.0, R_TMP
    elif f1:
        kind, src = k1, src1
    elif f2:
        kind, src = k2, src2
    # one call site: the single-env step inlines the helper here
    _acc_g(kind, W, src, dst, c, p, nc)


@njit(cache=True, inline="always", error_model="numpy")
def _delayed_args(
    P: Params, S: State, W: np.ndarray, j: int, c: int, tick: int, b0: int, nc: int
) -> None:
    """Rows ``R_XD + q``: the delayed states of agent j at stage time index c."""
    ch = b0 // W.shape[1]  # the chunk's own history block (contiguous)
    hx, hd0, hd1 = S.hx[ch], S.hd0[ch], S.hd1[ch]
    size = hx.shape[0]
    d_lo = P.d_lo[j]
    for d in range(d_lo, P.d_lo[j + 1]):
        row = R_XD + d - d_lo
        if P.lags_per_env == 0:
            s0 = (tick + P.u_tap_o[d, c]) % size
            s1 = s0 + 1 if s0 + 1 < size else 0
            w0 = P.u_tap_w[d, c, 0]
            w1 = P.u_tap_w[d, c, 1]
            w2 = P.u_tap_w[d, c, 2]
            w3 = P.u_tap_w[d, c, 3]
            if w1 == 0.0 and w2 == 0.0 and w3 == 0.0:  # on the grid: a shift
                for b in range(nc):
                    W[row, b] = hx[s0, d, b]
            else:
                for b in range(nc):
                    W[row, b] = (
                        w0 * hx[s0, d, b]
                        + w1 * hd0[s0, d, b]
                        + w2 * hx[s1, d, b]
                        + w3 * hd1[s0, d, b]
                    )
        else:
            slot = tick % size
            tw = S.tap_w
            for b in range(nc):
                e = b0 + b
                s0 = slot + S.tap_o[d, c, e]
                s0 = s0 + size if s0 < 0 else s0
                s1 = s0 + 1
                s1 = 0 if s1 >= size else s1
                W[row, b] = (
                    tw[d, c, 0, e] * hx[s0, d, b]
                    + tw[d, c, 1, e] * hd0[s0, d, b]
                    + tw[d, c, 2, e] * hx[s1, d, b]
                    + tw[d, c, 3, e] * hd1[s0, d, b]
                )


@njit(cache=True, inline="always", error_model="numpy")
def _src_row(d: int, d_lo: int, s: int) -> int:
    """Work row of a factor: delayed (history slot d >= 0) or the stage state."""
    return R_XD + d - d_lo if d >= 0 else R_XS + s


@njit(cache=True, inline="always", error_model="numpy")
def _frozen_part(
    P: Params,
    S: State,
    W: np.ndarray,
    j: int,
    c_t: float,
    uniform: bool,
    b0: int,
    nc: int,
) -> None:
    """``R_BASE``: frozen terms and d(t + c_t); ``R_PRE``: delayed factors of live
    terms (everything that is fixed over the stages sharing one stage time)."""
    n = P.order[j]
    c_lo, c_hi = P.c_lo[j], P.c_lo[j + 1]
    for i in range(n):  # start each row at the sum of its env-independent parts
        v = 0.0
        if uniform:
            for comp in range(c_lo, c_hi):
                if P.c_state[comp] == i and P.c_fixed[comp] != 0:
                    amp, om = S.d_amp[comp, b0], S.d_om[comp, b0]
                    v += amp * sin_scalar(om * (W[R_TIME, 0] + c_t) + S.d_ph[comp, b0])
        for b in range(nc):
            W[R_BASE + i, b] = v
    for comp in range(c_lo, c_hi):
        i = P.c_state[comp]
        if uniform and P.c_fixed[comp] != 0:
            continue  # already in the row
        else:
            for b in range(nc):
                e = b0 + b
                W[R_TMP, b] = S.d_om[comp, e] * (W[R_TIME, b] + c_t) + S.d_ph[comp, e]
            _g_into(G_SIN, W, R_TMP, R_GV, nc)
            for b in range(nc):
                W[R_BASE + i, b] += S.d_amp[comp, b0 + b] * W[R_GV, b]
    d_lo = P.d_lo[j]
    t_live = P.t_live[j]
    for q in range(P.t_lo[j], t_live):  # frozen: every factor delayed or constant
        _add_term(
            W,
            P.t_coef[q],
            -1,
            P.t_k1[q],
            _src_row(P.t_d1[q], d_lo, P.t_s1[q]),
            P.t_k2[q],
            _src_row(P.t_d2[q], d_lo, P.t_s2[q]),
            R_BASE + P.t_eq[q],
            nc,
        )
    r_pre = R_XN + P.n_agents * MAX_ORDER
    for q in range(t_live, P.t_lo[j + 1]):  # live terms with one delayed factor
        d1, d2 = P.t_d1[q], P.t_d2[q]
        if d1 < 0 and d2 < 0:
            continue
        row = r_pre + q - t_live
        for b in range(nc):
            W[row, b] = 0.0
        if d1 >= 0:
            kind, d = P.t_k1[q], d1
        else:
            kind, d = P.t_k2[q], d2
        _acc_g(kind, W, R_XD + d - d_lo, row, P.t_coef[q], -1, nc)


@njit(cache=True, inline="always", error_model="numpy")
def _stage_rhs(P: Params, S: State, W: np.ndarray, j: int, b0: int, nc: int) -> None:
    """``R_RHS = f(t_s, X_s)``: chain, input, frozen part, live terms."""
    n = P.order[j]
    for i in range(n - 1):
        for b in range(nc):
            W[R_RHS + i, b] = W[R_BASE + i, b] + W[R_XS + i + 1, b]
    gain = P.gain[j]
    w_row = S.ag[AG_W, j]
    for b in range(nc):
        W[R_RHS + n - 1, b] = W[R_BASE + n - 1, b] + gain * w_row[b0 + b]
    t_live = P.t_live[j]
    r_pre = R_XN + P.n_agents * MAX_ORDER
    for q in range(t_live, P.t_lo[j + 1]):
        d1, d2 = P.t_d1[q], P.t_d2[q]
        pre = r_pre + q - t_live if (d1 >= 0 or d2 >= 0) else -1
        _add_term(
            W,
            P.t_coef[q],
            pre,
            P.t_k1[q],
            R_XS + P.t_s1[q] if d1 < 0 else -1,
            P.t_k2[q],
            R_XS + P.t_s2[q] if d2 < 0 else -1,
            R_RHS + P.t_eq[q],
            nc,
        )


@njit(cache=True, inline="always", error_model="numpy")
def _actuators(P: Params, S: State, W: np.ndarray, b0: int, nc: int) -> None:
    """w_j = B_j(u_j) once per plant step (frozen for diverged envs)."""
    umax = P.u_max
    ag = S.ag
    for j in range(P.n_agents):
        kind = P.act[j]
        if kind == ACT_NONE:
            for b in range(nc):
                e = b0 + b
                u = min(max(ag[AG_U, j, e], -umax), umax)
                ag[AG_W, j, e] = u if W[R_OK, b] != 0.0 else ag[AG_W, j, e]
        elif kind == ACT_BACKLASH:
            m, br, bl = P.bl_m[j], P.bl_br[j], P.bl_bl[j]
            drift = P.gap_drift[j]
            if drift != 0.0:  # breathing gaps: scale = 1 + drift sin(freq t)
                freq = P.gap_freq[j]
                for b in range(nc):
                    W[R_TMP, b] = freq * W[R_TIME, b]
                _g_into(G_SIN, W, R_TMP, R_GV, nc)
                for b in range(nc):
                    W[R_GV, b] = 1.0 + drift * W[R_GV, b]
            else:
                for b in range(nc):
                    W[R_GV, b] = 1.0
            for b in range(nc):
                e = b0 + b
                u = min(max(ag[AG_U, j, e], -umax), umax)
                w = ag[AG_W, j, e]
                scale = W[R_GV, b]
                w_up = m * (u - br * scale)  # right line, reached driving up
                w_lo = m * (u - bl * scale)  # left line, reached driving down
                wn = w_up if w < w_up else (w_lo if w > w_lo else w)
                ag[AG_W, j, e] = wn if W[R_OK, b] != 0.0 else w
        elif kind == ACT_PI:
            p0, cen = P.pi_p0[j], P.pi_c[j]
            for b in range(nc):
                e = b0 + b
                v = min(max(ag[AG_U, j, e], -umax), umax) - cen
                W[R_TMP, b] = v
                W[R_GV, b] = p0 * v
            for op in range(P.pi_n[j]):
                r, p = P.pi_r[j, op], P.pi_w[j, op]
                for b in range(nc):
                    e = b0 + b
                    v = W[R_TMP, b]
                    z = min(max(v - r, S.piz[j, op, e]), v + r)
                    z = z if W[R_OK, b] != 0.0 else S.piz[j, op, e]
                    S.piz[j, op, e] = z
                    W[R_GV, b] += p * z
            for b in range(nc):
                e = b0 + b
                ag[AG_W, j, e] = W[R_GV, b] if W[R_OK, b] != 0.0 else ag[AG_W, j, e]
        else:  # hysteresis: exp per element (libm), once per plant step
            alpha, hc, b1 = P.h_alpha[j], P.h_c[j], P.h_b1[j]
            for b in range(nc):
                e = b0 + b
                if W[R_OK, b] == 0.0:
                    continue
                u = min(max(ag[AG_U, j, e], -umax), umax)
                ag[AG_W, j, e] = hysteresis_step(
                    ag[AG_W, j, e], ag[AG_UACT, j, e], u, alpha, hc, b1
                )
                ag[AG_UACT, j, e] = u


@njit(cache=True, inline="always", error_model="numpy")
def plant_step(P: Params, S: State, W: np.ndarray, tick: int, b0: int, nc: int) -> None:
    """Advance envs ``b0 .. b0 + nc`` by one plant step from global ``tick``.

    ``W`` is the chunk's scratch block. Envs already diverged are left unchanged;
    an env whose new state leaves ``state_bound`` or is not finite is flagged
    diverged and keeps its last state (nothing of this step is committed except
    the actuator output).
    """
    dt = P.dt
    half = 0.5 * dt
    ch = b0 // W.shape[1]
    size = S.hx.shape[1]
    slot = tick % size
    nxt = slot + 1 if slot + 1 < size else 0
    step = S.ev[EV_STEP]
    div = S.ev[EV_DIVERGED]
    same = 0
    for b in range(nc):
        e = b0 + b
        W[R_TIME, b] = step[e] * dt
        W[R_OK, b] = 1.0 if div[e] == 0 else 0.0
        same += 1 if step[e] == step[b0] else 0
    uniform = same == nc
    _actuators(P, S, W, b0, nc)
    n_agents = P.n_agents
    for j in range(n_agents):
        n = P.order[j]
        d_lo, d_hi = P.d_lo[j], P.d_lo[j + 1]
        xn = R_XN + j * MAX_ORDER
        for i in range(n):
            for b in range(nc):
                W[R_XS + i, b] = S.x[j, i, b0 + b]
        for st in range(4):
            if st != 2:  # stages 2 and 3 share the time t + h/2
                c = _STAGE_TIME[st]
                _delayed_args(P, S, W, j, c, tick, b0, nc)
                c_t = 0.0 if c == 0 else (half if c == 1 else dt)
                _frozen_part(P, S, W, j, c_t, uniform, b0, nc)
            _stage_rhs(P, S, W, j, b0, nc)
            if st == 0 or st == 3:  # right / left derivative for the history
                hd = S.hd0 if st == 0 else S.hd1
                for d in range(d_lo, d_hi):
                    i = P.d_state[d]
                    for b in range(nc):
                        hd[ch, slot, d, b] = W[R_RHS + i, b]
            for i in range(n):
                if st == 0:
                    for b in range(nc):
                        k = W[R_RHS + i, b]
                        W[R_ACC + i, b] = k
                        W[R_XS + i, b] = S.x[j, i, b0 + b] + half * k
                elif st < 3:
                    h_s = half if st == 1 else dt
                    for b in range(nc):
                        k = W[R_RHS + i, b]
                        W[R_ACC + i, b] += 2.0 * k
                        W[R_XS + i, b] = S.x[j, i, b0 + b] + h_s * k
                else:
                    for b in range(nc):
                        W[xn + i, b] = S.x[j, i, b0 + b] + (dt / 6.0) * (
                            W[R_ACC + i, b] + W[R_RHS + i, b]
                        )
    # commit envs whose new state is finite and inside the bound
    bound = P.state_bound
    for b in range(nc):
        W[R_TMP, b] = W[R_OK, b]
    for j in range(n_agents):
        xn = R_XN + j * MAX_ORDER
        for i in range(P.order[j]):
            for b in range(nc):
                good = abs(W[xn + i, b]) <= bound  # False for NaN
                W[R_TMP, b] = W[R_TMP, b] if good else 0.0
    for j in range(n_agents):
        xn = R_XN + j * MAX_ORDER
        for i in range(P.order[j]):
            for b in range(nc):
                e = b0 + b
                S.x[j, i, e] = W[xn + i, b] if W[R_TMP, b] != 0.0 else S.x[j, i, e]
    for d in range(S.hx.shape[2]):
        j, i = 0, P.d_state[d]
        while P.d_lo[j + 1] <= d:
            j += 1
        for b in range(nc):
            e = b0 + b
            S.hx[ch, nxt, d, b] = S.x[j, i, e]
    for b in range(nc):
        e = b0 + b
        if W[R_TMP, b] != 0.0:
            step[e] += 1
        elif W[R_OK, b] != 0.0:
            div[e] = 1


def _single_env_variant() -> Any:
    """:func:`plant_step` for a chunk of one env, with the term helper inlined.

    The inlined functions on the path from :func:`plant_step` to :func:`_acc_g`
    are copied into one scope where ``_acc_g`` is :func:`_acc_g_one`, so the
    single-env step adds each term in place (no call, no loop) while the batched
    step keeps one compiled copy of the vectorised helper. The arithmetic is the
    same, operation for operation.
    """
    scope = dict(globals())
    scope["_acc_g"] = _acc_g_one
    for name in ("_add_term", "_frozen_part", "_stage_rhs", "plant_step"):
        py_func = globals()[name].py_func
        copy = types.FunctionType(py_func.__code__, scope, name)
        copy.__qualname__ = f"{name}__single"
        copy.__doc__ = py_func.__doc__
        scope[name] = njit(inline="always", error_model="numpy")(copy)
    return scope["plant_step"]


#: :func:`plant_step` of the single-env kernels (``kernels.core_step_single``).
plant_step_single = _single_env_variant()
