"""RLlib glue: B copies of a scenario as one RLlib ``MultiAgentEnv``.

This is the only module of the simulator that imports Ray. :class:`RllibBatchedEnv`
runs ``B`` copies in one :class:`~masenv.simulator.core.BatchedCore` (or any
:class:`~masenv.simulator.stepper.BatchedStepper`) and presents every (copy,
follower) pair as
one RLlib agent, ``"c{b}/follower_{j}"``. One ``step`` is one compiled call for all
copies, so RLlib's per-``step`` costs (connector pipelines, one RLModule forward
pass, metrics) are paid once for ``B * N`` agent steps instead of once for N
(``python -m train.speed.rllib`` measures the gain). With ``num_copies=1`` the
env is the PettingZoo ``ParallelEnv`` behind RLlib's own ``ParallelPettingZooEnv``
with other agent ids.

Episode rules (RLlib's new API stack, multi-agent episodes):

* all copies start together at :meth:`reset` and are truncated together at the
  step limit (``truncateds[agent] = True``, ``"__all__"`` True: RLlib bootstraps
  the value there);
* a copy whose state diverges is *terminated* (``terminateds[agent] = True`` for
  its N agents, no bootstrap, ``infos[agent]["end_reason"] = END_DIVERGED``, the
  code every masenv view uses, :mod:`masenv.clients.infos`) and leaves
  the episode; the other copies go on. ``"__all__"`` terminates when every copy has
  diverged.

Seeding: ``reset(seed=s)`` seeds copy b with ``s * B + b`` (RLlib seeds env runner
w with ``seed + w``, so runners never share a copy seed); ``reset()`` continues
every copy's stream. Copy b is therefore bit-identical to
:class:`masenv.clients.pettingzoo_env.ConsensusEnv` reset with ``s * B + b`` under the
same actions.

Reward normalisation (optional, ``reward_norm_gamma``) follows Stable-Baselines3's
``VecNormalize``: rewards are divided by the running standard deviation of each
agent's discounted return and clipped; statistics are per env (per RLlib env
runner), as VecNormalize keeps them per VecEnv. Observations are left raw: their
normalisation is part of the policy (:mod:`agents.rllib_policy`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.utils.typing import MultiAgentDict

from masenv import scenarios
from masenv.clients.infos import END_DIVERGED, END_HORIZON
from masenv.simulator.config import Scenario, apply_overrides
from masenv.simulator.core import BatchedCore
from masenv.simulator.stepper import BatchedStepper, as_stepper
from masenv.simulator.validation import (
    check_action_array,
    check_int,
    check_seed,
    clip_actions,
)

__all__ = ["RllibBatchedEnv", "agent_id"]


def agent_id(copy: int, follower: int) -> str:
    """RLlib agent id of follower ``follower`` of copy ``copy``."""
    return f"c{copy}/follower_{follower}"


class _ReturnScaler:
    """Running std of discounted returns per agent stream (SB3 ``VecNormalize``).

    ``ret <- gamma * ret + r`` per stream, a running variance of ``ret`` over all
    streams (Chan et al.'s parallel update, as ``RunningMeanStd``), and
    ``r / sqrt(var + eps)`` clipped to ``[-clip, clip]``.
    """

    def __init__(self, shape: tuple[int, ...], gamma: float, clip: float) -> None:
        self.gamma, self.clip, self.eps = gamma, clip, 1e-8
        self.ret = np.zeros(shape)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, rew: np.ndarray, live: np.ndarray) -> np.ndarray:
        self.ret = self.gamma * self.ret + rew
        sample = self.ret[live]
        if sample.size:
            n, m, v = sample.size, float(sample.mean()), float(sample.var())
            total = self.count + n
            delta = m - self.mean
            m2 = self.var * self.count + v * n + delta**2 * self.count * n / total
            self.mean, self.var, self.count = (
                self.mean + delta * n / total,
                m2 / total,
                total,
            )
        return np.clip(rew / math.sqrt(self.var + self.eps), -self.clip, self.clip)

    def reset(self, copies: np.ndarray | None = None) -> None:
        if copies is None:
            self.ret[:] = 0.0
        else:
            self.ret[copies] = 0.0


class RllibBatchedEnv(MultiAgentEnv):
    r"""``B`` copies of a consensus scenario as one RLlib multi-agent env.

    Parameters
    ----------
    scenario : str or Scenario, default "default"
        Scenario name or object.
    num_copies : int, default 8
        Number of simulated copies B; the env has ``B * N`` agents.
    max_episode_steps : int, optional
        Episode length in env steps (default: the stepper's ``max_steps``, i.e. the
        scenario horizon).
    core : BatchedStepper, optional
        An injected stepper (e.g. :class:`agents.residual.ResidualCore`); then
        ``scenario``, ``num_copies`` and overrides must stay at their defaults.
    reward_norm_gamma : float, optional
        Normalise rewards by the running std of the discounted return with this
        discount (SB3 ``VecNormalize(norm_reward=True, gamma=...)``); None: raw
        rewards.
    reward_clip : float, default 10.0
        Clip of normalised rewards.
    **overrides
        Fields of the scenario's sections (unknown keys raise ``TypeError``).

    Attributes
    ----------
    possible_agents : list of str
        ``agent_id(b, j)`` in copy-major order (index ``b * N + j``).
    agent_kinds : dict of str to str
        Agent type (:data:`masenv.simulator.config.AGENT_KINDS`) of every agent id.

    Notes
    -----
    Actions are the per-agent ``Box(-1, 1, (1 + message_dim,))`` of
    :class:`~masenv.clients.pettingzoo_env.ConsensusEnv`: one entry per live agent,
    validated with
    :mod:`masenv.simulator.validation` (NaN/inf, wrong shapes, missing or unknown agents
    raise
    ``ValueError`` before anything changes; finite values outside the box are
    clipped). Observations are the per-agent observations of
    :class:`~masenv.simulator.layout.ObsLayout`. Per-step infos are empty except at an
    agent's last step (``end_reason``: :data:`~masenv.clients.infos.END_HORIZON` or
    :data:`~masenv.clients.infos.END_DIVERGED`), to keep RLlib's per-agent
    bookkeeping small.
    """

    def __init__(
        self,
        scenario: str | Scenario = "default",
        num_copies: int = 8,
        max_episode_steps: int | None = None,
        core: BatchedStepper | None = None,
        reward_norm_gamma: float | None = None,
        reward_clip: float = 10.0,
        **overrides: Any,
    ) -> None:
        super().__init__()
        if reward_norm_gamma is not None and not 0.0 < reward_norm_gamma <= 1.0:
            raise ValueError(
                f"reward_norm_gamma: must be in (0, 1], got {reward_norm_gamma!r}"
            )
        if not reward_clip > 0:
            raise ValueError(f"reward_clip: must be > 0, got {reward_clip!r}")
        if core is not None:
            if overrides or scenario != "default" or num_copies != 8:
                raise TypeError(
                    "RllibBatchedEnv: with core= the scenario, num_copies and "
                    "overrides come from the stepper; do not pass them"
                )
            self.core: BatchedStepper = as_stepper(core)
        else:
            copies = check_int(num_copies, "num_copies", 1)
            scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
            if not isinstance(scn, Scenario):
                raise TypeError(
                    f"scenario must be a name or a Scenario, got {type(scn).__name__}"
                )
            self.core = BatchedCore(apply_overrides(scn, overrides), copies)
        self.scenario = self.core.scenario
        self.num_copies = b = self.core.num_envs
        self.n_agents = n = self.core.n_agents
        steps = self.core.max_steps if max_episode_steps is None else max_episode_steps
        self.max_episode_steps = check_int(steps, "max_episode_steps", 1)
        self._ids = [agent_id(c, j) for c in range(b) for j in range(n)]
        self._live_ids: list[str] = []
        self.possible_agents = list(self._ids)
        self.agents: list[str] = []
        kinds = [a.kind for a in self.scenario.agents]
        self.agent_kinds = {
            agent_id(c, j): kinds[j] for c in range(b) for j in range(n)
        }
        lo, hi = self.core.observation_bounds()
        obs_space = spaces.Box(
            lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32
        )
        act_space = spaces.Box(-1.0, 1.0, (self.core.action_dim,), dtype=np.float32)
        obs_spaces: dict[str, spaces.Space[Any]] = dict.fromkeys(self._ids, obs_space)
        act_spaces: dict[str, spaces.Space[Any]] = dict.fromkeys(self._ids, act_space)
        self.observation_spaces = obs_spaces
        self.action_spaces = act_spaces
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Dict(act_spaces)
        self._scaler = (
            None
            if reward_norm_gamma is None
            else _ReturnScaler((b, n), float(reward_norm_gamma), float(reward_clip))
        )
        self._live = np.zeros(b, dtype=bool)
        self._steps = 0
        self._actions = np.zeros((b, n, self.core.action_dim))

    # ----------------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[MultiAgentDict, MultiAgentDict]:
        """Start an episode in every copy (copy b seeded with ``seed * B + b``)."""
        s = check_seed(seed)
        b = self.num_copies
        seeds = [None] * b if s is None else [s * b + c for c in range(b)]
        obs = self.core.reset(seeds)
        self._live[:] = True
        self._steps = 0
        if self._scaler is not None:
            self._scaler.reset()
        self._live_ids = list(self._ids)
        self.agents = list(self._ids)
        flat = obs.reshape(b * self.n_agents, -1)
        return dict(zip(self._ids, flat, strict=True)), {}

    # ------------------------------------------------------------------------ step
    def _action_array(self, action_dict: MultiAgentDict) -> np.ndarray:
        """Validated (B, N, A) actions (zeros for copies that left the episode)."""
        if not isinstance(action_dict, dict):
            raise TypeError(
                "actions must be a dict keyed by agent, got "
                f"{type(action_dict).__name__}"
            )
        agents = self._live_ids
        if len(action_dict) != len(agents) or any(a not in action_dict for a in agents):
            missing = [a for a in agents if a not in action_dict][:5]
            extra = [a for a in action_dict if a not in self.agent_kinds][:5]
            raise ValueError(
                f"actions: need one action per live agent ({len(agents)}); "
                f"missing {missing}, unknown {extra}"
            )
        dim = self.core.action_dim
        rows = [action_dict[a] for a in agents]
        try:
            arr = check_action_array(rows, (len(agents), dim))
        except (TypeError, ValueError):
            for a, row in zip(agents, rows, strict=True):  # name the agent at fault
                check_action_array(row, (dim,), f"action of {a}")
            raise
        arr, _ = clip_actions(arr)
        out = self._actions
        if len(agents) == len(self._ids):
            out[:] = arr.reshape(out.shape)
        else:
            out[:] = 0.0
            out[self._live] = arr.reshape(-1, self.n_agents, dim)
        return out

    def step(
        self, action_dict: MultiAgentDict
    ) -> tuple[
        MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict
    ]:
        """Advance every live copy one env step."""
        if not self._live_ids:
            raise RuntimeError(
                "step() called on a finished episode: call reset() first"
            )
        acts = self._action_array(action_dict)
        obs, rew, diverged = self.core.step(acts)
        self._steps += 1
        live = self._live.copy()
        if self._scaler is not None:
            rew = self._scaler(rew, live)
        agents = self._live_ids
        n = self.n_agents
        obs_rows = obs[live].reshape(-1, obs.shape[-1])
        rew_rows = rew[live].reshape(-1).tolist()
        out_obs = dict(zip(agents, obs_rows, strict=True))
        out_rew = dict(zip(agents, rew_rows, strict=True))
        newly = diverged & live
        horizon = self._steps >= self.max_episode_steps
        terminated: dict[str, bool] = dict.fromkeys(agents, False)
        truncated: dict[str, bool] = dict.fromkeys(agents, horizon)
        infos: dict[str, dict[str, Any]] = {}
        if newly.any():
            for c in np.flatnonzero(newly).tolist():
                for j in range(n):
                    a = agent_id(c, j)
                    terminated[a] = True
                    truncated[a] = False
                    infos[a] = {"end_reason": END_DIVERGED}
            self._live &= ~newly
            if self._scaler is not None:
                self._scaler.reset(newly)
        all_diverged = not self._live.any()
        if horizon and not all_diverged:
            for a in agents:
                if not terminated[a]:
                    infos[a] = {"end_reason": END_HORIZON}
        terminated["__all__"] = all_diverged
        truncated["__all__"] = horizon and not all_diverged
        if horizon or all_diverged:
            self._live_ids = []
        elif newly.any():
            live_copies = np.flatnonzero(self._live).tolist()
            self._live_ids = [agent_id(c, j) for c in live_copies for j in range(n)]
        self.agents = list(self._live_ids)
        return out_obs, out_rew, terminated, truncated, infos

    # --------------------------------------------------------------------- extras
    @property
    def live_copies(self) -> np.ndarray:
        """Copies still in the episode (not diverged), shape (B,)."""
        return self._live.copy()

    def close(self) -> None:
        """Nothing to release (the simulator holds no external resources)."""
