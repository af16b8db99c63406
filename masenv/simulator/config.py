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
Each range is a module constant below with the reason next to it. In short: state
-like magnitudes (states, outputs, amplitudes, bounds, ``u_max``) are at most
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
import itertools
import json
import math
import re
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np

from masenv.simulator.graph import unreachable as graph_unreachable
from masenv.simulator.validation import (
    check_bool,
    check_int,
    check_real,
    format_range,
)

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
    "MAX_TIME",
    "MAX_WEIGHT",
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
#: Communication (packet delivery) models, docs/model.md §5.2.
COMM_MODELS: tuple[str, ...] = ("none", "uniform", "jitter", "markov")
#: Agent types used for the one-hot feature in observations (default scenario, 2.2).
AGENT_KINDS: tuple[str, ...] = ("ugv", "wmr", "quad")

MAX_ORDER = 4
MAX_PI_OPERATORS = 16


# ------------------------------------------------------------------------ ranges
class Range(NamedTuple):
    """An allowed interval of a numeric field (``None``: unbounded side)."""

    lo: float | None
    hi: float | None
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""

    def __str__(self) -> str:
        return format_range(self.lo, self.hi, self.lo_open, self.hi_open, self.unit)


#: Largest state-like magnitude (states, outputs, offsets, amplitudes, u_max, bounds).
#: The reward and every controller square such values (errors, consensus terms,
#: u^2): at 1e6 a square is 1e12, far inside float64 even after weighting and
#: summing over 1024 agents; observations are float32 (7 digits), which still
#: resolves 0.1 at 1e6. The paper's states are O(1) m, m/s, rad.
MAX_MAGNITUDE = 1e6
#: Largest dimensionless weight (graph and reward weights, actuator slopes, PI
#: weights, hysteresis rates): observations carry graph weights as float32 entries
#: and the reward multiplies squared output differences (up to (2e6)^2) by them:
#: 4e15 at most per edge, far from the float64 overflow (1.8e308).
MAX_WEIGHT = 1e3
#: Largest angular frequency (rad/s) of a leader, disturbance or gap drift: 1.6 kHz,
#: far above the agents' dynamics (fastest pole 6.7 rad/s); it keeps A w^2 of the
#: leader's second derivative at most 1e14. A scenario also requires every
#: frequency to lie below the Nyquist frequency pi / dt of its plant step.
MAX_FREQ = 1e4
#: Longest time (s): horizons, start times, hold and rise times. One day of simulated
#: time is 4.3e7 plant steps at the paper's 2 ms; longer runs are several episodes.
MAX_TIME = 86_400.0
#: Longest state or link delay (s): 25 times the paper's largest delay (0.4 s).
MAX_DELAY = 10.0
#: Plant step range (s). Lower end 10 us, 200 times finer than the paper's 2 ms
#: (finer steps only lengthen the delay rings, see MAX_HISTORY_SLOTS). Upper end
#: 0.1 s: RK4 must resolve the fastest pole of the paper's agents (1/T_theta =
#: 6.7 1/s): dt |lambda| = 0.67, well inside RK4's stability limit 2.79.
DT_RANGE = (1e-5, 0.1)
#: Longest delay ring in plant steps (delay / dt): 65536 slots, e.g. a 0.65 s delay
#: window at the finest dt, 131 s at the paper's 2 ms. Rings are allocated per env.
MAX_HISTORY_SLOTS = 2**16
#: Most float64 entries of one env's delay ring or packet buffers (slots x agents x
#: states): 2^22 entries = 32 MiB per env. The default scenario needs 3795.
MAX_BUFFER_ENTRIES = 2**22
#: Most followers in a scenario (the graph is stored as an N x N table).
MAX_AGENTS = 1024
#: Deepest nesting of arrays and objects in a scenario JSON text. The deepest
#: scenario document nests 6 levels (scenario > agents > agent > actuator > list
#: > list); the decoder recurses per level, so far deeper text is refused before
#: it is parsed rather than exhausting the interpreter's recursion limit.
MAX_JSON_DEPTH = 32
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_JSON_OPEN = np.frombuffer(b"[{", dtype=np.uint8)
_JSON_CLOSE = np.frombuffer(b"]}", dtype=np.uint8)
#: Most plant steps per env step.
MAX_SUBSTEPS = 10_000
#: Most message entries per action.
MAX_MESSAGE_DIM = 8
#: Most sinusoids in a leader, most components of one noise band, most Markov levels.
MAX_LEADER_COMPONENTS = 64
MAX_NOISE_COMPONENTS = 256
MAX_MARKOV_LEVELS = 16
#: Largest phase magnitude (rad); beyond it float64 angles lose their digits.
MAX_PHASE = 1e3
#: Largest reward clip: costs beyond 1e12 only arise from diverging states, and
#: RL buffers store rewards as float32.
MAX_REWARD_CLIP = 1e12
#: Largest ramp slope (output units per second): the reference then stays below
#: 1e3 * MAX_TIME ~ 1e8 over any horizon, finite in float32 observations.
MAX_SLOPE = 1e3

