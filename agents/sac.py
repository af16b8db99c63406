"""SAC with parameter sharing on the batched VecEnv (one SB3 sub-env per agent).

The off-policy scratch learner: Stable-Baselines3's SAC, unchanged, on the same
:class:`masenv.clients.sb3_vec_env.Sb3VecEnv` as PPO. Every agent of every copy is one
SB3
sub-env, so one ``env.step`` adds ``B * N`` transitions to the replay buffer and one
actor and twin critic serve every agent (independent learners with shared
parameters, "ISAC"). The critics see the actor's inputs only (no privileged state).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecEnv

__all__ = ["ACTIVATIONS", "build_sac"]

#: Activation functions by name (the config stores names, not classes).
ACTIVATIONS: dict[str, type[torch.nn.Module]] = {
    "tanh": torch.nn.Tanh,
    "relu": torch.nn.ReLU,
}


def build_sac(
    venv: VecEnv,
    sac: Mapping[str, Any],
    seed: int,
    tensorboard_log: str | None = None,
) -> SAC:
    """An SB3 SAC for ``venv`` from the fields of :class:`train.learn.config.SACConfig`.

    Parameters
    ----------
    venv : VecEnv
        Training env (possibly wrapped in ``VecNormalize``; SB3 then stores raw
        transitions and normalises them when it samples).
    sac : mapping
        Hyper-parameters (SB3 names; ``net_arch``, ``activation``,
        ``log_std_init`` go into ``policy_kwargs``).
    seed : int
        ``SAC(seed=...)``: torch, the action space and the env copies.
    tensorboard_log : str, optional
        TensorBoard directory.
    """
    policy_kwargs = {
        "net_arch": list(sac["net_arch"]),
        "activation_fn": ACTIVATIONS[sac["activation"]],
        "log_std_init": sac["log_std_init"],
    }
    return SAC(
        "MlpPolicy",
        venv,
        learning_rate=sac["learning_rate"],
        buffer_size=sac["buffer_size"],
        learning_starts=sac["learning_starts"],
        batch_size=sac["batch_size"],
        tau=sac["tau"],
        gamma=sac["gamma"],
        train_freq=sac["train_freq"],
        gradient_steps=sac["gradient_steps"],
        ent_coef=sac["ent_coef"],
        target_entropy=sac["target_entropy"],
        policy_kwargs=policy_kwargs,
        tensorboard_log=tensorboard_log,
        seed=seed,
        device="cpu",
        verbose=0,
    )
