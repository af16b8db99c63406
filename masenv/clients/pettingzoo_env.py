"""PettingZoo glue: the ``consensus_v1`` ParallelEnv over the batched core.

All physics lives in :mod:`masenv.simulator.kernels`; :class:`ConsensusEnv` validates
actions (:mod:`masenv.simulator.validation`), converts arrays to per-agent dicts and
back,
builds the infos and applies the episode-end rule of :mod:`masenv.clients.infos`, and
documents the environment. :class:`ConsensusAECEnv` is its AEC version (each
action checked at its own turn).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from masenv import scenarios
from masenv.clients.infos import (
    END_DIVERGED,
    END_HORIZON,
    END_RUNNING,
    agent_infos,
    check_info_level,
    divergence_reward,
    end_reason_name,
)
from masenv.clients.render import EpisodeFrames
from masenv.simulator import validation as V
from masenv.simulator.config import Scenario, apply_overrides
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import StateLayout
from masenv.simulator.leader import leader_eval, leader_params, reference

__all__ = ["ConsensusAECEnv", "ConsensusEnv", "env", "parallel_env", "raw_env"]

#: Longest episode whose leader outputs are tabulated at construction (8 bytes a
#: step); longer episodes evaluate the leader beyond it.
Y_REF_TABLE_MAX = 100_000
#: Stand-in for the state rows below ``info_level="full"`` (never read there).
_NO_ROWS = np.zeros((0, 0))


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
    ``follower_0 ... follower_{N-1}``, all alive for the whole episode (they all
    end on the same step).

    ## Action Space
    ``Box(-1, 1, (1 + message_dim,), float32)`` per agent: entry 0 times ``u_max`` is
    the motor command u_j (before the actuator nonlinearity, held over the env step);
    the remaining entries are a message broadcast to out-neighbours. Finite actions
    outside the box are clipped and flagged in ``infos[agent]["action_clipped"]``.
    NaN/inf, wrong shapes and wrong agent keys raise ``ValueError``, values that are
    not real numbers (None, booleans, complex, strings, masked arrays) raise
    ``TypeError``; both name the agent and change nothing.

    ## Observation Space
    Fixed-size float32 vector per agent, layout
    :class:`masenv.simulator.layout.ObsLayout`
    (own measured output, own previous command, leader signals if pinned, received
    neighbour packets padded to the maximum in-degree with their weights as mask,
    agent-type one-hot, t / horizon). Identical shapes for all agents.

    ## State Space
    :meth:`state` is the global true state, ``state_space`` its float32 box,
    layout :class:`masenv.simulator.layout.StateLayout`: padded x of every agent (N *
    n_max),
    actuator outputs w (N), commands u (N), y_r, dy_r/dt, t. For centralised
    critics (privileged: controllers and actors never see it).

    ## Rewards
    :math:`r_j = -(\varepsilon_j^2 + \lambda_c \sum_k a_{jk}(y_j - y_k)^2 +
    \lambda_u u_j^2 + \lambda_\Delta (\Delta u_j)^2)`, clipped at ``-reward_clip``;
    ``-reward_clip`` for every agent on the step the state diverges.

    ## Starting State
    x_j(s) = x0_j for s in [-tau_max, 0] (plus ``x0_std`` Gaussian jitter),
    actuator output ``w0``.

    ## Episode End
    All agents at once (:mod:`masenv.clients.infos`): *truncation* after ``max_cycles``
    steps (``end_reason`` 1, ``TimeLimit.truncated=True``); *termination* when the
    state diverges (non-finite or ``|x| > state_bound``; ``end_reason`` 2,
    ``TimeLimit.truncated=False``, state frozen at its last finite value, reward
    ``-reward_clip``), so no learner bootstraps a diverged state.

    ## Infos
    Per agent, the same numeric keys at reset and at every step (table in
    :mod:`masenv.clients.infos`): ``y``, ``y_ref``, ``tracking_error``, ``u``, ``w``,
    ``x`` (padded to n_max), ``order``, ``action_clipped``,
    ``TimeLimit.truncated``, ``end_reason``. ``info_level`` selects fewer.

    ## Arguments
    ``scenario`` (name or :class:`~masenv.simulator.config.Scenario`), ``render_mode``
    (``rgb_array``/``human``), ``max_cycles`` (env steps until truncation, an int
    >= 1; default from the horizon), ``info_level`` (``full``, ``episode``,
    ``none``; default ``full``), and any field of the scenario's
    ``sim``/``reward``/``comm``/``leader`` sections as a keyword override (unknown
    keys raise ``TypeError``).

    ## Version History
    * v1: delayed states integrated at fourth order (cubic Hermite history read
      at every RK4 stage; v0 froze them over the step: first order); divergence
      *terminates* every agent with reward ``-reward_clip`` (v0: a truncation);
      infos have the same numeric keys at reset and every step (``x`` padded,
      ``order``, ``end_reason`` code replacing the ``reason`` string);
      ``state_space``; policies see the agent type, never the agent index.
    * v0: initial release.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "consensus_v1",
        "render_modes": ["rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(
        self,
        scenario: str | Scenario = "default",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        info_level: str = "full",
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} not in {self.metadata['render_modes']}"
            )
        self.info_level = check_info_level(info_level)
        if max_cycles is not None:
            max_cycles = V.check_int(max_cycles, "max_cycles", lo=1)
        scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(scn, Scenario):
            raise TypeError(
                f"scenario must be a name or a Scenario, got {type(scn).__name__}"
            )
        self.scenario = apply_overrides(scn, overrides)
        self.render_mode = render_mode
        self.core = BatchedCore(self.scenario, 1)
        # the views validate actions themselves: use the core's unchecked fast path
        # where it exists
        self._core_step = getattr(self.core, "step_unchecked", self.core.step)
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
        self.state_layout = StateLayout.for_scenario(self.scenario)
        self._state_bounds = self.state_layout.bounds(self.scenario)
        self.state_space = spaces.Box(
            self._state_bounds[0].astype(np.float32),
            self._state_bounds[1].astype(np.float32),
            dtype=np.float32,
        )
        self.max_cycles = (
            self.scenario.sim.max_steps if max_cycles is None else max_cycles
        )
        self._dim = self.core.action_dim
        self._live: frozenset[str] = frozenset()
        self._substeps = self.scenario.sim.substeps
        self._dt = self.scenario.sim.dt
        self._steps = 0
        self._started = False
        self._end = END_RUNNING
        self._orders = [a.order for a in self.scenario.agents]
        self._leader = leader_params(self.scenario.leader)
        # y_r at every env step of an episode (the leader is deterministic), the
        # same values as the compiled leader_eval (reference() loops it)
        sim = self.scenario.sim
        steps = np.arange(min(self.max_cycles, Y_REF_TABLE_MAX) + 1)
        self._y_ref_table: list[float] = reference(
            self.scenario.leader, (steps * sim.substeps) * sim.dt
        )[0].tolist()
        self._penalty = divergence_reward(self.scenario)
        self._frames = (
            None
            if render_mode is None
            else EpisodeFrames(self.scenario, render_mode, self._leader)
        )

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
        """Start an episode; ``seed=None`` continues the random stream.

        Parameters
        ----------
        seed : int, optional
            An int in ``[0, 2**63 - 1]`` (Python or numpy integer, or a 0-d integer
            array); ``None`` continues the env's random stream.
        options : dict, optional
            Accepted for API compatibility; no option is used.

        Returns
        -------
        observations, infos : dict
            Keyed by agent. ``TimeLimit.truncated``/``end_reason`` in the infos say
            how the previous episode ended (see :mod:`masenv.clients.infos`).
        """
        seed = V.check_seed(seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(
                f"options: expected a dict or None, got {type(options).__name__}"
            )
        obs = self.core.reset([seed])[0]
        previous = self._end
        self.agents = list(self.possible_agents)
        self._live = frozenset(self.agents)
        self._steps = 0
        self._started = True
        self._end = END_RUNNING
        if self._frames is not None:
            self._frames.start(self.core)
        infos = self._infos(
            [False] * len(self.agents), previous == END_HORIZON, previous
        )
        return dict(zip(self.agents, obs, strict=True)), infos

    # ------------------------------------------------------------------------ step
    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Advance one env step (``substeps`` plant steps) with every agent's action.

        Raises
        ------
        RuntimeError
            Before the first :meth:`reset` or after the episode ended.
        TypeError, ValueError
            For bad actions (naming the agent); nothing changes.
        """
        agents = self.agents
        if not agents:
            if not self._started:
                raise RuntimeError("step() called before reset(): call reset() first")
            raise RuntimeError(
                "step() called on a finished episode: call reset() first"
            )
        arr, clipped = V.check_action_dict(actions, agents, self._dim, self._live)
        obs, rew, diverged = self._core_step(arr[None])
        self._steps += 1
        if self._frames is not None:
            self._frames.add(self.core)
        if diverged[0]:
            code = END_DIVERGED
            rewards = dict.fromkeys(agents, self._penalty)
        else:
            code = END_HORIZON if self._steps >= self.max_cycles else END_RUNNING
            rewards = dict(zip(agents, rew[0].tolist(), strict=True))
        self._end = code
        out = (
            dict(zip(agents, obs[0], strict=True)),
            rewards,
            dict.fromkeys(agents, code == END_DIVERGED),
            dict.fromkeys(agents, code == END_HORIZON),
            self._infos(clipped, code == END_HORIZON, code),
        )
        if code != END_RUNNING:
            self.agents = []
            self._live = frozenset()
        return out

    def _y_ref(self) -> float:
        """Leader output now: from the per-step table, or evaluated if off it."""
        k = self._steps
        if self._end != END_DIVERGED and k < len(self._y_ref_table):
            return self._y_ref_table[k]
        # a diverged env's time is frozen where it diverged; past the table (a
        # max_cycles set above the horizon) the time is still steps x period
        t = float(self.core.t[0]) if self._end == END_DIVERGED else self._time()
        return float(leader_eval(*self._leader, t)[0])

    def _time(self) -> float:
        return (self._steps * self._substeps) * self._dt

    def _infos(
        self, clipped: list[bool], truncated: bool, code: int
    ) -> dict[str, dict[str, Any]]:
        level = self.info_level
        u: list[float]
        w: list[float]
        if level != "full":  # x, u, w and y_ref are not read below this level
            x, u, w = _NO_ROWS, [], []
            y_ref = 0.0
        else:
            x, u, w = self.core.env_signals(0)
            y_ref = self._y_ref()
        return agent_infos(
            self.possible_agents, level, x, u, w, y_ref, self._orders, clipped,
            truncated, code,
        )  # fmt: skip

    # --------------------------------------------------------------------- extras
    def state(self) -> np.ndarray:
        """Global true state (float32; layout ``StateLayout``).

        Padded true states x of every agent (N * n_max, agent-major), actuator
        outputs w (N), commands u (N), y_r, dy_r/dt and t (s), clipped to
        ``state_space`` (only an initial state already outside ``state_bound`` is
        ever clipped).
        """
        core = self.core
        y_r, yd_r, _ = core.reference()
        return self.state_layout.build(
            core.x, core.w, core.u, y_r, yd_r, core.t, self._state_bounds
        )[0]

    def render(self) -> np.ndarray | None:
        """Outputs vs leader over time and the graph (``rgb_array`` or ``human``)."""
        return None if self._frames is None else self._frames.frame()

    def close(self) -> None:
        """Release the figure of human rendering, if any."""
        if self._frames is not None:
            self._frames.close()

    @property
    def _renderer(self) -> Any:
        """The figure state reused across frames (None before the first frame)."""
        return None if self._frames is None else self._frames.renderer

    @property
    def diverged(self) -> bool:
        """Whether the current episode's state diverged."""
        return bool(self.core.diverged[0])

    @property
    def end_reason(self) -> str:
        """How the episode ended so far: ``running``, ``horizon`` or ``diverged``."""
        return end_reason_name(self._end)


