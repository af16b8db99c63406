"""The PPO cases of ``masenv speed --ppo``: end-to-end PPO fps, env vs zero-cost env.

Importing this module registers them (not run by default) and their targets.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from train.speed.loops import median_of, scenario_of
from train.speed.registry import (
    BenchSettings,
    Case,
    CaseUnavailable,
    Runner,
    Target,
    register_case,
    register_target,
)

__all__ = [
    "BATCHED_PPO_KWARGS",
    "PPO_CASES",
    "PPO_COPIES",
    "PPO_TRAIN_KWARGS",
    "NullStepper",
]

#: Simulated copies of the PPO cases (n_envs=8, as trained; SB3 sees 8 x N sub-envs).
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
        core: Any = ResidualCore(scenario_of(settings), PPO_COPIES)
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

            from agents.sb3_build import make_vec_env
            from masenv.clients.sb3_vec_env import Sb3VecEnv
            from train.learn.config import LEARNER_PRESET
        except ImportError as exc:  # the rl extra
            raise CaseUnavailable(f"needs the rl extra ({exc})") from exc
        venv: Any
        venv, _ = make_vec_env(
            "ppo", scenario_of(settings), PPO_COPIES, options=LEARNER_PRESET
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
#: rollout, CPU threads (the 2 cores of the dev box: the update's actor and
#: critic halves side by side, one torch intra-op thread each), the 64x64 actor;
#: epochs and minibatches are the trainer's defaults (the shipped update shape).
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
        "(P7) batched PPO e2e (learner view, 256 copies x 32 steps, 64x64, 2 threads), "
        "agent-steps/s",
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
        value=median_of("ppo_batched"),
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
