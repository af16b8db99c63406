"""Throughput benchmark of issue 2, section 6 (``masenv speed``).

All cases run on the same scenario (``default``: N = 5, 2 ms RK4, 10 plant steps per
env step, state delays and backlash on) in one process, with the hygiene of
``performance-notes.md`` sections 8-10:

* actions are presampled (``Box.sample()`` costs ~40 us per call on the dev box and
  would dominate), in one batched draw per case;
* every case is warmed up first (numba compiles or loads its cache on the first
  call), then its steps per repeat are calibrated so one repeat takes about
  ``seconds``;
* the cases are interleaved round-robin, ``repeats`` rounds, and reported as the
  median with the spread ``(max - min) / median``; ratios between cases are taken
  per round (same machine state) and their median is reported;
* every round also times the Python calibration loop ``sum(range(100000))``, so
  numbers from other machines (and load changes during the run) can be compared;
* episodes end at the scenario's horizon (2000 env steps by default) and are reset
  inside the timed loop, for our envs and for mpe2 (``max_cycles`` = the same
  2000), as a training loop would.

Default cases (``CASES``; :func:`register_case` adds more, e.g. closed-loop
controller cases or PPO, which then appear in the table and JSON):

1. ``parallel_env``: the PettingZoo ``ParallelEnv`` API, one env, dict actions.
2. ``mpe2``: mpe2 ``simple_spread_v3`` with N = 5 agents, continuous actions, same
   loop (skipped with a reason if mpe2 is not installed).
3. ``batched``: :class:`~masenv.simulator.core.BatchedCore` with B envs, arrays in and
out,
   no dicts; env-steps/s = batch steps/s * B. The kernels are serial (no
   ``prange``), so this runs on one thread.
4. ``floor``: a no-physics ``ParallelEnv`` with the same agents, spaces, action
   validation and output dicts: the cost of the Python API layer alone.
5. ``batched_threads``: case 3 with :data:`BATCHED_THREADS` numba threads.
6. ``vmas`` / ``vmas_threads``: VMAS ``simple_spread`` with N = 5 agents, B envs
   on CPU, continuous actions, ``torch.no_grad()``, presampled actions, torch on 1
   and on :data:`BATCHED_THREADS` threads (skipped with "not installed" if vmas,
   from the ``peers`` extra, is absent). The ratio rows (3)/(VMAS) and
   (3b)/(VMAS, 2 threads) are the per-round ratios of the batched cases to these.

For cases that simulate our plant the table also gives ns per agent-substep:
wall time per env step / (N agents x substeps plant steps).

Non-default PPO cases (issue 4; ``--cases`` with the keys of :data:`PPO_CASES`):
PPO end-to-end timesteps/s (timesteps / wall time of ``learn``, whole rollouts
per repeat) with ATCBAIC inside every env step
(:class:`agents.residual.ResidualCore`, 8 copies), next to the same PPO on
:class:`NullStepper` (same observation/action sizes and sub-envs, no work), with
SB3's default hyper-parameters and with ``masenv train``'s (n_steps=256,
batch_size=512); target: the first ratio >= 0.85. The batched trainer
(:mod:`train.learn.batched_ppo`: 256 copies per call, 64x64 actor and critic, 2
torch threads) in agent-steps/s next to the same trainer on :class:`NullStepper`;
targets: >= 100k agent-steps/s and a ratio >= 0.85.

Memory (:func:`measure_memory`): the ParallelEnv is stepped for L and for 10 L
steps; the tracemalloc peak of both runs and the resident set size (RSS) growth
over the 9 L extra steps show whether memory grows with episode length.

The functions here return plain data (JSON-serialisable dicts);
:func:`format_markdown` renders the tables the CLI prints.
"""

from __future__ import annotations

import dataclasses
import datetime
import gc
import math
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from masenv import scenarios
from masenv.clients.pettingzoo_env import ConsensusEnv
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore

__all__ = [
    "CASES",
    "PPO_CASES",
    "TARGETS",
    "BenchSettings",
    "Case",
    "CaseUnavailable",
    "FloorEnv",
    "NullStepper",
    "Runner",
    "Target",
    "calibration_ms",
    "format_markdown",
    "measure_memory",
    "register_case",
    "register_target",
    "run_speed",
]

