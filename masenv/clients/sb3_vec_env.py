"""Stable-Baselines3 glue: a parameter-sharing ``VecEnv`` over one batched core.

:class:`Sb3VecEnv` runs ``B`` copies of a scenario in one
:class:`~masenv.simulator.core.BatchedCore` and presents every *agent* of every copy as
one SB3
sub-environment (``num_envs = B * N``, sub-env ``i = b * N + j`` is follower j of copy
b), exactly like SuperSuit's ``MarkovVectorEnv``: one shared policy acts for all
agents. Unlike the SuperSuit recipe it works with ``PPO(..., seed=...)`` and writes
``TimeLimit.truncated`` so SB3 bootstraps the value at the horizon.

This module imports Stable-Baselines3 (and therefore torch); ``import masenv`` does
not. Use :func:`masenv.sb3_vec_env` to build it, or pass any
:class:`~masenv.simulator.stepper.BatchedStepper` as ``core=`` (e.g. the residual-RL
stepper
:class:`agents.residual.ResidualCore`, which runs a base controller inside each step).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from masenv import scenarios
from masenv.clients.infos import END_DIVERGED, END_HORIZON, divergence_reward
from masenv.simulator import validation as V
from masenv.simulator.config import Scenario, apply_overrides
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import StateLayout
from masenv.simulator.leader import reference
from masenv.simulator.stepper import BatchedStepper, as_stepper

__all__ = ["BatchedStepper", "Sb3VecEnv", "make_sb3_vec_env"]


class Sb3VecEnv(VecEnv):
    """``B`` batched copies of a scenario, one SB3 sub-env per (copy, agent).

    Parameters
    ----------
    scenario : str or Scenario, default "default"
        Scenario name (see :func:`masenv.scenarios.names`) or a scenario object.
    num_envs : int, default 8
        Number of simulated copies B (the SB3 ``num_envs`` is ``B * N``).
    max_episode_steps : int, optional
        Episode length in env steps (default: the scenario horizon, or the
        stepper's ``max_steps``).
    core : BatchedCore or BatchedStepper, optional
        An injected batched stepper; ``scenario``, ``num_envs`` and the overrides
        must then be left at their defaults (they come from the stepper).
    **overrides
        Fields of the scenario's ``sim``/``reward``/``comm``/``leader`` sections
        (unknown keys raise ``TypeError``).

    Attributes
    ----------
    core : BatchedCore or BatchedStepper
        The simulator (B copies): the injected stepper, else a new core.
    num_copies : int
        B.
    n_agents : int
        N.
    num_envs : int
        ``B * N``, what SB3 sees.

    Notes
    -----
    * Observations/actions are the per-agent spaces of
      :class:`~masenv.clients.pettingzoo_env.ConsensusEnv`. Actions are validated
      (NaN/inf or a wrong
      shape raise ``ValueError``) and clipped to [-1, 1].
    * When copy b ends (its step limit, or divergence) all of its N sub-envs are done
      at once; copy b is reset at once (continuing its random stream) and the
      returned observation is the new episode's first one. Each of its sub-envs gets
      ``infos[i]`` with ``terminal_observation`` (the last observation of the ended
      episode), ``TimeLimit.truncated`` (True at the step limit, False on
      divergence, which is a termination: SB3 does not bootstrap it),
      ``end_reason`` (code of :mod:`masenv.clients.infos`: 1 step limit, 2 diverged) and
      ``episode = {"r": agent's episode return, "l": length, "t": seconds since
      construction}`` (the keys SB3's logger and ``VecMonitor`` use; wrapping in
      ``VecMonitor`` is therefore optional). All other sub-envs get an empty dict
      (SB3 never stacks infos, and per-step diagnostics for B * N sub-envs would
      cost more than the step).
    * On the step a copy diverges, each of its agents receives the reward
      ``-reward_clip`` (:func:`masenv.clients.infos.divergence_reward`).
    * ``seed(s)`` makes the next :meth:`reset` seed copy b with ``s + b`` (SB3
      seeds "env idx with seed + idx"; here the copy, not the agent, is the unit of
      randomness). Later resets, including automatic ones, continue the streams.
      Copy b is therefore bit-identical to ``ConsensusEnv`` reset with ``s + b``
      under the same actions.
    * The sub-envs share one simulator, so :meth:`get_attr`, :meth:`set_attr` and
      :meth:`env_method` act on this object (the same value for every index);
      the per-sub-env attributes ``"agent"`` and ``"copy_index"`` are also
      available through :meth:`get_attr`.
    """

    def __init__(
        self,
        scenario: str | Scenario = "default",
        num_envs: int = 8,
        max_episode_steps: int | None = None,
        core: BatchedCore | BatchedStepper | None = None,
        **overrides: Any,
    ) -> None:
        if core is not None:
            if overrides or scenario != "default" or num_envs != 8:
                raise TypeError(
                    "Sb3VecEnv: with core= the scenario, num_envs and overrides "
                    "come from the stepper; do not pass them"
                )
            scn = core.scenario
            num_envs = core.num_envs
        else:
            scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(scn, Scenario):
            raise TypeError(
                f"scenario must be a name or a Scenario, got {type(scn).__name__}"
            )
        self.scenario = apply_overrides(scn, overrides)
        self.core: BatchedCore | BatchedStepper = (
            BatchedCore(self.scenario, num_envs) if core is None else core
        )
        self._stepper = as_stepper(self.core)
        self.num_copies = num_envs
        self.n_agents = self._stepper.n_agents
        self.possible_agents = [f"follower_{j}" for j in range(self.n_agents)]
        self.render_mode: str | None = None
        if max_episode_steps is None:
            max_episode_steps = self._stepper.max_steps
        self.max_episode_steps = V.check_int(max_episode_steps, "max_episode_steps", 1)
        self._penalty = divergence_reward(self._stepper.scenario)
        lo, hi = self._stepper.observation_bounds()
        obs_space = spaces.Box(
            lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32
        )
        act_space = spaces.Box(-1.0, 1.0, (self._stepper.action_dim,), dtype=np.float32)
        super().__init__(num_envs * self.n_agents, obs_space, act_space)
        b = num_envs
        self._copy_seeds: list[int | None] = [None] * b
        self._steps = np.zeros(b, dtype=np.int64)
        self._returns = np.zeros((b, self.n_agents))
        self._actions: np.ndarray | None = None
        self._started = False
        self._t0 = time.perf_counter()
        self.closed = False

    # ------------------------------------------------------------------- seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed copy b with ``seed + b`` at the next :meth:`reset`.

        Parameters
        ----------
        seed : int, optional
            Base seed; ``None`` draws one from NumPy's global generator (as SB3
            does) so that copies still get distinct seeds.

        Returns
        -------
        list of int
            The seed of every sub-env (``seed + b`` for sub-env ``b * N + j``).
        """
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))  # noqa: NPY002
        seed = V.check_int(seed, "seed", 0, V.MAX_SEED - self.num_copies + 1)
        self._copy_seeds = [seed + b for b in range(self.num_copies)]
        self._seeds = [s for s in self._copy_seeds for _ in range(self.n_agents)]
        return list(self._seeds)

    # --------------------------------------------------------------- reset/step
    def reset(self) -> VecEnvObs:
        """Reset every copy (using the stored seeds once) and return observations.

        Returns
        -------
        ndarray, shape (B * N, obs_dim), float32
            First observation of every sub-env.
        """
        obs = self._stepper.reset(self._copy_seeds)
        self._copy_seeds = [None] * self.num_copies
        self._reset_seeds()
        self._reset_options()
        self._steps[:] = 0
        self._returns[:] = 0.0
        self._started = True
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        """Validate and store the actions of every sub-env.

        Parameters
        ----------
        actions : ndarray, shape (B * N, 1 + message_dim)
            Normalised actions; finite values outside [-1, 1] are clipped.

        Raises
        ------
        RuntimeError
            If :meth:`reset` was never called.
        ValueError
            If the shape is wrong or any entry is NaN/inf (naming the sub-envs).
        """
        if not self._started:
            raise RuntimeError("step_async() called before reset()")
        dim = self._stepper.action_dim
        shape = (self.num_envs, dim)
        arr = V.real_array(actions, "actions")
        if arr.shape != shape and arr.size == self.num_envs * dim:
            arr = arr.reshape(shape)
        arr = V.check_action_array(arr, shape, "actions", self._sub_env_name)
        arr, _ = V.clip_actions(arr)
        self._actions = arr.reshape(self.num_copies, self.n_agents, dim)

    def _sub_env_name(self, i: int) -> str:
        n = self.n_agents
        return f"sub-env {i} (copy {i // n}, {self.possible_agents[i % n]})"

    def step_wait(self) -> VecEnvStepReturn:
        """Advance every copy one env step, auto-resetting copies that ended.

        Returns
        -------
        obs : ndarray, shape (B * N, obs_dim), float32
            Next observations (first observation of the new episode for sub-envs
            whose copy just ended).
        rewards : ndarray, shape (B * N,), float32
            Per-agent rewards.
        dones : ndarray, shape (B * N,), bool
            True for every agent of a copy that just ended.
        infos : list of dict
            See the class notes.
        """
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        acts, self._actions = self._actions, None
        obs, rew, diverged = self._stepper.step(acts)
        self._steps += 1
        if diverged.any():
            rew[diverged] = self._penalty
        self._returns += rew
        done = diverged | (self._steps >= self.max_episode_steps)
        n = self.n_agents
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            ended = np.flatnonzero(done)
            terminal = obs[ended]  # (k, N, D) fresh copy
            obs[ended] = self._stepper.reset(envs=ended.tolist())[ended]
            elapsed = round(time.perf_counter() - self._t0, 6)
            lengths = self._steps[ended].tolist()
            returns = self._returns[ended].tolist()
            div = diverged[ended].tolist()
            for k, b in enumerate(ended.tolist()):
                code = END_DIVERGED if div[k] else END_HORIZON
                for j in range(n):
                    infos[b * n + j] = {
                        "terminal_observation": terminal[k, j],
                        "TimeLimit.truncated": not div[k],
                        "end_reason": code,
                        "episode": {"r": returns[k][j], "l": lengths[k], "t": elapsed},
                    }
            self._steps[ended] = 0
            self._returns[ended] = 0.0
        return (
            obs.reshape(self.num_envs, -1),
            rew.reshape(-1).astype(np.float32),
            np.repeat(done, n),
            infos,
        )

    def close(self) -> None:
        """Mark the env closed (the simulator holds no external resources)."""
        self.closed = True

    def state(self) -> np.ndarray:
        """Global state of every copy, shape (B, S), float32, for centralised critics.

        The layout of :class:`masenv.simulator.layout.StateLayout` (the ParallelEnv's
        :meth:`~masenv.clients.pettingzoo_env.ConsensusEnv.state`); copy b's row is
        shared by its N
        sub-envs ``b * N ... b * N + N - 1``.
        """
        stepper = self._stepper
        scn = stepper.scenario
        layout = StateLayout.for_scenario(scn)
        y_r, yd_r, _ = reference(scn.leader, stepper.t)
        return layout.build(
            stepper.x, stepper.w, stepper.u, y_r, yd_r, stepper.t, layout.bounds(scn)
        )

    # -------------------------------------------------------- attribute access
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices) if isinstance(indices, Iterable) else [int(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Value of an attribute for each sub-env.

        ``"agent"`` gives the agent id and ``"copy_index"`` the copy b of each
        sub-env; any other name is looked up on this (shared) object.

        Raises
        ------
        AttributeError
            If the attribute does not exist.
        """
        idx = self._indices(indices)
        if attr_name == "agent":
            return [self.possible_agents[i % self.n_agents] for i in idx]
        if attr_name == "copy_index":
            return [i // self.n_agents for i in idx]
        value = getattr(self, attr_name)
        return [value] * len(idx)

    def set_attr(
        self, attr_name: str, value: Any, indices: VecEnvIndices = None
    ) -> None:
        """Set a shared attribute (only for all sub-envs at once).

        Raises
        ------
        ValueError
            If ``indices`` does not cover every sub-env: the sub-envs share one
            simulator, so per-sub-env attributes cannot differ.
        """
        if sorted(set(self._indices(indices))) != list(range(self.num_envs)):
            raise ValueError(
                "Sb3VecEnv sub-envs share one simulator: set_attr only applies to all "
                "sub-envs (indices=None)"
            )
        setattr(self, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of this shared object once; repeat its result per index."""
        idx = self._indices(indices)
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * len(idx)

    def env_is_wrapped(
        self,
        wrapper_class: type[gymnasium.Wrapper[Any, Any, Any, Any]],
        indices: VecEnvIndices = None,
    ) -> list[bool]:
        """No sub-env is a wrapped Gymnasium env: False for every index."""
        return [False] * len(self._indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Rendering is not supported: ``None`` for every sub-env."""
        return [None] * self.num_envs


def make_sb3_vec_env(
    scenario: str | Scenario = "default",
    num_envs: int = 8,
    seed: int | None = None,
    core: BatchedCore | BatchedStepper | None = None,
    **overrides: Any,
) -> Sb3VecEnv:
    """Build an :class:`Sb3VecEnv`, seeded with ``seed`` for its first reset.

    Parameters
    ----------
    scenario : str or Scenario, default "default"
        Scenario name or object.
    num_envs : int, default 8
        Number of simulated copies B (SB3 sees ``B * N`` sub-envs).
    seed : int, optional
        Copy b is seeded with ``seed + b`` at the first reset.
    core : BatchedCore or BatchedStepper, optional
        Injected stepper (then ``scenario`` and ``num_envs`` are taken from it).
    **overrides
        ``max_episode_steps`` or scenario section fields.

    Returns
    -------
    Sb3VecEnv
        The vectorised env (not yet reset; SB3 algorithms reset it).
    """
    if core is not None:
        venv = Sb3VecEnv(core=core, **overrides)
    else:
        venv = Sb3VecEnv(scenario, num_envs, **overrides)
    if seed is not None:
        venv.seed(seed)
    return venv
