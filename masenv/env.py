"""PettingZoo glue: the ``consensus_v0`` ParallelEnv over the batched core.

This is the only module of the simulator that knows PettingZoo. All physics lives in
:mod:`masenv.kernels`; this class validates actions, converts arrays to per-agent
dicts and back, and documents the environment.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from masenv import kernels as K
from masenv import scenarios
from masenv.config import Scenario, apply_overrides
from masenv.core import BatchedCore
from masenv.leader import leader_eval, leader_params
from masenv.types import FloatArray

__all__ = ["ConsensusEnv", "env", "parallel_env", "raw_env"]

#: Reason string written to ``infos[agent]["reason"]`` when the state diverged.
REASON_DIVERGED = "diverged"
#: Reason string when the horizon is reached.
REASON_HORIZON = "horizon"


class ConsensusEnv(ParallelEnv[str, np.ndarray, np.ndarray]):
    r"""Leader-follower consensus of heterogeneous delayed agents with backlash.

    ## Description
    N followers, each a strict-feedback nonlinear system of order n_j with unknown
    constant state delays, bounded disturbances and an actuator nonlinearity
    (backlash, Prandtl-Ishlinskii or backlash-like hysteresis) between the command
    u_j and the actuator output w(u_j), eq. (1) of Li et al. (2026). Followers talk
    over a directed graph; some are pinned to the leader y_r(t). Every y_j should
    track y_r.

    ## Agents
    ``follower_0 ... follower_{N-1}``, all alive for the whole episode.

    ## Action Space
    ``Box(-1, 1, (1 + message_dim,), float32)`` per agent: entry 0 times ``u_max`` is
    the motor command u_j (before the actuator nonlinearity, held over the env step);
    the remaining entries are a message broadcast to out-neighbours. Finite actions
    outside the box are clipped and flagged in ``infos[agent]["action_clipped"]``;
    NaN/inf, wrong shapes and wrong agent keys raise ``ValueError`` and change
    nothing.

    ## Observation Space
    Fixed-size float32 vector per agent, layout :class:`masenv.obs.ObsLayout`
    (own measured output, own previous command, leader signals if pinned, received
    neighbour packets padded to the maximum in-degree with their weights as mask,
    agent-type one-hot, t / horizon). Identical shapes for all agents.

    ## Rewards
    :math:`r_j = -(\varepsilon_j^2 + \lambda_c \sum_k a_{jk}(y_j - y_k)^2 +
    \lambda_u u_j^2 + \lambda_\Delta (\Delta u_j)^2)`, clipped at ``reward_clip``.

    ## Starting State
    x_j(s) = x0_j for s in [-tau_max, 0] (plus ``x0_std`` Gaussian jitter),
    actuator output ``w0``.

    ## Episode End
    Truncation of all agents at the horizon (``reason="horizon"``) or when the state
    diverges (non-finite or ``|x| > state_bound``; ``reason="diverged"``,
    ``TimeLimit.truncated=False``). There are no terminations.

    ## Arguments
    ``scenario`` (name or :class:`~masenv.config.Scenario`), ``render_mode``,
    ``max_cycles`` (env steps until truncation; default from the horizon), and any
    field of the scenario's ``sim``/``reward``/``comm``/``leader`` sections as a
    keyword override (unknown keys raise ``TypeError``).

    ## Version History
    * v0: initial release.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "consensus_v0",
        "render_modes": ["rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(
        self,
        scenario: str | Scenario = "default",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        **overrides: Any,
    ) -> None:
        scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(scn, Scenario):
            raise TypeError(
                f"scenario must be a name or a Scenario, got {type(scn).__name__}"
            )
        self.scenario = apply_overrides(scn, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} not in {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        self.core = BatchedCore(self.scenario, 1)
        self.layout = self.core.layout
        n = self.scenario.size
        self.possible_agents = [f"follower_{j}" for j in range(n)]
        self.agents: list[str] = []
        self._index = {a: j for j, a in enumerate(self.possible_agents)}
        lo, hi = self.layout.bounds(self.scenario)
        self._obs_space = spaces.Box(
            lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32
        )
        self._act_space = spaces.Box(
            -1.0, 1.0, (self.core.action_dim,), dtype=np.float32
        )
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        self.max_cycles = (
            self.scenario.sim.max_steps if max_cycles is None else int(max_cycles)
        )
        self._steps = 0
        self._orders = [a.order for a in self.scenario.agents]
        self._leader = leader_params(self.scenario.leader)
        self._history: list[np.ndarray] = []
        self._renderer: Any = None

    # ---------------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Box:
        """Observation space (the same object for every call and agent)."""
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        """Action space (the same object for every call and agent)."""
        self._check_agent(agent)
        return self._act_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(
                f"unknown agent {agent!r}; agents are {self.possible_agents}"
            )

    # ----------------------------------------------------------------------- reset
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed=None`` continues the random stream."""
        obs = self.core.reset([seed])[0]
        self.agents = list(self.possible_agents)
        self._steps = 0
        self._history = [self._snapshot()] if self.render_mode is not None else []
        infos = self._infos(np.zeros(len(self.agents), bool))
        for info in infos.values():
            # No episode-end flag at reset: SuperSuit's auto-reset merges reset infos
            # over the final step's infos, and False here would hide its True.
            del info["TimeLimit.truncated"]
        return dict(zip(self.agents, obs, strict=True)), infos

    # ------------------------------------------------------------------------ step
    def _actions_array(
        self, actions: Mapping[str, Any]
    ) -> tuple[FloatArray, np.ndarray]:
        """Validate the action dict; return (N, A) clipped actions and clip flags."""
        if not isinstance(actions, Mapping):
            raise TypeError(
                f"actions must be a dict keyed by agent, got {type(actions).__name__}"
            )
        agents = self.agents
        if len(actions) != len(agents) or any(a not in actions for a in agents):
            missing = [a for a in agents if a not in actions]
            extra = [a for a in actions if a not in agents]
            raise ValueError(
                f"actions: missing agents {missing}, unknown agents {extra}"
            )
        dim = self.core.action_dim
        try:
            arr = np.array([actions[a] for a in agents], dtype=np.float64)
        except (TypeError, ValueError):
            arr = np.empty(0)
        if arr.shape != (len(agents), dim):
            if arr.shape == (len(agents),) and dim == 1:
                arr = arr.reshape(len(agents), 1)
            else:
                for a in agents:
                    shape = np.shape(actions[a])
                    if shape not in ((dim,), () if dim == 1 else (dim,)):
                        raise ValueError(
                            f"action of {a}: expected shape ({dim},), got {shape}"
                        )
                raise ValueError(
                    f"actions: cannot convert to shape ({len(agents)}, {dim})"
                )
        clipped = np.zeros(len(agents), dtype=np.bool_)
        bad = K.scan_actions(arr, clipped)
        if bad >= 0:
            raise ValueError(f"action of {agents[bad]}: NaN or inf is not allowed")
        return arr, clipped

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Advance one env step (``substeps`` plant steps) with every agent's action."""
        if not self.agents:
            raise RuntimeError(
                "step() called on a finished episode: call reset() first"
            )
        arr, clipped = self._actions_array(actions)
        obs, rew, diverged = self.core.step(arr[None])
        self._steps += 1
        if self.render_mode is not None:
            self._history.append(self._snapshot())
        agents = self.agents
        done_div = bool(diverged[0])
        horizon = self._steps >= self.max_cycles
        done = done_div or horizon
        infos = self._infos(clipped)
        if done:
            reason = REASON_DIVERGED if done_div else REASON_HORIZON
            for info in infos.values():
                info["reason"] = reason
                info["TimeLimit.truncated"] = not done_div
        out = (
            dict(zip(agents, obs[0], strict=True)),
            dict(zip(agents, rew[0].tolist(), strict=True)),
            dict.fromkeys(agents, False),
            dict.fromkeys(agents, done),
            infos,
        )
        if done:
            self.agents = []
        return out

    def _infos(self, clipped: np.ndarray) -> dict[str, dict[str, Any]]:
        core = self.core
        x = core.x[0].copy()
        y_ref = leader_eval(*self._leader, float(core.t[0]))[0]
        ys = x[:, 0].tolist()
        us = core.u[0].tolist()
        ws = core.w[0].tolist()
        cl = clipped.tolist()
        return {
            a: {
                "y": ys[j],
                "y_ref": y_ref,
                "tracking_error": ys[j] - y_ref,
                "u": us[j],
                "w": ws[j],
                "x": x[j, : self._orders[j]],
                "action_clipped": cl[j],
                "TimeLimit.truncated": False,
            }
            for j, a in enumerate(self.possible_agents)
        }

    # --------------------------------------------------------------------- extras
    def state(self) -> np.ndarray:
        """Global true state: x (N*n), w (N), u (N), y_r, dy_r/dt, t."""
        core = self.core
        y_r, yd_r, _ = core.reference()
        return np.concatenate(
            [core.x[0].ravel(), core.w[0], core.u[0], [y_r[0], yd_r[0], core.t[0]]]
        ).astype(np.float64)

    def _snapshot(self) -> np.ndarray:
        core = self.core
        y_r = core.reference()[0][0]
        return np.concatenate([[core.t[0], y_r], core.x[0, :, 0], core.u[0], core.w[0]])

    def render(self) -> np.ndarray | None:
        """Outputs vs leader over time and the graph (``rgb_array`` or ``human``)."""
        if self.render_mode is None:
            return None
        from masenv.render import render_frame

        frame, self._renderer = render_frame(
            self.scenario, np.asarray(self._history), self.render_mode, self._renderer
        )
        return frame

    def close(self) -> None:
        """Release the figure of human rendering, if any."""
        if self._renderer is not None:
            from masenv.render import close_renderer

            close_renderer(self._renderer)
            self._renderer = None

    @property
    def diverged(self) -> bool:
        """Whether the current episode's state diverged."""
        return bool(self.core.ev[0, K.EV_DIVERGED])


def parallel_env(
    scenario: str | Scenario = "default",
    render_mode: str | None = None,
    max_cycles: int | None = None,
    **overrides: Any,
) -> ConsensusEnv:
    """Build the ParallelEnv (see :class:`ConsensusEnv` for the arguments)."""
    return ConsensusEnv(
        scenario, render_mode=render_mode, max_cycles=max_cycles, **overrides
    )


raw_env = parallel_env


def env(
    scenario: str | Scenario = "default",
    render_mode: str | None = None,
    max_cycles: int | None = None,
    **overrides: Any,
) -> Any:
    """Build the AEC version (``parallel_to_aec`` of :func:`parallel_env`)."""
    return parallel_to_aec(parallel_env(scenario, render_mode, max_cycles, **overrides))
