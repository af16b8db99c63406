"""Translate a validated scenario into kernel parameters.

This is the only place that knows both the readable configuration and the arrays of
:class:`masenv.simulator.arrays.Params`; the kernels never see a dataclass. It also
decides
what the state needs: which states keep a history (only those some delayed factor
reads, with a delay > 0), how long the history is (the longest delay the scenario
can realise, not ``state_delay_max``) and how many packets the communication model
buffers (none for ``model="none"``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from masenv.simulator import arrays as A
from masenv.simulator.config import (
    ACTUATOR_KINDS,
    AGENT_KINDS,
    COMM_MODELS,
    LEADER_KINDS,
    MAX_ORDER,
    TERM_KINDS,
    Scenario,
)
from masenv.simulator.graph import neighbour_table
from masenv.simulator.history import ring_size, taps
from masenv.simulator.types import FloatArray, IntArray

__all__ = ["CHUNK", "Compiled", "compile_scenario"]

#: Envs per chunk of the plant step: the chunk's work rows (~40 x CHUNK floats)
#: stay in L1 while the loops over its envs vectorise.
CHUNK = 64
#: Scratch rows of the plant step (per chunk): stage state, RK4 sum, stage
#: derivative, frozen terms + disturbances, delayed values (MAX_ORDER each), then
#: single rows, then the new states (N * MAX_ORDER) and the delayed-factor products
#: of the live terms.
R_XS = 0
R_ACC = R_XS + MAX_ORDER
R_RHS = R_ACC + MAX_ORDER
R_BASE = R_RHS + MAX_ORDER
R_XD = R_BASE + MAX_ORDER
R_TMP = R_XD + MAX_ORDER
R_GV = R_TMP + 1
R_TIME = R_TMP + 2
R_OK = R_TMP + 3
R_XN = R_TMP + 4


class Compiled(NamedTuple):
    """Static parameters of one scenario plus what a reset needs."""

    arrays: dict[str, np.ndarray]  # every parameter field of masenv.simulator.arrays
    n_agents: int
    n_max: int
    ring: int  # history slots H
    ring_comm: int  # broadcast ring slots Hc
    arrive_slots: int  # Ha (jitter model only)
    n_delayed: int  # D
    n_pre_rows: int  # live terms with a delayed factor, max per agent
    d_agent: IntArray  # (D,) agent of each delayed state
    d_state: IntArray  # (D,) state index of each delayed state
    x0: FloatArray  # (N, n)
    delays: FloatArray  # (N, n) nominal delays (s)
    fixed_dist: FloatArray  # (C, 3) amp, omega, phase (zeros for band components)
    band_idx: IntArray  # (C,) NoiseBand number of each component, -1 for fixed ones
    band_std: FloatArray  # (n_bands,)
    band_fmax: FloatArray
    band_k: IntArray
    edge_i: IntArray  # (E, 2): (receiver j, sender k)

    def scratch_rows(self) -> int:
        """Rows of the per-chunk scratch block."""
        return R_XN + self.n_agents * MAX_ORDER + max(self.n_pre_rows, 1)


def _terms(scn: Scenario, d_index: dict[tuple[int, int], int]) -> dict[str, np.ndarray]:
    """Term arrays: per agent its frozen terms first, then its live ones."""
    coef: list[float] = []
    rows: list[list[int]] = []
    t_lo = np.zeros(scn.size + 1, dtype=np.int64)
    t_live = np.zeros(scn.size + 1, dtype=np.int64)
    for j, a in enumerate(scn.agents):
        frozen: list[tuple[float, list[int]]] = []
        live: list[tuple[float, list[int]]] = []
        for i, eq in enumerate(a.drift):
            for term in eq:
                k1 = TERM_KINDS.index(term.kind)
                k2 = -1 if term.kind2 is None else TERM_KINDS.index(term.kind2)
                # a factor on a zero-delay state reads the current state at every
                # RK4 stage (x(t - 0) = x(t)); const (kind 0) reads nothing
                d1 = d_index.get((j, term.state - 1), -1) if term.delayed else -1
                d2 = d_index.get((j, term.state2 - 1), -1) if term.delayed2 else -1
                live1 = k1 != 0 and d1 < 0
                live2 = k2 > 0 and d2 < 0
                row = [i, k1, term.state - 1, d1, k2, term.state2 - 1, d2]
                (live if live1 or live2 else frozen).append((term.coef, row))
        t_live[j] = len(coef) + len(frozen)
        for c, row in frozen + live:
            coef.append(c)
            rows.append(row)
        t_lo[j + 1] = len(coef)
    t_live[scn.size] = len(coef)
    ti = np.asarray(rows, dtype=np.int64).reshape(-1, 7)
    names = ("t_eq", "t_k1", "t_s1", "t_d1", "t_k2", "t_s2", "t_d2")
    out = {name: np.ascontiguousarray(ti[:, c]) for c, name in enumerate(names)}
    out["t_coef"] = np.asarray(coef, dtype=np.float64)
    out["t_lo"] = t_lo
    out["t_live"] = t_live
    return out


def _delayed_states(scn: Scenario) -> list[tuple[int, int]]:
    """(agent, state) pairs that some delayed factor reads, with a delay > 0."""
    out: set[tuple[int, int]] = set()
    for j, a in enumerate(scn.agents):
        for eq in a.drift:
            for term in eq:
                for flag, kind, s in (
                    (term.delayed, term.kind, term.state),
                    (term.delayed2, term.kind2, term.state2),
                ):
                    if flag and kind not in (None, "const") and a.delays[s - 1] > 0:
                        out.add((j, s - 1))
    return sorted(out)


def _float_scalars(scn: Scenario) -> FloatArray:
    """Float scalars of the simulation, reward, communication and leader sections."""
    sim, comm, rew, lead = scn.sim, scn.comm, scn.reward, scn.leader
    fs = np.zeros(A.F_SCALARS)
    fs[A.F_DT] = sim.dt
    fs[A.F_UMAX] = sim.u_max
    fs[A.F_BOUND] = sim.state_bound
    fs[A.F_NOISE] = sim.noise_std
    fs[A.F_HORIZON] = sim.horizon
    fs[A.F_OBSCLIP] = sim.obs_clip
    fs[A.F_LC] = rew.lambda_c
    fs[A.F_LU] = rew.lambda_u
    fs[A.F_LDU] = rew.lambda_du
    fs[A.F_RCLIP] = rew.reward_clip
    fs[A.F_CDMIN] = comm.delay_min
    fs[A.F_CDMAX] = comm.delay_max
    fs[A.F_CJIT] = comm.jitter_mean
    fs[A.F_CDROP] = comm.drop_prob
    fs[A.F_L_OFFSET] = lead.offset
    fs[A.F_L_T0] = lead.t0
    fs[A.F_L_RISE] = lead.rise_time
    fs[A.F_L_SLOPE] = lead.slope
    return fs


class _Delays(NamedTuple):
    """The state-delay section: delayed states, their history and input taps."""

    delayed: list[tuple[int, int]]  # (agent, state) pairs with a history
    d_index: dict[tuple[int, int], int]  # their rows
    d_agent: IntArray
    d_state: IntArray
    d_lo: IntArray  # (N + 1,) first row of each agent
    ring: int  # history slots
    u_tap_o: IntArray
    u_tap_w: FloatArray
    lags_per_env: int  # 1: a reset draws lags per env (delay_spread > 0)


def _delays(scn: Scenario) -> _Delays:
    """Which states keep a history, how long it is and the input-delay taps."""
    sim = scn.sim
    delayed = _delayed_states(scn)
    d_agent = np.array([j for j, _ in delayed], dtype=np.int64)
    nominal_lag = np.array(
        [scn.agents[j].delays[i] / sim.dt for j, i in delayed], dtype=np.float64
    )
    # the longest lag a reset can realise (delay_spread scales, then clips)
    longest = min(max(nominal_lag, default=0.0) * (1.0 + sim.delay_spread), math.inf)
    longest = min(longest, sim.state_delay_max / sim.dt)
    u_tap_o, u_tap_w = taps(nominal_lag, sim.dt)
    return _Delays(
        delayed=delayed,
        d_index={js: q for q, js in enumerate(delayed)},
        d_agent=d_agent,
        d_state=np.array([i for _, i in delayed], dtype=np.int64),
        d_lo=np.searchsorted(d_agent, np.arange(scn.size + 1)).astype(np.int64),
        ring=ring_size(longest) if delayed else 1,
        u_tap_o=u_tap_o,
        u_tap_w=u_tap_w,
        lags_per_env=int(sim.delay_spread > 0.0 and bool(delayed)),
    )


def _comm_rings(scn: Scenario) -> tuple[int, int]:
    """Broadcast ring slots and arrival slots of the communication section."""
    comm = scn.comm
    if comm.model == "none":
        ring_c = 1  # every packet arrives at once: only the current broadcast
    else:
        ring_c = math.ceil(comm.delay_max / scn.sim.dt - 1e-9) + 3
    arrive_slots = ring_c if comm.model == "jitter" else 0
    return ring_c, arrive_slots


def _int_scalars(scn: Scenario, lags_per_env: int, chunk: int) -> IntArray:
    """Integer scalars: sizes, leader and communication kinds, sub-steps, chunk."""
    sim, comm, lead = scn.sim, scn.comm, scn.leader
    is_ = np.zeros(A.I_SCALARS, dtype=np.int64)
    is_[A.I_N] = scn.size
    is_[A.I_NMAX] = max(a.order for a in scn.agents)
    is_[A.I_LEADER] = LEADER_KINDS.index(lead.kind)
    is_[A.I_COMM] = COMM_MODELS.index(comm.model)
    is_[A.I_MD] = comm.message_dim
    is_[A.I_HOLD] = max(1, round(comm.hold / sim.dt))
    is_[A.I_NKINDS] = len(AGENT_KINDS)
    is_[A.I_SUB] = sim.substeps
    is_[A.I_LAGS_PER_ENV] = lags_per_env
    is_[A.I_CHUNK] = chunk
    return is_


#: Float fields of every agent (and its actuator) packed per agent.
_AGENT_FLOATS = (
    "gain",
    "bl_m",
    "bl_br",
    "bl_bl",
    "gap_drift",
    "gap_freq",
    "pi_p0",
    "pi_c",
    "h_alpha",
    "h_c",
    "h_b1",
    "pin",
)


def _agent_arrays(scn: Scenario) -> dict[str, np.ndarray]:
    """Per-agent arrays of the agents and actuators sections (and pinning)."""
    n_agents = scn.size
    n_max = max(a.order for a in scn.agents)
    n_ops = max(max(len(a.actuator.pi_weights) for a in scn.agents), 1)
    out = {name: np.zeros(n_agents) for name in _AGENT_FLOATS}
    for name in ("order", "act", "pi_n", "kind"):
        out[name] = np.zeros(n_agents, dtype=np.int64)
    out["pi_w"] = np.zeros((n_agents, n_ops))
    out["pi_r"] = np.zeros((n_agents, n_ops))
    out["x0"] = np.zeros((n_agents, n_max))
    out["delays"] = np.zeros((n_agents, n_max))
    for j, a in enumerate(scn.agents):
        act = a.actuator
        out["gain"][j] = a.gain
        out["bl_m"][j] = act.slope
        out["bl_br"][j] = act.gap_right
        out["bl_bl"][j] = act.gap_left
        out["gap_drift"][j] = act.gap_drift
        out["gap_freq"][j] = act.gap_drift_freq
        out["pi_p0"][j] = act.pi_p0
        out["pi_c"][j] = act.pi_center
        out["h_alpha"][j] = act.hyst_alpha
        out["h_c"][j] = act.hyst_c
        out["h_b1"][j] = act.hyst_b1
        out["pin"][j] = scn.graph.pinning[j]
        out["order"][j] = a.order
        out["act"][j] = ACTUATOR_KINDS.index(act.kind)
        out["pi_n"][j] = len(act.pi_weights)
        out["kind"][j] = AGENT_KINDS.index(a.kind)
        out["pi_w"][j, : len(act.pi_weights)] = act.pi_weights
        out["pi_r"][j, : len(act.pi_thresholds)] = act.pi_thresholds
        out["x0"][j, : a.order] = a.x0
        out["delays"][j, : a.order] = a.delays
    return out


def _pre_rows(terms: dict[str, np.ndarray], n_agents: int) -> int:
    """Most live terms with a delayed factor of one agent (scratch rows)."""
    live_lo, t_lo = terms["t_live"], terms["t_lo"]
    pre_rows = 0
    for j in range(n_agents):
        with_delay = [
            q
            for q in range(int(live_lo[j]), int(t_lo[j + 1]))
            if terms["t_d1"][q] >= 0 or terms["t_d2"][q] >= 0
        ]
        pre_rows = max(pre_rows, int(t_lo[j + 1] - live_lo[j]) if with_delay else 0)
    return pre_rows


class _Disturbances(NamedTuple):
    """Disturbance components: fixed sinusoids then band noise, by agent."""

    c_lo: IntArray  # (N + 1,) first component of each agent
    c_state: IntArray  # (C,) state each component enters
    fixed: FloatArray  # (C, 3) amp, omega, phase (zeros for band components)
    band_idx: IntArray  # (C,) band number, -1 for fixed components
    band_std: FloatArray
    band_fmax: FloatArray
    band_k: IntArray


def _disturbances(scn: Scenario) -> _Disturbances:
    """Disturbances of the agents section: fixed sinusoids, then noise bands."""
    c_state: list[int] = []
    fixed: list[tuple[float, float, float]] = []
    comp_kind: list[int] = []  # -1 fixed, else band number
    stds: list[float] = []
    fmaxs: list[float] = []
    ks: list[int] = []
    c_lo = np.zeros(scn.size + 1, dtype=np.int64)
    for j, a in enumerate(scn.agents):
        for s in a.disturbances:
            c_state.append(s.state - 1)
            fixed.append((s.amplitude, s.freq, s.phase))
            comp_kind.append(-1)
        for nb in a.noise:
            band = len(stds)
            stds.append(nb.std)
            fmaxs.append(nb.freq_max)
            ks.append(nb.components)
            for _ in range(nb.components):
                c_state.append(nb.state - 1)
                fixed.append((0.0, 0.0, 0.0))
                comp_kind.append(band)
        c_lo[j + 1] = len(c_state)
    return _Disturbances(
        c_lo=c_lo,
        c_state=np.asarray(c_state, dtype=np.int64),
        fixed=np.asarray(fixed, dtype=np.float64).reshape(-1, 3),
        band_idx=np.asarray(comp_kind, dtype=np.int64),
        band_std=np.asarray(stds, dtype=np.float64),
        band_fmax=np.asarray(fmaxs, dtype=np.float64),
        band_k=np.asarray(ks, dtype=np.int64),
    )


def _graph_arrays(scn: Scenario) -> tuple[IntArray, FloatArray, IntArray]:
    """Graph section: neighbour edge numbers, weights (N, D) and edges (E, 2)."""
    adj = np.asarray(scn.graph.adjacency, dtype=np.float64)
    idx, weight = neighbour_table(adj)  # slots: the maximum in-degree
    edges: list[tuple[int, int]] = []
    nb_i = np.full_like(idx, -1)
    for j in range(scn.size):
        for slot in range(idx.shape[1]):
            if idx[j, slot] >= 0:
                nb_i[j, slot] = len(edges)
                edges.append((j, int(idx[j, slot])))
    edge_i = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    return nb_i, weight.astype(np.float64), edge_i


def _markov_table(scn: Scenario) -> FloatArray:
    """Markov delay levels with the cumulative transition rows (comm section)."""
    comm = scn.comm
    levels = np.asarray(comm.markov_levels)
    trans = np.cumsum(np.asarray(comm.markov_transition), axis=1)
    trans[:, -1] = 1.0 + 1e-12  # guard against round-off in the last bin
    return np.concatenate([levels[:, None], trans], axis=1)


def compile_scenario(scn: Scenario, chunk: int = CHUNK) -> Compiled:
    """Pack ``scn`` into the parameter arrays the kernels read, section by section."""
    lead = scn.leader
    dl = _delays(scn)
    ring_c, arrive_slots = _comm_rings(scn)
    agents = _agent_arrays(scn)
    x0, delays = agents.pop("x0"), agents.pop("delays")
    terms = _terms(scn, dl.d_index)
    dist = _disturbances(scn)
    nb_i, nb_w, edge_i = _graph_arrays(scn)
    arrs: dict[str, np.ndarray] = {
        "f_scal": _float_scalars(scn),
        "i_scal": _int_scalars(scn, dl.lags_per_env, chunk),
        **agents,
        **terms,
        "u_tap_w": dl.u_tap_w,
        "u_tap_o": dl.u_tap_o,
        "d_lo": dl.d_lo,
        "d_state": dl.d_state,
        "c_lo": dist.c_lo,
        "c_state": dist.c_state,
        "c_fixed": (dist.band_idx < 0).astype(np.int64),
        "nb_i": nb_i,
        "nb_w": nb_w,
        "edge_i": edge_i,
        "l_amps": np.asarray(lead.amplitudes, dtype=np.float64),
        "l_freqs": np.asarray(lead.freqs, dtype=np.float64),
        "l_phases": np.asarray(lead.phases, dtype=np.float64),
        "mk": _markov_table(scn),
    }
    return Compiled(
        arrays=arrs,
        n_agents=scn.size,
        n_max=max(a.order for a in scn.agents),
        ring=dl.ring,
        ring_comm=ring_c,
        arrive_slots=arrive_slots,
        n_delayed=len(dl.delayed),
        n_pre_rows=_pre_rows(terms, scn.size),
        d_agent=dl.d_agent,
        d_state=dl.d_state,
        x0=x0,
        delays=delays,
        fixed_dist=dist.fixed,
        band_idx=dist.band_idx,
        band_std=dist.band_std,
        band_fmax=dist.band_fmax,
        band_k=dist.band_k,
        edge_i=edge_i,
    )
