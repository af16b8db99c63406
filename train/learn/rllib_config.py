"""Settings of ``masenv train --engine rllib`` (no Ray import: the CLI parser uses it).

:class:`RllibSettings` holds what only the RLlib engine has (env runners, the
Ray address, the env glue, the policy mapping); everything the two engines share
(scenario, seeds, budget, PPO hyper-parameters, evaluation, checkpoints) stays in
:class:`train.learn.config.TrainConfig`, so ``--set ppo.learning_rate=1e-4`` means the
same for both. How each :class:`~train.learn.config.PPOConfig` field maps onto RLlib is
in :func:`train.learn.rllib.build_algo_config`.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any

from agents import registry

__all__ = [
    "ENV_KINDS",
    "POLICY_MODES",
    "RllibSettings",
    "add_arguments",
    "engine_of",
    "settings_from_args",
]

# : Env glue: ``batched`` = :class:`masenv.clients.rllib_env.RllibBatchedEnv` (B copies
# in
#: one compiled call, one RLlib agent per (copy, follower)); ``pettingzoo`` =
#: RLlib's ``ParallelPettingZooEnv(masenv.parallel_env(...))``, one copy per env.
ENV_KINDS: tuple[str, ...] = ("batched", "pettingzoo")
#: ``shared``: one RLModule for every agent (the agent-type one-hot is in the
#: observation, as for SB3); ``per-type``: one RLModule per agent type present.
POLICY_MODES: tuple[str, ...] = ("shared", "per-type")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass(frozen=True, slots=True, kw_only=True)
class RllibSettings:
    """What only the RLlib engine needs.

    Parameters
    ----------
    num_env_runners : int
        Remote RLlib env runners (Ray actors) sampling in parallel; 0 samples in
        the driver process (no extra process; fully deterministic).
    env : str
        Env glue, one of :data:`ENV_KINDS`.
    copies : int or None
        Simulated copies per env (``batched`` only); None: ``TrainConfig.n_envs``.
        With R runners R * copies copies sample in parallel; the rollout size
        (``ppo.n_steps * n_envs * N`` agent steps per PPO update) does not
        change with R.
    policies : str
        One of :data:`POLICY_MODES`.
    address : str or None
        Ray cluster to join (``ray.init(address=...)``, e.g. ``"auto"`` or
        ``"ray://head:10001"``); None starts a local Ray instance.
    num_cpus_per_env_runner : int
        CPUs Ray reserves for each env runner.
    vf_clip_param : float or None
        RLlib's value-loss clip; None: no clip (SB3's PPO has none).
    envs_per_runner : int
        RLlib's own vectorisation (``num_envs_per_env_runner``): this many envs
        per runner in a ``SyncVectorMultiAgentEnv`` (a Python loop over the envs,
        with a deep copy of their observations each step); RLlib seeds env k of
        runner w with ``seed + w + k``, so runners share env seeds when this is
        above 1. The batched env vectorises inside one compiled call instead.
    """

    num_env_runners: int = 1
    env: str = "batched"
    copies: int | None = None
    policies: str = "shared"
    address: str | None = None
    num_cpus_per_env_runner: int = 1
    vf_clip_param: float | None = None
    envs_per_runner: int = 1

    def __post_init__(self) -> None:
        o = "RllibSettings"
        if not _is_int(self.num_env_runners) or self.num_env_runners < 0:
            raise ValueError(
                f"{o}.num_env_runners: must be an int >= 0, "
                f"got {self.num_env_runners!r}"
            )
        if self.env not in ENV_KINDS:
            raise ValueError(f"{o}.env: one of {ENV_KINDS}, got {self.env!r}")
        if self.copies is not None and (not _is_int(self.copies) or self.copies < 1):
            raise ValueError(f"{o}.copies: must be an int >= 1, got {self.copies!r}")
        if self.env == "pettingzoo" and self.copies not in (None, 1):
            raise ValueError(f"{o}.copies: the pettingzoo env holds one copy")
        if self.policies not in POLICY_MODES:
            raise ValueError(
                f"{o}.policies: one of {POLICY_MODES}, got {self.policies!r}"
            )
        if self.address is not None and not (
            isinstance(self.address, str) and self.address
        ):
            raise ValueError(f"{o}.address: a non-empty string or None")
        if (
            not _is_int(self.num_cpus_per_env_runner)
            or self.num_cpus_per_env_runner < 0
        ):
            raise ValueError(f"{o}.num_cpus_per_env_runner: must be an int >= 0")
        if not _is_int(self.envs_per_runner) or self.envs_per_runner < 1:
            raise ValueError(f"{o}.envs_per_runner: must be an int >= 1")
        v = self.vf_clip_param
        if v is not None and not (
            isinstance(v, (int, float)) and math.isfinite(v) and v > 0
        ):
            raise ValueError(f"{o}.vf_clip_param: a number > 0 or None, got {v!r}")

    def copies_for(self, n_envs: int) -> int:
        """Copies per env: ``copies``, else ``n_envs`` (``batched``), else 1."""
        if self.env == "pettingzoo":
            return 1
        return n_envs if self.copies is None else self.copies


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Engine flags of ``masenv train`` (beside the learner config's flags)."""
    group = parser.add_argument_group("engine (RLlib flags need the ray extra)")
    group.add_argument(
        "--engine",
        choices=registry.engines(),
        default=None,
        help="sb3 (Stable-Baselines3) or rllib (RLlib multi-agent PPO); default: "
        "the kind's first engine in agents.registry (sb3 for the shipped kinds)",
    )
    group.add_argument(
        "--num-env-runners",
        type=int,
        default=None,
        help="rllib: remote env runners sampling in parallel (0: in-process; "
        "default 1)",
    )
    group.add_argument(
        "--address",
        default=None,
        help="rllib: Ray cluster address (e.g. auto); default: start a local Ray",
    )
    group.add_argument(
        "--policies",
        choices=POLICY_MODES,
        default=None,
        help="rllib: one shared policy (default) or one per agent type",
    )
    group.add_argument(
        "--rllib-env",
        choices=ENV_KINDS,
        default=None,
        help="rllib: batched env (default) or RLlib's ParallelPettingZooEnv",
    )
    group.add_argument(
        "--envs-per-runner",
        type=int,
        default=None,
        help="rllib: RLlib's num_envs_per_env_runner (a vector of envs per runner)",
    )
    group.add_argument(
        "--copies-per-runner",
        type=int,
        default=None,
        help="rllib, batched env: simulated copies per env runner (default --n-envs)",
    )