#: Presampled action sets per case (a power of two, indexed with ``i & mask``).
PRESAMPLE = 256
#: Presampled action sets of the batched case (each is B x N x (1 + md) floats).
PRESAMPLE_BATCHED = 16
#: Iterations of the calibration loop per measurement (best of).
CALIBRATION_LOOPS = 10
#: Shortest probe used to estimate a case's rate (s) and its share of ``seconds``.
PROBE_MIN_S = 0.02
PROBE_SHARE = 0.1
#: Factor by which a probe aims past ``probe`` so that the loop ends quickly.
PROBE_OVERSHOOT = 1.2
#: Memory is "flat" if the 10x run's tracemalloc peak exceeds the 1x peak by less.
MEMORY_FLAT_BYTES = 64 * 1024
KIB = 1024


class CaseUnavailable(RuntimeError):
    """Raised by a case builder when the case cannot run here (reason as message)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class BenchSettings:
    """Settings of one benchmark run.

    Parameters
    ----------
    repeats : int
        Interleaved rounds; every case is timed once per round.
    seconds : float
        Target duration of one timed repeat of one case (s).
    batch : int
        Batch size B of the batched-core case.
    scenario : str
        Scenario name (the targets refer to ``default``).
    seed : int
        Seed of the envs and of the presampled actions.
    memory_steps : int
        Episode length L of the memory check (0 disables it).
    cases : tuple of str or None
        Keys of :data:`CASES` to run; ``None`` runs every default case.
    """

    repeats: int = 5
    seconds: float = 2.0
    batch: int = 1024
    scenario: str = "default"
    seed: int = 0
    memory_steps: int = 1000
    cases: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be an int >= 1, got {self.repeats!r}")
        if not self.seconds > 0:
            raise ValueError(f"seconds must be > 0, got {self.seconds!r}")
        if not isinstance(self.batch, int) or self.batch < 1:
            raise ValueError(f"batch must be an int >= 1, got {self.batch!r}")
        if not isinstance(self.memory_steps, int) or self.memory_steps < 0:
            raise ValueError(
                f"memory_steps must be an int >= 0, got {self.memory_steps}"
            )


class Runner(Protocol):
    """A prepared benchmark case.

    ``run(n)`` does ``n`` steps, each worth ``units_per_step`` env-steps and
    ``sim_dt`` simulated seconds per env-step (0 if the case simulates nothing of
    ours). ``prepare()`` runs untimed before every timed repeat.
    """

    units_per_step: int
    sim_dt: float

    def prepare(self) -> None:
        """Untimed set-up before a repeat (e.g. a reset)."""
        ...

    def run(self, n: int) -> None:
        """Do ``n`` steps (timed)."""
        ...


@dataclass(frozen=True, slots=True, kw_only=True)
class Case:
    """A registered benchmark case.

    Parameters
    ----------
    key : str
        Identifier (JSON key, ``--cases`` value).
    label : str
        Row label of the table.
    build : callable
        ``build(settings) -> Runner``; raises :class:`CaseUnavailable` to skip.
    default : bool
        Whether the case runs when ``settings.cases`` is ``None``.
    """

    key: str
    label: str
    build: Callable[[BenchSettings], Runner]
    default: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class Target:
    """A pass/miss criterion evaluated on the result dict.

    Parameters
    ----------
    key : str
        Identifier.
    label : str
        Row label of the targets table.
    threshold : float
        Required minimum of ``value(result)``.
    unit : str
        Unit shown next to values (``env-steps/s``, ``x``).
    value : callable
        ``value(result) -> float or None`` (``None``: not measured, e.g. skipped).
    """

    key: str
    label: str
    threshold: float
    unit: str
    value: Callable[[Mapping[str, Any]], float | None]


#: Registered cases in table order.
CASES: dict[str, Case] = {}
#: Registered targets in table order.
TARGETS: dict[str, Target] = {}


def register_case(case: Case) -> Case:
    """Add a case to :data:`CASES` (its key must be new)."""
    if case.key in CASES:
        raise ValueError(f"benchmark case {case.key!r} is already registered")
    CASES[case.key] = case
    return case


def register_target(target: Target) -> Target:
    """Add a target to :data:`TARGETS` (its key must be new)."""
    if target.key in TARGETS:
        raise ValueError(f"benchmark target {target.key!r} is already registered")
    TARGETS[target.key] = target
    return target


# -------------------------------------------------------------------------- cases
def _scenario(settings: BenchSettings) -> Scenario:
    return scenarios.get(settings.scenario)


def _dict_actions(
    agents: Sequence[str], box: spaces.Box, seed: int, count: int = PRESAMPLE
) -> list[dict[str, np.ndarray]]:
    """``count`` presampled action dicts, uniform in ``box``, in one batched draw."""
    rng = np.random.default_rng(seed)
    draw = rng.uniform(box.low, box.high, size=(count, len(agents), *box.shape))
    arr = draw.astype(box.dtype)
    return [dict(zip(agents, arr[i], strict=True)) for i in range(count)]


class _ParallelLoop:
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
    env = ConsensusEnv(_scenario(settings))
    loop = _ParallelLoop(env, env.scenario.sim.env_dt, settings.seed)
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
    scn = _scenario(settings)
    env = simple_spread_v3.parallel_env(
        N=scn.size, max_cycles=scn.sim.max_steps, continuous_actions=True
    )
    return _ParallelLoop(env, 0.0, settings.seed)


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
    scn = _scenario(settings)
    return _ParallelLoop(FloorEnv(scn), scn.sim.env_dt, settings.seed)


class _BatchedLoop:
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
    return _BatchedLoop(_scenario(settings), settings.batch, settings.seed)


#: Thread count of the threaded batched case (this machine has 2 cores).
BATCHED_THREADS = 2


def _build_batched_threads(settings: BenchSettings) -> Runner:
    return _BatchedLoop(
        _scenario(settings), settings.batch, settings.seed, threads=BATCHED_THREADS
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


def _median_of(key: str) -> Callable[[Mapping[str, Any]], float | None]:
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
        value=_median_of("parallel_env"),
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
        value=_median_of("batched"),
    )
)
#: Issue 7: the batched core at least twice VMAS's rate, one thread each.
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


# --------------------------------------------------------------------- PPO cases
#: Simulated copies of the PPO cases (issue 4: n_envs=8; SB3 sees 8 x N sub-envs).
PPO_COPIES = 8
#: PPO settings of the ``ppo_*_train`` cases: ``masenv train``'s defaults
#: (train.learn.config.PPOConfig), where the env share of the cost is largest.
PPO_TRAIN_KWARGS: dict[str, Any] = {"n_steps": 256, "batch_size": 512}


class NullStepper:
    """A zero-cost batched stepper with given sizes.

    Observations are zeros of the residual stepper's shape and bounds, rewards
    zeros, nothing diverges; the episode length is the residual stepper's. Driven
    through the same :class:`~masenv.clients.sb3_vec_env.Sb3VecEnv`, it gives the PPO
    throughput ceiling of this machine for the same obs/action sizes and number
    of sub-envs.
    """

    def __init__(self, like: Any) -> None:
        self.scenario = like.scenario
        self.num_envs = like.num_envs
        self._n = like.n_agents
        self._a = like.action_dim
        self._max = like.max_steps
        self._bounds = like.observation_bounds()
        d = self._bounds[0].shape[0]
        self._obs = np.zeros((self.num_envs, self._n, d), dtype=np.float32)
        self._rew = np.zeros((self.num_envs, self._n))
        self._state = np.zeros((self.num_envs, self._n, 1))
        self._t = np.zeros(self.num_envs)
        self._div = np.zeros(self.num_envs, dtype=bool)

    @property
    def n_agents(self) -> int:
        """N."""
        return self._n

    @property
    def action_dim(self) -> int:
        """Action length."""
        return self._a

    @property
    def max_steps(self) -> int:
        """Episode length."""
        return self._max

    @property
    def x(self) -> np.ndarray:
        """Zero states."""
        return self._state

    @property
    def u(self) -> np.ndarray:
        """Zero commands."""
        return self._rew

    @property
    def w(self) -> np.ndarray:
        """Zero actuator outputs."""
        return self._rew

    @property
    def t(self) -> np.ndarray:
        """Zero times."""
        return self._t

    @property
    def diverged(self) -> np.ndarray:
        """Nothing diverges."""
        return self._div

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the stepper it imitates."""
        return self._bounds

    def reset(self, seeds: Any = None, envs: Any = None) -> np.ndarray:
        """Zeros."""
        return self._obs.copy()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, Any, Any]:
        """Zeros, no work."""
        return self._obs.copy(), self._rew.copy(), self._div


