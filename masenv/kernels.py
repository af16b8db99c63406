r"""Compiled simulation kernels: RK4 plant steps, delays, actuators, packets.

One call of :func:`core_step` advances every environment of a batch by one
environment step (``substeps`` plant steps): all loops live inside numba, the
Python layer only moves arrays. The plant of follower j is eq. (1) of [1]_:

.. math::

    \dot x_{j,i} &= x_{j,i+1} + f_{j,i}(\bar x_{j,i}, \bar x_{j,i\tau}) + d_{j,i}(t),
    \quad i < n_j \\
    \dot x_{j,n} &= b_{j,0}\, w(u_j) + f_{j,n}(\bar x_{j,n}, \bar x_{j,n\tau})
                    + d_{j,n}(t)

Numerics (method-spec 6): fixed-step RK4 at ``dt``; delayed arguments
:math:`x_{j,i}(t-\tau_{j,i})` read from a ring buffer by linear interpolation at the
start of the step and frozen over it; the actuator output w updated once per plant
step from the held command (zero-order hold).

Array layout (``B`` envs, ``N`` agents, ``n`` = max order, agent axis after batch):

================  ===========================  ========================================
name              shape                        content
================  ===========================  ========================================
``x``             (B, N, n)                    true plant state x_{j,i}
``hist``          (B, H, N, n)                 state history ring, slot = tick % H
``ag``            (B, N, AG)                   per-agent signals, columns ``AG_*``
``dly``           (B, N, n)                    state delays tau_{j,i} / dt (plant steps)
``piz``           (B, N, M)                    Prandtl-Ishlinskii play states
``msg``           (B, N, m)                    message each agent broadcasts
``ev``            (B, EV)                      per-env integers, columns ``EV_*``
``key``           (B,)                         per-env random key (uint64)
``dist``          (B, C, 3)                    disturbances (amp, omega, phase)
``send``          (B, Hc, N, 1 + m)            broadcast ring (y_meas, message)
``edge``          (B, E, ED)                   per-link delivery state, columns ``ED_*``
``arrive``        (B, E, Hc)                   arrival tick of each buffered packet
``recv``          (B, E, 1 + m)                packet currently held by the receiver
================  ===========================  ========================================

Static parameters (from :func:`masenv.compile.compile_scenario`): ``sp`` float and
``si`` int scalars (``SP_*``/``SI_*``), ``ap`` (N, AP) / ``ai`` (N, AI) per-agent
floats / ints, ``api`` (N, M, 2) PI weights and thresholds, terms ``tf`` (T,) and
``ti`` (T, TI) with each agent's frozen terms (constant or delayed factors only)
before its live ones, ``ptr`` (3, N + 1): term, disturbance and first-live-term
offsets per agent, ``dist_idx``
(C, 2), neighbour slots ``nb_i``/``nb_w`` (N, D), links ``edge_i`` (E, 2), leader
components ``lc`` (L, 3), Markov table ``mk`` (K, K + 1).

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable

import numpy as np
from numba import njit, prange

from masenv.actuators import backlash_step, hysteresis_step, pi_step
from masenv.leader import leader_eval

# ----------------------------------------------------------------- column indices
# sp: float scalars
SP_DT = 0
SP_UMAX = 1
SP_BOUND = 2
SP_NOISE = 3
SP_HORIZON = 4
SP_OBSCLIP = 5
SP_LC = 6
SP_LU = 7
SP_LDU = 8
SP_RCLIP = 9
SP_CDMIN = 10
SP_CDMAX = 11
SP_CJIT = 12
SP_CDROP = 13
SP_L_OFFSET = 14
SP_L_T0 = 15
SP_L_RISE = 16
SP_L_SLOPE = 17
SP_SIZE = 18
# si: int scalars
SI_N = 0
SI_NMAX = 1
SI_LEADER = 2
SI_COMM = 3
SI_MD = 4
SI_HOLD = 5
SI_NKINDS = 6
SI_H = 7
SI_HC = 8
SI_SUB = 9  # plant steps per env step
SI_SIZE = 10
# ap: per-agent floats
AP_GAIN = 0
AP_M = 1
AP_BR = 2
AP_BL = 3
AP_W0 = 4
AP_DRIFT = 5
AP_DRIFT_FREQ = 6
AP_PI_P0 = 7
AP_PI_C = 8
AP_H_ALPHA = 9
AP_H_C = 10
AP_H_B1 = 11
AP_PIN = 12
AP_SIZE = 13
# ai: per-agent ints
AI_ORDER = 0
AI_ACT = 1
AI_PI_N = 2
AI_KIND = 3
AI_SIZE = 4
# ti: per-term ints (agent, equation, kind1, state1, delayed1, kind2, state2, delayed2)
TI_AGENT = 0
TI_EQ = 1
TI_K1 = 2
TI_S1 = 3
TI_D1 = 4
TI_K2 = 5
TI_S2 = 6
TI_D2 = 7
TI_LIVE = 8  # bit 0: factor 1 reads the current state, bit 1: factor 2 does
TI_SIZE = 9
# ag: per-env per-agent signals
AG_W = 0  # actuator output w(u)
AG_U = 1  # command held over the current env step
AG_ULAST = 2  # command of the previous env step
AG_YMEAS = 3  # measured output
AG_UACT = 4  # actuator's previous input (hysteresis)
AG_SIZE = 5
# ev: per-env ints
EV_STEP = 0  # plant steps since reset
EV_DIVERGED = 1
EV_CTR = 2  # random counter
EV_SIZE = 3
# edge: per-link delivery state
ED_DELAY = 0  # current link delay (s)
ED_NEXT = 1  # tick of the next delay resample (uniform model)
ED_STATE = 2  # Markov state index
ED_RECV_TICK = 3  # send tick of the packet held (jitter model)
ED_AGE = 4  # age of the delivered information (s)
ED_SIZE = 5

# actuator kinds (index into config.ACTUATOR_KINDS)
ACT_NONE = 0
ACT_BACKLASH = 1
ACT_PI = 2
ACT_HYST = 3
# comm models (index into config.COMM_MODELS)
COMM_NONE = 0
COMM_UNIFORM = 1
COMM_JITTER = 2
COMM_MARKOV = 3

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_M53 = 1.0 / 9007199254740992.0


# ------------------------------------------------------------------- random numbers
@njit(cache=True, inline="always")
def uniform01(key: np.uint64, ctr: int) -> float:
    """Counter-based uniform draw in [0, 1) (splitmix64 of key + ctr * golden)."""
    z = key + np.uint64(ctr) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * _TWO_M53


@njit(cache=True, inline="always")
def _draw(key: np.ndarray, ev: np.ndarray, b: int) -> float:
    c = ev[b, EV_CTR]
    ev[b, EV_CTR] = c + 1
    return uniform01(key[b], c)


@njit(cache=True, inline="always")
def _normal(key: np.ndarray, ev: np.ndarray, b: int) -> float:
    u1 = 1.0 - _draw(key, ev, b)
    u2 = _draw(key, ev, b)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


# ------------------------------------------------------------------ elementary terms
@njit(cache=True, inline="always")
def term_fn(kind: int, v: float) -> float:
    """Elementary function g of :data:`masenv.config.TERM_KINDS` (by index)."""
    if kind == 1:
        return v
    if kind == 2:
        return math.sin(v)
    if kind == 3:
        return math.cos(v)
    if kind == 4:
        return math.tanh(v)
    if kind == 5:
        return v * abs(v)
    if kind == 6:
        return v * v
    return 1.0


@njit(cache=True, inline="always")
def ring_read(ring: np.ndarray, b: int, tick: int, lag: float, j: int, i: int) -> float:
    r"""Linear interpolation of a ring buffer ``lag`` ticks before ``tick``.

    .. math:: x(t_k - \ell\,dt) \approx (1-\phi)\,x_{k-\lfloor\ell\rfloor}
              + \phi\,x_{k-\lfloor\ell\rfloor-1}, \quad \phi = \ell - \lfloor\ell\rfloor

    ``lag`` must lie in ``[0, size - 2]``.
    """
    size = ring.shape[1]
    whole = int(lag)
    frac = lag - whole
    s0 = tick % size - whole
    if s0 < 0:
        s0 += size
    v0 = ring[b, s0, j, i]
    if frac == 0.0:
        return v0
    s1 = s0 - 1 if s0 > 0 else size - 1
    return (1.0 - frac) * v0 + frac * ring[b, s1, j, i]


@njit(cache=True)
def _actuator(
    ap: np.ndarray,
    ai: np.ndarray,
    api: np.ndarray,
    ag: np.ndarray,
    piz: np.ndarray,
    b: int,
    j: int,
    u: float,
    t: float,
) -> float:
    kind = ai[j, AI_ACT]
    w = ag[b, j, AG_W]
    if kind == ACT_BACKLASH:
        scale = 1.0 + ap[j, AP_DRIFT] * math.sin(ap[j, AP_DRIFT_FREQ] * t)
        w = backlash_step(w, u, ap[j, AP_M], ap[j, AP_BR] * scale, ap[j, AP_BL] * scale)
    elif kind == ACT_PI:
        w = pi_step(
            piz[b, j],
            u,
            ap[j, AP_PI_P0],
            api[j, :, 0],
            api[j, :, 1],
            ap[j, AP_PI_C],
            ai[j, AI_PI_N],
        )
    elif kind == ACT_HYST:
        w = hysteresis_step(
            w, ag[b, j, AG_UACT], u, ap[j, AP_H_ALPHA], ap[j, AP_H_C], ap[j, AP_H_B1]
        )
        ag[b, j, AG_UACT] = u
    else:
        w = u
    ag[b, j, AG_W] = w
    return w


# --------------------------------------------------------------------- right-hand side
@njit(cache=True, inline="always")
def _rhs(
    n: int,
    xs: np.ndarray,
    w: float,
    gain: float,
    base: np.ndarray,
    dsum: np.ndarray,
    tf_pre: np.ndarray,
    ti: np.ndarray,
    live_lo: int,
    live_hi: int,
    out: np.ndarray,
) -> None:
    """Evaluate eq. (1) for one agent at stage state ``xs`` (frozen parts: ``base``)."""
    for i in range(n):
        out[i] = base[i] + dsum[i]
    for i in range(n - 1):
        out[i] += xs[i + 1]
    out[n - 1] += gain * w
    for q in range(live_lo, live_hi):
        v = tf_pre[q]
        live = ti[q, TI_LIVE]
        if live & 1:
            v *= term_fn(ti[q, TI_K1], xs[ti[q, TI_S1]])
        if live & 2:
            v *= term_fn(ti[q, TI_K2], xs[ti[q, TI_S2]])
        out[ti[q, TI_EQ]] += v


@njit(cache=True, inline="always")
def _prepare_terms(
    n: int,
    xd: np.ndarray,
    tf: np.ndarray,
    ti: np.ndarray,
    t_lo: int,
    live_lo: int,
    t_hi: int,
    tf_pre: np.ndarray,
    base: np.ndarray,
) -> None:
    """Sum the frozen terms into ``base``; fold frozen factors of live terms."""
    for i in range(n):
        base[i] = 0.0
    for q in range(t_lo, t_hi):
        v = tf[q]
        if ti[q, TI_D1] == 1:
            v *= term_fn(ti[q, TI_K1], xd[ti[q, TI_S1]])
        if ti[q, TI_K2] > 0 and ti[q, TI_D2] == 1:
            v *= term_fn(ti[q, TI_K2], xd[ti[q, TI_S2]])
        if q < live_lo:
            base[ti[q, TI_EQ]] += v
        else:
            tf_pre[q] = v


@njit(cache=True, inline="always")
def _disturbance(
    dist: np.ndarray,
    dist_idx: np.ndarray,
    b: int,
    d_lo: int,
    d_hi: int,
    t: float,
    n: int,
    out: np.ndarray,
) -> None:
    for i in range(n):
        out[i] = 0.0
    for c in range(d_lo, d_hi):
        out[dist_idx[c, 1]] += dist[b, c, 0] * math.sin(
            dist[b, c, 1] * t + dist[b, c, 2]
        )


# ------------------------------------------------------------------------- substep
@njit(cache=True, inline="always")
def plant_substep(
    b: int,
    tick: int,
    sp: np.ndarray,
    si: np.ndarray,
    ap: np.ndarray,
    ai: np.ndarray,
    api: np.ndarray,
    tf: np.ndarray,
    ti: np.ndarray,
    ptr: np.ndarray,
    dist_idx: np.ndarray,
    x: np.ndarray,
    hist: np.ndarray,
    ag: np.ndarray,
    dly: np.ndarray,
    piz: np.ndarray,
    ev: np.ndarray,
    dist: np.ndarray,
    scratch: np.ndarray,
    tf_pre: np.ndarray,
    xnew: np.ndarray,
) -> bool:
    """Advance env ``b`` by one plant step from ``tick``; False if it diverged.

    ``scratch`` (10, n), ``tf_pre`` (T,) and ``xnew`` (N, n) are work arrays. The new
    state is committed only if every agent stays finite and inside the bound.
    """
    dt = sp[SP_DT]
    umax = sp[SP_UMAX]
    bound = sp[SP_BOUND]
    n_agents = si[SI_N]
    t = ev[b, EV_STEP] * dt
    half = 0.5 * dt
    xd = scratch[0]
    base = scratch[1]
    d0 = scratch[2]
    dh = scratch[3]
    d1 = scratch[4]
    k1 = scratch[5]
    k2 = scratch[6]
    k3 = scratch[7]
    k4 = scratch[8]
    xs = scratch[9]
    for j in range(n_agents):  # actuators first: they hold w over the plant step
        u = min(max(ag[b, j, AG_U], -umax), umax)
        kind = ai[j, AI_ACT]
        if kind == ACT_NONE:
            ag[b, j, AG_W] = u
        elif kind == ACT_BACKLASH and ap[j, AP_DRIFT] == 0.0:  # hot path, no call
            ag[b, j, AG_W] = backlash_step(
                ag[b, j, AG_W], u, ap[j, AP_M], ap[j, AP_BR], ap[j, AP_BL]
            )
        else:
            _actuator(ap, ai, api, ag, piz, b, j, u, t)
    ok = True
    for j in range(n_agents):
        n = ai[j, AI_ORDER]
        w = ag[b, j, AG_W]
        for i in range(n):
            xd[i] = ring_read(hist, b, tick, dly[b, j, i], j, i)
        t_lo, t_hi, live_lo = ptr[0, j], ptr[0, j + 1], ptr[2, j]
        d_lo, d_hi = ptr[1, j], ptr[1, j + 1]
        _prepare_terms(n, xd, tf, ti, t_lo, live_lo, t_hi, tf_pre, base)
        _disturbance(dist, dist_idx, b, d_lo, d_hi, t, n, d0)
        _disturbance(dist, dist_idx, b, d_lo, d_hi, t + half, n, dh)
        _disturbance(dist, dist_idx, b, d_lo, d_hi, t + dt, n, d1)
        gain = ap[j, AP_GAIN]
        xj = x[b, j]
        _rhs(n, xj, w, gain, base, d0, tf_pre, ti, live_lo, t_hi, k1)
        for i in range(n):
            xs[i] = xj[i] + half * k1[i]
        _rhs(n, xs, w, gain, base, dh, tf_pre, ti, live_lo, t_hi, k2)
        for i in range(n):
            xs[i] = xj[i] + half * k2[i]
        _rhs(n, xs, w, gain, base, dh, tf_pre, ti, live_lo, t_hi, k3)
        for i in range(n):
            xs[i] = xj[i] + dt * k3[i]
        _rhs(n, xs, w, gain, base, d1, tf_pre, ti, live_lo, t_hi, k4)
        for i in range(n):
            v = xj[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            if not (abs(v) <= bound):  # also catches NaN
                ok = False
            xnew[j, i] = v
        if not ok:
            return False  # nothing committed: the env stays at time t, all finite
    nxt = (tick + 1) % hist.shape[1]
    for j in range(n_agents):
        for i in range(ai[j, AI_ORDER]):
            x[b, j, i] = xnew[j, i]
            hist[b, nxt, j, i] = xnew[j, i]
    ev[b, EV_STEP] += 1
    return True


@njit(cache=True, inline="always")
def measure(
    b: int,
    sp: np.ndarray,
    si: np.ndarray,
    x: np.ndarray,
    ag: np.ndarray,
    ev: np.ndarray,
    key: np.ndarray,
) -> None:
    """Measured outputs y_j + sigma * N(0, 1) (counter-based stream of env b)."""
    sigma = sp[SP_NOISE]
    for j in range(si[SI_N]):
        y = x[b, j, 0]
        if sigma > 0.0:
            y += sigma * _normal(key, ev, b)
        ag[b, j, AG_YMEAS] = y


# -------------------------------------------------------------------- communication
@njit(cache=True, inline="always")
def communicate(
    b: int,
    tick: int,
    sp: np.ndarray,
    si: np.ndarray,
    edge_i: np.ndarray,
    mk: np.ndarray,
    ag: np.ndarray,
    msg: np.ndarray,
    ev: np.ndarray,
    key: np.ndarray,
    send: np.ndarray,
    edge: np.ndarray,
    arrive: np.ndarray,
    recv: np.ndarray,
) -> None:
    """Broadcast (y_meas, msg) at ``tick`` and deliver packets over every link."""
    dt = sp[SP_DT]
    hc = send.shape[1]
    slot = tick % hc
    md = si[SI_MD]
    for k in range(si[SI_N]):
        send[b, slot, k, 0] = ag[b, k, AG_YMEAS]
        for m in range(md):
            send[b, slot, k, 1 + m] = msg[b, k, m]
    model = si[SI_COMM]
    for e in range(edge_i.shape[0]):
        k = edge_i[e, 1]
        if model == COMM_NONE:
            for m in range(md + 1):
                recv[b, e, m] = send[b, slot, k, m]
            edge[b, e, ED_AGE] = 0.0
            continue
        if model == COMM_JITTER:
            _deliver_jitter(b, e, k, tick, sp, ev, key, send, edge, arrive, recv, md)
            continue
        if model == COMM_UNIFORM:
            if tick >= edge[b, e, ED_NEXT]:
                lo, hi = sp[SP_CDMIN], sp[SP_CDMAX]
                edge[b, e, ED_DELAY] = lo + (hi - lo) * _draw(key, ev, b)
                edge[b, e, ED_NEXT] = tick + si[SI_HOLD]
        else:  # Markov chain over delay levels, one transition per tick
            s = int(edge[b, e, ED_STATE])
            r = _draw(key, ev, b)
            ns = mk.shape[0] - 1
            for c in range(mk.shape[0]):
                if r < mk[s, 1 + c]:
                    ns = c
                    break
            edge[b, e, ED_STATE] = ns
            edge[b, e, ED_DELAY] = mk[ns, 0]
        lag = min(edge[b, e, ED_DELAY] / dt, hc - 2.0)
        for m in range(md + 1):
            recv[b, e, m] = ring_read(send, b, tick, lag, k, m)
        edge[b, e, ED_AGE] = edge[b, e, ED_DELAY]


@njit(cache=True, inline="always")
def _deliver_jitter(
    b: int,
    e: int,
    k: int,
    tick: int,
    sp: np.ndarray,
    ev: np.ndarray,
    key: np.ndarray,
    send: np.ndarray,
    edge: np.ndarray,
    arrive: np.ndarray,
    recv: np.ndarray,
    md: int,
) -> None:
    """Jitter-plus-loss: newest-by-send-time arrived packet, zero-order hold."""
    dt = sp[SP_DT]
    hc = send.shape[1]
    span = sp[SP_CDMAX] - sp[SP_CDMIN]
    lat = sp[SP_CDMIN] + min(-sp[SP_CJIT] * math.log(1.0 - _draw(key, ev, b)), span)
    dropped = _draw(key, ev, b) < sp[SP_CDROP]
    arrive[b, e, tick % hc] = np.inf if dropped else tick + lat / dt
    held = edge[b, e, ED_RECV_TICK]
    for back in range(hc - 1):
        st = tick - back
        if st <= held:
            break
        if arrive[b, e, st % hc] <= tick:
            for m in range(md + 1):
                recv[b, e, m] = send[b, st % hc, k, m]
            edge[b, e, ED_RECV_TICK] = st
            break
    edge[b, e, ED_AGE] = (tick - edge[b, e, ED_RECV_TICK]) * dt


# ------------------------------------------------------------------- observation
@njit(cache=True)
def observe(
    b: int,
    sp: np.ndarray,
    si: np.ndarray,
    ap: np.ndarray,
    ai: np.ndarray,
    lc: np.ndarray,
    nb_i: np.ndarray,
    nb_w: np.ndarray,
    ag: np.ndarray,
    ev: np.ndarray,
    recv: np.ndarray,
    out: np.ndarray,
) -> None:
    """Write the observation of every agent of env ``b`` (layout: masenv.obs)."""
    t = ev[b, EV_STEP] * sp[SP_DT]
    clip = sp[SP_OBSCLIP]
    umax = sp[SP_UMAX]
    md = si[SI_MD]
    y_r, yd_r, _ = leader_eval(
        si[SI_LEADER],
        lc[:, 0],
        lc[:, 1],
        lc[:, 2],
        sp[SP_L_OFFSET],
        sp[SP_L_T0],
        sp[SP_L_RISE],
        sp[SP_L_SLOPE],
        t,
    )
    y_r = min(max(y_r, -clip), clip)
    yd_r = min(max(yd_r, -clip), clip)
    n_slots = nb_i.shape[1]
    stride = 2 + md
    kind0 = 5 + n_slots * stride
    nk = si[SI_NKINDS]
    tfeat = min(t / sp[SP_HORIZON], 1.0)
    for j in range(si[SI_N]):
        o = out[b, j]
        o[0] = min(max(ag[b, j, AG_YMEAS], -clip), clip)
        o[1] = min(max(ag[b, j, AG_U] / umax, -1.0), 1.0)
        pin = ap[j, AP_PIN]
        o[2] = pin
        o[3] = y_r if pin > 0.0 else 0.0
        o[4] = yd_r if pin > 0.0 else 0.0
        for s in range(n_slots):
            base = 5 + s * stride
            e = nb_i[j, s]
            if e < 0:
                for m in range(stride):
                    o[base + m] = 0.0
                continue
            o[base] = nb_w[j, s]
            o[base + 1] = min(max(recv[b, e, 0], -clip), clip)
            for m in range(md):
                o[base + 2 + m] = min(max(recv[b, e, 1 + m], -1.0), 1.0)
        for c in range(nk):
            o[kind0 + c] = 1.0 if ai[j, AI_KIND] == c else 0.0
        o[kind0 + nk] = tfeat


@njit(cache=True)
def reward(
    b: int,
    sp: np.ndarray,
    si: np.ndarray,
    lc: np.ndarray,
    nb_i: np.ndarray,
    nb_w: np.ndarray,
    edge_i: np.ndarray,
    x: np.ndarray,
    ag: np.ndarray,
    ev: np.ndarray,
    out: np.ndarray,
) -> None:
    r"""Per-agent reward of env ``b`` (see :class:`masenv.config.RewardConfig`)."""
    t = ev[b, EV_STEP] * sp[SP_DT]
    y_r, _, _ = leader_eval(
        si[SI_LEADER],
        lc[:, 0],
        lc[:, 1],
        lc[:, 2],
        sp[SP_L_OFFSET],
        sp[SP_L_T0],
        sp[SP_L_RISE],
        sp[SP_L_SLOPE],
        t,
    )
    clip = sp[SP_RCLIP]
    for j in range(si[SI_N]):
        yj = x[b, j, 0]
        eps = yj - y_r
        dis = 0.0
        for s in range(nb_i.shape[1]):
            e = nb_i[j, s]
            if e >= 0:
                dy = yj - x[b, edge_i[e, 1], 0]
                dis += nb_w[j, s] * dy * dy
        u = ag[b, j, AG_U]
        du = u - ag[b, j, AG_ULAST]
        cost = eps * eps + sp[SP_LC] * dis + sp[SP_LU] * u * u + sp[SP_LDU] * du * du
        out[b, j] = -min(cost, clip)


# ---------------------------------------------------------------------- env step
def _core_step(
    tick: int,
    n_sub: int,
    sp: np.ndarray,
    si: np.ndarray,
    ap: np.ndarray,
    ai: np.ndarray,
    api: np.ndarray,
    tf: np.ndarray,
    ti: np.ndarray,
    ptr: np.ndarray,
    dist_idx: np.ndarray,
    nb_i: np.ndarray,
    nb_w: np.ndarray,
    edge_i: np.ndarray,
    lc: np.ndarray,
    mk: np.ndarray,
    x: np.ndarray,
    hist: np.ndarray,
    ag: np.ndarray,
    dly: np.ndarray,
    piz: np.ndarray,
    msg: np.ndarray,
    ev: np.ndarray,
    key: np.ndarray,
    dist: np.ndarray,
    send: np.ndarray,
    edge: np.ndarray,
    arrive: np.ndarray,
    recv: np.ndarray,
    actions: np.ndarray,
    obs_out: np.ndarray,
    rew_out: np.ndarray,
) -> int:
    """One environment step (``n_sub`` plant steps) for every env; returns new tick.

    ``actions`` (B, N, 1 + m) in [-1, 1]: command fraction of u_max, then message.
    Diverged envs are frozen (their state stays at the last finite values). Envs
    are independent (own state, own random stream), so :func:`core_step` and
    :func:`core_step_parallel` give bit-identical results.
    """
    n_agents = si[SI_N]
    md = si[SI_MD]
    umax = sp[SP_UMAX]
    n_state = max(si[SI_NMAX], 1)
    for b in prange(x.shape[0]):
        if ev[b, EV_DIVERGED] != 0:
            continue
        scratch = np.zeros((10, n_state))  # per env: private to its thread
        tf_pre = np.zeros(max(tf.shape[0], 1))
        xnew = np.zeros((n_agents, n_state))
        for j in range(n_agents):
            ag[b, j, AG_ULAST] = ag[b, j, AG_U]
            ag[b, j, AG_U] = actions[b, j, 0] * umax
            for m in range(md):
                msg[b, j, m] = actions[b, j, 1 + m]
        for s in range(n_sub):
            tk = tick + s
            ok = plant_substep(
                b,
                tk,
                sp,
                si,
                ap,
                ai,
                api,
                tf,
                ti,
                ptr,
                dist_idx,
                x,
                hist,
                ag,
                dly,
                piz,
                ev,
                dist,
                scratch,
                tf_pre,
                xnew,
            )
            if not ok:
                ev[b, EV_DIVERGED] = 1
                break
            measure(b, sp, si, x, ag, ev, key)
            if si[SI_COMM] == COMM_NONE and s < n_sub - 1:
                continue  # instantaneous links: only the last delivery is observed
            communicate(
                b,
                tk + 1,
                sp,
                si,
                edge_i,
                mk,
                ag,
                msg,
                ev,
                key,
                send,
                edge,
                arrive,
                recv,
            )
        observe(b, sp, si, ap, ai, lc, nb_i, nb_w, ag, ev, recv, obs_out)
        reward(b, sp, si, lc, nb_i, nb_w, edge_i, x, ag, ev, rew_out)
    return tick + n_sub


#: Serial env step (``prange`` runs as ``range`` without ``parallel=True``).
core_step = njit(cache=True)(_core_step)
#: The same with the envs spread over numba's threads. A renamed copy of the Python
#: function, so that its numba cache entries do not collide with the serial ones.
_core_step_parallel = types.FunctionType(
    _core_step.__code__.replace(co_name="_core_step_parallel"), globals()
)
_core_step_parallel.__qualname__ = "_core_step_parallel"
core_step_parallel = njit(cache=True, parallel=True)(_core_step_parallel)


# not cached: numba's cache index cannot pickle the types of dispatcher arguments
# once the dispatcher of an earlier process is gone ("underlying object has
# vanished"); compiling this small loop costs ~1 s per process and controller.
@njit(cache=False)
def closed_loop(
    kernel: Callable[..., None],  # dispatcher: kernel(obs, out, state, ticks, par, cfg)
    n_steps: int,
    tick: int,
    sp: np.ndarray,
    si: np.ndarray,
    ap: np.ndarray,
    ai: np.ndarray,
    api: np.ndarray,
    tf: np.ndarray,
    ti: np.ndarray,
    ptr: np.ndarray,
    dist_idx: np.ndarray,
    nb_i: np.ndarray,
    nb_w: np.ndarray,
    edge_i: np.ndarray,
    lc: np.ndarray,
    mk: np.ndarray,
    x: np.ndarray,
    hist: np.ndarray,
    ag: np.ndarray,
    dly: np.ndarray,
    piz: np.ndarray,
    msg: np.ndarray,
    ev: np.ndarray,
    key: np.ndarray,
    dist: np.ndarray,
    send: np.ndarray,
    edge: np.ndarray,
    arrive: np.ndarray,
    recv: np.ndarray,
    obs: np.ndarray,
    rew: np.ndarray,
    c_state: np.ndarray,
    c_ticks: np.ndarray,
    c_par: np.ndarray,
    c_cfg: np.ndarray,
    actions: np.ndarray,
    residual: np.ndarray,
    rew_sum: np.ndarray,
    rec_y: np.ndarray,
    rec_u: np.ndarray,
    rec_w: np.ndarray,
) -> int:
    """``n_steps`` env steps with a compiled controller in the loop; returns tick.

    Each step: ``kernel`` maps the current observations ``obs`` (float32, exactly
    what an agent observes) to ``actions``; ``residual`` (B, N) is added to the
    command entry and clipped to [-1, 1] (all zeros: the controller alone, exactly);
    then one :func:`core_step`. Rewards are summed into ``rew_sum``; if ``rec_y`` has
    ``n_steps`` rows, true outputs, commands and actuator outputs are recorded.
    Equivalent, bit for bit, to calling the controller and :func:`core_step` from
    Python in turn, without the per-step dispatch cost.
    """
    record = rec_y.shape[0] >= n_steps
    n_agents = si[SI_N]
    for k in range(n_steps):
        kernel(obs, actions, c_state, c_ticks, c_par, c_cfg)
        for b in range(actions.shape[0]):
            for j in range(n_agents):
                a = actions[b, j, 0] + residual[b, j]
                actions[b, j, 0] = min(max(a, -1.0), 1.0)
        tick = core_step(
            tick,
            si[SI_SUB],
            sp,
            si,
            ap,
            ai,
            api,
            tf,
            ti,
            ptr,
            dist_idx,
            nb_i,
            nb_w,
            edge_i,
            lc,
            mk,
            x,
            hist,
            ag,
            dly,
            piz,
            msg,
            ev,
            key,
            dist,
            send,
            edge,
            arrive,
            recv,
            actions,
            obs,
            rew,
        )
        for b in range(rew.shape[0]):
            for j in range(n_agents):
                rew_sum[b, j] += rew[b, j]
                if record:
                    rec_y[k, b, j] = x[b, j, 0]
                    rec_u[k, b, j] = ag[b, j, AG_U]
                    rec_w[k, b, j] = ag[b, j, AG_W]
    return tick


@njit(cache=True)
def scan_actions(actions: np.ndarray, clipped: np.ndarray) -> int:
    """Clip ``actions`` (N, A) to [-1, 1] in place, flag clipped rows.

    Returns the index of the first row holding NaN/inf (and changes nothing in that
    case), or -1 when every entry is finite.
    """
    n, a = actions.shape
    for j in range(n):
        for m in range(a):
            if not math.isfinite(actions[j, m]):
                return j
    for j in range(n):
        c = False
        for m in range(a):
            v = actions[j, m]
            if v > 1.0:
                actions[j, m] = 1.0
                c = True
            elif v < -1.0:
                actions[j, m] = -1.0
                c = True
        clipped[j] = c
    return -1
