"""Frozen, validated configuration dataclasses: the single source of truth.

Every number a scenario uses lives in one of these dataclasses; the kernels consume
the arrays that :mod:`masenv.compile` derives from them. Each dataclass validates
itself in ``__post_init__`` and raises :class:`ValueError` naming the field.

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

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

__all__ = [
    "ACTUATOR_KINDS",
    "AGENT_KINDS",
    "COMM_MODELS",
    "LEADER_KINDS",
    "TERM_KINDS",
    "ActuatorConfig",
    "AgentConfig",
    "CommConfig",
    "GraphConfig",
    "LeaderConfig",
    "NoiseBand",
    "NominalAgent",
    "RewardConfig",
    "Scenario",
    "SimConfig",
    "Sinusoid",
    "Term",
    "apply_overrides",
    "scenario_from_dict",
    "scenario_from_json",
    "scenario_to_dict",
    "scenario_to_json",
]

#: Elementary functions g(x) a drift term may apply to a state (code = index).
TERM_KINDS: tuple[str, ...] = (
    "const",
    "linear",
    "sin",
    "cos",
    "tanh",
    "xabsx",
    "square",
)
#: Actuator nonlinearities between the command u_j and the actuator output w(u_j).
ACTUATOR_KINDS: tuple[str, ...] = ("none", "backlash", "pi", "hysteresis")
#: Leader reference families.
LEADER_KINDS: tuple[str, ...] = ("sine", "multisine", "step", "ramp")
#: Communication (packet delivery) models, method-spec 2.4.
COMM_MODELS: tuple[str, ...] = ("none", "uniform", "jitter", "markov")
#: Agent types used for the one-hot feature in observations (default scenario, 2.2).
AGENT_KINDS: tuple[str, ...] = ("ugv", "wmr", "quad")

MAX_ORDER = 4
MAX_PI_OPERATORS = 16

_T = TypeVar("_T")


def _fail(owner: str, name: str, problem: str) -> ValueError:
    return ValueError(f"{owner}.{name}: {problem}")


def _finite(owner: str, name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise TypeError(
            f"{owner}.{name}: expected a number, got {type(value).__name__}"
        )
    if not math.isfinite(value):
        raise _fail(owner, name, f"must be finite, got {value!r}")


def _positive(owner: str, name: str, value: float) -> None:
    _finite(owner, name, value)
    if value <= 0:
        raise _fail(owner, name, f"must be > 0, got {value!r}")


def _nonneg(owner: str, name: str, value: float) -> None:
    _finite(owner, name, value)
    if value < 0:
        raise _fail(owner, name, f"must be >= 0, got {value!r}")


def _choice(owner: str, name: str, value: str, options: tuple[str, ...]) -> None:
    if value not in options:
        raise _fail(owner, name, f"unknown value {value!r}; expected one of {options}")


def _tuple_of_floats(owner: str, name: str, value: Any) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except TypeError as exc:
        raise TypeError(f"{owner}.{name}: expected a sequence of numbers") from exc
    for v in out:
        _finite(owner, name, v)
    return out


# --------------------------------------------------------------------------- agents
@dataclass(frozen=True, slots=True, kw_only=True)
class Term:
    r"""One additive term of a drift nonlinearity f_{j,i}.

    .. math::

        \mathrm{term} = c \, g_1(x_{j,s_1}(t - d_1 \tau_{j,s_1}))
                        \, g_2(x_{j,s_2}(t - d_2 \tau_{j,s_2}))

    with :math:`g \in` :data:`TERM_KINDS` and :math:`d \in \{0, 1\}` the ``delayed``
    flags. ``kind2=None`` means no second factor. States are 1-based as in eq. (1).

    Examples
    --------
    ``0.2 x_{1}(t - tau_1) cos(x_1)`` is
    ``Term(coef=0.2, kind="linear", state=1, delayed=True, kind2="cos", state2=1)``.
    """

    coef: float
    kind: str = "linear"
    state: int = 1
    delayed: bool = False
    kind2: str | None = None
    state2: int = 1
    delayed2: bool = False

    def __post_init__(self) -> None:
        _finite("Term", "coef", self.coef)
        _choice("Term", "kind", self.kind, TERM_KINDS)
        if self.kind2 is not None:
            _choice("Term", "kind2", self.kind2, TERM_KINDS)
        for name in ("state", "state2"):
            s = getattr(self, name)
            if not isinstance(s, int) or not 1 <= s <= MAX_ORDER:
                raise _fail(
                    "Term", name, f"must be an int in 1..{MAX_ORDER}, got {s!r}"
                )

    @property
    def max_state(self) -> int:
        """Highest state index the term reads (0 for a constant)."""
        s1 = 0 if self.kind == "const" else self.state
        s2 = 0 if self.kind2 in (None, "const") else self.state2
        return max(s1, s2)


@dataclass(frozen=True, slots=True, kw_only=True)
class Sinusoid:
    r"""Disturbance component :math:`A \sin(\omega t + \phi)` on state ``state``."""

    state: int
    amplitude: float
    freq: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.state, int) or not 1 <= self.state <= MAX_ORDER:
            raise _fail("Sinusoid", "state", f"must be an int in 1..{MAX_ORDER}")
        _finite("Sinusoid", "amplitude", self.amplitude)
        _nonneg("Sinusoid", "freq", self.freq)
        _finite("Sinusoid", "phase", self.phase)


@dataclass(frozen=True, slots=True, kw_only=True)
class NoiseBand:
    r"""Seeded band-limited noise on state ``state``.

    Realised at every reset as ``components`` sinusoids with frequencies drawn
    uniformly in ``[0, freq_max]`` rad/s, uniform phases and equal amplitudes
    :math:`\sigma\sqrt{2/K}`, so its standard deviation is ``std`` and it is bounded
    by :math:`\sigma\sqrt{2K}` (Assumption: bounded disturbances).
    """

    state: int
    std: float
    freq_max: float = 5.0
    components: int = 8

    def __post_init__(self) -> None:
        if not isinstance(self.state, int) or not 1 <= self.state <= MAX_ORDER:
            raise _fail("NoiseBand", "state", f"must be an int in 1..{MAX_ORDER}")
        _nonneg("NoiseBand", "std", self.std)
        _positive("NoiseBand", "freq_max", self.freq_max)
        if not isinstance(self.components, int) or self.components < 1:
            raise _fail("NoiseBand", "components", "must be an int >= 1")


@dataclass(frozen=True, slots=True, kw_only=True)
class ActuatorConfig:
    r"""Actuator nonlinearity between command u and output w (method-spec 3.1-3.2).

    * ``none``: w = u.
    * ``backlash``: classic backlash with slope ``slope`` and crossings
      ``gap_right`` > 0 > ``gap_left``, exact discrete update once per plant step.
    * ``pi``: Prandtl-Ishlinskii, :math:`w = p_0 v + \sum_i p_i F_{r_i}[v]`,
      :math:`v = u - c`.
    * ``hysteresis``: backlash-like hysteresis of Su et al. (2000),
      :math:`\dot w = \alpha |\dot u| (c u - w) + B_1 \dot u`.

    ``gap_drift`` / ``gap_drift_freq`` let the backlash gaps breathe slowly:
    :math:`B(t) = B (1 + \text{gap\_drift} \sin(\text{gap\_drift\_freq}\, t))`.
    """

    kind: str = "backlash"
    slope: float = 1.0
    gap_right: float = 0.3
    gap_left: float = -0.3
    w0: float = 0.0
    gap_drift: float = 0.0
    gap_drift_freq: float = 0.0
    pi_p0: float = 0.05
    pi_weights: tuple[float, ...] = (0.10, 0.20, 0.30, 0.20, 0.15)
    pi_thresholds: tuple[float, ...] = (0.05, 0.10, 0.15, 0.20, 0.25)
    pi_center: float = 0.0
    hyst_alpha: float = 1.0
    hyst_c: float = 3.15
    hyst_b1: float = 0.345

    def __post_init__(self) -> None:
        o = "ActuatorConfig"
        _choice(o, "kind", self.kind, ACTUATOR_KINDS)
        _positive(o, "slope", self.slope)
        _finite(o, "gap_right", self.gap_right)
        _finite(o, "gap_left", self.gap_left)
        if self.kind == "backlash":
            if self.gap_right < 0:
                raise _fail(o, "gap_right", f"must be >= 0, got {self.gap_right}")
            if self.gap_left > 0:
                raise _fail(o, "gap_left", f"must be <= 0, got {self.gap_left}")
        _finite(o, "w0", self.w0)
        _nonneg(o, "gap_drift", self.gap_drift)
        if self.gap_drift >= 1.0:
            raise _fail(o, "gap_drift", "must be < 1 so the gaps keep their sign")
        _nonneg(o, "gap_drift_freq", self.gap_drift_freq)
        object.__setattr__(
            self, "pi_weights", _tuple_of_floats(o, "pi_weights", self.pi_weights)
        )
        object.__setattr__(
            self,
            "pi_thresholds",
            _tuple_of_floats(o, "pi_thresholds", self.pi_thresholds),
        )
        _nonneg(o, "pi_p0", self.pi_p0)
        _finite(o, "pi_center", self.pi_center)
        if self.kind == "pi":
            if len(self.pi_weights) != len(self.pi_thresholds):
                raise _fail(
                    o,
                    "pi_weights",
                    f"length {len(self.pi_weights)} != len(pi_thresholds) "
                    f"{len(self.pi_thresholds)}",
                )
            if not 1 <= len(self.pi_weights) <= MAX_PI_OPERATORS:
                raise _fail(
                    o, "pi_weights", f"need 1..{MAX_PI_OPERATORS} play operators"
                )
            if any(p < 0 for p in self.pi_weights):
                raise _fail(o, "pi_weights", "weights must be >= 0")
            r = self.pi_thresholds
            if r[0] <= 0 or any(b <= a for a, b in itertools.pairwise(r)):
                raise _fail(
                    o, "pi_thresholds", "must be positive and strictly increasing"
                )
        _positive(o, "hyst_alpha", self.hyst_alpha)
        _positive(o, "hyst_c", self.hyst_c)
        _finite(o, "hyst_b1", self.hyst_b1)

    def scaled(
        self, gap_factor: float = 1.0, slope_factor: float = 1.0
    ) -> ActuatorConfig:
        """Return a copy with gaps and slope scaled (identification error models)."""
        return dataclasses.replace(
            self,
            gap_right=self.gap_right * gap_factor,
            gap_left=self.gap_left * gap_factor,
            slope=self.slope * slope_factor,
            pi_weights=tuple(p * slope_factor for p in self.pi_weights),
            pi_p0=self.pi_p0 * slope_factor,
            pi_thresholds=tuple(r * gap_factor for r in self.pi_thresholds),
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class AgentConfig:
    """One follower of eq. (1): the true plant, hidden from every controller."""

    name: str
    kind: str
    order: int
    gain: float
    drift: tuple[tuple[Term, ...], ...]
    delays: tuple[float, ...]
    x0: tuple[float, ...]
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    disturbances: tuple[Sinusoid, ...] = ()
    noise: tuple[NoiseBand, ...] = ()

    def __post_init__(self) -> None:
        o = f"AgentConfig[{self.name}]"
        _choice(o, "kind", self.kind, AGENT_KINDS)
        if not isinstance(self.order, int) or not 1 <= self.order <= MAX_ORDER:
            raise _fail(
                o, "order", f"must be an int in 1..{MAX_ORDER}, got {self.order!r}"
            )
        _positive(o, "gain", self.gain)
        n = self.order
        drift = tuple(tuple(eq) for eq in self.drift)
        object.__setattr__(self, "drift", drift)
        if len(drift) != n:
            raise _fail(
                o, "drift", f"needs {n} equations (one per state), got {len(drift)}"
            )
        for i, eq in enumerate(drift, start=1):
            for term in eq:
                if not isinstance(term, Term):
                    raise TypeError(
                        f"{o}.drift: expected Term, got {type(term).__name__}"
                    )
                if term.max_state > i:
                    raise _fail(
                        o,
                        "drift",
                        f"f_{i} reads x_{term.max_state}: strict-feedback form allows "
                        f"only x_1..x_{i}",
                    )
        delays = _tuple_of_floats(o, "delays", self.delays)
        object.__setattr__(self, "delays", delays)
        if len(delays) != n:
            raise _fail(
                o, "delays", f"needs {n} values (one per state), got {len(delays)}"
            )
        if any(d < 0 for d in delays):
            raise _fail(o, "delays", f"delays must be >= 0, got {delays}")
        x0 = _tuple_of_floats(o, "x0", self.x0)
        object.__setattr__(self, "x0", x0)
        if len(x0) != n:
            raise _fail(o, "x0", f"needs {n} values, got {len(x0)}")
        if not isinstance(self.actuator, ActuatorConfig):
            raise TypeError(f"{o}.actuator: expected ActuatorConfig")
        for name in ("disturbances", "noise"):
            for comp in getattr(self, name):
                if comp.state > n:
                    raise _fail(o, name, f"state {comp.state} > order {n}")


@dataclass(frozen=True, slots=True, kw_only=True)
class NominalAgent:
    """What a control designer knows about follower j (never the true plant).

    ``gain`` is the identified input gain of the channel (b_{j,0} times the actuator
    slope); ``actuator`` holds the *identified* actuator parameters used to build
    approximate inverses.
    """

    kind: str
    order: int
    gain: float
    actuator: ActuatorConfig

    def __post_init__(self) -> None:
        _choice("NominalAgent", "kind", self.kind, AGENT_KINDS)
        if not isinstance(self.order, int) or not 1 <= self.order <= MAX_ORDER:
            raise _fail("NominalAgent", "order", f"must be an int in 1..{MAX_ORDER}")
        _positive("NominalAgent", "gain", self.gain)


# --------------------------------------------------------------------- graph/leader
@dataclass(frozen=True, slots=True, kw_only=True)
class GraphConfig:
    """Directed communication graph and leader pinning.

    ``adjacency[j][k] = a_jk > 0`` iff follower j receives from follower k; the
    leader reaches follower j directly iff ``pinning[j] > 0``. Reachability from the
    leader is checked in :class:`Scenario` (it needs the agent names).
    """

    adjacency: tuple[tuple[float, ...], ...]
    pinning: tuple[float, ...]

    def __post_init__(self) -> None:
        o = "GraphConfig"
        adj = tuple(_tuple_of_floats(o, "adjacency", row) for row in self.adjacency)
        object.__setattr__(self, "adjacency", adj)
        pin = _tuple_of_floats(o, "pinning", self.pinning)
        object.__setattr__(self, "pinning", pin)
        n = len(adj)
        if n == 0:
            raise _fail(o, "adjacency", "needs at least one follower")
        for j, row in enumerate(adj):
            if len(row) != n:
                raise _fail(
                    o, "adjacency", f"row {j} has length {len(row)}, expected {n}"
                )
            if row[j] != 0.0:
                raise _fail(o, "adjacency", f"diagonal entry ({j},{j}) must be 0")
            if any(a < 0 for a in row):
                raise _fail(o, "adjacency", f"row {j} has a negative weight")
        if len(pin) != n:
            raise _fail(o, "pinning", f"length {len(pin)} != number of followers {n}")
        if any(p < 0 for p in pin):
            raise _fail(o, "pinning", "weights must be >= 0")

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
      the smooth step, blended over ``rise_time``).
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
        for name in ("amplitudes", "freqs", "phases"):
            object.__setattr__(
                self, name, _tuple_of_floats(o, name, getattr(self, name))
            )
        if not (len(self.amplitudes) == len(self.freqs) == len(self.phases) >= 1):
            raise _fail(
                o, "amplitudes", "amplitudes, freqs and phases need equal length >= 1"
            )
        if any(f < 0 for f in self.freqs):
            raise _fail(o, "freqs", "frequencies must be >= 0")
        _finite(o, "offset", self.offset)
        _nonneg(o, "t0", self.t0)
        _positive(o, "rise_time", self.rise_time)
        _finite(o, "slope", self.slope)


# ----------------------------------------------------------------- communication
@dataclass(frozen=True, slots=True, kw_only=True)
class CommConfig:
    """Packet delivery between followers (method-spec 2.4).

    Every plant step each follower broadcasts ``(y_meas, message)``; the message is
    the last ``message_dim`` action entries (in [-1, 1]; a controller multiplies by
    ``message_scale`` to recover physical units). Delays apply to neighbour packets
    only; the leader signal of pinned followers is received undelayed.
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
        _nonneg(o, "delay_min", self.delay_min)
        _nonneg(o, "delay_max", self.delay_max)
        if self.delay_max < self.delay_min:
            raise _fail(o, "delay_max", "must be >= delay_min")
        _positive(o, "hold", self.hold)
        _positive(o, "jitter_mean", self.jitter_mean)
        _nonneg(o, "drop_prob", self.drop_prob)
        if self.drop_prob >= 1:
            raise _fail(o, "drop_prob", "must be < 1")
        levels = _tuple_of_floats(o, "markov_levels", self.markov_levels)
        object.__setattr__(self, "markov_levels", levels)
        if any(v < 0 for v in levels) or len(levels) < 1:
            raise _fail(o, "markov_levels", "need >= 1 non-negative delays")
        if self.model == "markov" and max(levels) > self.delay_max:
            raise _fail(o, "markov_levels", "levels must be <= delay_max")
        rows = tuple(
            _tuple_of_floats(o, "markov_transition", r) for r in self.markov_transition
        )
        object.__setattr__(self, "markov_transition", rows)
        if len(rows) != len(levels) or any(len(r) != len(levels) for r in rows):
            raise _fail(o, "markov_transition", "must be square with one row per level")
        for r in rows:
            if any(p < 0 for p in r) or abs(sum(r) - 1.0) > 1e-9:
                raise _fail(
                    o, "markov_transition", "rows must be probabilities summing to 1"
                )
        if not isinstance(self.message_dim, int) or not 0 <= self.message_dim <= 8:
            raise _fail(o, "message_dim", "must be an int in 0..8")
        _positive(o, "message_scale", self.message_scale)