class _PPOLoop:
    """``model.learn`` of whole rollouts; units = SB3 timesteps per rollout."""

    def __init__(self, venv: Any, ppo_kwargs: dict[str, Any], seed: int) -> None:
        import torch
        from stable_baselines3 import PPO

        torch.set_num_threads(1)
        self.model = PPO("MlpPolicy", venv, seed=seed, device="cpu", **ppo_kwargs)
        self.units_per_step = self.model.n_steps * venv.num_envs
        self.sim_dt = 0.0

    def prepare(self) -> None:
        pass

    def run(self, n: int) -> None:
        self.model.learn(n * self.units_per_step, reset_num_timesteps=False)


def _ppo_builder(
    zero_cost: bool, ppo_kwargs: dict[str, Any]
) -> Callable[[BenchSettings], Runner]:
    def build(settings: BenchSettings) -> Runner:
        try:
            from agents.residual import ResidualCore
            from masenv.clients.sb3_vec_env import Sb3VecEnv
        except ImportError as exc:  # the rl extra
            raise CaseUnavailable(f"needs the rl extra ({exc})") from exc
        core: Any = ResidualCore(_scenario(settings), PPO_COPIES)
        if zero_cost:
            core = NullStepper(core)
        venv = Sb3VecEnv(core=core)
        return _PPOLoop(venv, dict(ppo_kwargs), settings.seed)

    return build


