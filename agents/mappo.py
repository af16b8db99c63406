"""Centralised critic, decentralised actor (MAPPO-style) from SB3 components.

A shared actor-critic is trained on observations that carry two parts::

    [ policy input (P entries: what the agent measures or receives) | state (S) ]

:class:`CriticStateStepper` appends the global state
(:class:`masenv.simulator.layout.StateLayout`:
true plant states, actuator outputs, commands, leader, time) of the agent's env copy
to every agent's policy input, as a block marked ``privileged``
(:class:`masenv.simulator.layout.Entry`), which :class:`agents.policy_input.PolicyInput`
refuses.
:class:`CentralCriticPolicy` is an SB3 ``ActorCriticPolicy`` whose latent networks
(:class:`LocalActorExtractor`) read ``features[..., :P]`` in the actor and the whole
vector in the critic (the "agent-specific global state" critic of Yu et al. 2022,
"The surprising effectiveness of PPO in cooperative multi-agent games"). The actor
has no path to the state: its first layer has P inputs (tested: its output does not
change when the state part does).

Privileged information used in training (stated in the README's comparison
section): the critic sees the true states x_{j,i} of every follower of the copy,
their actuator outputs w_j and commands u_j, the leader's y_r, dy_r/dt and the time.
Nothing of it reaches the actor, at training or when acting.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy

from masenv.simulator.layout import Entry, StateLayout
from masenv.simulator.leader import reference
from masenv.simulator.stepper import BatchedStepper, StepperSignals
from masenv.simulator.types import BoolArray, FloatArray

__all__ = ["CentralCriticPolicy", "CriticStateStepper", "LocalActorExtractor"]


def _mlp(n_in: int, arch: Sequence[int], act: type[torch.nn.Module]) -> torch.nn.Module:
    layers: list[torch.nn.Module] = []
    for width in arch:
        layers += [torch.nn.Linear(n_in, width), act()]
        n_in = width
    return torch.nn.Sequential(*layers)


class LocalActorExtractor(torch.nn.Module):
    """Latent networks: the actor reads the first ``actor_dim`` features only.

    Parameters
    ----------
    actor_dim : int
        P, the policy-input part of the features.
    feature_dim : int
        P + S, everything (the critic's input).
    pi_arch, vf_arch : sequence of int
        Hidden layer widths of the actor and the critic.
    activation_fn : type of torch.nn.Module
        Activation after every hidden layer.
    """

    def __init__(
        self,
        actor_dim: int,
        feature_dim: int,
        pi_arch: Sequence[int],
        vf_arch: Sequence[int],
        activation_fn: type[torch.nn.Module],
    ) -> None:
        super().__init__()
        if not 1 <= actor_dim <= feature_dim:
            raise ValueError(
                f"LocalActorExtractor.actor_dim: in 1..{feature_dim}, got {actor_dim}"
            )
        self.actor_dim = actor_dim
        self.policy_net = _mlp(actor_dim, pi_arch, activation_fn)
        self.value_net = _mlp(feature_dim, vf_arch, activation_fn)
        self.latent_dim_pi = pi_arch[-1] if pi_arch else actor_dim
        self.latent_dim_vf = vf_arch[-1] if vf_arch else feature_dim

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actor and critic latents."""
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        """Actor latent from the policy-input part alone."""
        return self.policy_net(features[..., : self.actor_dim])

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        """Critic latent from policy input and state."""
        return self.value_net(features)


class CentralCriticPolicy(ActorCriticPolicy):
    """SB3 actor-critic with a local actor and a centralised critic.

    Takes the ``ActorCriticPolicy`` arguments plus ``actor_dim`` (P). Use with a
    ``FlattenExtractor`` (the default) and ``share_features_extractor=True``: the
    features are then the observation itself, so the actor's input is exactly the
    policy input.
    """

    def __init__(self, *args: Any, actor_dim: int, **kwargs: Any) -> None:
        self.actor_dim = int(actor_dim)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        arch = self.net_arch
        if isinstance(arch, dict):
            pi, vf = list(arch.get("pi", [])), list(arch.get("vf", []))
        else:
            pi = vf = list(arch)
        self.mlp_extractor = LocalActorExtractor(  # type: ignore[assignment]
            self.actor_dim, self.features_dim, pi, vf, self.activation_fn
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["actor_dim"] = self.actor_dim
        return data


class CriticStateStepper(StepperSignals):
    """Policy inputs followed by the env copy's global state (privileged block).

    Parameters
    ----------
    stepper : BatchedStepper
        Produces the policy inputs (``agents.policy_input.FeatureStepper``) and the
        true signals (``x``, ``w``, ``u``, ``t``).

    Notes
    -----
    Observations are ``(B, N, P + S)``: entries ``[:P]`` the wrapped stepper's,
    ``[P:]`` the state of :class:`masenv.simulator.layout.StateLayout` (the same row for
    all N
    agents of a copy), clipped to its box.
    """

    def __init__(self, stepper: BatchedStepper) -> None:
        self.stepper = stepper
        self.scenario = stepper.scenario
        self.num_envs = stepper.num_envs
        self.state_layout = StateLayout.for_scenario(stepper.scenario)
        self._bounds = self.state_layout.bounds(stepper.scenario)
        self.actor_dim = int(stepper.observation_bounds()[0].shape[0])

    def entries(self) -> tuple[Entry, ...]:
        """The policy input (one block) and the privileged state."""
        return (
            Entry("policy_input", 0, self.actor_dim),
            Entry("state", self.actor_dim, self.state_layout.size, privileged=True),
        )

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Policy-input bounds, then the state box."""
        lo, hi = self.stepper.observation_bounds()
        return np.concatenate([lo, self._bounds[0]]), np.concatenate(
            [hi, self._bounds[1]]
        )

    def _with_state(self, obs: np.ndarray) -> np.ndarray:
        st = self.stepper
        y_r, yd_r, _ = reference(self.scenario.leader, st.t)
        state = self.state_layout.build(st.x, st.w, st.u, y_r, yd_r, st.t, self._bounds)
        n = self.n_agents
        full = np.broadcast_to(state[:, None, :], (state.shape[0], n, state.shape[1]))
        return np.concatenate([np.asarray(obs, dtype=np.float32), full], axis=2)

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset (see the wrapped stepper); observations with the state."""
        return self._with_state(self.stepper.reset(seeds, envs))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Step the wrapped stepper; observations with the state."""
        obs, rew, diverged = self.stepper.step(actions)
        return self._with_state(obs), rew, diverged