# -------------------------------------------------------------------- simulation
@dataclass(frozen=True, slots=True, kw_only=True)
class SimConfig:
    """Integration, limits and episode settings (method-spec 6)."""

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
        _positive(o, "dt", self.dt)
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise _fail(o, "substeps", f"must be an int >= 1, got {self.substeps!r}")
        _positive(o, "horizon", self.horizon)
        if self.horizon < self.dt * self.substeps:
            raise _fail(o, "horizon", "shorter than one environment step")
        _nonneg(o, "state_delay_max", self.state_delay_max)
        _positive(o, "u_max", self.u_max)
        _positive(o, "state_bound", self.state_bound)
        _nonneg(o, "noise_std", self.noise_std)
        _nonneg(o, "x0_std", self.x0_std)
        _nonneg(o, "delay_spread", self.delay_spread)
        if self.delay_spread >= 1:
            raise _fail(o, "delay_spread", "must be < 1")
        _positive(o, "obs_clip", self.obs_clip)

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

        r_j = -\left(\varepsilon_j^2 + \lambda_c \sum_k a_{jk}(y_j - y_k)^2
               + \lambda_u u_j^2 + \lambda_\Delta (\Delta u_j)^2\right)

    with :math:`u_j` in physical units (method-spec 2.5 defaults).
    """

    lambda_c: float = 0.5
    lambda_u: float = 1e-3
    lambda_du: float = 1e-2
    reward_clip: float = 1e4

    def __post_init__(self) -> None:
        for name in ("lambda_c", "lambda_u", "lambda_du"):
            _nonneg("RewardConfig", name, getattr(self, name))
        _positive("RewardConfig", "reward_clip", self.reward_clip)


# ----------------------------------------------------------------------- scenario
@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    """A complete, validated scenario: plant, designer's knowledge, graph, leader."""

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
        object.__setattr__(self, "agents", tuple(self.agents))
        object.__setattr__(self, "nominal", tuple(self.nominal))
        n = len(self.agents)
        if n == 0:
            raise _fail(o, "agents", "needs at least one follower")
        if len(self.nominal) != n:
            raise _fail(
                o, "nominal", f"length {len(self.nominal)} != number of agents {n}"
            )
        if self.graph.size != n:
            raise _fail(
                o, "graph", f"graph has {self.graph.size} followers, agents has {n}"
            )
        names = [a.name for a in self.agents]
        if len(set(names)) != n:
            raise _fail(o, "agents", "agent names must be unique")
        for a, nom in zip(self.agents, self.nominal, strict=True):
            if nom.order != a.order:
                raise _fail(
                    o, "nominal", f"{a.name}: nominal order {nom.order} != {a.order}"
                )
            if nom.kind != a.kind:
                raise _fail(
                    o, "nominal", f"{a.name}: nominal kind {nom.kind} != {a.kind}"
                )
            too_long = [d for d in a.delays if d > self.sim.state_delay_max + 1e-12]
            if too_long:
                raise _fail(
                    o,
                    "agents",
                    f"{a.name}.delays {a.delays} exceed sim.state_delay_max "
                    f"{self.sim.state_delay_max}",
                )
        from masenv.graph import unreachable as _unreachable  # graph imports config

        unreachable = _unreachable(self.graph.adjacency, self.graph.pinning)
        if unreachable:
            who = ", ".join(f"follower_{j} ({names[j]})" for j in unreachable)
            raise _fail(o, "graph", f"the leader does not reach: {who}")
        if self.comm.model != "none" and self.comm.delay_max < self.sim.dt:
            raise _fail(o, "comm", "delay_max must be >= sim.dt for a delayed model")

    @property
    def size(self) -> int:
        """Number of followers N."""
        return len(self.agents)

    def replace(self, **changes: Any) -> Scenario:
        """Return a copy with top-level fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------- overrides
_FLAT_SECTIONS = ("sim", "reward", "comm", "leader")


def apply_overrides(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """Apply keyword overrides to a scenario.

    Keys are either top-level :class:`Scenario` fields (``agents``, ``graph``, ``sim``,
    ...) or a field of exactly one of the ``sim``, ``reward``, ``comm`` and ``leader``
    sections, e.g. ``substeps=1`` or ``noise_std=1e-3``. Unknown keys raise
    :class:`TypeError` naming the key.
    """
    top: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {s: {} for s in _FLAT_SECTIONS}
    top_names = {f.name for f in fields(Scenario)}
    for key, value in overrides.items():
        if key in top_names:
            top[key] = value
            continue
        owners = [
            s for s in _FLAT_SECTIONS if key in _field_names(getattr(scenario, s))
        ]
        if len(owners) != 1:
            raise TypeError(f"unknown scenario override {key!r}")
        sections[owners[0]][key] = value
    for s, changes in sections.items():
        if changes:
            base = top.get(s, getattr(scenario, s))
            top[s] = dataclasses.replace(base, **changes)
    return dataclasses.replace(scenario, **top) if top else scenario


def _field_names(obj: Any) -> set[str]:
    return {f.name for f in fields(obj)}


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


def _decode(obj: Any) -> Any:
    if isinstance(obj, dict):
        name = obj.get("__type__")
        if name not in _CLASSES:
            raise ValueError(f"unknown config type {name!r}")
        cls = _CLASSES[name]
        known = _field_names_cls(cls)
        extra = set(obj) - known - {"__type__"}
        if extra:
            raise TypeError(f"{name}: unknown field(s) {sorted(extra)}")
        kwargs = {k: _decode(v) for k, v in obj.items() if k != "__type__"}
        return cls(**kwargs)
    if isinstance(obj, list):
        return tuple(_decode(v) for v in obj)
    return obj


def _field_names_cls(cls: type) -> set[str]:
    return {f.name for f in fields(cls)}


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """Encode a scenario as plain JSON-compatible data (lossless)."""
    encoded = _encode(scenario)
    assert isinstance(encoded, dict)
    return encoded


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Decode :func:`scenario_to_dict` output; unknown fields raise ``TypeError``."""
    out = _decode(dict(data))
    if not isinstance(out, Scenario):
        raise ValueError("data does not encode a Scenario")
    return out


def scenario_to_json(scenario: Scenario, indent: int | None = 1) -> str:
    """Serialise a scenario to JSON text."""
    return json.dumps(scenario_to_dict(scenario), indent=indent)


def scenario_from_json(text: str) -> Scenario:
    """Parse :func:`scenario_to_json` output."""
    return scenario_from_dict(json.loads(text))