class ConsensusAECEnv(parallel_to_aec_wrapper):
    """AEC version of :class:`ConsensusEnv` that checks each action at its turn.

    PettingZoo's ``parallel_to_aec`` stores every agent's action until the last
    agent of the cycle has acted and only then steps the parallel env, so a bad
    action of ``follower_2`` would be reported at ``follower_4``'s turn and stay
    stored, failing every later cycle. Here each action is validated when its
    agent acts (the error names that agent and nothing is stored), and a copy is
    stored, so later changes to the caller's array cannot reach the simulation.
    """

    def __init__(self, parallel_env: ConsensusEnv) -> None:
        super().__init__(parallel_env)
        self._dim = parallel_env.core.action_dim

    def step(self, action: Any) -> None:
        """Act for ``agent_selection`` (``None`` for agents that are done)."""
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            action = V.check_agent_action(action, agent, self._dim)
        super().step(action)


def parallel_env(
    scenario: str | Scenario = "default",
    render_mode: str | None = None,
    max_cycles: int | None = None,
    info_level: str = "full",
    **overrides: Any,
) -> ConsensusEnv:
    """Build the ParallelEnv (see :class:`ConsensusEnv` for the arguments)."""
    return ConsensusEnv(
        scenario,
        render_mode=render_mode,
        max_cycles=max_cycles,
        info_level=info_level,
        **overrides,
    )


