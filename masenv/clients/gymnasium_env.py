"""Gymnasium glue: a single-agent, centralised view of the consensus task.

:class:`CentralizedEnv` drives one :class:`~masenv.simulator.core.BatchedCore`
(``num_envs=1``)
with the *joint* action of all followers and returns their *joint* observation. It
is registered with Gymnasium as ``masenv/Consensus-v1`` (see
:mod:`masenv.clients.registration`) and is meant for single-agent algorithms (a central
controller) and for Gymnasium/SB3 tooling that needs a plain :class:`gymnasium.Env`.

Pass any :class:`~masenv.simulator.stepper.BatchedStepper` as ``core=``: a
:class:`~masenv.simulator.core.BatchedCore` or anything else that steps B copies of
a scenario, e.g. a residual-RL stepper with the base controller inside the
environment step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from masenv import scenarios
from masenv.clients.infos import (
    END_HORIZON,
    END_RUNNING,
    check_info_level,
    divergence_reward,
    end_code,
    end_reason_name,
)
from masenv.clients.render import EpisodeFrames
from masenv.simulator import validation as V
from masenv.simulator.config import Scenario, apply_overrides
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import StateLayout
from masenv.simulator.leader import leader_eval, leader_params
from masenv.simulator.stepper import BatchedStepper, as_stepper

__all__ = ["CentralizedEnv"]


class CentralizedEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    r"""Centralised single-agent view: joint observation, joint action.

    ## Description
    The same simulation as :class:`masenv.clients.pettingzoo_env.ConsensusEnv` (N
    heterogeneous
    delayed followers with actuator nonlinearities tracking a leader over a directed
    graph), seen by one central agent that acts for every follower.

    ## Action Space
    ``Box(-1, 1, (N * (1 + message_dim),), float32)``: the per-agent actions of
    :class:`~masenv.clients.pettingzoo_env.ConsensusEnv` concatenated in agent order,
    i.e. entry
    ``j * (1 + message_dim)`` is follower j's command fraction of ``u_max``.
    Finite actions outside the box are clipped (flagged per agent in
    ``info["action_clipped"]``); NaN/inf or a wrong size raise ``ValueError``
    (naming the agent), values that are not real numbers ``TypeError``, and the
    state is left unchanged.

    ## Observation Space
    ``Box(lo, hi, (N * obs_dim,), float32)``: the per-agent observations
    (:class:`masenv.simulator.layout.ObsLayout`) concatenated in agent order, with the
    same finite
    bounds tiled N times.

    ## Rewards
    Mean of the per-agent rewards of
    :class:`~masenv.clients.pettingzoo_env.ConsensusEnv`
    (``-reward_clip`` on the step the state diverges).

    ## Episode End
    ``truncated`` is True after ``max_episode_steps`` steps
    (``info["end_reason"] == 1``, ``info["TimeLimit.truncated"]`` True);
    ``terminated`` is True when the state diverges (``end_reason == 2``,
    ``TimeLimit.truncated`` False). So SB3 (``DummyVecEnv`` derives
    ``TimeLimit.truncated`` from ``truncated and not terminated``) and every
    Gymnasium learner bootstrap at the time limit only, never from a diverged
    state. Codes: :data:`masenv.clients.infos.END_REASONS`.

    ## Info
    The same keys at reset and after every step (``info_level="full"``): per-agent
    arrays of shape (N,) ``y`` (true output), ``y_ref`` (leader output,
    repeated), ``tracking_error`` (``y - y_ref``), ``u`` (command), ``w``
    (actuator output), ``order``, ``action_clipped`` (bool); ``x`` (N, n_max) true
    states padded with zeros; ``state`` (the global state vector of
    :class:`masenv.simulator.layout.StateLayout`, for critics); scalars
    ``TimeLimit.truncated``
    and ``end_reason`` (at reset: how the previous episode ended).
    ``info_level="episode"`` keeps ``action_clipped``, ``TimeLimit.truncated`` and
    ``end_reason``; ``"none"`` gives an empty dict.

    ## Rendering
    ``render_mode="rgb_array"`` (an 800 x 320 RGB frame of the outputs against the
    leader and the graph, what SB3's ``make_vec_env`` asks for) or ``"human"``; needs
    matplotlib (the ``plot`` extra) when a frame is drawn.

    ## Seeding
    ``reset(seed=s)`` seeds ``self.np_random`` (Gymnasium convention) *and* the
    simulator's own generator with ``s``; ``reset(seed=None)`` continues the
    simulator's random stream. The simulation never draws from ``self.np_random``.

    ## Arguments
    ``scenario`` (name or :class:`~masenv.simulator.config.Scenario`),
    ``max_episode_steps``
    (default: the scenario horizon in env steps), ``render_mode``, ``info_level``
    and any ``sim``/``reward``/``comm``/``leader`` field as a keyword override
    (unknown keys raise ``TypeError``). ``core``: an injected
    :class:`BatchedStepper` with ``num_envs == 1`` (e.g. a residual stepper with a
    base controller inside); the scenario, spaces and default step limit then come
    from it, and ``scenario``/overrides must not be given.

    ## Version History
    * v1: the plant of :class:`~masenv.clients.pettingzoo_env.ConsensusEnv` v1
    (fourth-order
      delays); divergence is a termination (v0: a truncation) with reward
      ``-reward_clip``; infos have the same keys at reset and every step
      (``end_reason`` code instead of the ``reason`` string, ``x``, ``order``,
      ``state``); ``render_mode="rgb_array"``/``"human"``.
    * v0: initial release.
    """

    # gymnasium.Env declares ``metadata`` as an instance attribute, hence no ClassVar
    metadata: dict[str, Any] = {  # noqa: RUF012
        "render_modes": ["rgb_array", "human"],
        "render_fps": 10,
    }

    def __init__(
        self,
        scenario: str | Scenario = "default",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        core: BatchedCore | BatchedStepper | None = None,
        info_level: str = "full",
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} not in {self.metadata['render_modes']}"
            )
        self.info_level = check_info_level(info_level)
        if max_episode_steps is not None:
            max_episode_steps = V.check_int(max_episode_steps, "max_episode_steps", 1)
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
        self.max_episode_steps = (
            self._stepper.max_steps if max_episode_steps is None else max_episode_steps
        )
        self.state_layout = StateLayout.for_scenario(self.scenario)
        self._state_bounds = self.state_layout.bounds(self.scenario)
        self._orders = np.array([a.order for a in self.scenario.agents])
        self._leader = leader_params(self.scenario.leader)
        self._penalty = divergence_reward(self.scenario)
        self._steps = 0
        self._done = True
        self._started = False
        self._end = END_RUNNING
        self._frames = (
            None
            if render_mode is None
            else EpisodeFrames(self.scenario, render_mode, self._leader)
        )

    # ------------------------------------------------------------------ reset/step
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        Parameters
        ----------
        seed : int, optional
            Seeds both ``self.np_random`` and the simulator (an int in
            ``[0, 2**63 - 1]``). ``None`` continues the simulator's random stream.
        options : dict, optional
            Unused (accepted for API compatibility).

        Returns
        -------
        obs : ndarray, shape (N * obs_dim,), float32
            Joint observation (a fresh array).
        info : dict
            Per-agent diagnostics (see the class docstring).
        """
        seed = V.check_seed(seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(
                f"options: expected a dict or None, got {type(options).__name__}"
            )
        super().reset(seed=seed)
        obs = self._stepper.reset([seed])
        previous = self._end
        self._steps = 0
        self._done = False
        self._started = True
        self._end = END_RUNNING
        if self._frames is not None:
            self._frames.start(self._stepper)
        info = self._info(np.zeros(self.n_agents, dtype=bool), previous)
        return obs.reshape(-1), info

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
            Mean of the agents' rewards (``-reward_clip`` on divergence).
        terminated : bool
            True when the state diverged.
        truncated : bool
            True at the step limit (and not diverged).
        info : dict
            Per-agent diagnostics (see the class docstring).

        Raises
        ------
        RuntimeError
            Before the first :meth:`reset` or after the episode ended.
        TypeError, ValueError
            If the action is not real numbers, has the wrong size or contains
            NaN/inf.
        """
        if self._done:
            if not self._started:
                raise RuntimeError("step() called before reset(): call reset() first")
            raise RuntimeError(
                "step() called on a finished episode: call reset() first"
            )
        n, dim = self.n_agents, self.agent_action_dim
        arr = V.real_array(action, "action")
        if arr.size != n * dim or arr.ndim > 2:
            raise ValueError(
                f"action: expected shape ({n * dim},) (N={n} agents x {dim}), "
                f"got {arr.shape}"
            )
        arr = V.check_action_array(
            arr.reshape(n, dim), (n, dim), "action", self.possible_agents.__getitem__
        )
        arr, clipped = V.clip_actions(arr)
        obs, rew, diverged = self._stepper.step(arr[None])
        self._steps += 1
        if self._frames is not None:
            self._frames.add(self._stepper)
        div = bool(diverged[0])
        code = end_code(div, self._steps >= self.max_episode_steps)
        self._end = code
        self._done = code != END_RUNNING
        reward = self._penalty if div else float(rew[0].mean())
        info = self._info(clipped, code)
        return obs.reshape(-1), reward, div, code == END_HORIZON, info

    def _info(self, clipped: np.ndarray, code: int) -> dict[str, Any]:
        level = self.info_level
        if level == "none":
            return {}
        out: dict[str, Any] = {
            "action_clipped": clipped,
            "TimeLimit.truncated": code == END_HORIZON,
            "end_reason": code,
        }
        if level == "episode":
            return out
        core = self._stepper
        x = core.x[0].copy()
        t = float(core.t[0])
        y_r, yd_r, _ = leader_eval(*self._leader, t)
        y = x[:, 0].copy()
        y_ref = np.full(self.n_agents, y_r)
        state = self.state_layout.build(
            x[None],
            core.w[:1],
            core.u[:1],
            np.array([y_r]),
            np.array([yd_r]),
            np.array([t]),
            self._state_bounds,
        )[0]
        return {
            "y": y,
            "y_ref": y_ref,
            "tracking_error": y - y_ref,
            "u": core.u[0].copy(),
            "w": core.w[0].copy(),
            "x": x,
            "order": self._orders.copy(),
            "state": state,
            **out,
        }

    # -------------------------------------------------------------------- render
    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """Outputs vs leader over time and the graph (``rgb_array`` or ``human``)."""
        return None if self._frames is None else self._frames.frame()

    def close(self) -> None:
        """Release the figure of human rendering, if any."""
        if self._frames is not None:
            self._frames.close()
        super().close()

    @property
    def diverged(self) -> bool:
        """Whether the current episode's state diverged."""
        return bool(self._stepper.diverged[0])

    @property
    def end_reason(self) -> str:
        """How the episode ended so far: ``running``, ``horizon`` or ``diverged``."""
        return end_reason_name(self._end)