MAGNITUDE = Range(-MAX_MAGNITUDE, MAX_MAGNITUDE)
POSITIVE_MAGNITUDE = Range(0.0, MAX_MAGNITUDE, lo_open=True)
NONNEG_MAGNITUDE = Range(0.0, MAX_MAGNITUDE)
WEIGHT = Range(0.0, MAX_WEIGHT)
POSITIVE_WEIGHT = Range(0.0, MAX_WEIGHT, lo_open=True)
SIGNED_WEIGHT = Range(-MAX_WEIGHT, MAX_WEIGHT)
FREQ = Range(0.0, MAX_FREQ, unit="rad/s")
POSITIVE_FREQ = Range(0.0, MAX_FREQ, lo_open=True, unit="rad/s")
PHASE = Range(-MAX_PHASE, MAX_PHASE, unit="rad")
DELAY = Range(0.0, MAX_DELAY, unit="s")
POSITIVE_DELAY = Range(0.0, MAX_DELAY, lo_open=True, unit="s")
TIME = Range(0.0, MAX_TIME, unit="s")
POSITIVE_TIME = Range(0.0, MAX_TIME, lo_open=True, unit="s")
FRACTION = Range(0.0, 1.0, hi_open=True)
PROBABILITY = Range(0.0, 1.0)


# ----------------------------------------------------------------------- helpers
def _fail(owner: str, name: str, problem: str) -> ValueError:
    return ValueError(f"{owner}.{name}: {problem}")


def _real(owner: str, name: str, value: Any, rng: Range) -> float:
    return check_real(
        value,
        f"{owner}.{name}",
        rng.lo,
        rng.hi,
        lo_open=rng.lo_open,
        hi_open=rng.hi_open,
        unit=rng.unit,
    )


def _set_real(obj: Any, owner: str, name: str, rng: Range) -> float:
    """Check field ``name`` of ``obj`` against ``rng`` and store it as a float."""
    value = _real(owner, name, getattr(obj, name), rng)
    object.__setattr__(obj, name, value)
    return value


def _set_int(obj: Any, owner: str, name: str, lo: int, hi: int) -> int:
    value = check_int(getattr(obj, name), f"{owner}.{name}", lo, hi)
    object.__setattr__(obj, name, value)
    return value


def _set_bool(obj: Any, owner: str, name: str) -> bool:
    value = check_bool(getattr(obj, name), f"{owner}.{name}")
    object.__setattr__(obj, name, value)
    return value


