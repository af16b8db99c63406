"""Gymnasium glue: a single-agent, centralised view of the consensus task.

:class:`CentralizedEnv` drives one :class:`~masenv.core.BatchedCore` (``num_envs=1``)
with the *joint* action of all followers and returns their *joint* observation. It
is registered with Gymnasium as ``masenv/Consensus-v0`` (see
:mod:`masenv.registration`) and is meant for single-agent algorithms (a central
controller) and for Gymnasium/SB3 tooling that needs a plain :class:`gymnasium.Env`.

This module also defines :class:`BatchedStepper`, the interface both this view and
:class:`masenv.vec_env.Sb3VecEnv` drive: a :class:`~masenv.core.BatchedCore` (which
is one) or anything else that steps B copies of a scenario, e.g. the residual-RL
stepper :class:`agents.residual.ResidualCore` (base controller inside the
environment step). Pass it as ``core=``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, SupportsFloat, runtime_checkable

import gymnasium
import numpy as np
from gymnasium import spaces

from masenv import scenarios
from masenv.config import Scenario, apply_overrides
from masenv.core import BatchedCore
from masenv.leader import leader_eval, leader_params
from masenv.types import BoolArray, FloatArray

__all__ = ["BatchedStepper", "CentralizedEnv", "as_stepper"]

#: Reason written to ``info["reason"]`` when the state diverged.
REASON_DIVERGED = "diverged"
#: Reason written to ``info["reason"]`` when the episode reached its step limit.
REASON_HORIZON = "horizon"


@runtime_checkable
class BatchedStepper(Protocol):
    """B copies of a scenario stepped together, arrays in and out (no dicts).

    The views (:class:`CentralizedEnv`, :class:`masenv.vec_env.Sb3VecEnv`) only use
    the members below. Observations are per agent, ``(B, N, obs_dim)`` float32;
    actions ``(B, N, action_dim)`` in [-1, 1]; rewards ``(B, N)``.
    """

    scenario: Scenario
    num_envs: int

    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        ...

    @property
    def action_dim(self) -> int:
        """Action length per agent."""
        ...

    @property
    def max_steps(self) -> int:
        """Steps of one episode (the truncation limit)."""
        ...

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Finite per-agent lower and upper observation bounds, shape (obs_dim,)."""
        ...

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs ``envs`` (default all) and return every observation."""
        ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Advance every env one step: ``(obs, reward, diverged)``."""
        ...

    @property
    def x(self) -> FloatArray:
        """True plant states (B, N, n)."""
        ...

    @property
    def u(self) -> FloatArray:
        """Commands (B, N), physical units."""
        ...

    @property
    def w(self) -> FloatArray:
        """Actuator outputs (B, N)."""
        ...

    @property
    def t(self) -> FloatArray:
        """Simulated time of every env (s)."""
        ...

    @property
    def diverged(self) -> BoolArray:
        """Envs whose state diverged (B,)."""
        ...


def as_stepper(core: BatchedCore | BatchedStepper) -> BatchedStepper:
    """Check that ``core`` is a :class:`BatchedStepper` (a ``BatchedCore`` is one).

    Raises
    ------
    TypeError
        If ``core`` does not provide the stepper members.
    """
    if not isinstance(core, BatchedStepper):
        raise TypeError(
            f"core must be a BatchedCore or a BatchedStepper, got {type(core).__name__}"
        )
    return core


class CentralizedEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    r"""Centralised single-agent view: joint observation, joint action.

    ## Description
    The same simulation as :class:`masenv.env.ConsensusEnv` (N heterogeneous
    delayed followers with actuator nonlinearities tracking a leader over a directed
    graph), seen by one central agent that acts for every follower.

    ## Action Space
    ``Box(-1, 1, (N * (1 + message_dim),), float32)``: the per-agent actions of
    :class:`~masenv.env.ConsensusEnv` concatenated in agent order, i.e. entry
    ``j * (1 + message_dim)`` is follower j's command fraction of ``u_max``.
    Finite actions outside the box are clipped (flagged per agent in
    ``info["action_clipped"]``); NaN/inf or a wrong size raise ``ValueError`` and
    leave the state unchanged.

    ## Observation Space
    ``Box(lo, hi, (N * obs_dim,), float32)``: the per-agent observations
    (:class:`masenv.obs.ObsLayout`) concatenated in agent order, with the same finite
    bounds tiled N times.

    ## Rewards
    Mean of the per-agent rewards of :class:`~masenv.env.ConsensusEnv`.

    ## Episode End
    ``terminated`` is always False. ``truncated`` is True after
    ``max_episode_steps`` steps (``info["reason"] == "horizon"``) or when the state
    diverges (``info["reason"] == "diverged"``). ``info["TimeLimit.truncated"]`` is
    True only in the first case, so SB3 bootstraps at the time limit only.

    ## Info
    Per-agent arrays of shape (N,): ``y`` (true output), ``y_ref`` (leader output,
    repeated), ``tracking_error`` (``y - y_ref``), ``u`` (command), ``w`` (actuator
    output), ``action_clipped`` (bool); plus, after a step, ``TimeLimit.truncated``
    and, at the end of an episode, ``reason``.

    ## Seeding
    ``reset(seed=s)`` seeds ``self.np_random`` (Gymnasium convention) *and* the
    simulator's own generator with ``s``; ``reset(seed=None)`` continues the
    simulator's random stream. The simulation never draws from ``self.np_random``.

    ## Arguments
    ``scenario`` (name or :class:`~masenv.config.Scenario`), ``max_episode_steps``
    (default: the scenario horizon in env steps) and any ``sim``/``reward``/
    ``comm``/``leader`` field as a keyword override (unknown keys raise
    ``TypeError``). ``core``: an injected :class:`BatchedStepper` with
    ``num_envs == 1`` (e.g. a residual stepper with a base controller inside);
    the scenario, spaces and default step limit then come from it, and
    ``scenario``/overrides must not be given.

    ## Version History
    * v0: initial release.
    """

    # gymnasium.Env declares ``metadata`` as an instance attribute, hence no ClassVar
    metadata: dict[str, Any] = {"render_modes": [], "render_fps": 10}  # noqa: RUF012

    def __init__(
        self,
        scenario: str | Scenario = "default",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        core: BatchedCore | BatchedStepper | None = None,
        **overrides: Any,
    ) -> None:
        if core is not None:
            if overrides or scenario != "default":
                raise TypeError(
                    "CentralizedEnv: pass either core= or scenario/overrides, not both"
                )
            scn = core.scenario
        else:
            scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(scn, Scenario):
            raise TypeError(
                f"scenario must be a name or a Scenario, got {type(scn).__name__}"
            )
        if render_mode is not None:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported by CentralizedEnv "
                "(use masenv.parallel_env(render_mode=...) to draw trajectories)"
            )
        self.render_mode = render_mode
        self.scenario = apply_overrides(scn, overrides)
        self.core: BatchedCore | BatchedStepper = (
            BatchedCore(self.scenario, 1) if core is None else core
        )
        self._stepper = as_stepper(self.core)
        if self._stepper.num_envs != 1:
            raise ValueError(
                f"CentralizedEnv needs a stepper with num_envs == 1, got "
                f"{self._stepper.num_envs}"
            )
        self.n_agents = self._stepper.n_agents
        self.agent_action_dim = self._stepper.action_dim
        self.possible_agents = [f"follower_{j}" for j in range(self.n_agents)]
        lo, hi = self._stepper.observation_bounds()
        self.observation_space = spaces.Box(
            np.tile(lo, self.n_agents).astype(np.float32),
            np.tile(hi, self.n_agents).astype(np.float32),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(
            -1.0, 1.0, (self.n_agents * self.agent_action_dim,), dtype=np.float32
        )
        if max_episode_steps is None:
            max_episode_steps = self._stepper.max_steps
        if int(max_episode_steps) < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.max_episode_steps = int(max_episode_steps)
        self._leader = leader_params(self.scenario.leader)
        self._steps = 0
        self._done = True

    # ------------------------------------------------------------------ reset/step
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        Parameters
        ----------
        seed : int, optional
            Seeds both ``self.np_random`` and the simulator. ``None`` continues the
            simulator's random stream.
        options : dict, optional
            Unused (accepted for API compatibility).

        Returns
        -------
        obs : ndarray, shape (N * obs_dim,), float32
            Joint observation (a fresh array).
        info : dict
            Per-agent diagnostics (see the class docstring).
        """
        super().reset(seed=seed)
        obs = self._stepper.reset([seed])
        self._steps = 0
        self._done = False
        info = self._info(np.zeros(self.n_agents, dtype=bool))
        del info["TimeLimit.truncated"]  # an episode-end flag, meaningless at reset
        return obs.reshape(-1), info

    def _action_array(self, action: Any) -> tuple[np.ndarray, np.ndarray]:
        arr = np.asarray(action, dtype=np.float64)
        size = self.n_agents * self.agent_action_dim
        if arr.size != size or arr.ndim > 2:
            raise ValueError(
                f"action: expected shape ({size},) (N={self.n_agents} agents x "
                f"{self.agent_action_dim}), got {arr.shape}"
            )
        arr = arr.reshape(1, self.n_agents, self.agent_action_dim)
        finite = np.asarray(np.isfinite(arr).all(axis=2))[0]
        if not finite.all():
            bad = [
                a for a, ok in zip(self.possible_agents, finite, strict=True) if not ok
            ]
            raise ValueError(f"action of {', '.join(bad)}: NaN or inf is not allowed")
        clipped = np.asarray((np.abs(arr) > 1.0).any(axis=2))[0]
        if clipped.any():
            arr = np.clip(arr, -1.0, 1.0)
        return arr, clipped

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Advance one env step with the joint action.

        Parameters
        ----------
        action : array_like, shape (N * (1 + message_dim),)
            Joint normalised action (also accepted with shape (N, 1 + message_dim)).

        Returns
        -------
        obs : ndarray, shape (N * obs_dim,), float32
            Joint observation (a fresh array).
        reward : float
            Mean of the agents' rewards.
        terminated : bool
            Always False.
        truncated : bool
            True at the step limit or on divergence.
        info : dict
            Per-agent diagnostics (see the class docstring).

        Raises
        ------
        RuntimeError
            If the episode has ended (call :meth:`reset`).
        ValueError
            If the action has the wrong size or contains NaN/inf.
        """
        if self._done:
            raise RuntimeError(
                "step() called on a finished episode: call reset() first"
            )
        arr, clipped = self._action_array(action)
        obs, rew, diverged = self._stepper.step(arr)
        self._steps += 1
        div = bool(diverged[0])
        truncated = div or self._steps >= self.max_episode_steps
        info = self._info(clipped)
        if truncated:
            info["reason"] = REASON_DIVERGED if div else REASON_HORIZON
            info["TimeLimit.truncated"] = not div
            self._done = True
        return obs.reshape(-1), float(rew[0].mean()), False, truncated, info

    def _info(self, clipped: np.ndarray) -> dict[str, Any]:
        core = self._stepper
        y = core.x[0, :, 0].copy()
        y_ref = np.full(self.n_agents, leader_eval(*self._leader, float(core.t[0]))[0])
        return {
            "y": y,
            "y_ref": y_ref,
            "tracking_error": y - y_ref,
            "u": core.u[0].copy(),
            "w": core.w[0].copy(),
            "action_clipped": clipped,
            "TimeLimit.truncated": False,
        }

    @property
    def diverged(self) -> bool:
        """Whether the current episode's state diverged."""
        return bool(self._stepper.diverged[0])