for _key, _zero, _kw, _label in (
    (
        "ppo_residual",
        False,
        {},
        "(P1) PPO e2e, residual env (ATCBAIC inside), SB3 defaults",
    ),
    ("ppo_zero_cost", True, {}, "(P2) PPO e2e, zero-cost env, SB3 defaults"),
    (
        "ppo_residual_train",
        False,
        PPO_TRAIN_KWARGS,
        "(P3) PPO e2e, residual env, n_steps=256 batch=512",
    ),
    (
        "ppo_zero_cost_train",
        True,
        PPO_TRAIN_KWARGS,
        "(P4) PPO e2e, zero-cost env, n_steps=256 batch=512",
    ),
):
    register_case(
        Case(key=_key, label=_label, build=_ppo_builder(_zero, _kw), default=False)
    )


def _scratch_builder(zero_cost: bool) -> Callable[[BenchSettings], Runner]:
    """PPO from scratch as ``masenv train ppo`` trains it: the learner view
    (:data:`train.learn.config.LEARNER_PRESET`), policy inputs, ``VecNormalize``,
    :data:`PPO_TRAIN_KWARGS`; or the same sizes on a zero-cost stepper."""

    def build(settings: BenchSettings) -> Runner:
        try:
            from stable_baselines3.common.vec_env import VecNormalize

            from agents.ppo import make_vec_env
            from masenv.clients.sb3_vec_env import Sb3VecEnv
            from train.learn.config import LEARNER_PRESET
        except ImportError as exc:  # the rl extra
            raise CaseUnavailable(f"needs the rl extra ({exc})") from exc
        venv: Any
        venv, _ = make_vec_env(
            "ppo", _scenario(settings), PPO_COPIES, options=LEARNER_PRESET
        )
        if zero_cost:
            venv = Sb3VecEnv(core=NullStepper(venv.core))
        venv = VecNormalize(venv, gamma=0.99)
        return _PPOLoop(venv, dict(PPO_TRAIN_KWARGS), settings.seed)

    return build


for _key, _zero, _label in (
    (
        "ppo_scratch_train",
        False,
        "(P5) PPO e2e from scratch (learner view), n_steps=256 batch=512",
    ),
    (
        "ppo_zero_cost_scratch_train",
        True,
        "(P6) PPO e2e, zero-cost env of (P5)'s sizes, n_steps=256 batch=512",
    ),
):
    register_case(
        Case(key=_key, label=_label, build=_scratch_builder(_zero), default=False)
    )

