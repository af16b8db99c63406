"""Frozen, validated configuration dataclasses: the single source of truth.

Every number a scenario uses lives in one of these dataclasses; the kernels consume
the arrays that :mod:`masenv.simulator.compile` derives from them. Each dataclass
validates
itself in ``__post_init__``, before anything is allocated or simulated: a
:class:`TypeError` for a value of the wrong kind, a :class:`ValueError` for a value
outside its allowed range, both naming the field (``SimConfig.dt: must be in
[1e-05, 0.1] s, got 1e-12``). Numbers may be Python or numpy numbers (they are
stored as Python ``float``/``int``); booleans are never numbers, and numbers are
never booleans.

Public vocabulary (descriptive names) versus paper symbols of eq. (1) in [1]_:

===================  ======================  ==========================================
field                paper symbol            meaning
===================  ======================  ==========================================
``order``            n_j                     order of follower j (1..4)
``gain``             b_{j,0}                 control gain of the last state equation
``drift``            f_{j,i}                 known-structure, unknown-to-controller
                                             nonlinearity of state equation i
``delays``           tau_{j,i}               constant state delay of x_{j,i} (s)
``disturbances``     d_{j,i}(t)              bounded disturbance (sum of sinusoids)
``slope``            m                       backlash slope
``gap_right``        B_r                     right backlash crossing (> 0)
``gap_left``         B_l                     left backlash crossing (< 0)
``adjacency``        a_{jk}                  weight of edge k -> j (j receives from k)
``pinning``          \\mathcal{B}_j           leader pinning weight
===================  ======================  ==========================================

Allowed ranges
--------------
Each range is a constant of :mod:`masenv.simulator.config_fields` (re-exported
here) with the reason next to it. In short: state-like magnitudes (states,
outputs, amplitudes, bounds, ``u_max``) are at most
:data:`MAX_MAGNITUDE` = 1e6, so every square the reward or a controller forms stays
finite in float64 and observations fit float32 with sub-unit resolution;
dimensionless weights (graph weights, reward weights, actuator slopes) are at most
:data:`MAX_WEIGHT` = 1e3; frequencies are at most :data:`MAX_FREQ` and below the
Nyquist frequency of the plant step; times are at most :data:`MAX_TIME` (one day),
delays at most :data:`MAX_DELAY`; the plant step is in :data:`DT_RANGE`; and the
history rings and packet buffers a scenario needs are bounded
(:data:`MAX_HISTORY_SLOTS`, :data:`MAX_BUFFER_ENTRIES`) before any allocation.

JSON
----
:func:`scenario_from_dict` type-checks every section against the dataclass fields:
unknown keys, missing fields and values of the wrong type raise :class:`TypeError`
naming the path (``Scenario.agents[2].actuator.slope``); values out of range raise
:class:`ValueError` with the same path. The ``__type__`` tags written by
:func:`scenario_to_dict` are optional when reading (hand-written files may omit
them), but a tag that names the wrong class is an error.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from masenv.simulator.config_agents import (
    ActuatorConfig,
    AgentConfig,
    NoiseBand,
    NominalAgent,
    Sinusoid,
    Term,
)
from masenv.simulator.config_fields import (
    ACTUATOR_KINDS,
    AGENT_KINDS,
    COMM_MODELS,
    DELAY,
    DT_RANGE,
    FRACTION,
    FREQ,
    LEADER_KINDS,
    MAGNITUDE,
    MAX_AGENTS,
    MAX_BUFFER_ENTRIES,
    MAX_DELAY,
    MAX_FREQ,
    MAX_HISTORY_SLOTS,
    MAX_LEADER_COMPONENTS,
    MAX_MAGNITUDE,
    MAX_MARKOV_LEVELS,
    MAX_MESSAGE_DIM,
    MAX_NOISE_COMPONENTS,
    MAX_ORDER,
    MAX_PHASE,
    MAX_PI_OPERATORS,
    MAX_REWARD_CLIP,
    MAX_SLOPE,
    MAX_SUBSTEPS,
    MAX_TIME,
    MAX_WEIGHT,
    NONNEG_MAGNITUDE,
    PHASE,
    POSITIVE_DELAY,
    POSITIVE_FREQ,
    POSITIVE_MAGNITUDE,
    POSITIVE_TIME,
    POSITIVE_WEIGHT,
    PROBABILITY,
    SIGNED_WEIGHT,
    TERM_KINDS,
    TIME,
    WEIGHT,
    Range,
    _check_str,
    _choice,
    _fail,
    _instance,
    _instances,
    _real_tuple,
    _sequence,
    _set_int,
    _set_real,
    _set_real_tuple,
)
from masenv.simulator.graph import unreachable as graph_unreachable

__all__ = [
    "ACTUATOR_KINDS",
    "AGENT_KINDS",
    "COMM_MODELS",
    "DT_RANGE",
    "LEADER_KINDS",
    "MAX_AGENTS",
    "MAX_BUFFER_ENTRIES",
    "MAX_DELAY",
    "MAX_FREQ",
    "MAX_HISTORY_SLOTS",
    "MAX_MAGNITUDE",
    "MAX_NOISE_COMPONENTS",
    "MAX_ORDER",
    "MAX_PHASE",
    "MAX_PI_OPERATORS",
    "MAX_TIME",
    "MAX_WEIGHT",
    "POSITIVE_FREQ",
    "POSITIVE_WEIGHT",
    "SIGNED_WEIGHT",
    "TERM_KINDS",
    "ActuatorConfig",
    "AgentConfig",
    "CommConfig",
    "GraphConfig",
    "LeaderConfig",
    "NoiseBand",
    "NominalAgent",
    "Range",
    "RewardConfig",
    "Scenario",
    "SimConfig",
    "Sinusoid",
    "Term",
    "apply_overrides",
    "buffer_entries",
    "history_slots",
    "scenario_from_dict",
    "scenario_from_json",
    "scenario_to_dict",
    "scenario_to_json",
]


def history_slots(delay: float, dt: float) -> int:
    """Ring slots a delay window of ``delay`` seconds needs at plant step ``dt``.

    ``ceil(delay / dt)`` plus the three slots of docs/model.md §7.2 (interpolation and
    safety), i.e. what :mod:`masenv.simulator.compile` allocates per state.
    """
    return math.ceil(delay / dt - 1e-9) + 3


def buffer_entries(scenario: Scenario) -> dict[str, int]:
    """Float64 entries per env of the delay ring and of the packet buffers.

    A lower bound on what the core allocates (``slots x agents x states`` for the
    state history; ``slots x (agents x packet + links)`` for delayed links, zero for
    ``model="none"``), checked against :data:`MAX_BUFFER_ENTRIES` at validation.
    """
    sim, comm = scenario.sim, scenario.comm
    n = scenario.size
    n_max = max(a.order for a in scenario.agents)
    out = {"history": history_slots(sim.state_delay_max, sim.dt) * n * n_max}
    if comm.model == "none":
        out["packets"] = 0
    else:
        links = sum(1 for row in scenario.graph.adjacency for a in row if a > 0)
        per_slot = n * (1 + comm.message_dim) + links
        out["packets"] = history_slots(comm.delay_max, sim.dt) * per_slot
    return out


# --------------------------------------------------------------------- graph/leader
@dataclass(frozen=True, slots=True, kw_only=True)
class GraphConfig:
    """Directed communication graph and leader pinning.

    ``adjacency[j][k] = a_jk > 0`` iff follower j receives from follower k; the
    leader reaches follower j directly iff ``pinning[j] > 0``. Weights are in
    [0, MAX_WEIGHT] (they enter the observations as float32 and multiply squared
    output differences in the reward). Reachability from the leader is checked in
    :class:`Scenario` (it needs the agent names);
    :func:`masenv.simulator.random_graphs.random_graph`
    builds random leader-rooted graphs.
    """

    adjacency: tuple[tuple[float, ...], ...]
    pinning: tuple[float, ...]

    def __post_init__(self) -> None:
        o = "GraphConfig"
        rows = _sequence(o, "adjacency", self.adjacency, "rows")
        n = len(rows)
        if not 1 <= n <= MAX_AGENTS:
            raise _fail(o, "adjacency", f"needs 1..{MAX_AGENTS} followers, got {n}")
        adj = tuple(
            _real_tuple(o, f"adjacency[{j}]", row, WEIGHT) for j, row in enumerate(rows)
        )
        object.__setattr__(self, "adjacency", adj)
        for j, row in enumerate(adj):
            if len(row) != n:
                raise _fail(
                    o, "adjacency", f"row {j} has length {len(row)}, expected {n}"
                )
            if row[j] != 0.0:
                raise _fail(o, "adjacency", f"diagonal entry ({j},{j}) must be 0")
        pin = _set_real_tuple(self, o, "pinning", WEIGHT)
        if len(pin) != n:
            raise _fail(o, "pinning", f"length {len(pin)} != number of followers {n}")

    @property
    def size(self) -> int:
        """Number of followers."""
        return len(self.adjacency)


@dataclass(frozen=True, slots=True, kw_only=True)
class LeaderConfig:
    r"""Leader reference y_r(t) with exact first and second derivatives.

    * ``sine``: :math:`A_0 \sin(\omega_0 t + \phi_0) + \text{offset}` (first entries);
    * ``multisine``: :math:`\sum_m A_m \sin(\omega_m t + \phi_m) + \text{offset}`;
    * ``step``: smooth (quintic) step of height ``amplitudes[0]`` from ``t0`` over
      ``rise_time``;
    * ``ramp``: smooth ramp of slope ``slope`` starting at ``t0`` (the integral of
      the smooth step, blended over ``rise_time``);
    * ``steps``: a train of smooth steps, up by ``amplitudes[0]`` and back down,
      one every half period ``pi / freqs[0]`` from ``t0`` (a square wave whose
      edges are the quintic step over ``rise_time``; ``freqs[0] > 0`` and
      ``rise_time <= pi / freqs[0]``).

    Ranges: amplitudes and offset within MAX_MAGNITUDE (1..64 components), freqs in
    FREQ, ``t0`` in TIME, ``rise_time`` in [DT_RANGE[0], MAX_TIME] (and at least one
    plant step, checked by :class:`Scenario`), ``|slope| <= MAX_SLOPE``.
    """

    kind: str = "sine"
    amplitudes: tuple[float, ...] = (1.0,)
    freqs: tuple[float, ...] = (0.5,)
    phases: tuple[float, ...] = (0.0,)
    offset: float = 0.0
    t0: float = 1.0
    rise_time: float = 2.0
    slope: float = 0.1

    def __post_init__(self) -> None:
        o = "LeaderConfig"
        _choice(o, "kind", self.kind, LEADER_KINDS)
        top = MAX_LEADER_COMPONENTS
        amps = _set_real_tuple(self, o, "amplitudes", MAGNITUDE, 1, top)
        freqs = _set_real_tuple(self, o, "freqs", FREQ, 1, top)
        phases = _set_real_tuple(self, o, "phases", PHASE, 1, top)
        if not len(amps) == len(freqs) == len(phases):
            raise _fail(
                o, "amplitudes", "amplitudes, freqs and phases need equal length >= 1"
            )
        if self.kind == "multisine" and len(set(freqs)) != len(freqs):
            raise _fail(
                o, "freqs", f"multisine frequencies must be distinct, got {freqs}"
            )
        _set_real(self, o, "offset", MAGNITUDE)
        _set_real(self, o, "t0", TIME)
        _set_real(self, o, "rise_time", Range(DT_RANGE[0], MAX_TIME, unit="s"))
        _set_real(self, o, "slope", Range(-MAX_SLOPE, MAX_SLOPE))
        if self.kind == "steps":
            if freqs[0] <= 0.0:
                raise _fail(o, "freqs", f"steps need freqs[0] > 0, got {freqs[0]!r}")
            half = math.pi / freqs[0]
            if self.rise_time > half:
                raise _fail(
                    o,
                    "rise_time",
                    f"steps need rise_time <= pi / freqs[0] = {half:g} s (one edge "
                    f"per half period), got {self.rise_time!r}",
                )

    def active_freqs(self) -> tuple[float, ...]:
        """Frequencies the reference actually uses (sine: the first only)."""
        if self.kind == "sine":
            return self.freqs[:1]
        if self.kind == "multisine":
            return self.freqs
        if self.kind == "steps":  # the train's fundamental
            return self.freqs[:1]
        return ()


# ----------------------------------------------------------------- communication
@dataclass(frozen=True, slots=True, kw_only=True)
class CommConfig:
    """Packet delivery between followers (docs/model.md §5.2).

    Every plant step each follower broadcasts ``(y_meas, message)``; the message is
    the last ``message_dim`` action entries (in [-1, 1]; a controller multiplies by
    ``message_scale`` to recover physical units). Delays apply to neighbour packets
    only; the leader signal of pinned followers is received undelayed.

    Ranges: delays in [0, MAX_DELAY] s; ``hold`` in (0, MAX_TIME] s;
    ``drop_prob`` in [0, 1); 1..16 Markov levels; ``message_dim`` an int in 0..8.
    """

    model: str = "none"
    delay_min: float = 0.02
    delay_max: float = 0.15
    hold: float = 0.1
    jitter_mean: float = 0.04
    drop_prob: float = 0.05
    markov_levels: tuple[float, ...] = (0.02, 0.08, 0.15)
    markov_transition: tuple[tuple[float, ...], ...] = (
        (0.98, 0.02, 0.0),
        (0.01, 0.98, 0.01),
        (0.0, 0.02, 0.98),
    )
    message_dim: int = 0
    message_scale: float = 5.0

    def __post_init__(self) -> None:
        o = "CommConfig"
        _choice(o, "model", self.model, COMM_MODELS)
        _set_real(self, o, "delay_min", DELAY)
        _set_real(self, o, "delay_max", DELAY)
        if self.delay_max < self.delay_min:
            raise _fail(
                o,
                "delay_max",
                f"must be >= delay_min = {self.delay_min!r}, got {self.delay_max!r}",
            )
        _set_real(self, o, "hold", POSITIVE_TIME)
        _set_real(self, o, "jitter_mean", POSITIVE_DELAY)
        _set_real(self, o, "drop_prob", FRACTION)
        levels = _set_real_tuple(self, o, "markov_levels", DELAY, 1, MAX_MARKOV_LEVELS)
        if self.model == "markov" and max(levels) > self.delay_max:
            raise _fail(o, "markov_levels", "levels must be <= delay_max")
        rows = _sequence(o, "markov_transition", self.markov_transition, "rows")
        trans = tuple(
            _real_tuple(o, f"markov_transition[{i}]", r, PROBABILITY)
            for i, r in enumerate(rows)
        )
        object.__setattr__(self, "markov_transition", trans)
        if len(trans) != len(levels) or any(len(r) != len(levels) for r in trans):
            raise _fail(o, "markov_transition", "must be square with one row per level")
        for i, r in enumerate(trans):
            if abs(sum(r) - 1.0) > 1e-9:
                raise _fail(
                    o, f"markov_transition[{i}]", f"must sum to 1, sums to {sum(r)!r}"
                )
        _set_int(self, o, "message_dim", 0, MAX_MESSAGE_DIM)
        _set_real(self, o, "message_scale", POSITIVE_MAGNITUDE)


# -------------------------------------------------------------------- simulation
@dataclass(frozen=True, slots=True, kw_only=True)
class SimConfig:
    """Integration, limits and episode settings (docs/model.md §7).

    Ranges: ``dt`` in :data:`DT_RANGE`; ``substeps`` an int in 1..10000;
    ``horizon`` in (0, MAX_TIME] s and at least one env step; ``state_delay_max``
    in [0, MAX_DELAY] s with at most :data:`MAX_HISTORY_SLOTS` ring slots;
    ``u_max``, ``state_bound`` and ``obs_clip`` in (0, MAX_MAGNITUDE]; ``noise_std``
    and ``x0_std`` in [0, MAX_MAGNITUDE]; ``delay_spread`` in [0, 1). Initial states
    or references beyond ``state_bound`` are allowed: the episode then ends at its
    first step with the divergence reason (tests use this on purpose).
    """

    dt: float = 2e-3
    substeps: int = 10
    horizon: float = 40.0
    state_delay_max: float = 0.5
    u_max: float = 50.0
    state_bound: float = 1e3
    noise_std: float = 0.0
    x0_std: float = 0.0
    delay_spread: float = 0.0
    obs_clip: float = 100.0

    def __post_init__(self) -> None:
        o = "SimConfig"
        dt = _set_real(self, o, "dt", Range(*DT_RANGE, unit="s"))
        sub = _set_int(self, o, "substeps", 1, MAX_SUBSTEPS)
        horizon = _set_real(self, o, "horizon", POSITIVE_TIME)
        if horizon < dt * sub * (1.0 - 1e-12):
            raise _fail(
                o,
                "horizon",
                f"{horizon!r} s is shorter than one environment step "
                f"(dt * substeps = {dt * sub!r} s)",
            )
        delay = _set_real(self, o, "state_delay_max", DELAY)
        if history_slots(delay, dt) > MAX_HISTORY_SLOTS:
            raise _fail(
                o,
                "state_delay_max",
                f"{delay!r} s at dt = {dt!r} s needs {history_slots(delay, dt)} ring "
                f"slots > {MAX_HISTORY_SLOTS}; allowed: state_delay_max <= "
                f"{(MAX_HISTORY_SLOTS - 3) * dt:g} s at this dt",
            )
        _set_real(self, o, "u_max", POSITIVE_MAGNITUDE)
        _set_real(self, o, "state_bound", POSITIVE_MAGNITUDE)
        _set_real(self, o, "noise_std", NONNEG_MAGNITUDE)
        _set_real(self, o, "x0_std", NONNEG_MAGNITUDE)
        _set_real(self, o, "delay_spread", FRACTION)
        _set_real(self, o, "obs_clip", POSITIVE_MAGNITUDE)

    @property
    def env_dt(self) -> float:
        """Environment (agent) period in seconds."""
        return self.dt * self.substeps

    @property
    def max_steps(self) -> int:
        """Number of environment steps until truncation."""
        return round(self.horizon / self.env_dt)


@dataclass(frozen=True, slots=True, kw_only=True)
class RewardConfig:
    r"""Per-agent reward weights.

    .. math::

        r_j = -\min\left(\varepsilon_j^2 + \lambda_c \sum_k a_{jk}(y_j - y_k)^2
               + \lambda_u u_j^2 + \lambda_\Delta (\Delta u_j)^2,\;
               \text{reward\_clip}\right)

    with :math:`\varepsilon_j = y_j - y_r`, true outputs and :math:`u_j` in physical
    units (docs/model.md §6.3 defaults). Weights in [0, MAX_WEIGHT]; ``reward_clip`` in
    (0, 1e12].
    """

    lambda_c: float = 0.5
    lambda_u: float = 1e-3
    lambda_du: float = 1e-2
    reward_clip: float = 1e4

    def __post_init__(self) -> None:
        o = "RewardConfig"
        for name in ("lambda_c", "lambda_u", "lambda_du"):
            _set_real(self, o, name, WEIGHT)
        _set_real(self, o, "reward_clip", Range(0.0, MAX_REWARD_CLIP, lo_open=True))


# ----------------------------------------------------------------------- scenario
_SECTIONS: tuple[tuple[str, type], ...] = ()  # filled after Scenario (needs classes)


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    """A complete, validated scenario: plant, designer's knowledge, graph, leader.

    Cross-field checks: one nominal entry and one graph node per agent (at most
    :data:`MAX_AGENTS`), unique names, state delays within ``sim.state_delay_max``,
    the leader reaching every follower, every frequency below the Nyquist
    frequency ``pi / sim.dt``, a rise time of at least one plant step, and delay
    rings and packet buffers within :data:`MAX_BUFFER_ENTRIES` per env.
    """

    name: str
    agents: tuple[AgentConfig, ...]
    nominal: tuple[NominalAgent, ...]
    graph: GraphConfig
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    comm: CommConfig = field(default_factory=CommConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        o = "Scenario"
        _check_str(o, "name", self.name)
        agents = _instances(o, "agents", self.agents, AgentConfig)
        nominal = _instances(o, "nominal", self.nominal, NominalAgent)
        object.__setattr__(self, "agents", agents)
        object.__setattr__(self, "nominal", nominal)
        for name, cls in _SECTIONS:
            _instance(o, name, getattr(self, name), cls)
        n = len(agents)
        if not 1 <= n <= MAX_AGENTS:
            raise _fail(o, "agents", f"needs 1..{MAX_AGENTS} followers, got {n}")
        if len(nominal) != n:
            raise _fail(o, "nominal", f"length {len(nominal)} != number of agents {n}")
        if self.graph.size != n:
            raise _fail(
                o, "graph", f"graph has {self.graph.size} followers, agents has {n}"
            )
        names = [a.name for a in agents]
        if len(set(names)) != n:
            raise _fail(o, "agents", "agent names must be unique")
        self._check_agents()
        unreachable = graph_unreachable(self.graph.adjacency, self.graph.pinning)
        if unreachable:
            who = ", ".join(f"follower_{j} ({names[j]})" for j in unreachable)
            raise _fail(o, "graph", f"the leader does not reach: {who}")
        self._check_signals()
        self._check_buffers()

    def _check_agents(self) -> None:
        o, sim = "Scenario", self.sim
        for j, (a, nom) in enumerate(zip(self.agents, self.nominal, strict=True)):
            if nom.order != a.order:
                raise _fail(
                    o,
                    f"nominal[{j}].order",
                    f"{nom.order} != agents[{j}].order {a.order} ({a.name})",
                )
            if nom.kind != a.kind:
                raise _fail(
                    o,
                    f"nominal[{j}].kind",
                    f"{nom.kind!r} != agents[{j}].kind {a.kind!r} ({a.name})",
                )
            if any(d > sim.state_delay_max + 1e-12 for d in a.delays):
                raise _fail(
                    o,
                    f"agents[{j}].delays",
                    f"{a.name}: {a.delays} exceed sim.state_delay_max "
                    f"{sim.state_delay_max}",
                )

    def _check_signals(self) -> None:
        o, sim, lead = "Scenario", self.sim, self.leader
        nyquist = math.pi / sim.dt
        freqs: list[tuple[str, float]] = [
            (f"leader.freqs[{m}]", w) for m, w in enumerate(lead.active_freqs())
        ]
        for j, a in enumerate(self.agents):
            freqs += [
                (f"agents[{j}].disturbances[{k}].freq", d.freq)
                for k, d in enumerate(a.disturbances)
            ]
            freqs += [
                (f"agents[{j}].noise[{k}].freq_max", nb.freq_max)
                for k, nb in enumerate(a.noise)
            ]
            freqs.append(
                (f"agents[{j}].actuator.gap_drift_freq", a.actuator.gap_drift_freq)
            )
        for where, w in freqs:
            if w >= nyquist:
                raise _fail(
                    o,
                    where,
                    f"{w:g} rad/s is at or above the Nyquist frequency pi / sim.dt = "
                    f"{nyquist:g} rad/s of the plant step",
                )
        if lead.kind in ("step", "ramp", "steps") and lead.rise_time < sim.dt:
            raise _fail(
                o,
                "leader.rise_time",
                f"{lead.rise_time:g} s is shorter than one plant step "
                f"(sim.dt = {sim.dt:g} s)",
            )

    def _check_buffers(self) -> None:
        for what, entries in buffer_entries(self).items():
            if entries > MAX_BUFFER_ENTRIES:
                fields_ = (
                    "sim.state_delay_max, sim.dt"
                    if what == "history"
                    else "comm.delay_max, sim.dt"
                )
                raise _fail(
                    "Scenario",
                    "sim" if what == "history" else "comm",
                    f"the {what} buffers need {entries} float64 entries per env "
                    f"(> {MAX_BUFFER_ENTRIES}); reduce {fields_} or the number of "
                    "agents",
                )
        if self.comm.model != "none":
            slots = history_slots(self.comm.delay_max, self.sim.dt)
            if slots > MAX_HISTORY_SLOTS:
                raise _fail(
                    "Scenario",
                    "comm.delay_max",
                    f"{self.comm.delay_max:g} s at sim.dt = {self.sim.dt:g} s needs "
                    f"{slots} ring slots > {MAX_HISTORY_SLOTS}",
                )
            if self.comm.delay_max < self.sim.dt:
                raise _fail(
                    "Scenario",
                    "comm",
                    "delay_max must be >= sim.dt for a delayed model",
                )

    @property
    def size(self) -> int:
        """Number of followers N."""
        return len(self.agents)

    def replace(self, **changes: Any) -> Scenario:
        """Return a copy with top-level fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


