"""Configuration of the followers: drift terms, disturbances, actuators, agents.

:class:`AgentConfig` is one follower of eq. (1) (what the plant is);
:class:`NominalAgent` is what its designer knows about it. Re-exported by
:mod:`masenv.simulator.config`.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass, field

from masenv.simulator.config_fields import (
    ACTUATOR_KINDS,
    AGENT_KINDS,
    DELAY,
    FRACTION,
    FREQ,
    MAGNITUDE,
    MAX_NOISE_COMPONENTS,
    MAX_ORDER,
    MAX_PI_OPERATORS,
    NONNEG_MAGNITUDE,
    PHASE,
    POSITIVE_FREQ,
    POSITIVE_MAGNITUDE,
    POSITIVE_WEIGHT,
    SIGNED_WEIGHT,
    TERM_KINDS,
    WEIGHT,
    _check_str,
    _choice,
    _fail,
    _instance,
    _instances,
    _sequence,
    _set_bool,
    _set_int,
    _set_real,
    _set_real_tuple,
)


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