#: Batched trainer of the ``ppo_batched*`` cases: copies per call, steps per
#: rollout, torch threads (the 2 cores of the dev box), the 64x64 actor.
BATCHED_PPO_KWARGS: dict[str, Any] = {
    "num_envs": 256,
    "n_steps": 32,
    "threads": 2,
    "hidden": (64, 64),
    "critic_hidden": (64, 64),
}


class _BatchedPPOLoop:
    """Iterations (one rollout of every copy, then its PPO epochs) of the batched
    trainer; units = agent-steps per iteration."""

    def __init__(self, zero_cost: bool, kwargs: dict[str, Any], seed: int) -> None:
        from train.learn.batched_ppo import BatchedPPO, BatchedPPOConfig

        cfg = BatchedPPOConfig(seed=seed, **kwargs)
        self.trainer = BatchedPPO(cfg, NullStepper if zero_cost else None)
        self.units_per_step = cfg.n_steps * cfg.num_envs * self.trainer.n_agents
        self.sim_dt = 0.0

    def prepare(self) -> None:
        pass

    def run(self, n: int) -> None:
        for _ in range(n):
            self.trainer.iterate()


def _batched_builder(
    zero_cost: bool, kwargs: dict[str, Any]
) -> Callable[[BenchSettings], Runner]:
    """The batched PPO trainer (:mod:`train.learn.batched_ppo`) on the learner view
    of the default scenario, or on a zero-cost stepper of the same sizes."""

    def build(settings: BenchSettings) -> Runner:
        try:
            import torch  # noqa: F401
        except ImportError as exc:  # the rl extra
            raise CaseUnavailable(f"needs the rl extra ({exc})") from exc
        return _BatchedPPOLoop(zero_cost, dict(kwargs), settings.seed)

    return build


for _key, _zero, _label in (
    (
        "ppo_batched",
        False,
        "(P7) batched PPO e2e (learner view, 256 copies, 64x64), agent-steps/s",
    ),
    (
        "ppo_zero_cost_batched",
        True,
        "(P8) batched PPO e2e, zero-cost env of (P7)'s sizes, agent-steps/s",
    ),
):
    register_case(
        Case(
            key=_key,
            label=_label,
            build=_batched_builder(_zero, BATCHED_PPO_KWARGS),
            default=False,
        )
    )

#: Cases ``masenv speed --ppo`` runs (SB3 defaults; the train-settings pairs too;
#: the batched trainer and its zero-cost ceiling).
PPO_CASES = (
    "ppo_residual",
    "ppo_zero_cost",
    "ppo_residual_train",
    "ppo_zero_cost_train",
    "ppo_scratch_train",
    "ppo_zero_cost_scratch_train",
    "ppo_batched",
    "ppo_zero_cost_batched",
)


def _ppo_ratio(key: str, ceiling: str) -> Callable[[Mapping[str, Any]], float | None]:
    def value(result: Mapping[str, Any]) -> float | None:
        a, b = result["cases"].get(key), result["cases"].get(ceiling)
        if not a or not b or a.get("status") != "ok" or b.get("status") != "ok":
            return None
        return statistics.median(
            x / y for x, y in zip(a["rates"], b["rates"], strict=True) if y > 0
        )

    return value


register_target(
    Target(
        key="ppo_vs_zero_cost",
        label="(P1)/(P2) PPO e2e fps, base controller in the loop vs zero-cost env",
        threshold=0.85,
        unit="ratio",
        value=_ppo_ratio("ppo_residual", "ppo_zero_cost"),
    )
)


register_target(
    Target(
        key="ppo_scratch_vs_zero_cost",
        label="(P5)/(P6) PPO e2e fps from scratch, env in the loop vs zero-cost env",
        threshold=0.85,
        unit="ratio",
        value=_ppo_ratio("ppo_scratch_train", "ppo_zero_cost_scratch_train"),
    )
)

#: The batched trainer's end-to-end rate target (agent-steps/s, 64x64 actor).
BATCHED_PPO_RATE_TARGET = 100_000.0
register_target(
    Target(
        key="ppo_batched_rate",
        label="(P7) batched PPO e2e agent-steps/s",
        threshold=BATCHED_PPO_RATE_TARGET,
        unit="agent-steps/s",
        value=_median_of("ppo_batched"),
    )
)
register_target(
    Target(
        key="ppo_batched_vs_zero_cost",
        label="(P7)/(P8) batched PPO e2e, env in the loop vs zero-cost env",
        threshold=0.85,
        unit="ratio",
        value=_ppo_ratio("ppo_batched", "ppo_zero_cost_batched"),
    )
)


