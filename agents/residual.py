r"""Residual RL: a base controller inside the environment step, a learned correction.

:class:`ResidualCore` is a batched stepper
(:class:`masenv.simulator.stepper.BatchedStepper`)
for residual policy learning [1]_ [2]_: every RL step it runs the base controller
(the paper's ATCBAIC [3]_, or PID) at its design rate, once per 2 ms plant step, for
``period`` plant steps, and adds a residual held over the whole RL period:

.. math::

    u_j = \mathrm{sat}\left(u_{j,\mathrm{base}} + \beta_j a_{j,\mathrm{res}}\right),
    \qquad a_{j,\mathrm{res}} \in [-1, 1],

with the saturation applied in normalised units,
``clip(a_base[..., 0] + beta / u_max * a_res, -1, 1)``, before the actuator
(backlash). Messages of the base controller pass through unchanged. With
:math:`a_\mathrm{res} \equiv 0` the trajectory is bit-identical to the base
controller alone (:class:`agents.scripted.ScriptedPolicy` on a
:class:`~masenv.simulator.core.BatchedCore` at one plant step per env step).

:class:`HoldCore` is the same plant-rate loop without a base controller (the
action is the env's own action, held over the period): it reproduces
``BatchedCore`` at ``substeps = period`` and lets learned policies be sampled at the
plant rate, like the benchmark's scripted controllers.

Symbol table:

===============  =====================================  ===========  ==========
code             meaning                                shape        units
===============  =====================================  ===========  ==========
``a_res``        residual action                        (B, N)       [-1, 1]
``beta``         residual authority per agent           (N,)         command
``u_base``       base command / u_max (last plant step) (B, N)       1
``direction``    latched sign of the base command's     (B, N)       {-1, 0, 1}
                 last motion larger than the deadband
``e``            local consensus error from the obs,    (B, N)       [y]
                 :math:`B_j(y_j - y_r) + \sum_k a_{jk}(y_j - y_k)`
``P``            RL period in plant steps               scalar       steps
===============  =====================================  ===========  ==========

Residual observation (per agent): the environment observation at the end of the
period (:class:`masenv.simulator.layout.ObsLayout`) followed by the extras of
:attr:`ResidualConfig.obs_extras`, in :data:`OBS_EXTRAS` order:

==================  ==========================================================
extra               content (why a compensator needs it)
==================  ==========================================================
``u_base``          base command u_base / u_max at the end of the period (the
                    operating point of the actuator)
``du_base``         its change over the period / u_max (speed of the command)
``direction``       latched direction of the base command's motion (+1 / -1;
                    0 before the first move): backlash depends on the side of
                    the gap the gears engage, and the approximate inverse
                    under-compensates at every reversal by the missing gap
``consensus_error`` e / error_scale (what the base controller drives to zero)
``d_consensus``     change of e over the period / error_scale (its rate)
``dy``              own output change over the period / error_scale (velocity)
``dy_neighbours``   each neighbour slot's output change / error_scale
                    (neighbour velocities, to anticipate rather than lag)
``a_prev``          the residual held over the last period (makes the rate
                    penalty of the reward Markov; the filtered residual if
                    ``filter_tau > 0``)
==================  ==========================================================

All extras are computed from the observations and the base controller's own
commands; the residual never sees the true plant. There is no follower-index
one-hot: a shared policy tells agents apart by type (the ``kind`` one-hot of the
observation) and by their graph features, so one trained residual runs on any
scenario built from the same agent types (:mod:`agents.policy_input`).
:meth:`ResidualCore.entries` names every block (``dy_neighbours`` is per
neighbour slot).

References
----------
.. [1] T. Silver, K. Allen, J. Tenenbaum and L. Kaelbling, "Residual policy
   learning", arXiv:1812.06298, 2018.
.. [2] T. Johannink, S. Bahl, A. Nair et al., "Residual reinforcement learning for
   robot control", ICRA 2019, arXiv:1812.03201.
.. [3] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import controllers
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import Entry, ObsLayout
from masenv.simulator.leader import reference
from masenv.simulator.recorder import TrajectoryRecorder
from masenv.simulator.types import BoolArray, FloatArray

__all__ = [
    "BASE_CONTROLLERS",
    "DEFAULT_OBS_EXTRAS",
    "HOLD_KINDS",
    "OBS_EXTRAS",
    "REWARD_KINDS",
    "HoldCore",
    "PlantRecorder",
    "ResidualConfig",
    "ResidualCore",
    "plant_scenario",
    "rl_scenario",
]

#: Base controllers a residual can sit on (names of :func:`controllers.make`).
BASE_CONTROLLERS: tuple[str, ...] = ("atcbaic", "pid")
#: Every observation extra, in the order they are appended.
OBS_EXTRAS: tuple[str, ...] = (
    "u_base",
    "du_base",
    "direction",
    "consensus_error",
    "d_consensus",
    "dy",
    "dy_neighbours",
    "a_prev",
)
#: Default extras: all of them (see the module table for the reason of each).
DEFAULT_OBS_EXTRAS: tuple[str, ...] = OBS_EXTRAS
#: ``tracking``: mean over the period of ((y_j - y_r) / error_scale)^2 (the
#: benchmark's metric); ``env``: mean over the period of the scenario's reward.
REWARD_KINDS: tuple[str, ...] = ("tracking", "env")
#: How the residual is applied within the RL period (see ``ResidualConfig.hold``).
HOLD_KINDS: tuple[str, ...] = ("zoh", "ramp")


def _check_nonneg(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"ResidualConfig.{name}: expected a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"ResidualConfig.{name}: must be finite and >= 0, got {value}")


def _check_positive(name: str, value: float) -> None:
    _check_nonneg(name, value)
    if value <= 0:
        raise ValueError(f"ResidualConfig.{name}: must be > 0, got {value}")


@dataclass(frozen=True, slots=True, kw_only=True)
class ResidualConfig:
    r"""How the residual is combined with the base controller, observed and rewarded.

    Parameters
    ----------
    base : str
        Base controller, one of :data:`BASE_CONTROLLERS`. Default ``"atcbaic"``: the
        paper's controller, whose approximate backlash inverse is what the residual
        is meant to correct.
    base_options : dict
        Overrides of the base controller's parameter dataclass (as
        ``controllers.make(base, ctx, **base_options)``). Default: none (the
        controller's own defaults).
    beta : float, tuple of float or None
        Residual authority :math:`\beta_j` in command units (the units of the
        backlash gaps), one value for all agents or one per agent; ``None``
        derives it from the *identified* gaps (``beta_gap_factor``). Default 5.0
        (10 % of ``u_max``), from measurements on ``backlash-mismatch`` (issue 4
        notes): ATCBAIC's error there is a phase lag at the leader frequency
        (96-99 % of it is the 0.5 rad/s component; the backlash harmonics are
        1.5-3 mm), the loop rejects an additive input at that frequency by ~90 %,
        and the open-loop feed-forward that removes 85 % of the error needs
        amplitudes of 0.4-5.1 command units. A gap-sized authority (the rule
        below, 0.13-0.64) can only fix the reversals and left the error
        unchanged in training (17.3 -> 17.5 mm).
    beta_gap_factor : float
        With ``beta=None``, :math:`\beta_j = \text{factor} \cdot
        \max(|\hat B_{r,j}|, |\hat B_{l,j}|)`. Default 1.5: a wear-induced
        under-identification of the gap is the error to fix; in the
        ``backlash-mismatch`` scenario the true gap at the drift peak is
        1.6 x 1.2 / 0.85 = 2.26 identified gaps, i.e. the inverse misses 1.26
        identified gaps at each reversal, and 1.5 covers it with ~20 % margin
        for the slope error.
    beta_floor : float
        Lower bound of a derived :math:`\beta_j` (command units), for actuators
        without an identified gap. Default 0.1: the smallest paper gap (QUAD-A).
    period : int or None
        RL period in plant steps; ``None`` (default) takes the scenario's
        ``sim.substeps`` (10, i.e. a 20 ms RL period over 2 ms plant steps).
    engage_time : float
        Time (s) at which the residual engages. Before it the base controller
        runs alone: a reset of every env advances the plant and the base
        controller to this time (batched), so RL episodes span
        ``[engage_time, horizon]``; an env reset on its own (after a
        divergence) starts at t = 0 with its residual gated off (action
        ignored, reward 0) until ``engage_time``. Default 10 s: the residual is
        a steady-state compensator; ATCBAIC's adaptive transient (tracking errors
        up to 0.5 m in the first seconds) would otherwise outweigh the 1 cm
        steady-state errors by four orders of magnitude in the reward, and the
        benchmark scores only the second half of the 40 s horizon.
    obs_extras : tuple of str
        Observation extras (subset of :data:`OBS_EXTRAS`, any order; they are
        appended in :data:`OBS_EXTRAS` order). Default: all.
    direction_deadband : float
        A base-command change smaller than this (command units) does not flip the
        latched direction. Default 1e-4: the dead-band of the discrete backlash
        inverse (``controllers.inverse.EPS_INV``, method-spec 3.3 item 1).
    error_scale : float
        Scale of the error features and of the tracking reward (output units).
        Default 0.01 (1 cm): the order of ATCBAIC's steady-state RMS error on the
        paper scenario (3-25 mm), so the reward and the features are O(1); with
        the scenario reward (``eps^2``, eps ~ 1 cm) the command penalty
        ``lambda_u u^2`` would dominate instead.
    hold : str
        How the residual is applied over the RL period: ``"zoh"`` (default, held
        constant, the issue's definition) or ``"ramp"`` (linear from the previous
        residual to the new one over the period, reaching it at the last plant
        step: a causal first-order-hold that removes the 20 ms steps the base
        controller would otherwise react to).
    filter_tau : float
        Time constant (s) of a first-order low-pass filter between the held
        residual and the command, :math:`r_k = r_{k-1} + (1 - e^{-dt/\tau})
        (\beta a - r_{k-1})` every plant step; 0 (default) applies
        :math:`\beta a` directly. Default 1.0 s. The residuals that pay off here
        are slow feed-forwards (the base controller's phase lag at the leader
        frequency, 0.5 rad/s); the filter keeps the policy's step-to-step
        jitter and its exploration noise out of the command (total variation of
        u) at the cost of 27 deg of phase at 0.5 rad/s, which the policy leads.
        In training (same budget and seed) 1.0 s reached -38 % RMS at 1.45x TV
        where 0.2 s needed 2x TV for the same RMS. The filtered residual is the
        ``a_prev`` observation (in units of beta).
    reward : str
        One of :data:`REWARD_KINDS`. Default ``"tracking"``.
    team_weight : float
        Share of the team mean in each agent's tracking/env cost, in [0, 1]:
        ``(1 - w) cost_j + w mean_k cost_k``. A follower's residual also moves
        the followers downstream of it in the graph, so the own error alone
        rewards helping oneself at their expense. Default 0.7: the own error only
        (0) left the validation RMS unchanged with gamma 0.995; the team mean
        only (1) reduced it by 57 % but doubled UGV-A's error, the graph root.
    lambda_residual : float
        Penalty weight on :math:`a_\mathrm{res}^2`. Default 0 (the residual's size
        is already bounded by ``beta``).
    lambda_residual_rate : float
        Penalty weight on :math:`(a_\mathrm{res} - a_\mathrm{prev})^2` per RL
        step. Default 1.0: a full-scale jump costs as much as a 1 cm tracking
        error for one period, which keeps the total variation of u close to the
        base controller's (issue 4 bounds its increase by 50 %).
    lambda_tv : float
        Penalty weight per unit of total variation of the applied command over the
        period (command units), the benchmark's ``u_tv`` metric. Default 15: the
        base controllers' TV is ~0.025 per period and the tracking cost ~3, so a
        50 % TV increase costs ~0.2, about the gain of a 5 % RMS reduction; 50
        stopped learning (-15 % RMS), 0 let TV grow 4x.
    lambda_tv_relative : float
        Penalty weight on the period's total variation of u *relative to the base
        controller's own rate*: ``tv / tv_ref`` with ``tv_ref`` the base
        controller's TV per RL period of the same env and agent over the last
        ``tv_reference_time`` seconds of the warm-up. 1 means "as much TV as the
        base controller", so the penalty weighs every agent's TV increase
        relative to its own level, as the benchmark's per-agent TV(u) comparison
        does (base TV differs 10x between agents). Default 0.
    tv_reference_time : float
        Length (s) of the warm-up window that measures ``tv_ref``. Default 4 s:
        the end of the 10 s warm-up, after the adaptive transient (errors are
        down to a few cm by t = 6 s) and long enough to include reversals.
    tv_reference_floor : float
        Lower bound of ``tv_ref`` (command units per RL period), so an agent whose
        base command does not move is not penalised without bound. Default 1e-3:
        an order below the smallest base rate on the paper scenarios (~8e-3).
    """

    base: str = "atcbaic"
    base_options: dict[str, Any] = field(default_factory=dict)
    beta: float | tuple[float, ...] | None = 5.0
    beta_gap_factor: float = 1.5
    beta_floor: float = 0.1
    period: int | None = None
    engage_time: float = 10.0
    obs_extras: tuple[str, ...] = DEFAULT_OBS_EXTRAS
    direction_deadband: float = 1e-4
    error_scale: float = 0.01
    hold: str = "zoh"
    filter_tau: float = 1.0
    reward: str = "tracking"
    team_weight: float = 0.7
    lambda_residual: float = 0.0
    lambda_residual_rate: float = 1.0
    lambda_tv: float = 15.0
    lambda_tv_relative: float = 0.0
    tv_reference_time: float = 4.0
    tv_reference_floor: float = 1e-3

    def __post_init__(self) -> None:
        o = "ResidualConfig"
        if self.base not in BASE_CONTROLLERS:
            raise ValueError(
                f"{o}.base: unknown {self.base!r}; expected one of {BASE_CONTROLLERS}"
            )
        if not isinstance(self.base_options, Mapping):
            raise TypeError(f"{o}.base_options: expected a mapping")
        object.__setattr__(
            self,
            "base_options",
            {str(k): _tuples(v) for k, v in self.base_options.items()},
        )
        if self.beta is not None:
            if isinstance(self.beta, (list, tuple)):
                object.__setattr__(self, "beta", tuple(float(b) for b in self.beta))
                if not self.beta:
                    raise ValueError(f"{o}.beta: empty tuple")
                for b in self.beta:
                    _check_positive("beta", b)
            else:
                _check_positive("beta", self.beta)
        _check_positive("beta_gap_factor", self.beta_gap_factor)
        _check_positive("beta_floor", self.beta_floor)
        if self.period is not None and (
            isinstance(self.period, bool)
            or not isinstance(self.period, int)
            or self.period < 1
        ):
            raise ValueError(f"{o}.period: must be None or an int >= 1")
        _check_nonneg("engage_time", self.engage_time)
        extras = tuple(self.obs_extras)
        object.__setattr__(self, "obs_extras", extras)
        bad = [e for e in extras if e not in OBS_EXTRAS]
        if bad or len(set(extras)) != len(extras):
            raise ValueError(
                f"{o}.obs_extras: {extras} must be distinct names from {OBS_EXTRAS}"
            )
        _check_nonneg("direction_deadband", self.direction_deadband)
        _check_nonneg("filter_tau", self.filter_tau)
        _check_positive("error_scale", self.error_scale)
        if self.hold not in HOLD_KINDS:
            raise ValueError(f"{o}.hold: expected one of {HOLD_KINDS}")
        if self.reward not in REWARD_KINDS:
            raise ValueError(f"{o}.reward: expected one of {REWARD_KINDS}")
        _check_nonneg("team_weight", self.team_weight)
        if self.team_weight > 1:
            raise ValueError(f"{o}.team_weight: must be in [0, 1]")
        _check_nonneg("lambda_residual", self.lambda_residual)
        _check_nonneg("lambda_residual_rate", self.lambda_residual_rate)
        _check_nonneg("lambda_tv", self.lambda_tv)
        _check_nonneg("lambda_tv_relative", self.lambda_tv_relative)
        _check_nonneg("tv_reference_time", self.tv_reference_time)
        _check_positive("tv_reference_floor", self.tv_reference_floor)

    def betas(self, scenario: Scenario) -> FloatArray:
        """Residual authority of every agent (N,), command units."""
        n = scenario.size
        if isinstance(self.beta, tuple):
            if len(self.beta) != n:
                raise ValueError(
                    f"ResidualConfig.beta: {len(self.beta)} values for {n} agents"
                )
            return np.asarray(self.beta, dtype=np.float64)
        if self.beta is not None:
            return np.full(n, float(self.beta))
        out = np.empty(n)
        for j, nom in enumerate(scenario.nominal):
            act = nom.actuator
            gap = (
                max(abs(act.gap_right), abs(act.gap_left))
                if act.kind == "backlash"
                else 0.0
            )
            out[j] = max(self.beta_gap_factor * gap, self.beta_floor)
        return out

    def period_of(self, scenario: Scenario) -> int:
        """The RL period in plant steps for ``scenario``."""
        return scenario.sim.substeps if self.period is None else self.period

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible dict (tuples become lists)."""
        return {f.name: _jsonable(getattr(self, f.name)) for f in _fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ResidualConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``TypeError``."""
        known = {f.name for f in dataclasses.fields(cls)}
        extra = set(data) - known
        if extra:
            raise TypeError(f"ResidualConfig: unknown field(s) {sorted(extra)}")
        kwargs = {k: _tuples(v) for k, v in data.items()}
        if "base_options" in kwargs:
            kwargs["base_options"] = {
                k: _tuples(v) for k, v in dict(data["base_options"]).items()
            }
        return cls(**kwargs)


def _fields(obj: Any) -> tuple[dataclasses.Field[Any], ...]:
    return dataclasses.fields(obj)


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


def _tuples(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


# --------------------------------------------------------------------- scenarios
def rl_scenario(scenario: Scenario, period: int) -> Scenario:
    """The scenario seen at the RL rate: ``sim.substeps = period``."""
    return scenario.replace(sim=dataclasses.replace(scenario.sim, substeps=period))


def plant_scenario(scenario: Scenario) -> Scenario:
    """The scenario at the plant rate (``sim.substeps = 1``): the controllers' rate."""
    return rl_scenario(scenario, 1)


# ---------------------------------------------------------------------- recorder
#: Plant-rate samples of y, u and w (the simulator's one trajectory recorder).
PlantRecorder = TrajectoryRecorder


# ------------------------------------------------------------------ base stepper
class _PlantRateStepper:
    """A plant-rate core stepped ``period`` times per RL step (shared plumbing)."""

    def __init__(self, scenario: Scenario, num_envs: int, period: int) -> None:
        if isinstance(period, bool) or not isinstance(period, int) or period < 1:
            raise ValueError(f"period must be an int >= 1, got {period!r}")
        self.period = period
        self.scenario = rl_scenario(scenario, period)
        self.plant = plant_scenario(scenario)
        self.core = BatchedCore(self.plant, num_envs)
        self.num_envs = num_envs
        self.layout: ObsLayout = self.core.layout
        self.recorder: PlantRecorder | None = None

    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        return self.core.n_agents

    @property
    def max_steps(self) -> int:
        """RL steps per episode (the scenario horizon over the RL period)."""
        return self.scenario.sim.max_steps

    @property
    def x(self) -> FloatArray:
        """True plant states (B, N, n)."""
        return self.core.x

    @property
    def u(self) -> FloatArray:
        """Commands applied at the last plant step (B, N), physical units."""
        return self.core.u

    @property
    def w(self) -> FloatArray:
        """Actuator outputs (B, N)."""
        return self.core.w

    @property
    def t(self) -> FloatArray:
        """Simulated time (B,)."""
        return self.core.t

    @property
    def diverged(self) -> BoolArray:
        """Diverged envs (B,)."""
        return self.core.diverged

    def start_recording(self, n_steps: int) -> PlantRecorder:
        """Record y, u, w from the next full :meth:`reset` on.

        The recorder takes the sample right after the reset, every warm-up plant
        step (residual stepper) and every plant step of the next ``n_steps`` RL
        steps.
        """
        rec = PlantRecorder(
            self.num_envs,
            self.n_agents,
            n_steps * self.period + self._warmup_plant_steps() + 1,
        )
        self.recorder = rec
        return rec

    def _warmup_plant_steps(self) -> int:
        return 0


class HoldCore(_PlantRateStepper):
    """The env's own action held over ``period`` plant steps of a plant-rate core.

    The states and observations equal those of ``BatchedCore`` at
    ``substeps = period`` (tested); the reward is the mean of the plant-step
    rewards over the period. Used to sample learned (non-residual) policies at the
    plant rate.

    Parameters
    ----------
    scenario : Scenario
        Scenario (its ``substeps`` is the default period).
    num_envs : int, default 1
        B.
    period : int, optional
        Plant steps per RL step (default: ``scenario.sim.substeps``).
    """

    def __init__(
        self, scenario: Scenario, num_envs: int = 1, period: int | None = None
    ) -> None:
        super().__init__(
            scenario, num_envs, scenario.sim.substeps if period is None else period
        )

    @property
    def action_dim(self) -> int:
        """Command plus message."""
        return self.core.action_dim

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Bounds of the environment observation."""
        return self.layout.bounds(self.scenario)

    def entries(self) -> tuple[Entry, ...]:
        """Named blocks of the observation (the environment's)."""
        return self.layout.entries()

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs (see :meth:`masenv.simulator.core.BatchedCore.reset`)."""
        obs = self.core.reset(seeds, envs)
        if envs is None and self.recorder is not None:
            self.recorder.record(self.core)
        return obs

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Hold ``actions`` (B, N, 1 + message_dim) for ``period`` plant steps."""
        acts = np.ascontiguousarray(actions, dtype=np.float64)
        total = np.zeros((self.num_envs, self.n_agents))
        obs = self.core.obs
        for _ in range(self.period):
            obs, rew, _ = self.core.step(acts)
            total += rew
            if self.recorder is not None:
                self.recorder.record(self.core)
        return obs, total / self.period, self.core.diverged


class ResidualCore(_PlantRateStepper):
    """Base controller at the plant rate plus a residual held over the RL period.

    Parameters
    ----------
    scenario : Scenario
        Scenario (any ``substeps``: the plant core runs at one plant step per
        controller tick; the RL period is ``config.period`` or the scenario's
        ``substeps``).
    num_envs : int, default 1
        B.
    config : ResidualConfig, optional
        Combination, observation and reward settings.

    Attributes
    ----------
    controller : Controller
        The base controller (built from the plant-rate scenario's
        :class:`~controllers.base.ControlContext`, never from the true plant).
    beta : ndarray, shape (N,)
        Residual authority per agent (command units).
    core : BatchedCore
        The plant-rate simulator.
    """

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int = 1,
        config: ResidualConfig | None = None,
    ) -> None:
        cfg = ResidualConfig() if config is None else config
        super().__init__(scenario, num_envs, cfg.period_of(scenario))
        self.config = cfg
        if self.max_steps < 1:
            raise ValueError(
                f"ResidualConfig.engage_time {cfg.engage_time} s leaves no RL step "
                f"before the horizon {self.scenario.sim.horizon} s"
            )
        ctx = controllers.ControlContext.from_scenario(self.plant)
        self.controller = controllers.make(cfg.base, ctx, **cfg.base_options)
        if not hasattr(self.controller, "reset_envs"):
            raise TypeError(f"base controller {cfg.base!r} has no reset_envs()")
        self.beta = cfg.betas(self.plant)
        u_max = self.plant.sim.u_max
        self._u_max = u_max
        self._scale = self.beta / u_max
        lay = self.layout
        deg = lay.max_in_degree
        self._nb_w = np.array([lay.neighbour(s) for s in range(deg)], dtype=np.int64)
        self._nb_y = self._nb_w + 1
        self._extras = tuple(e for e in OBS_EXTRAS if e in cfg.obs_extras)
        self._clip = self.plant.sim.obs_clip
        b, n = num_envs, self.n_agents
        self._obs64 = np.zeros((b, n, lay.size))
        self._u_base = np.zeros((b, n))
        self._u_base_start = np.zeros((b, n))
        self._direction = np.zeros((b, n))
        self._e = np.zeros((b, n))
        self._e_prev = np.zeros((b, n))
        self._y_prev = np.zeros((b, n))
        self._nb_prev = np.zeros((b, n, deg))
        self._a_prev = np.zeros((b, n))
        self._feat = np.zeros((b, n, lay.size + self.n_extras), dtype=np.float32)
        self._reward_clip = self.plant.reward.reward_clip
        self._tv_ref = np.full((b, n), cfg.tv_reference_floor)
        self._r = np.zeros((b, n))  # filtered residual, normalised command units
        self._filter_gain = (
            -math.expm1(-self.plant.sim.dt / cfg.filter_tau)
            if cfg.filter_tau > 0
            else 0.0
        )

    # ------------------------------------------------------------------ spaces
    @property
    def engage_steps(self) -> int:
        """Plant steps of base-controller-only warm-up before the residual engages."""
        return round(self.config.engage_time / self.plant.sim.dt)

    @property
    def max_steps(self) -> int:
        """RL steps of one episode: from ``engage_time`` to the horizon."""
        return self.scenario.sim.max_steps - math.ceil(self.engage_steps / self.period)

    @property
    def n_extras(self) -> int:
        """Number of observation extras per agent."""
        return sum(self._width(e) for e in self._extras)

    def _width(self, extra: str) -> int:
        return self.layout.max_in_degree if extra == "dy_neighbours" else 1

    def entries(self) -> tuple[Entry, ...]:
        """Named blocks: the environment's, then the extras (in observation order)."""
        out = list(self.layout.entries())
        pos = self.layout.size
        for e in self._extras:
            if e == "dy_neighbours":
                out.append(Entry(e, pos, 1, self.layout.max_in_degree))
            else:
                out.append(Entry(e, pos, 1))
            pos += self._width(e)
        return tuple(out)

    @property
    def action_dim(self) -> int:
        """One residual channel per agent (the command)."""
        return 1

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Environment bounds followed by the bounds of the extras."""
        lo, hi = self.layout.bounds(self.scenario)
        ext_lo, ext_hi = [], []
        c = self._clip
        for e in self._extras:
            width = self._width(e)
            bound = {
                "u_base": 1.0,
                "du_base": 2.0,
                "direction": 1.0,
                "a_prev": 1.0,
            }.get(e, c)
            ext_lo += [-bound] * width
            ext_hi += [bound] * width
        return np.concatenate([lo, ext_lo]), np.concatenate([hi, ext_hi])

    def extra_names(self) -> list[str]:
        """Names of the extra observation entries (for tables and plots)."""
        out: list[str] = []
        for e in self._extras:
            if e == "dy_neighbours":
                out += [f"dy_nb{s}" for s in range(self.layout.max_in_degree)]
            else:
                out.append(e)
        return out

    # -------------------------------------------------------------- features
    def _consensus_error(self, obs: np.ndarray) -> FloatArray:
        lay = self.layout
        y = obs[..., lay.Y]
        e = obs[..., lay.LEADER_WEIGHT] * (y - obs[..., lay.Y_REF])
        if self._nb_w.size:
            w = obs[..., self._nb_w]
            e = e + (w * (y[..., None] - obs[..., self._nb_y])).sum(axis=-1)
        return np.asarray(e, dtype=np.float64)

    def _features(self, obs64: np.ndarray, idx: np.ndarray | slice) -> None:
        """Write the observation + extras of envs ``idx`` into ``self._feat``."""
        lay = self.layout
        s = self.config.error_scale
        c = self._clip
        parts: list[np.ndarray] = [obs64[idx]]
        for e in self._extras:
            if e == "u_base":
                parts.append(self._u_base[idx][..., None])
            elif e == "du_base":
                parts.append((self._u_base[idx] - self._u_base_start[idx])[..., None])
            elif e == "direction":
                parts.append(self._direction[idx][..., None])
            elif e == "consensus_error":
                parts.append(np.clip(self._e[idx] / s, -c, c)[..., None])
            elif e == "d_consensus":
                de = (self._e[idx] - self._e_prev[idx]) / s
                parts.append(np.clip(de, -c, c)[..., None])
            elif e == "dy":
                dy = (obs64[idx][..., lay.Y] - self._y_prev[idx]) / s
                parts.append(np.clip(dy, -c, c)[..., None])
            elif e == "dy_neighbours":
                dnb = (obs64[idx][..., self._nb_y] - self._nb_prev[idx]) / s
                parts.append(np.clip(dnb, -c, c))
            elif self._filter_gain > 0:  # "a_prev": filtered residual / beta
                parts.append(np.clip(self._r[idx] / self._scale, -1.0, 1.0)[..., None])
            else:  # "a_prev"
                parts.append(self._a_prev[idx][..., None])
        self._feat[idx] = np.concatenate(parts, axis=-1)

    # ------------------------------------------------------------- reset/step
    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset the plant and the base controller of envs ``envs`` (default all).

        Returns
        -------
        ndarray, shape (B, N, obs_dim + n_extras), float32
            Residual observations of every env (rows of envs not reset are the
            last ones returned).
        """
        obs = self.core.reset(seeds, envs)
        full = envs is None or sorted(set(envs)) == list(range(self.num_envs))
        if envs is None:
            self.controller.reset(self.num_envs)
            idx: np.ndarray = np.arange(self.num_envs)
        else:
            idx = np.asarray(list(envs), dtype=np.int64)
            self.controller.reset_envs(idx)  # type: ignore[attr-defined]
        if full:
            if self.recorder is not None:
                self.recorder.record(self.core)
            obs = self._warm_up(obs)
        obs64 = np.asarray(obs, dtype=np.float64)
        self._obs64[idx] = obs64[idx]
        if not full:
            for arr in (self._u_base, self._u_base_start, self._direction):
                arr[idx] = 0.0
        self._a_prev[idx] = 0.0
        self._r[idx] = 0.0
        e = self._consensus_error(obs64[idx])
        self._e[idx] = e
        self._e_prev[idx] = e
        self._y_prev[idx] = obs64[idx][..., self.layout.Y]
        self._nb_prev[idx] = obs64[idx][..., self._nb_y]
        self._features(self._obs64, idx)
        return self._feat.copy()

    def _warmup_plant_steps(self) -> int:
        return self.engage_steps

    def _warm_up(self, obs: np.ndarray) -> np.ndarray:
        """Base controller alone for :attr:`engage_steps` plant steps (all envs)."""
        obs64 = np.asarray(obs, dtype=np.float64)
        u_prev = np.zeros((self.num_envs, self.n_agents))
        direction = np.zeros_like(u_prev)
        deadband = self.config.direction_deadband / self._u_max
        n_ref = round(self.config.tv_reference_time / self.plant.sim.dt)
        ref_start = self.engage_steps - min(n_ref, self.engage_steps)
        tv = np.zeros_like(u_prev)
        for k in range(self.engage_steps):
            act = self.controller.act(obs64)
            u_base = act[..., 0]
            du = u_base - u_prev
            direction = np.where(np.abs(du) > deadband, np.sign(du), direction)
            if k > ref_start:
                tv += np.abs(du)
            u_prev = u_base.copy()
            obs, _, _ = self.core.step(act)
            obs64 = np.asarray(obs, dtype=np.float64)
            if self.recorder is not None:
                self.recorder.record(self.core)
        periods = (self.engage_steps - ref_start) / self.period
        if periods > 0:
            floor = self.config.tv_reference_floor
            self._tv_ref = np.maximum(tv * self._u_max / periods, floor)
        self._u_base[:] = u_prev
        self._u_base_start[:] = u_prev
        self._direction[:] = direction
        return obs

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """One RL step: ``period`` plant steps of base controller + held residual.

        Parameters
        ----------
        actions : ndarray, shape (B, N, 1)
            Residual actions in [-1, 1] (clipped).

        Returns
        -------
        obs : ndarray, shape (B, N, obs_dim + n_extras), float32
            Residual observations at the end of the period.
        reward : ndarray, shape (B, N)
            Per-agent reward (see :class:`ResidualConfig`).
        diverged : ndarray, shape (B,)
            Diverged envs (frozen by the core).
        """
        cfg = self.config
        b, n = self.num_envs, self.n_agents
        a_res = np.clip(
            np.asarray(actions, dtype=np.float64).reshape(b, n, -1)[..., 0], -1.0, 1.0
        )
        gate = self.core.t >= self.config.engage_time - 0.5 * self.plant.sim.dt
        if not gate.all():  # envs reset alone: residual off until engage_time
            a_res = np.where(gate[:, None], a_res, 0.0)
        delta = self._scale * a_res
        ramp = cfg.hold == "ramp"
        delta_prev = self._scale * self._a_prev
        filt = self._filter_gain
        r = self._r
        tracking = cfg.reward == "tracking"
        deadband = cfg.direction_deadband / self._u_max
        self._u_base_start[:] = self._u_base
        u_prev = self._u_base
        direction = self._direction
        total = np.zeros((b, n))
        tv = np.zeros((b, n))
        obs64 = self._obs64
        leader = self.plant.leader
        core = self.core
        u_applied = core.u.copy()
        for k in range(self.period):
            act = self.controller.act(obs64)
            u_base = act[..., 0].copy()
            du = u_base - u_prev
            moving = np.abs(du) > deadband
            direction = np.where(moving, np.sign(du), direction)
            u_prev = u_base
            d = (
                delta_prev + (k + 1) / self.period * (delta - delta_prev)
                if ramp
                else delta
            )
            if filt > 0:
                r = r + filt * (d - r)
                d = r
            active = d != 0.0  # exact pass-through where the residual is zero
            if active.any():
                act[..., 0] = np.where(active, np.clip(u_base + d, -1.0, 1.0), u_base)
            obs, rew, _ = core.step(act)
            obs64 = np.asarray(obs, dtype=np.float64)
            if cfg.lambda_tv > 0 or cfg.lambda_tv_relative > 0:
                tv += np.abs(core.u - u_applied)
                u_applied = core.u.copy()
            if tracking:
                err = core.x[:, :, 0] - reference(leader, core.t)[0][:, None]
                total += err * err
            else:
                total += rew
            if self.recorder is not None:
                self.recorder.record(core)
        mean = total / self.period
        if cfg.team_weight > 0:
            w = cfg.team_weight
            mean = (1.0 - w) * mean + w * mean.mean(axis=1, keepdims=True)
        if tracking:
            reward = -mean / cfg.error_scale**2
        else:
            reward = mean
        reward = reward - cfg.lambda_residual * a_res**2
        reward = reward - cfg.lambda_residual_rate * (a_res - self._a_prev) ** 2
        reward = reward - cfg.lambda_tv * tv
        if cfg.lambda_tv_relative > 0:
            reward = reward - cfg.lambda_tv_relative * tv / self._tv_ref
        reward = np.where(gate[:, None], np.maximum(reward, -self._reward_clip), 0.0)
        # period state for the next observation
        self._obs64 = obs64
        self._u_base = u_prev
        self._direction = direction
        self._e_prev = self._e
        self._e = self._consensus_error(obs64)
        self._a_prev = a_res
        if filt > 0:
            self._r = r
        self._features(obs64, slice(None))
        self._y_prev = obs64[..., self.layout.Y].copy()
        self._nb_prev = obs64[..., self._nb_y].copy()
        return self._feat.copy(), reward, core.diverged
