"""Building SB3 learners: the parameter-sharing VecEnv and the PPO model.

:func:`make_vec_env` turns a scenario into the SB3 ``VecEnv`` a learner of a kind
trains on (one SB3 sub-env per agent, one network for all agents; observations are
the policy inputs of :mod:`agents.policy_input`); :func:`build_ppo` makes the PPO of
every PPO kind of :mod:`agents.registry` from its hyper-parameters (a residual kind
starts exactly at its base controller: zero mean head, low initial log-std; a
``central_critic`` kind reads the global state in its critic only). The bundles
these models go into are :mod:`agents.sb3_policy`'s; SAC is built by
:mod:`agents.sac`. No training loop lives here (see :mod:`train.learn.sb3`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from agents import registry
from agents.learned_rollout import learner_view
from agents.mappo import CentralCriticPolicy, CriticStateStepper
from agents.policy_input import (
    DEFAULT_MAX_NEIGHBOURS,
    FeatureStepper,
    PolicyInput,
    default_entries,
    entries_of,
)
from agents.residual import ResidualConfig, ResidualCore
from agents.sac import ACTIVATIONS
from masenv.clients.learner_view import LearnerOptions, LearnerStepper
from masenv.clients.sb3_vec_env import Sb3VecEnv
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore

__all__ = [
    "ACTIVATIONS",
    "build_ppo",
    "critic_only",
    "make_vec_env",
    "zero_mean_head",
]


def make_vec_env(
    kind: str,
    scenario: Scenario,
    num_envs: int,
    residual: ResidualConfig | None = None,
    entries: Sequence[str] | None = None,
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS,
    options: LearnerOptions | None = None,
    critic_state: bool = False,
) -> tuple[Sb3VecEnv, PolicyInput]:
    """Parameter-sharing SB3 VecEnv for training a policy of ``kind``.

    A kind acting with the env's own action (:mod:`agents.registry`) trains on
    the batched core at the scenario's ``substeps`` (one compiled call per step,
    the env's own reward); a residual kind on a
    :class:`~agents.residual.ResidualCore`. The VecEnv's observations are the
    policy inputs (:class:`~agents.policy_input.FeatureStepper`). The env is not
    seeded here: ``PPO(seed=...)`` seeds copy b with ``seed + b``.

    Parameters
    ----------
    entries : sequence of str, optional
        Policy input blocks (default :func:`default_entries`).
    max_neighbours : int
        Neighbour slots of the policy input.
    options : LearnerOptions, optional
        Command scaling, observation features and reward terms of the learner's
        view (:class:`masenv.clients.learner_view.LearnerStepper`; scratch kinds only).
    critic_state : bool
        Append the global state to every observation for a centralised critic
        (:class:`agents.mappo.CriticStateStepper`, a kind with ``central_critic``);
        the policy input stays the first ``policy_input.size`` entries.

    Returns
    -------
    venv : Sb3VecEnv
    policy_input : PolicyInput
        What the trained policy reads (goes into its bundle).
    """
    stepper: BatchedCore | ResidualCore | LearnerStepper
    if registry.get(kind).is_residual:
        stepper = ResidualCore(scenario, num_envs, residual)
    else:
        stepper = learner_view(BatchedCore(scenario, num_envs), options)
    names = default_entries(kind, stepper) if entries is None else tuple(entries)
    source = entries_of(stepper)
    pin = PolicyInput.for_source(names, source, scenario, max_neighbours)
    binding = pin.bind(source, scenario)
    inputs: Any = FeatureStepper(stepper, binding)
    if critic_state:
        inputs = CriticStateStepper(inputs)
    return Sb3VecEnv(core=inputs), pin


def zero_mean_head(model: PPO) -> None:
    """Zero the weight and bias of the policy's mean head (deterministic output 0)."""
    head = model.policy.action_net
    assert isinstance(head, torch.nn.Linear)
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()


def _actor_parameters(model: PPO) -> list[torch.nn.Parameter]:
    pol = model.policy
    params = list(pol.mlp_extractor.policy_net.parameters())
    params += list(pol.action_net.parameters())
    params.append(pol.log_std)
    if not pol.share_features_extractor:
        params += list(pol.pi_features_extractor.parameters())
    return params


def critic_only(model: PPO, frozen: bool) -> None:
    """Freeze (``frozen=True``) or release the actor: critic warm-up.

    With the actor frozen a PPO update only fits the value function, so the critic
    learns the base controller's value before the residual moves (residual policy
    learning, staged training). Parameters with ``requires_grad=False`` get no
    gradient and Adam leaves them unchanged.
    """
    for p in _actor_parameters(model):
        p.requires_grad_(not frozen)


def build_ppo(
    venv: VecEnv,
    kind: str,
    ppo: Mapping[str, Any],
    seed: int,
    tensorboard_log: str | None = None,
    actor_dim: int | None = None,
) -> PPO:
    """An SB3 PPO for ``venv`` from the hyper-parameters of ``ppo``.

    Parameters
    ----------
    venv : VecEnv
        Training env (possibly wrapped in ``VecNormalize``).
    kind : str
        Policy kind (:mod:`agents.registry`); a residual kind zeroes the mean head,
        a ``central_critic`` kind gets :class:`agents.mappo.CentralCriticPolicy`.
    ppo : mapping
        Fields of :class:`train.learn.config.PPOConfig` (resolved: ``log_std_init``
        set).
    seed : int
        ``PPO(seed=...)``: torch, the action space and the env copies.
    tensorboard_log : str, optional
        TensorBoard directory.
    actor_dim : int, optional
        A ``central_critic`` kind: the policy-input part P of the observation (the
        actor's whole input; the rest is the critic's state, :mod:`agents.mappo`).
    """
    net = list(ppo["net_arch"])
    policy_kwargs: dict[str, Any] = {
        "net_arch": {"pi": net, "vf": list(ppo.get("vf_arch") or net)},
        "activation_fn": ACTIVATIONS[ppo["activation"]],
        "ortho_init": ppo["ortho_init"],
        "log_std_init": ppo["log_std_init"],
    }
    learner = registry.get(kind)
    policy: Any = "MlpPolicy"
    if learner.central_critic:
        if actor_dim is None:
            raise ValueError(f"build_ppo: kind {kind!r} needs actor_dim")
        policy = CentralCriticPolicy
        policy_kwargs["actor_dim"] = actor_dim
    model = PPO(
        policy,
        venv,
        learning_rate=ppo["learning_rate"],
        n_steps=ppo["n_steps"],
        batch_size=ppo["batch_size"],
        n_epochs=ppo["n_epochs"],
        gamma=ppo["gamma"],
        gae_lambda=ppo["gae_lambda"],
        clip_range=ppo["clip_range"],
        ent_coef=ppo["ent_coef"],
        vf_coef=ppo["vf_coef"],
        max_grad_norm=ppo["max_grad_norm"],
        target_kl=ppo["target_kl"],
        policy_kwargs=policy_kwargs,
        tensorboard_log=tensorboard_log,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    if learner.is_residual:
        zero_mean_head(model)
    return model
