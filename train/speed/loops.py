"""The default cases of ``masenv speed``: ParallelEnv, mpe2, batched core, floor, VMAS.

Importing this module registers them (and their targets) in
:data:`train.speed.registry.CASES` / :data:`~train.speed.registry.TARGETS`.
"""

from __future__ import annotations

import os
import statistics
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from masenv import scenarios
from masenv.clients.pettingzoo_env import ConsensusEnv
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from train.speed.registry import (
    PRESAMPLE,
    PRESAMPLE_BATCHED,
    BenchSettings,
    Case,
    CaseUnavailable,
    Runner,
    Target,
    register_case,
    register_target,
)

__all__ = [
    "BATCHED_THREADS",
    "VMAS_AGENTS",
    "BatchedLoop",
    "FloorEnv",
    "ParallelLoop",
    "scenario_of",
]


def scenario_of(settings: BenchSettings) -> Scenario:
    """The registered scenario a run's cases simulate."""
    return scenarios.get(settings.scenario)


def _dict_actions(
    agents: Sequence[str], box: spaces.Box, seed: int, count: int = PRESAMPLE
) -> list[dict[str, np.ndarray]]:
    """``count`` presampled action dicts, uniform in ``box``, in one batched draw."""
    rng = np.random.default_rng(seed)
    draw = rng.uniform(box.low, box.high, size=(count, len(agents), *box.shape))
    arr = draw.astype(box.dtype)
    return [dict(zip(agents, arr[i], strict=True)) for i in range(count)]


class ParallelLoop:
    """The PettingZoo parallel loop shared by cases 1, 2 and 4."""

    def __init__(self, env: Any, sim_dt: float, seed: int) -> None:
        self.env = env
        self.sim_dt = sim_dt
        self.units_per_step = 1
        self.agent_substeps = 0  # set for envs that simulate our plant
        self.seed = seed
        env.reset(seed=seed)
        agents = list(env.agents)
        self.actions = _dict_actions(agents, env.action_space(agents[0]), seed)
        self.episodes = 0

    def prepare(self) -> None:
        self.env.reset(seed=self.seed)

    def run(self, n: int) -> None:
        env, pre = self.env, self.actions
        mask = len(pre) - 1
        for i in range(n):
            env.step(pre[i & mask])
            if not env.agents:
                env.reset()
                self.episodes += 1


def _build_parallel_env(settings: BenchSettings) -> Runner:
    env = ConsensusEnv(scenario_of(settings))
    loop = ParallelLoop(env, env.scenario.sim.env_dt, settings.seed)
    loop.agent_substeps = env.scenario.size * env.scenario.sim.substeps
    return loop


def _build_mpe2(settings: BenchSettings) -> Runner:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from mpe2 import simple_spread_v3
    except ImportError as exc:
        raise CaseUnavailable(
            f"mpe2 is not installed ({exc}); install the dev extra"
        ) from exc
    scn = scenario_of(settings)
    env = simple_spread_v3.parallel_env(
        N=scn.size, max_cycles=scn.sim.max_steps, continuous_actions=True
    )
    return ParallelLoop(env, 0.0, settings.seed)