# ------------------------------------------------------------------------ harness
def calibration_ms(loops: int = CALIBRATION_LOOPS) -> float:
    """Best-of-``loops`` time of ``sum(range(100000))`` in milliseconds.

    About 0.7-0.9 ms on a typical desktop, 1.5-2.2 ms on the project's dev box.
    """
    best = math.inf
    for _ in range(loops):
        t0 = time.perf_counter()
        sum(range(100000))
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def _timed(runner: Runner, n: int) -> float:
    runner.prepare()
    gc.collect()
    t0 = time.perf_counter()
    runner.run(n)
    return time.perf_counter() - t0


def _calibrate_steps(runner: Runner, seconds: float) -> tuple[int, float]:
    """Warm up (first call: numba compile or cache load), then size one repeat."""
    runner.prepare()
    t0 = time.perf_counter()
    runner.run(1)
    warmup_s = time.perf_counter() - t0
    probe = max(PROBE_MIN_S, PROBE_SHARE * seconds)
    n = 1
    while True:
        elapsed = _timed(runner, n)
        if elapsed >= probe:
            break
        grow = math.ceil(n * PROBE_OVERSHOOT * probe / max(elapsed, 1e-9))
        n = max(n + 1, min(10 * n, grow))
    return max(1, round(n * seconds / elapsed)), warmup_s


def _stats(rates: list[float]) -> dict[str, float]:
    med = statistics.median(rates)
    return {
        "median": med,
        "min": min(rates),
        "max": max(rates),
        "spread": (max(rates) - min(rates)) / med if med > 0 else math.nan,
    }


