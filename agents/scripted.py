"""Scripted policies: any :class:`controllers.Controller` as an environment policy.

:class:`ScriptedPolicy` serves both paths with one controller state:

* the PettingZoo path, dict in / dict out (:meth:`ScriptedPolicy.act_dict`), for a
  plain ``while`` loop over ``env.step(...)``;
* the batched fast path, arrays in / arrays out (:meth:`ScriptedPolicy.act`), for
  :class:`masenv.simulator.core.BatchedCore` (used by the benchmark).

Both feed the controller the same float32 observations cast to float64, so the two
paths give identical trajectories for the same seed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from controllers.base import Controller
from masenv.simulator.types import FloatArray

__all__ = ["ScriptedPolicy"]


class ScriptedPolicy:
    """Wrap a controller into a policy on the environment's observations.

    Parameters
    ----------
    controller : Controller
        A batched controller (``reset(num_envs)``, ``act(obs) -> actions``).
    agents : sequence of str, optional
        Agent ids in controller order (default ``follower_0 ... follower_{N-1}``).

    Examples
    --------
    >>> import masenv, controllers
    >>> env = masenv.parallel_env("default", substeps=1, max_cycles=5)
    >>> ctx = controllers.ControlContext.from_scenario(env.scenario)
    >>> policy = ScriptedPolicy(controllers.make("pid", ctx))
    >>> obs, _ = env.reset(seed=0)
    >>> policy.reset(seed=0)
    >>> while env.agents:
    ...     obs, rew, term, trunc, info = env.step(policy.act_dict(obs))
    """

    def __init__(
        self, controller: Controller, agents: Sequence[str] | None = None
    ) -> None:
        self.controller = controller
        self.name = controller.name
        self._agents = list(agents) if agents is not None else None
        self._num_envs = 0

    def reset(self, seed: int | None = None, num_envs: int = 1) -> None:
        """Reset the controller state for ``num_envs`` environments.

        Scripted controllers are deterministic; ``seed`` is accepted for interface
        parity with learned policies and ignored.
        """
        del seed
        self.controller.reset(num_envs)
        self._num_envs = num_envs

    def act(self, obs: np.ndarray) -> FloatArray:
        """Batched actions (B, N, A) for observations (B, N, D)."""
        if self._num_envs == 0:
            raise RuntimeError("ScriptedPolicy.act called before reset()")
        arr = np.asarray(obs, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[0] != self._num_envs:
            raise ValueError(
                f"obs: expected shape ({self._num_envs}, N, D), got {arr.shape}"
            )
        return self.controller.act(arr)

    def act_dict(self, obs: Mapping[str, Any]) -> dict[str, FloatArray]:
        """Actions dict for one environment's observation dict."""
        agents = self._agents
        if agents is None:
            agents = sorted(obs, key=_agent_index)
            self._agents = agents
        stacked = np.stack([np.asarray(obs[a]) for a in agents])[None]
        actions = self.act(stacked)[0]
        return dict(zip(agents, actions, strict=True))

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[FloatArray, Any]:
        """SB3-style ``predict`` on batched observations (B, N, D)."""
        del episode_start, deterministic
        return self.act(observation), state


def _agent_index(agent: str) -> int:
    try:
        return int(agent.rsplit("_", 1)[1])
    except (IndexError, ValueError):
        raise ValueError(
            f"agent id {agent!r} is not of the form follower_<j>"
        ) from None
