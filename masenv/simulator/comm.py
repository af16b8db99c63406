r"""Per-env random numbers, output measurement and packet delivery (docs/model.md §5.2).

Random numbers are counter-based (splitmix64 of the env's key plus a counter times
the golden ratio), so every env has its own reproducible stream whatever the batch.
Every plant step each follower broadcasts :math:`(y_{\text{meas}}, \text{message})`;
a link k -> j delivers it under the scenario's model:

* ``none``: at once (the broadcast ring has one slot);
* ``uniform``: a delay drawn uniformly in [delay_min, delay_max], held ``hold``;
  the delivered send time never moves back (a step up of the delay holds the
  newest sample until the delayed stream catches up);
* ``jitter``: delay_min + exponential jitter (capped), packets dropped with
  ``drop_prob``, the newest arrived packet held;
* ``markov``: the delay follows a Markov chain over ``markov_levels`` (delivered
  send times never move back, as for ``uniform``).

Delayed packets are read from the broadcast ring by linear interpolation between
plant steps. This is per-env scalar code (state arrays with the env axis first):
it runs once per plant step only for the delay models, and once per env step for
``none``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from masenv.simulator.arrays import Params, State
from masenv.simulator.plant import AG_YMEAS, EV_CTR, EV_KEY

__all__ = ["communicate", "measure", "normal", "uniform01"]

# edge: per-link delivery state
ED_DELAY = 0  # current link delay (s)
ED_NEXT = 1  # tick of the next delay resample (uniform model)
ED_STATE = 2  # Markov state index
ED_RECV_TICK = 3  # send tick of the information held (fractional for uniform/markov)
ED_AGE = 4  # age of the delivered information (s)
ED_SIZE = 5
# comm models (index into config.COMM_MODELS)
COMM_NONE = 0
COMM_UNIFORM = 1
COMM_JITTER = 2
COMM_MARKOV = 3

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_M53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def uniform01(key: np.uint64, ctr: int) -> float:
    """Counter-based uniform draw in [0, 1) (splitmix64 of key + ctr * golden)."""
    z = key + np.uint64(ctr) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * _TWO_M53


@njit(cache=True, inline="always")
def draw(S: State, b: int) -> float:
    """Next uniform draw of env ``b`` (advances its counter)."""
    c = S.ev[EV_CTR, b]
    S.ev[EV_CTR, b] = c + 1
    return uniform01(np.uint64(S.ev[EV_KEY, b]), c)


@njit(cache=True, inline="always", error_model="numpy")
def normal(S: State, b: int) -> float:
    """Standard normal draw of env ``b`` (Box-Muller)."""
    u1 = 1.0 - draw(S, b)
    u2 = draw(S, b)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True, inline="always", error_model="numpy")
def measure(P: Params, S: State, b: int) -> None:
    """Measured outputs y_j + sigma N(0, 1) of env ``b``."""
    sigma = P.noise_std
    for j in range(P.n_agents):
        y = S.x[j, 0, b]
        if sigma > 0.0:
            y += sigma * normal(S, b)
        S.ag[AG_YMEAS, j, b] = y


@njit(cache=True, inline="always", error_model="numpy")
def _ring_read(
    ring: np.ndarray, b: int, tick: int, lag: float, k: int, m: int
) -> float:
    r"""Linear interpolation of the broadcast ring ``lag`` ticks before ``tick``.

    .. math:: v(t_k - \ell\,h) \approx (1-\phi)\,v_{k-\lfloor\ell\rfloor}
              + \phi\,v_{k-\lfloor\ell\rfloor-1}, \quad \phi = \ell - \lfloor\ell\rfloor
    """
    size = ring.shape[1]
    whole = int(lag)
    frac = lag - whole
    s0 = tick % size - whole
    if s0 < 0:
        s0 += size
    v0 = ring[b, s0, k, m]
    if frac == 0.0:
        return v0
    s1 = s0 - 1 if s0 > 0 else size - 1
    return (1.0 - frac) * v0 + frac * ring[b, s1, k, m]


@njit(cache=True, inline="always", error_model="numpy")
def communicate(P: Params, S: State, b: int, tick: int) -> None:
    """Broadcast (y_meas, msg) of env ``b`` at ``tick`` and deliver every link."""
    send, edge, recv = S.send, S.edge, S.recv
    hc = send.shape[1]
    slot = tick % hc
    md = P.message_dim
    for k in range(P.n_agents):
        send[b, slot, k, 0] = S.ag[AG_YMEAS, k, b]
        for m in range(md):
            send[b, slot, k, 1 + m] = S.msg[k, m, b]
    model = P.comm
    for e in range(P.edge_i.shape[0]):
        k = P.edge_i[e, 1]
        if model == COMM_NONE:
            for m in range(md + 1):
                recv[b, e, m] = send[b, slot, k, m]
            edge[b, e, ED_AGE] = 0.0
            continue
        if model == COMM_JITTER:
            _deliver_jitter(P, S, b, e, k, tick)
            continue
        if model == COMM_UNIFORM:
            if tick >= edge[b, e, ED_NEXT]:
                lo, hi = P.delay_min, P.delay_max
                edge[b, e, ED_DELAY] = lo + (hi - lo) * draw(S, b)
                edge[b, e, ED_NEXT] = tick + P.hold
        else:  # Markov chain over delay levels, one transition per tick
            mk = P.mk
            s = int(edge[b, e, ED_STATE])
            r = draw(S, b)
            ns = mk.shape[0] - 1
            for c in range(mk.shape[0]):
                if r < mk[s, 1 + c]:
                    ns = c
                    break
            edge[b, e, ED_STATE] = ns
            edge[b, e, ED_DELAY] = mk[ns, 0]
        lag = min(edge[b, e, ED_DELAY] / P.dt, hc - 2.0)
        # A receiver keeps the newest information it has: when the delay steps up,
        # the older samples it would now deliver arrive after newer ones and are
        # discarded, so the delivered send time never moves back (hold instead).
        sent = tick - lag
        if sent < edge[b, e, ED_RECV_TICK]:
            sent = edge[b, e, ED_RECV_TICK]
            lag = tick - sent
        edge[b, e, ED_RECV_TICK] = sent
        for m in range(md + 1):
            recv[b, e, m] = _ring_read(send, b, tick, lag, k, m)
        edge[b, e, ED_AGE] = lag * P.dt


@njit(cache=True, inline="always", error_model="numpy")
def _deliver_jitter(P: Params, S: State, b: int, e: int, k: int, tick: int) -> None:
    """Jitter-plus-loss: newest-by-send-time arrived packet, zero-order hold."""
    send, edge, arrive, recv = S.send, S.edge, S.arrive, S.recv
    hc = send.shape[1]
    span = P.delay_max - P.delay_min
    lat = P.delay_min + min(-P.jitter_mean * math.log(1.0 - draw(S, b)), span)
    dropped = draw(S, b) < P.drop_prob
    arrive[b, e, tick % hc] = np.inf if dropped else tick + lat / P.dt
    held = edge[b, e, ED_RECV_TICK]
    for back in range(hc - 1):
        st = tick - back
        if st <= held:
            break
        if arrive[b, e, st % hc] <= tick:
            for m in range(P.message_dim + 1):
                recv[b, e, m] = send[b, st % hc, k, m]
            edge[b, e, ED_RECV_TICK] = st
            break
    edge[b, e, ED_AGE] = (tick - edge[b, e, ED_RECV_TICK]) * P.dt