def _rss_bytes() -> int | None:
    """Current resident set size (Linux ``/proc``), else the peak from getrusage."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return int(peak) * (1 if sys.platform == "darwin" else KIB)


def measure_memory(
    scenario: str | Scenario = "default", steps: int = 1000, seed: int = 0
) -> dict[str, Any]:
    """Memory of the ParallelEnv for episode lengths L = ``steps`` and 10 L.

    Parameters
    ----------
    scenario : str or Scenario, optional
        Scenario (``render_mode=None``: the env keeps no history).
    steps : int, optional
        L, in env steps.
    seed : int, optional
        Seed of the env and of the presampled actions.

    Returns
    -------
    dict
        ``tracemalloc_peak_kib`` for 1 L and 10 L (peak traced allocation during
        the run, above the level at its start), their difference
        ``tracemalloc_growth_kib``, ``rss_growth_kib`` (resident memory after 10 L
        steps minus after L steps, untraced run), and ``flat`` (growth below
        :data:`MEMORY_FLAT_BYTES`).
    """
    scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
    # One episode longer than 10 L, so both runs step inside one episode: a reset's
    # transient buffers (history weights, leader table) in the 10 L run only would
    # read as growth with episode length (it did: +149 KiB from resets alone).
    n_steps = 10 * steps + 1
    sim = dataclasses.replace(scn.sim, horizon=n_steps * scn.sim.env_dt)
    scn = dataclasses.replace(scn, sim=sim)
    env = ConsensusEnv(scn, max_cycles=n_steps)
    loop = _ParallelLoop(env, scn.sim.env_dt, seed)
    # zero commands: random ones drive the open loop past state_bound within a few
    # thousand steps, and the resets that follow would be measured, not the steps
    loop.actions = [{a: np.zeros_like(v) for a, v in d.items()} for d in loop.actions]
    loop.run(2)  # warm-up
    peaks: dict[int, int] = {}
    for mult in (1, 10):
        loop.prepare()
        gc.collect()
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        loop.run(mult * steps)
        peaks[mult] = tracemalloc.get_traced_memory()[1] - base
        tracemalloc.stop()
    loop.prepare()
    loop.run(steps)
    gc.collect()
    rss_1 = _rss_bytes()
    loop.run(9 * steps)
    gc.collect()
    rss_10 = _rss_bytes()
    growth = peaks[10] - peaks[1]
    return {
        "steps": steps,
        "tracemalloc_peak_kib": {"1x": peaks[1] / KIB, "10x": peaks[10] / KIB},
        "tracemalloc_growth_kib": growth / KIB,
        "rss_growth_kib": None
        if rss_1 is None or rss_10 is None
        else (rss_10 - rss_1) / KIB,
        "flat": growth < MEMORY_FLAT_BYTES,
        "episodes_reset": loop.episodes,
    }


def _machine() -> dict[str, Any]:
    import numba

    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "loadavg": load,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threads": numba.get_num_threads(),
        "utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds"
        ),
    }


def _selected(settings: BenchSettings) -> list[Case]:
    if settings.cases is None:
        return [c for c in CASES.values() if c.default]
    unknown = [k for k in settings.cases if k not in CASES]
    if unknown:
        raise ValueError(
            f"unknown benchmark case(s) {unknown}; known: {', '.join(CASES)}"
        )
    return [CASES[k] for k in settings.cases]


def run_speed(settings: BenchSettings | None = None) -> dict[str, Any]:
    """Run the benchmark and return its results as a JSON-serialisable dict.

    Parameters
    ----------
    settings : BenchSettings, optional
        Defaults: 5 repeats of 2 s per case, B = 1024, the ``default`` scenario.

    Returns
    -------
    dict
        ``settings``, ``machine``, ``calibration`` (ms of the calibration loop,
        per round), ``cases`` (per key: ``label``, ``status`` ``"ok"`` or
        ``"skipped"`` with ``reason``, ``rates`` in env-steps/s per round,
        ``median``/``min``/``max``/``spread``, ``steps_per_repeat``,
        ``units_per_step``, ``warmup_s``, ``real_time_factor`` = simulated seconds
        per wall second, ``ratio_vs_mpe2`` = median of per-round ratios),
        ``memory`` (see :func:`measure_memory`, or ``None``) and ``targets``
        (``label``, ``value``, ``threshold``, ``unit``, ``passed``: bool, or None if
        not measured).
    """
    st = BenchSettings() if settings is None else settings
    selected = _selected(st)
    cases: dict[str, dict[str, Any]] = {}
    runners: dict[str, tuple[Runner, int]] = {}
    calib_start = calibration_ms()
    for case in selected:
        entry: dict[str, Any] = {"label": case.label}
        cases[case.key] = entry
        try:
            runner = case.build(st)
        except CaseUnavailable as exc:
            entry.update(status="skipped", reason=str(exc))
            continue
        n, warm = _calibrate_steps(runner, st.seconds)
        runners[case.key] = (runner, n)
        entry.update(
            status="ok",
            steps_per_repeat=n,
            units_per_step=runner.units_per_step,
            warmup_s=warm,
            rates=[],
        )
    calib_rounds = []
    for _ in range(st.repeats):
        calib_rounds.append(calibration_ms())
        for key, (runner, n) in runners.items():
            elapsed = _timed(runner, n)
            cases[key]["rates"].append(n * runner.units_per_step / elapsed)
    mpe = cases.get("mpe2", {}).get("rates")
    for key, (runner, _) in runners.items():
        entry = cases[key]
        entry.update(_stats(entry["rates"]))
        entry["real_time_factor"] = (
            entry["median"] * runner.sim_dt if runner.sim_dt > 0 else None
        )
        entry["ratio_vs_mpe2"] = (
            statistics.median(
                r / m for r, m in zip(entry["rates"], mpe, strict=True) if m > 0
            )
            if mpe and key != "mpe2"
            else None
        )
        if isinstance(runner, _BatchedLoop):
            entry["diverged_envs"] = runner.diverged_envs
        per_env = getattr(runner, "agent_substeps", 0)
        entry["ns_per_agent_substep"] = (
            1e9 / (entry["median"] * per_env)
            if per_env and entry["median"] > 0
            else None
        )
    memory = (
        measure_memory(st.scenario, st.memory_steps, st.seed)
        if st.memory_steps > 0
        else None
    )
    result: dict[str, Any] = {
        "settings": dataclasses.asdict(st),
        "machine": _machine(),
        "calibration": {
            "ms_before": calib_start,
            "ms_per_round": calib_rounds,
            "ms_median": statistics.median(calib_rounds),
        },
        "cases": cases,
        "memory": memory,
    }
    targets = []
    for tgt in TARGETS.values():
        value = tgt.value(result)
        targets.append(
            {
                "key": tgt.key,
                "label": tgt.label,
                "value": value,
                "threshold": tgt.threshold,
                "unit": tgt.unit,
                "passed": None if value is None else bool(value >= tgt.threshold),
            }
        )
    if memory is not None:
        targets.append(
            {
                "key": "memory_flat",
                "label": "memory flat in episode length",
                "value": memory["tracemalloc_growth_kib"],
                "threshold": MEMORY_FLAT_BYTES / KIB,
                "unit": "KiB growth",
                "passed": bool(memory["flat"]),
            }
        )
    result["targets"] = targets
    return result


# --------------------------------------------------------------------- formatting
def _num(value: float | None, unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    if unit == "x":
        return f"{value:.1f}x"
    if abs(value) >= 100:
        return f"{value:,.0f}"
    return f"{value:.3g}"


def _verdict(passed: bool | None) -> str:
    return "n/a" if passed is None else ("PASS" if passed else "MISS")


def format_markdown(result: Mapping[str, Any]) -> str:
    """Render :func:`run_speed` results as Markdown (cases, targets, memory).

    Parameters
    ----------
    result : mapping
        Output of :func:`run_speed` (or its JSON).

    Returns
    -------
    str
        The tables and a short header with settings, machine and calibration.
    """
    st, mach, cal = result["settings"], result["machine"], result["calibration"]
    load = mach.get("loadavg")
    load_s = "n/a" if not load else ", ".join(f"{v:.2f}" for v in load)
    lines = [
        f"masenv speed: scenario `{st['scenario']}`, {st['repeats']} interleaved "
        f"repeats of ~{st['seconds']:g} s per case, B={st['batch']}",
        f"python {mach['python']}, numpy {mach['numpy']}, numba {mach['numba']}, "
        f"{mach['cpu_count']} CPUs, load average {load_s}; calibration loop "
        f"`sum(range(100000))`: {cal['ms_median']:.2f} ms (median of rounds; "
        "typical desktop 0.7-0.9 ms)",
        "",
        "| case | env-steps/s (median) | spread | min - max | x mpe2 | "
        "real-time factor | ns / agent-substep |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for entry in result["cases"].values():
        if entry["status"] != "ok":
            lines.append(f"| {entry['label']} | skipped: {entry['reason']} | | | | | |")
            continue
        rtf = entry.get("real_time_factor")
        ns = entry.get("ns_per_agent_substep")
        lines.append(
            f"| {entry['label']} | {_num(entry['median'])} | "
            f"{100 * entry['spread']:.0f}% | "
            f"{_num(entry['min'])} - {_num(entry['max'])} | "
            f"{_num(entry.get('ratio_vs_mpe2'), 'x')} | "
            f"{_num(rtf, 'x')} | {_num(ns)} |"
        )
    lines += ["", "| target | measured | required | result |", "|---|---:|---:|---|"]
    for tgt in result["targets"]:
        unit = tgt["unit"]
        req = (
            f"< {tgt['threshold']:g} {unit}"
            if tgt["key"] == "memory_flat"
            else f">= {_num(tgt['threshold'], unit)}"
        )
        val = tgt["value"]
        if tgt["key"] == "memory_flat" and val is not None:
            shown = f"{val:+.1f} {unit}"
        else:
            shown = _num(val, unit)
        lines.append(
            f"| {tgt['label']} | {shown} | {req} | {_verdict(tgt['passed'])} |"
        )
    mem = result.get("memory")
    if mem:
        peak = mem["tracemalloc_peak_kib"]
        rss = mem["rss_growth_kib"]
        rss_s = "n/a" if rss is None else f"{rss:+.0f} KiB"
        lines += [
            "",
            f"memory (ParallelEnv, L={mem['steps']} steps): tracemalloc peak "
            f"{peak['1x']:.1f} KiB at L vs {peak['10x']:.1f} KiB at 10 L; "
            f"RSS growth over the extra 9 L steps {rss_s}",
        ]
    return "\n".join(lines)