_SECTIONS = (
    ("graph", GraphConfig),
    ("leader", LeaderConfig),
    ("comm", CommConfig),
    ("sim", SimConfig),
    ("reward", RewardConfig),
)


# ------------------------------------------------------------------- overrides
_FLAT_SECTIONS = ("sim", "reward", "comm", "leader")


def apply_overrides(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """Apply keyword overrides to a scenario.

    Keys are either top-level :class:`Scenario` fields (``agents``, ``graph``, ``sim``,
    ...) or a field of exactly one of the ``sim``, ``reward``, ``comm`` and ``leader``
    sections, e.g. ``substeps=1`` or ``noise_std=1e-3``. Unknown keys raise
    :class:`TypeError` naming the key; values are validated like the fields.
    """
    _instance("apply_overrides", "scenario", scenario, Scenario)
    top: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {s: {} for s in _FLAT_SECTIONS}
    top_names = _field_names(Scenario)
    for key, value in overrides.items():
        if key in top_names:
            top[key] = value
            continue
        owners = [s for s in _FLAT_SECTIONS if key in _field_names(_section_cls(s))]
        if len(owners) != 1:
            raise TypeError(f"unknown scenario override {key!r}")
        sections[owners[0]][key] = value
    for s, changes in sections.items():
        if changes:
            base = top.get(s, getattr(scenario, s))
            _instance("Scenario", s, base, _section_cls(s))
            top[s] = dataclasses.replace(base, **changes)
    return dataclasses.replace(scenario, **top) if top else scenario


def _section_cls(name: str) -> type:
    return dict(_SECTIONS)[name]


@functools.cache
def _field_names(cls: type) -> frozenset[str]:
    return frozenset(f.name for f in fields(cls))


# --------------------------------------------------------------- serialization
_CLASSES: dict[str, type] = {
    c.__name__: c
    for c in (
        Term,
        Sinusoid,
        NoiseBand,
        ActuatorConfig,
        AgentConfig,
        NominalAgent,
        GraphConfig,
        LeaderConfig,
        CommConfig,
        SimConfig,
        RewardConfig,
        Scenario,
    )
}


def _encode(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out: dict[str, Any] = {"__type__": type(obj).__name__}
        for f in fields(obj):
            out[f.name] = _encode(getattr(obj, f.name))
        return out
    if isinstance(obj, tuple):
        return [_encode(v) for v in obj]
    return obj


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "an object"
    return type(value).__name__


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _decode(value: Any, hint: Any, path: str) -> Any:
    """Decode JSON data against a field type, naming ``path`` in every error."""
    if isinstance(hint, type) and hint in _CLASSES.values():
        return _decode_object(value, hint, path)
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise TypeError(f"{path}: expected a list, got {_json_type(value)}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _decode(v, args[0], f"{path}[{k}]") for k, v in enumerate(value)
            )
        if len(value) != len(args):
            raise TypeError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _decode(v, a, f"{path}[{k}]")
            for k, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin in (typing.Union, types.UnionType):
        return value  # str | None: the constructor checks it
    if isinstance(value, (list, Mapping)):
        raise TypeError(f"{path}: expected a scalar, got {_json_type(value)}")
    return value


def _decode_object(value: Any, cls: type, path: str) -> Any:
    if not isinstance(value, Mapping):
        raise TypeError(
            f"{path}: expected an object ({cls.__name__}), got {_json_type(value)}"
        )
    tag = value.get("__type__", cls.__name__)
    if tag != cls.__name__:
        raise TypeError(f"{path}.__type__: expected {cls.__name__!r}, got {tag!r}")
    known = _field_names(cls)
    extra = sorted(set(value) - known - {"__type__"})
    if extra:
        raise TypeError(
            f"{path}: unknown field(s) {extra}; {cls.__name__} has {sorted(known)}"
        )
    required = {
        f.name
        for f in fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    }
    missing = sorted(required - set(value))
    if missing:
        raise TypeError(f"{path}: missing field(s) {missing}")
    hints = _hints(cls)
    kwargs = {
        k: _decode(v, hints[k], f"{path}.{k}") for k, v in value.items() if k in known
    }
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise _repath(exc, cls.__name__, path) from None


def _repath(exc: TypeError | ValueError, owner: str, path: str) -> Exception:
    """The same error with the class prefix of its message replaced by ``path``."""
    msg = str(exc)
    if msg.startswith(owner + "."):
        msg = path + msg[len(owner) :]
    elif not msg.startswith(path):
        msg = f"{path}: {msg}"
    return type(exc)(msg)


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """Encode a scenario as plain JSON-compatible data (lossless)."""
    encoded = _encode(scenario)
    assert isinstance(encoded, dict)
    return encoded


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Decode :func:`scenario_to_dict` output (or a hand-written equivalent).

    Every section is type-checked: unknown keys, missing fields and values of the
    wrong type raise :class:`TypeError`, values out of range :class:`ValueError`,
    both naming the path, e.g. ``Scenario.agents[2].actuator.slope``.
    """
    out = _decode_object(data, Scenario, "Scenario")
    assert isinstance(out, Scenario)
    return out


def scenario_to_json(scenario: Scenario, indent: int | None = 1) -> str:
    """Serialise a scenario to JSON text."""
    return json.dumps(scenario_to_dict(scenario), indent=indent)


#: Deepest nesting of arrays and objects in a scenario JSON text. The deepest
#: scenario document nests 6 levels (scenario > agents > agent > actuator > list
#: > list); the decoder recurses per level, so far deeper text is refused before
#: it is parsed rather than exhausting the interpreter's recursion limit.
MAX_JSON_DEPTH = 32
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_JSON_OPEN = np.frombuffer(b"[{", dtype=np.uint8)
_JSON_CLOSE = np.frombuffer(b"]}", dtype=np.uint8)


def json_depth(text: str) -> int:
    """Deepest nesting of ``[`` / ``{`` in JSON text (brackets in strings skipped).

    String literals are removed first, then the running count of opening minus
    closing brackets is taken with numpy: no recursion, linear in the text, so it
    is safe and fast on any input. It does not check that the text is valid JSON.

    Examples
    --------
    >>> json_depth('{"a": [1, [2], "]]"]}')
    3
    """
    bare = _JSON_STRING.sub("", text).encode("utf-8", "replace")
    codes = np.frombuffer(bare, dtype=np.uint8)
    step = np.isin(codes, _JSON_OPEN).astype(np.int64) - np.isin(codes, _JSON_CLOSE)
    return int(np.cumsum(step).max(initial=0))


def scenario_from_json(text: str) -> Scenario:
    """Parse :func:`scenario_to_json` output (errors as :func:`scenario_from_dict`).

    Raises
    ------
    ValueError
        If ``text`` is not valid JSON (the message gives the line and column) or
        nests arrays/objects deeper than :data:`MAX_JSON_DEPTH`.
    """
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise ValueError(
            f"Scenario: JSON nested {depth} levels deep > {MAX_JSON_DEPTH} "
            "(not a scenario)"
        )
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"Scenario: invalid JSON: {exc}") from None
    return scenario_from_dict(data)