class FloorEnv(ParallelEnv[str, np.ndarray, np.ndarray]):
    """No-physics ``ParallelEnv``: the API cost floor of :class:`ConsensusEnv`.

    Same agents, observation and action spaces, action validation (dict keys,
    shapes, finiteness, clipping) and output dicts (fresh observation arrays,
    rewards, terminations, truncations, infos with the same keys) as
    :class:`~masenv.clients.pettingzoo_env.ConsensusEnv`, but the state never changes.

    Parameters
    ----------
    scenario : Scenario
        Scenario whose spaces and horizon are mirrored.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "floor_v0", "render_modes": []}

    def __init__(self, scenario: Scenario) -> None:
        ref = ConsensusEnv(scenario)
        self.possible_agents = list(ref.possible_agents)
        self.agents: list[str] = []
        self._obs_space = ref.observation_space(self.possible_agents[0])
        self._act_space = ref.action_space(self.possible_agents[0])
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        n = len(self.possible_agents)
        self._dim = int(self._act_space.shape[0])
        self._obs = np.zeros((n, int(self._obs_space.shape[0])), dtype=np.float32)
        self._x = np.zeros((n, max(a.order for a in scenario.agents)))
        self._orders = [a.order for a in scenario.agents]
        self.max_cycles = scenario.sim.max_steps
        self._steps = 0

    def observation_space(self, agent: str) -> spaces.Box:
        """Observation space (shared object)."""
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        """Action space (shared object)."""
        return self._act_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode (nothing is simulated)."""
        self.agents = list(self.possible_agents)
        self._steps = 0
        obs = self._obs.copy()
        return dict(zip(self.agents, obs, strict=True)), self._infos(
            np.zeros(len(self.agents), bool)
        )

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Validate the actions and build the five output dicts."""
        agents = self.agents
        if len(actions) != len(agents) or any(a not in actions for a in agents):
            raise ValueError("actions: missing or unknown agents")
        rows = []
        for a in agents:
            v = np.asarray(actions[a], dtype=np.float64)
            if v.shape != (self._dim,):
                raise ValueError(f"action of {a}: wrong shape {v.shape}")
            rows.append(v)
        arr = np.stack(rows)
        if not np.isfinite(arr).all():
            raise ValueError("NaN or inf action")
        clipped = np.asarray((np.abs(arr) > 1.0).any(axis=1))
        self._steps += 1
        done = self._steps >= self.max_cycles
        obs = self._obs.copy()
        rew = np.zeros(len(agents))
        infos = self._infos(clipped)
        out = (
            dict(zip(agents, obs, strict=True)),
            dict(zip(agents, rew.tolist(), strict=True)),
            dict.fromkeys(agents, False),
            dict.fromkeys(agents, done),
            infos,
        )
        if done:
            self.agents = []
        return out

    def _infos(self, clipped: np.ndarray) -> dict[str, dict[str, Any]]:
        x = self._x
        ys = x[:, 0].tolist()
        cl = clipped.tolist()
        return {
            a: {
                "y": ys[j],
                "y_ref": 0.0,
                "tracking_error": ys[j],
                "u": 0.0,
                "w": 0.0,
                "x": x[j, : self._orders[j]].copy(),
                "action_clipped": cl[j],
                "TimeLimit.truncated": False,
            }
            for j, a in enumerate(self.possible_agents)
        }


def _build_floor(settings: BenchSettings) -> Runner:
    scn = scenario_of(settings)
    return ParallelLoop(FloorEnv(scn), scn.sim.env_dt, settings.seed)


class BatchedLoop:
    """Batched core: presampled (B, N, 1 + md) actions, reset at the horizon."""

    def __init__(
        self, scenario: Scenario, batch: int, seed: int, threads: int = 1
    ) -> None:
        self.core = BatchedCore(scenario, batch, threads=threads)
        self.units_per_step = batch
        self.agent_substeps = scenario.size * scenario.sim.substeps
        self.sim_dt = scenario.sim.env_dt
        self.seeds = [seed + b for b in range(batch)]
        self.max_steps = scenario.sim.max_steps
        rng = np.random.default_rng(seed)
        shape = (PRESAMPLE_BATCHED, batch, self.core.n_agents, self.core.action_dim)
        self.actions = rng.uniform(-1.0, 1.0, size=shape)
        self._k = 0
        self.diverged_envs = 0

    def prepare(self) -> None:
        self.core.reset(self.seeds)
        self._k = 0

    def run(self, n: int) -> None:
        core, pre = self.core, self.actions
        mask = len(pre) - 1
        for i in range(n):
            core.step_unchecked(pre[i & mask])  # presampled: finite, in [-1, 1]
            self._k += 1
            if self._k >= self.max_steps:
                core.reset()
                self._k = 0
        self.diverged_envs = max(self.diverged_envs, int(core.diverged.sum()))


def _build_batched(settings: BenchSettings) -> Runner:
    return BatchedLoop(scenario_of(settings), settings.batch, settings.seed)


#: Thread count of the threaded batched case (this machine has 2 cores).
BATCHED_THREADS = 2


def _build_batched_threads(settings: BenchSettings) -> Runner:
    return BatchedLoop(
        scenario_of(settings), settings.batch, settings.seed, threads=BATCHED_THREADS
    )


#: VMAS peer case: simple_spread with this many agents (as our default scenario).
VMAS_AGENTS = 5


class _VmasLoop:
    """VMAS ``simple_spread`` on CPU: presampled actions, no autograd."""

    def __init__(self, batch: int, seed: int, threads: int) -> None:
        try:
            import torch
            import vmas
        except ImportError as exc:
            raise CaseUnavailable(
                f"vmas is not installed ({exc}); install the peers extra"
            ) from exc
        self.torch = torch
        self.threads = threads
        torch.set_num_threads(threads)
        self.env = vmas.make_env(
            "simple_spread",
            num_envs=batch,
            device="cpu",
            continuous_actions=True,
            seed=seed,
            n_agents=VMAS_AGENTS,
        )
        self.units_per_step = batch
        self.sim_dt = 0.0
        gen = torch.Generator().manual_seed(seed)
        shapes = [space.shape for space in self.env.action_space]
        self.actions = [
            [torch.rand((batch, *sh), generator=gen) * 2.0 - 1.0 for sh in shapes]
            for _ in range(PRESAMPLE_BATCHED)
        ]

    def prepare(self) -> None:
        self.torch.set_num_threads(self.threads)  # cases are interleaved
        with self.torch.no_grad():
            self.env.reset()

    def run(self, n: int) -> None:
        pre, step = self.actions, self.env.step
        mask = len(pre) - 1
        with self.torch.no_grad():
            for i in range(n):
                step(pre[i & mask])


def _build_vmas(settings: BenchSettings) -> Runner:
    return _VmasLoop(settings.batch, settings.seed, threads=1)


def _build_vmas_threads(settings: BenchSettings) -> Runner:
    return _VmasLoop(settings.batch, settings.seed, threads=BATCHED_THREADS)


register_case(
    Case(
        key="parallel_env",
        label="(1) ParallelEnv API, single env",
        build=_build_parallel_env,
    )
)
register_case(
    Case(
        key="mpe2",
        label="(2) mpe2 simple_spread N=5, parallel, continuous",
        build=_build_mpe2,
    )
)
register_case(
    Case(
        key="batched",
        label="(3) batched core, no dicts, 1 thread",
        build=_build_batched,
    )
)
register_case(
    Case(key="floor", label="(4) no-physics ParallelEnv floor", build=_build_floor)
)
register_case(
    Case(
        key="batched_threads",
        label=f"(3b) batched core, {BATCHED_THREADS} numba threads",
        build=_build_batched_threads,
    )
)
register_case(
    Case(
        key="vmas",
        label=f"(V) VMAS simple_spread N={VMAS_AGENTS}, CPU, 1 torch thread",
        build=_build_vmas,
    )
)
register_case(
    Case(
        key="vmas_threads",
        label=(
            f"(Vb) VMAS simple_spread N={VMAS_AGENTS}, {BATCHED_THREADS} torch threads"
        ),
        build=_build_vmas_threads,
    )
)


def median_of(key: str) -> Callable[[Mapping[str, Any]], float | None]:
    def value(result: Mapping[str, Any]) -> float | None:
        case = result["cases"].get(key)
        return None if case is None or case["status"] != "ok" else case["median"]

    return value


def _ratio_of(key: str) -> Callable[[Mapping[str, Any]], float | None]:
    def value(result: Mapping[str, Any]) -> float | None:
        case = result["cases"].get(key)
        return None if case is None else case.get("ratio_vs_mpe2")

    return value


def _per_round_ratio(
    key: str, peer: str
) -> Callable[[Mapping[str, Any]], float | None]:
    """Median over rounds of rate(key) / rate(peer) (same machine state)."""

    def value(result: Mapping[str, Any]) -> float | None:
        a, b = result["cases"].get(key), result["cases"].get(peer)
        if not a or not b or a.get("status") != "ok" or b.get("status") != "ok":
            return None
        return statistics.median(
            x / y for x, y in zip(a["rates"], b["rates"], strict=True) if y > 0
        )

    return value


def _memory_growth(result: Mapping[str, Any]) -> float | None:
    mem = result.get("memory")
    return None if not mem else float(mem["tracemalloc_growth_kib"])


register_target(
    Target(
        key="parallel_env_rate",
        label="(1) ParallelEnv env-steps/s",
        threshold=25_000.0,
        unit="env-steps/s",
        value=median_of("parallel_env"),
    )
)
register_target(
    Target(
        key="parallel_env_vs_mpe2",
        label="(1)/(2) ratio vs mpe2 N=5",
        threshold=30.0,
        unit="x",
        value=_ratio_of("parallel_env"),
    )
)
register_target(
    Target(
        key="batched_rate",
        label="(3) batched core env-steps/s",
        threshold=100_000.0,
        unit="env-steps/s",
        value=median_of("batched"),
    )
)
#: Target: the batched core at least twice VMAS's rate, one thread each.
VMAS_RATIO_TARGET = 2.0
register_target(
    Target(
        key="batched_vs_vmas",
        label="(3)/(V) batched core vs VMAS simple_spread N=5, 1 thread each",
        threshold=VMAS_RATIO_TARGET,
        unit="x",
        value=_per_round_ratio("batched", "vmas"),
    )
)
register_target(
    Target(
        key="batched_threads_vs_vmas_threads",
        label=f"(3b)/(Vb) the same, {BATCHED_THREADS} threads each",
        threshold=VMAS_RATIO_TARGET,
        unit="x",
        value=_per_round_ratio("batched_threads", "vmas_threads"),
    )
)