raw_env = parallel_env


def env(
    scenario: str | Scenario = "default",
    render_mode: str | None = None,
    max_cycles: int | None = None,
    info_level: str = "full",
    **overrides: Any,
) -> Any:
    """Build the AEC version (:class:`ConsensusAECEnv`, order enforced)."""
    par = parallel_env(scenario, render_mode, max_cycles, info_level, **overrides)
    return _OrderEnforced(ConsensusAECEnv(par))


class _OrderEnforced(OrderEnforcingWrapper):
    """PettingZoo's order enforcement, with the parallel env's error before reset.

    PettingZoo raises a bare ``AssertionError`` for ``step()``, ``observe()``,
    ``state()`` and ``render()`` before ``reset()`` (and an ``AttributeError`` from
    ``last()``); every other masenv entry point raises ``RuntimeError`` there, so
    this one does too (``RuntimeError`` is what callers of either view catch). A
    refused ``reset()`` (e.g. ``seed=-1``) changes nothing: an env never reset
    before still counts as not reset, and one mid-episode keeps its episode.
    """

    _has_reset: bool
    _has_updated: bool

    def _require_reset(self, call: str) -> None:
        if not self._has_reset:
            raise RuntimeError(f"{call}() called before reset(): call reset() first")

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> None:
        """Start an episode; a refused call leaves the env as it was."""
        flags = (self._has_reset, self._has_updated)
        try:
            super().reset(seed=seed, options=options)
        except BaseException:
            self._has_reset, self._has_updated = flags
            raise

    def step(self, action: Any) -> None:
        """Act for ``agent_selection``; ``RuntimeError`` before the first reset."""
        self._require_reset("step")
        super().step(action)

    def observe(self, agent: str) -> np.ndarray | None:
        """Observation of ``agent``; ``RuntimeError`` before the first reset."""
        self._require_reset("observe")
        return super().observe(agent)

    def last(self, observe: bool = True) -> Any:
        """The selected agent's last step; ``RuntimeError`` before the first reset."""
        self._require_reset("last")
        return super().last(observe)

    def state(self) -> np.ndarray:
        """Global state; ``RuntimeError`` before the first reset."""
        self._require_reset("state")
        return super().state()

    def render(self) -> Any:
        """Render a frame; ``RuntimeError`` before the first reset."""
        self._require_reset("render")
        return super().render()
