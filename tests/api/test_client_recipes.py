"""The README's recipes for off-the-shelf learners: returns improve with them.

Regression: with the raw reward scale and the libraries' default exploration,
SB3 PPO and a TorchRL-tutorial-style MAPPO did not learn on the env (SB3 value
losses of 1e9; the tutorial loop's returns got worse). The README ("Scales that
learn") gives the settings; these tests train each learner for a small budget with
them and check that the deterministic policy's return on held-out seeds improves
by a stated factor over the untrained policy's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import masenv  # noqa: E402

SCENARIO = "default"
HORIZON = 2.0  # s: short episodes keep the data near the reference
GAMMA = 0.95
EVAL_SEED = 1000  # evaluation seeds differ from the training seeds
#: The trained return must be at most this fraction of the untrained one (both < 0).
SB3_FACTOR = 0.85
MAPPO_FACTOR = 0.5


pytestmark = pytest.mark.usefixtures("torch_one_thread_quiet")


# ------------------------------------------------------------------ SB3 PPO
def _sb3_return(model: Any, norm: Any) -> float:
    """Mean reward per agent-step of the deterministic policy, one episode."""
    env = masenv.sb3_vec_env(SCENARIO, num_envs=4, seed=EVAL_SEED, horizon=HORIZON)
    obs = env.reset()
    total = 0.0
    for _ in range(env.max_episode_steps):
        action, _ = model.predict(norm.normalize_obs(obs), deterministic=True)
        obs, rew, _, _ = env.step(action)
        total += float(np.mean(rew))
    return total / env.max_episode_steps


def test_sb3_ppo_with_the_recipe_improves_returns() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    venv = masenv.sb3_vec_env(SCENARIO, num_envs=8, seed=0, horizon=HORIZON)
    norm = VecNormalize(venv, gamma=GAMMA)  # observations and returns
    model = PPO(
        policy="MlpPolicy",
        env=norm,
        seed=0,
        n_steps=100,
        batch_size=500,
        n_epochs=5,
        learning_rate=1e-3,
        gamma=GAMMA,
        policy_kwargs={"log_std_init": -2.0},
    )
    norm.training = False
    before = _sb3_return(model, norm)
    norm.training = True
    model.learn(100_000)
    norm.training = False
    after = _sb3_return(model, norm)
    assert before < 0
    assert after > SB3_FACTOR * before, (before, after)


# ------------------------------------------------- TorchRL tutorial-style MAPPO
def _mappo_parts(env: Any, group: str) -> tuple[Any, Any]:
    """The tutorial's shared-parameter actor and centralised critic, std 0.2."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal

    obs_dim = env.observation_spec[group, "observation"].shape[-1]
    act_dim = env.full_action_spec[group, "action"].shape[-1]
    n = env.n_agents

    def mlp(out: int, centralised: bool) -> nn.Module:
        return MultiAgentMLP(
            obs_dim,
            out,
            n,
            centralised=centralised,
            share_params=True,
            depth=2,
            num_cells=64,
            activation_class=nn.Tanh,
        )

    net = nn.Sequential(
        mlp(2 * act_dim, False),
        NormalParamExtractor(scale_mapping="biased_softplus_0.2"),
    )
    policy = ProbabilisticActor(
        TensorDictModule(
            net,
            in_keys=[(group, "observation")],
            out_keys=[(group, "loc"), (group, "scale")],
        ),
        in_keys=[(group, "loc"), (group, "scale")],
        out_keys=[(group, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
    )
    critic = TensorDictModule(
        mlp(1, True),
        in_keys=[(group, "observation")],
        out_keys=[(group, "state_value")],
    )
    return policy, critic


def test_torchrl_tutorial_mappo_with_the_recipe_improves_returns() -> None:
    pytest.importorskip("torchrl")
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.envs import ExplorationType, set_exploration_type
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    group = "follower"
    torch.manual_seed(0)
    env = masenv.make_env(
        SCENARIO, num_envs=20, seed=0, horizon=HORIZON, info_level="none"
    )
    policy, critic = _mappo_parts(env, group)
    frames = 20 * env.max_steps  # one batch: one episode of every env
    loss = ClipPPOLoss(policy, critic, clip_epsilon=0.2, entropy_coeff=1e-4)
    loss.set_keys(
        reward=(group, "reward"),
        action=(group, "action"),
        value=(group, "state_value"),
        done=(group, "done"),
        terminated=(group, "terminated"),
        sample_log_prob=(group, "action_log_prob"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.9)
    optim = torch.optim.Adam(loss.parameters(), 3e-4)
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames),
        sampler=SamplerWithoutReplacement(),
        batch_size=frames // 4,
    )

    def evaluate() -> float:
        test = masenv.make_env(
            SCENARIO, num_envs=4, seed=EVAL_SEED, horizon=HORIZON, info_level="none"
        )
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            td = test.rollout(test.max_steps, policy)
        return td["next", group, "reward"].mean().item()

    before = evaluate()
    collector = Collector(
        env, policy, frames_per_batch=frames, total_frames=15 * frames
    )
    for batch in collector:
        with torch.no_grad():
            loss.value_estimator(
                batch,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        buffer.extend(batch.reshape(-1))
        for _ in range(10 * 4):  # 10 epochs of 4 minibatches
            out = loss(buffer.sample())
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optim.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optim.step()
        collector.update_policy_weights_()
    after = evaluate()
    assert before < 0
    assert after > MAPPO_FACTOR * before, (before, after)
