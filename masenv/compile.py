"""Translate a validated :class:`~masenv.config.Scenario` into kernel arrays.

This is the only place that knows both the readable configuration and the packed
column layout of :mod:`masenv.kernels`; the kernels never see a dataclass.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from masenv import kernels as K
from masenv.config import (
    ACTUATOR_KINDS,
    AGENT_KINDS,
    COMM_MODELS,
    LEADER_KINDS,
    TERM_KINDS,
    Scenario,
)
from masenv.graph import neighbour_table
from masenv.types import FloatArray, IntArray

__all__ = ["RING_MARGIN", "Compiled", "compile_scenario"]

#: Extra ring slots beyond the longest delay: one for interpolation, two for safety
#: (method-spec 6: length ceil(tau_max / dt) + 3).
RING_MARGIN = 3


class Compiled(NamedTuple):
    """Static kernel parameters of one scenario (see :mod:`masenv.kernels`)."""

    sp: FloatArray
    si: IntArray
    ap: FloatArray
    ai: IntArray
    api: FloatArray
    tf: FloatArray
    ti: IntArray
    ptr: IntArray
    dist_idx: IntArray
    nb_i: IntArray
    nb_w: FloatArray
    edge_i: IntArray
    lc: FloatArray
    mk: FloatArray
    # reset-time data (per agent, padded to n_max)
    x0: FloatArray
    delays: FloatArray
    fixed_dist: FloatArray  # (C_fixed, 3) amp, omega, phase of the fixed sinusoids
    n_fixed: int
    band_idx: IntArray  # (C,) NoiseBand number of each component, -1 for fixed ones
    band_std: FloatArray  # (n_bands,)
    band_fmax: FloatArray
    band_k: IntArray

    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        return int(self.si[K.SI_N])

    @property
    def n_max(self) -> int:
        """Padded state dimension (maximum order)."""
        return int(self.si[K.SI_NMAX])


def compile_scenario(scn: Scenario) -> Compiled:
    """Pack ``scn`` into the arrays the kernels read."""
    n_agents = scn.size
    n_max = max(a.order for a in scn.agents)
    sim, comm, rew, lead = scn.sim, scn.comm, scn.reward, scn.leader

    sp = np.zeros(K.SP_SIZE)
    sp[K.SP_DT] = sim.dt
    sp[K.SP_UMAX] = sim.u_max
    sp[K.SP_BOUND] = sim.state_bound
    sp[K.SP_NOISE] = sim.noise_std
    sp[K.SP_HORIZON] = sim.horizon
    sp[K.SP_OBSCLIP] = sim.obs_clip
    sp[K.SP_LC] = rew.lambda_c
    sp[K.SP_LU] = rew.lambda_u
    sp[K.SP_LDU] = rew.lambda_du
    sp[K.SP_RCLIP] = rew.reward_clip
    sp[K.SP_CDMIN] = comm.delay_min
    sp[K.SP_CDMAX] = comm.delay_max
    sp[K.SP_CJIT] = comm.jitter_mean
    sp[K.SP_CDROP] = comm.drop_prob
    sp[K.SP_L_OFFSET] = lead.offset
    sp[K.SP_L_T0] = lead.t0
    sp[K.SP_L_RISE] = lead.rise_time
    sp[K.SP_L_SLOPE] = lead.slope

    ring = math.ceil(sim.state_delay_max / sim.dt - 1e-9) + RING_MARGIN
    ring_c = math.ceil(comm.delay_max / sim.dt - 1e-9) + RING_MARGIN
    si = np.zeros(K.SI_SIZE, dtype=np.int64)
    si[K.SI_N] = n_agents
    si[K.SI_NMAX] = n_max
    si[K.SI_LEADER] = LEADER_KINDS.index(lead.kind)
    si[K.SI_COMM] = COMM_MODELS.index(comm.model)
    si[K.SI_MD] = comm.message_dim
    si[K.SI_HOLD] = max(1, round(comm.hold / sim.dt))
    si[K.SI_NKINDS] = len(AGENT_KINDS)
    si[K.SI_H] = ring
    si[K.SI_HC] = ring_c
    si[K.SI_SUB] = sim.substeps

    n_ops = max((len(a.actuator.pi_weights) for a in scn.agents), default=1)
    ap = np.zeros((n_agents, K.AP_SIZE))
    ai = np.zeros((n_agents, K.AI_SIZE), dtype=np.int64)
    api = np.zeros((n_agents, max(n_ops, 1), 2))
    x0 = np.zeros((n_agents, n_max))
    delays = np.zeros((n_agents, n_max))
    for j, a in enumerate(scn.agents):
        act = a.actuator
        ap[j, K.AP_GAIN] = a.gain
        ap[j, K.AP_M] = act.slope
        ap[j, K.AP_BR] = act.gap_right
        ap[j, K.AP_BL] = act.gap_left
        ap[j, K.AP_W0] = act.w0
        ap[j, K.AP_DRIFT] = act.gap_drift
        ap[j, K.AP_DRIFT_FREQ] = act.gap_drift_freq
        ap[j, K.AP_PI_P0] = act.pi_p0
        ap[j, K.AP_PI_C] = act.pi_center
        ap[j, K.AP_H_ALPHA] = act.hyst_alpha
        ap[j, K.AP_H_C] = act.hyst_c
        ap[j, K.AP_H_B1] = act.hyst_b1
        ap[j, K.AP_PIN] = scn.graph.pinning[j]
        ai[j, K.AI_ORDER] = a.order
        ai[j, K.AI_ACT] = ACTUATOR_KINDS.index(act.kind)
        ai[j, K.AI_PI_N] = len(act.pi_weights)
        ai[j, K.AI_KIND] = AGENT_KINDS.index(a.kind)
        api[j, : len(act.pi_weights), 0] = act.pi_weights
        api[j, : len(act.pi_thresholds), 1] = act.pi_thresholds
        x0[j, : a.order] = a.x0
        delays[j, : a.order] = a.delays

    tf_list: list[float] = []
    ti_list: list[list[int]] = []
    ptr = np.zeros((3, n_agents + 1), dtype=np.int64)
    for j, a in enumerate(scn.agents):
        frozen: list[tuple[float, list[int]]] = []
        live: list[tuple[float, list[int]]] = []
        for i, eq in enumerate(a.drift):
            for term in eq:
                k1 = TERM_KINDS.index(term.kind)
                k2 = -1 if term.kind2 is None else TERM_KINDS.index(term.kind2)
                # a factor on a zero-delay state reads the current state: it must be
                # re-evaluated at every RK4 stage, not frozen (delay_spread keeps 0)
                d1 = term.delayed and a.delays[term.state - 1] > 0.0
                d2 = term.delayed2 and a.delays[term.state2 - 1] > 0.0
                live1 = k1 != 0 and not d1  # const (kind 0) reads nothing
                live2 = k2 > 0 and not d2
                row = [j, i, k1, term.state - 1, int(d1)]
                row += [k2, term.state2 - 1, int(d2), live1 + 2 * live2]
                (live if live1 or live2 else frozen).append((term.coef, row))
        ptr[2, j] = len(tf_list) + len(frozen)
        for coef, row in frozen + live:
            tf_list.append(coef)
            ti_list.append(row)
        ptr[0, j + 1] = len(tf_list)
    ptr[2, n_agents] = len(tf_list)
    tf = np.asarray(tf_list, dtype=np.float64)
    ti = np.asarray(ti_list, dtype=np.int64).reshape(-1, K.TI_SIZE)

    # disturbances: fixed sinusoids then band-noise components, grouped by agent
    dist_rows: list[tuple[int, int]] = []
    fixed: list[tuple[float, float, float]] = []
    stds: list[float] = []
    fmaxs: list[float] = []
    ks: list[int] = []
    comp_kind: list[int] = []  # -1 fixed, else band number
    for j, a in enumerate(scn.agents):
        for s in a.disturbances:
            dist_rows.append((j, s.state - 1))
            fixed.append((s.amplitude, s.freq, s.phase))
            comp_kind.append(-1)
        for nb in a.noise:
            band = len(stds)
            stds.append(nb.std)
            fmaxs.append(nb.freq_max)
            ks.append(nb.components)
            for _ in range(nb.components):
                dist_rows.append((j, nb.state - 1))
                comp_kind.append(band)
        ptr[1, j + 1] = len(dist_rows)
    # fixed components first within each agent block -> keep a map for reset
    dist_idx = np.asarray(dist_rows, dtype=np.int64).reshape(-1, 2)
    fixed_arr = np.asarray(fixed, dtype=np.float64).reshape(-1, 3)

    adj = np.asarray(scn.graph.adjacency, dtype=np.float64)
    idx, weight = neighbour_table(adj)  # slots: the maximum in-degree
    max_deg = idx.shape[1]
    edges: list[tuple[int, int]] = []
    nb_i = np.full_like(idx, -1)
    for j in range(n_agents):
        for slot in range(max_deg):
            if idx[j, slot] >= 0:
                nb_i[j, slot] = len(edges)
                edges.append((j, int(idx[j, slot])))
    edge_i = np.asarray(edges, dtype=np.int64).reshape(-1, 2)

    lc = np.stack(
        [np.asarray(lead.amplitudes), np.asarray(lead.freqs), np.asarray(lead.phases)],
        axis=1,
    )
    levels = np.asarray(comm.markov_levels)
    trans = np.cumsum(np.asarray(comm.markov_transition), axis=1)
    trans[:, -1] = 1.0 + 1e-12  # guard against round-off in the last bin
    mk = np.concatenate([levels[:, None], trans], axis=1)

    return Compiled(
        sp=sp,
        si=si,
        ap=ap,
        ai=ai,
        api=api,
        tf=tf,
        ti=ti,
        ptr=ptr,
        dist_idx=dist_idx,
        nb_i=nb_i,
        nb_w=weight.astype(np.float64),
        edge_i=edge_i,
        lc=lc,
        mk=mk,
        x0=x0,
        delays=delays,
        fixed_dist=fixed_arr,
        n_fixed=len(fixed),
        band_idx=np.asarray(comp_kind, dtype=np.int64),
        band_std=np.asarray(stds, dtype=np.float64),
        band_fmax=np.asarray(fmaxs, dtype=np.float64),
        band_k=np.asarray(ks, dtype=np.int64),
    )