#: ``masenv train`` flags that only the RLlib engine reads (argparse dest names).
RLLIB_FLAGS = (
    "num_env_runners",
    "address",
    "policies",
    "rllib_env",
    "copies_per_runner",
    "envs_per_runner",
)


def engine_of(args: argparse.Namespace, default: str = "sb3") -> str:
    """The engine of parsed ``masenv train`` arguments (``default`` if unset).

    Raises
    ------
    ValueError
        If an RLlib-only flag is given without ``--engine rllib`` (it would be
        ignored silently otherwise).
    """
    engine = str(getattr(args, "engine", None) or default)
    given = [f for f in RLLIB_FLAGS if getattr(args, f, None) is not None]
    if engine != "rllib" and given:
        flags = ", ".join("--" + f.replace("_", "-") for f in given)
        raise ValueError(f"{flags} need --engine rllib")
    return engine


def settings_from_args(args: argparse.Namespace) -> RllibSettings:
    """:class:`RllibSettings` of parsed arguments (flags left out keep defaults)."""
    given = {
        "num_env_runners": getattr(args, "num_env_runners", None),
        "address": getattr(args, "address", None),
        "policies": getattr(args, "policies", None),
        "env": getattr(args, "rllib_env", None),
        "copies": getattr(args, "copies_per_runner", None),
        "envs_per_runner": getattr(args, "envs_per_runner", None),
    }
    return RllibSettings(**{k: v for k, v in given.items() if v is not None})