def _check_str(owner: str, name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise TypeError(
            f"{owner}.{name}: expected a string, got {type(value).__name__}"
        )
    return value


def _choice(owner: str, name: str, value: Any, options: tuple[str, ...]) -> None:
    _check_str(owner, name, value)
    if value not in options:
        raise _fail(owner, name, f"unknown value {value!r}; expected one of {options}")


def _sequence(owner: str, name: str, value: Any, what: str) -> list[Any]:
    """``value`` as a list if it is a sequence (never a string or a mapping)."""
    if isinstance(value, np.ndarray):
        if value.ndim == 0:
            raise TypeError(f"{owner}.{name}: expected a sequence of {what}")
        return list(value)
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise TypeError(
            f"{owner}.{name}: expected a sequence of {what}, got {type(value).__name__}"
        )
    return list(value)


def _real_tuple(
    owner: str,
    name: str,
    value: Any,
    rng: Range,
    min_len: int = 0,
    max_len: int | None = None,
) -> tuple[float, ...]:
    items = _sequence(owner, name, value, "numbers")
    if len(items) < min_len or (max_len is not None and len(items) > max_len):
        bound = f"{min_len}..{max_len}" if max_len is not None else f">= {min_len}"
        raise _fail(owner, name, f"needs {bound} values, got {len(items)}")
    if all(type(v) is float for v in items) and _inside(items, rng):
        return tuple(items)  # fast path (large graphs): plain floats, all in range
    return tuple(_real(owner, f"{name}[{k}]", v, rng) for k, v in enumerate(items))


def _inside(items: list[float], rng: Range) -> bool:
    """Whether every float of ``items`` is finite and inside ``rng`` (vectorised)."""
    arr = np.asarray(items, dtype=np.float64)
    ok = np.isfinite(arr)
    if rng.lo is not None:
        ok &= arr > rng.lo if rng.lo_open else arr >= rng.lo
    if rng.hi is not None:
        ok &= arr < rng.hi if rng.hi_open else arr <= rng.hi
    return bool(ok.all())


def _set_real_tuple(
    obj: Any,
    owner: str,
    name: str,
    rng: Range,
    min_len: int = 0,
    max_len: int | None = None,
) -> tuple[float, ...]:
    value = _real_tuple(owner, name, getattr(obj, name), rng, min_len, max_len)
    object.__setattr__(obj, name, value)
    return value


def _instances(owner: str, name: str, value: Any, cls: type) -> tuple[Any, ...]:
    items = tuple(_sequence(owner, name, value, cls.__name__))
    for k, item in enumerate(items):
        if not isinstance(item, cls):
            raise TypeError(
                f"{owner}.{name}[{k}]: expected {cls.__name__}, "
                f"got {type(item).__name__}"
            )
    return items


def _instance(owner: str, name: str, value: Any, cls: type) -> None:
    if not isinstance(value, cls):
        raise TypeError(
            f"{owner}.{name}: expected {cls.__name__}, got {type(value).__name__}"
        )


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


# --------------------------------------------------------------------------- agents
@dataclass(frozen=True, slots=True, kw_only=True)
class Term:
    r"""One additive term of a drift nonlinearity f_{j,i}.

    .. math::

        \mathrm{term} = c \, g_1(x_{j,s_1}(t - d_1 \tau_{j,s_1}))
                        \, g_2(x_{j,s_2}(t - d_2 \tau_{j,s_2}))

    with :math:`g \in` :data:`TERM_KINDS` and :math:`d \in \{0, 1\}` the ``delayed``
    flags. ``kind2=None`` means no second factor. States are 1-based as in eq. (1).
    ``|coef| <= MAX_MAGNITUDE``.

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
        o = "Term"
        _set_real(self, o, "coef", MAGNITUDE)
        _choice(o, "kind", self.kind, TERM_KINDS)
        if self.kind2 is not None:
            _choice(o, "kind2", self.kind2, TERM_KINDS)
        _set_int(self, o, "state", 1, MAX_ORDER)
        _set_int(self, o, "state2", 1, MAX_ORDER)
        _set_bool(self, o, "delayed")
        _set_bool(self, o, "delayed2")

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
        o = "Sinusoid"
        _set_int(self, o, "state", 1, MAX_ORDER)
        _set_real(self, o, "amplitude", MAGNITUDE)
        _set_real(self, o, "freq", FREQ)
        _set_real(self, o, "phase", PHASE)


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
        o = "NoiseBand"
        _set_int(self, o, "state", 1, MAX_ORDER)
        _set_real(self, o, "std", NONNEG_MAGNITUDE)
        _set_real(self, o, "freq_max", POSITIVE_FREQ)
        _set_int(self, o, "components", 1, MAX_NOISE_COMPONENTS)


@dataclass(frozen=True, slots=True, kw_only=True)
class ActuatorConfig:
    r"""Actuator nonlinearity between command u and output w (docs/model.md §3).

    * ``none``: w = u.
    * ``backlash``: classic backlash with slope ``slope`` and crossings
      ``gap_right`` >= 0 >= ``gap_left``, exact discrete update once per plant step.
    * ``pi``: Prandtl-Ishlinskii, :math:`w = p_0 v + \sum_i p_i F_{r_i}[v]`,
      :math:`v = u - c`, play states starting at 0.
    * ``hysteresis``: backlash-like hysteresis of Su et al. (2000),
      :math:`\dot w = \alpha |\dot u| (c u - w) + B_1 \dot u` with :math:`c > B_1`
      (their condition for a backlash-like loop), solved exactly per plant step.

    ``gap_drift`` / ``gap_drift_freq`` let the backlash gaps breathe slowly: the
    update of plant step k (from :math:`t_k = k\,dt` to :math:`t_{k+1}`) uses

    .. math::

        B(t_k) = B \, (1 + \text{gap\_drift} \sin(\text{gap\_drift\_freq}\; t_k)).

    Ranges: slope and weights in (0, MAX_WEIGHT]; gaps, ``w0``, thresholds and the
    PI centre within MAX_MAGNITUDE; ``gap_drift`` in [0, 1) so the gaps keep their
    sign; frequencies in FREQ.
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
        _set_real(self, o, "slope", POSITIVE_WEIGHT)
        _set_real(self, o, "gap_right", MAGNITUDE)
        _set_real(self, o, "gap_left", MAGNITUDE)
        if self.kind == "backlash":
            if self.gap_right < 0:
                raise _fail(o, "gap_right", f"must be >= 0, got {self.gap_right!r}")
            if self.gap_left > 0:
                raise _fail(o, "gap_left", f"must be <= 0, got {self.gap_left!r}")
        _set_real(self, o, "w0", MAGNITUDE)
        _set_real(self, o, "gap_drift", FRACTION)
        _set_real(self, o, "gap_drift_freq", FREQ)
        _set_real(self, o, "pi_p0", WEIGHT)
        weights = _set_real_tuple(
            self, o, "pi_weights", WEIGHT, max_len=MAX_PI_OPERATORS
        )
        thresholds = _set_real_tuple(
            self, o, "pi_thresholds", POSITIVE_MAGNITUDE, max_len=MAX_PI_OPERATORS
        )
        _set_real(self, o, "pi_center", MAGNITUDE)
        # The compiler packs the play operators of every agent whatever its kind,
        # so the pairing of weights and thresholds is checked for every kind.
        if len(weights) != len(thresholds):
            raise _fail(
                o,
                "pi_weights",
                f"length {len(weights)} != len(pi_thresholds) {len(thresholds)}",
            )
        if self.kind == "pi":
            if not weights:
                raise _fail(
                    o, "pi_weights", f"need 1..{MAX_PI_OPERATORS} play operators"
                )
            if any(b <= a for a, b in itertools.pairwise(thresholds)):
                raise _fail(o, "pi_thresholds", "must be strictly increasing")
        _set_real(self, o, "hyst_alpha", POSITIVE_WEIGHT)
        _set_real(self, o, "hyst_c", POSITIVE_WEIGHT)
        _set_real(self, o, "hyst_b1", SIGNED_WEIGHT)
        if self.kind == "hysteresis" and not self.hyst_c > self.hyst_b1:
            raise _fail(
                o,
                "hyst_b1",
                f"must be < hyst_c = {self.hyst_c!r} (Su et al.'s condition for a "
                f"backlash-like loop), got {self.hyst_b1!r}",
            )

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
    """One follower of eq. (1): the true plant, hidden from every controller.

    Ranges: ``gain`` in (0, MAX_MAGNITUDE]; ``delays`` in [0, MAX_DELAY] s (and at
    most ``sim.state_delay_max``, checked by :class:`Scenario`); ``x0`` within
    MAX_MAGNITUDE.
    """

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
        o = "AgentConfig"
        if not _check_str(o, "name", self.name):
            raise _fail(o, "name", "must not be empty")
        _choice(o, "kind", self.kind, AGENT_KINDS)
        n = _set_int(self, o, "order", 1, MAX_ORDER)
        _set_real(self, o, "gain", POSITIVE_MAGNITUDE)
        rows = _sequence(o, "drift", self.drift, "equations (sequences of Term)")
        if len(rows) != n:
            raise _fail(
                o, "drift", f"needs {n} equations (one per state), got {len(rows)}"
            )
        drift = tuple(
            _instances(o, f"drift[{i}]", eq, Term) for i, eq in enumerate(rows)
        )
        object.__setattr__(self, "drift", drift)
        for i, eq in enumerate(drift, start=1):
            for term in eq:
                if term.max_state > i:
                    raise _fail(
                        o,
                        "drift",
                        f"f_{i} reads x_{term.max_state}: strict-feedback form allows "
                        f"only x_1..x_{i}",
                    )
        delays = _set_real_tuple(self, o, "delays", DELAY)
        if len(delays) != n:
            raise _fail(
                o, "delays", f"needs {n} values (one per state), got {len(delays)}"
            )
        x0 = _set_real_tuple(self, o, "x0", MAGNITUDE)
        if len(x0) != n:
            raise _fail(o, "x0", f"needs {n} values, got {len(x0)}")
        _instance(o, "actuator", self.actuator, ActuatorConfig)
        for name, cls in (("disturbances", Sinusoid), ("noise", NoiseBand)):
            comps = _instances(o, name, getattr(self, name), cls)
            object.__setattr__(self, name, comps)
            for k, comp in enumerate(comps):
                if comp.state > n:
                    raise _fail(
                        o, f"{name}[{k}].state", f"state {comp.state} > order {n}"
                    )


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
        o = "NominalAgent"
        _choice(o, "kind", self.kind, AGENT_KINDS)
        _set_int(self, o, "order", 1, MAX_ORDER)
        _set_real(self, o, "gain", POSITIVE_MAGNITUDE)
        _instance(o, "actuator", self.actuator, ActuatorConfig)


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
      the smooth step, blended over ``rise_time``).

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

    def active_freqs(self) -> tuple[float, ...]:
        """Frequencies the reference actually uses (sine: the first only)."""
        if self.kind == "sine":
            return self.freqs[:1]
        if self.kind == "multisine":
            return self.freqs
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
        if lead.kind in ("step", "ramp") and lead.rise_time < sim.dt:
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
