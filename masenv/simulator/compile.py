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


def compile_scenario(scn: Scenario, chunk: int = CHUNK) -> Compiled:
    """Pack ``scn`` into the parameter arrays the kernels read."""
    n_agents = scn.size
    n_max = max(a.order for a in scn.agents)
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

    delayed = _delayed_states(scn)
    d_index = {js: q for q, js in enumerate(delayed)}
    d_agent = np.array([j for j, _ in delayed], dtype=np.int64)
    d_state = np.array([i for _, i in delayed], dtype=np.int64)
    d_lo = np.searchsorted(d_agent, np.arange(n_agents + 1)).astype(np.int64)
    nominal_lag = np.array(
        [scn.agents[j].delays[i] / sim.dt for j, i in delayed], dtype=np.float64
    )
    # the longest lag a reset can realise (delay_spread scales, then clips)
    longest = min(max(nominal_lag, default=0.0) * (1.0 + sim.delay_spread), math.inf)
    longest = min(longest, sim.state_delay_max / sim.dt)
    ring = ring_size(longest) if delayed else 1
    u_tap_o, u_tap_w = taps(nominal_lag, sim.dt)
    lags_per_env = int(sim.delay_spread > 0.0 and bool(delayed))

    if comm.model == "none":
        ring_c = 1  # every packet arrives at once: only the current broadcast
    else:
        ring_c = math.ceil(comm.delay_max / sim.dt - 1e-9) + 3
    arrive_slots = ring_c if comm.model == "jitter" else 0

    is_ = np.zeros(A.I_SCALARS, dtype=np.int64)
    is_[A.I_N] = n_agents
    is_[A.I_NMAX] = n_max
    is_[A.I_LEADER] = LEADER_KINDS.index(lead.kind)
    is_[A.I_COMM] = COMM_MODELS.index(comm.model)
    is_[A.I_MD] = comm.message_dim
    is_[A.I_HOLD] = max(1, round(comm.hold / sim.dt))
    is_[A.I_NKINDS] = len(AGENT_KINDS)
    is_[A.I_SUB] = sim.substeps
    is_[A.I_LAGS_PER_ENV] = lags_per_env
    is_[A.I_CHUNK] = chunk

    n_ops = max(max(len(a.actuator.pi_weights) for a in scn.agents), 1)
    per_agent = {
        name: np.zeros(n_agents)
        for name in (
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
    }
    ints = {name: np.zeros(n_agents, dtype=np.int64) for name in ("order", "act")}
    ints["pi_n"] = np.zeros(n_agents, dtype=np.int64)
    ints["kind"] = np.zeros(n_agents, dtype=np.int64)
    pi_w = np.zeros((n_agents, n_ops))
    pi_r = np.zeros((n_agents, n_ops))
    x0 = np.zeros((n_agents, n_max))
    delays = np.zeros((n_agents, n_max))
    for j, a in enumerate(scn.agents):
        act = a.actuator
        per_agent["gain"][j] = a.gain
        per_agent["bl_m"][j] = act.slope
        per_agent["bl_br"][j] = act.gap_right
        per_agent["bl_bl"][j] = act.gap_left
        per_agent["gap_drift"][j] = act.gap_drift
        per_agent["gap_freq"][j] = act.gap_drift_freq
        per_agent["pi_p0"][j] = act.pi_p0
        per_agent["pi_c"][j] = act.pi_center
        per_agent["h_alpha"][j] = act.hyst_alpha
        per_agent["h_c"][j] = act.hyst_c
        per_agent["h_b1"][j] = act.hyst_b1
        per_agent["pin"][j] = scn.graph.pinning[j]
        ints["order"][j] = a.order
        ints["act"][j] = ACTUATOR_KINDS.index(act.kind)
        ints["pi_n"][j] = len(act.pi_weights)
        ints["kind"][j] = AGENT_KINDS.index(a.kind)
        pi_w[j, : len(act.pi_weights)] = act.pi_weights
        pi_r[j, : len(act.pi_thresholds)] = act.pi_thresholds
        x0[j, : a.order] = a.x0
        delays[j, : a.order] = a.delays

    terms = _terms(scn, d_index)
    live_lo, t_lo = terms["t_live"], terms["t_lo"]
    pre_rows = 0
    for j in range(n_agents):
        with_delay = [
            q
            for q in range(int(live_lo[j]), int(t_lo[j + 1]))
            if terms["t_d1"][q] >= 0 or terms["t_d2"][q] >= 0
        ]
        pre_rows = max(pre_rows, int(t_lo[j + 1] - live_lo[j]) if with_delay else 0)

    # disturbances: fixed sinusoids then band-noise components, grouped by agent
    c_state: list[int] = []
    fixed: list[tuple[float, float, float]] = []
    comp_kind: list[int] = []  # -1 fixed, else band number
    stds: list[float] = []
    fmaxs: list[float] = []
    ks: list[int] = []
    c_lo = np.zeros(n_agents + 1, dtype=np.int64)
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
    band_idx = np.asarray(comp_kind, dtype=np.int64)

    adj = np.asarray(scn.graph.adjacency, dtype=np.float64)
    idx, weight = neighbour_table(adj)  # slots: the maximum in-degree
    edges: list[tuple[int, int]] = []
    nb_i = np.full_like(idx, -1)
    for j in range(n_agents):
        for slot in range(idx.shape[1]):
            if idx[j, slot] >= 0:
                nb_i[j, slot] = len(edges)
                edges.append((j, int(idx[j, slot])))
    edge_i = np.asarray(edges, dtype=np.int64).reshape(-1, 2)

    levels = np.asarray(comm.markov_levels)
    trans = np.cumsum(np.asarray(comm.markov_transition), axis=1)
    trans[:, -1] = 1.0 + 1e-12  # guard against round-off in the last bin
    mk = np.concatenate([levels[:, None], trans], axis=1)

    arrs: dict[str, np.ndarray] = {
        "f_scal": fs,
        "i_scal": is_,
        **per_agent,
        **ints,
        "pi_w": pi_w,
        "pi_r": pi_r,
        **terms,
        "u_tap_w": u_tap_w,
        "u_tap_o": u_tap_o,
        "d_lo": d_lo,
        "d_state": d_state,
        "c_lo": c_lo,
        "c_state": np.asarray(c_state, dtype=np.int64),
        "c_fixed": (band_idx < 0).astype(np.int64),
        "nb_i": nb_i,
        "nb_w": weight.astype(np.float64),
        "edge_i": edge_i,
        "l_amps": np.asarray(lead.amplitudes, dtype=np.float64),
        "l_freqs": np.asarray(lead.freqs, dtype=np.float64),
        "l_phases": np.asarray(lead.phases, dtype=np.float64),
        "mk": mk,
    }
    return Compiled(
        arrays=arrs,
        n_agents=n_agents,
        n_max=n_max,
        ring=ring,
        ring_comm=ring_c,
        arrive_slots=arrive_slots,
        n_delayed=len(delayed),
        n_pre_rows=pre_rows,
        d_agent=d_agent,
        d_state=d_state,
        x0=x0,
        delays=delays,
        fixed_dist=np.asarray(fixed, dtype=np.float64).reshape(-1, 3),
        band_idx=band_idx,
        band_std=np.asarray(stds, dtype=np.float64),
        band_fmax=np.asarray(fmaxs, dtype=np.float64),
        band_k=np.asarray(ks, dtype=np.int64),
        edge_i=edge_i,
    )
