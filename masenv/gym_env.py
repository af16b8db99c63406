"""Gymnasium glue: a single-agent, centralised view of the consensus task.

:class:`CentralizedEnv` drives one :class:`~masenv.core.BatchedCore` (``num_envs=1``)
with the *joint* action of all followers and returns their *joint* observation. It
is registered with Gymnasium as ``masenv/Consensus-v0`` (see
:mod:`masenv.registration`) and is meant for single-agent algorithms (a central
controller) and for Gymnasium/SB3 tooling that needs a plain :class:`gymnasium.Env`.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from masenv import scenarios
from masenv.config import Scenario, apply_overrides
from masenv.core import BatchedCore
from masenv.leader import leader_eval, leader_params

__all__ = ["CentralizedEnv"]

#: Reason written to ``info["reason"]`` when the state diverged.
REASON_DIVERGED = "diverged"
#: Reason written to ``info["reason"]`` when the episode reached its step limit.
REASON_HORIZON = "horizon"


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
    ``TypeError``).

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
        **overrides: Any,
    ) -> None:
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
        self.core = BatchedCore(self.scenario, 1)
        self.n_agents = self.core.n_agents
        self.agent_action_dim = self.core.action_dim
        self.possible_agents = [f"follower_{j}" for j in range(self.n_agents)]
        lo, hi = self.core.layout.bounds(self.scenario)
        self.observation_space = spaces.Box(
            np.tile(lo, self.n_agents).astype(np.float32),
            np.tile(hi, self.n_agents).astype(np.float32),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(
            -1.0, 1.0, (self.n_agents * self.agent_action_dim,), dtype=np.float32
        )
        if max_episode_steps is None:
            max_episode_steps = self.scenario.sim.max_steps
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
        obs = self.core.reset([seed])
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
        obs, rew, diverged = self.core.step(arr)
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
        core = self.core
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
        return bool(self.core.diverged[0])
