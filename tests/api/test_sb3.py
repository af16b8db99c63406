"""Stable-Baselines3 integration: ``masenv.sb3_vec_env`` and the SuperSuit recipe.

PPO runs are smoke runs of a few hundred steps on one torch thread (the CI box has
two cores shared with other jobs).
"""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import numpy as np
import pytest

import masenv
from masenv.clients.infos import END_DIVERGED, END_HORIZON
from masenv.clients.pettingzoo_env import ConsensusEnv

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper  # noqa: E402

SHORT = 0.4  # s: a 20-step horizon at the default 20 ms env period
HORIZON_STEPS = 20
PPO_KW: dict[str, Any] = {"n_steps": 16, "batch_size": 32, "n_epochs": 2}


@pytest.fixture(autouse=True)
def _one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class RecordRewards(VecEnvWrapper):
    """Keep the raw rewards the env returned (before SB3 adds bootstrap values)."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.rewards: list[np.ndarray] = []

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rew, done, infos = self.venv.step_wait()
        self.rewards.append(rew.copy())
        return obs, rew, done, infos


def test_import_masenv_does_not_import_sb3_or_torch() -> None:
    code = (
        "import sys, masenv; "
        "heavy = ('stable_baselines3', 'torch', 'supersuit', 'torchrl', 'tensordict'); "
        "bad = [m for m in heavy "
        "if m in sys.modules]; "
        "assert not bad, bad; assert callable(masenv.sb3_vec_env)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_vec_env_layout_and_spaces() -> None:
    venv = masenv.sb3_vec_env("comm-delay", num_envs=3, seed=0, message_dim=2)
    par = masenv.parallel_env("comm-delay", message_dim=2)
    n = len(par.possible_agents)
    assert venv.num_envs == 3 * n
    assert venv.observation_space == par.observation_space("follower_0")
    assert venv.action_space == par.action_space("follower_0")
    obs = venv.reset()
    assert obs.shape == (3 * n, *venv.observation_space.shape)
    assert obs.dtype == np.float32
    assert venv.get_attr("render_mode") == [None] * venv.num_envs
    assert venv.get_attr("agent", [0, n + 1]) == ["follower_0", "follower_1"]
    assert venv.get_attr("copy_index", [0, n, 2 * n + 1]) == [0, 1, 2]
    assert venv.env_is_wrapped(VecEnvWrapper) == [False] * venv.num_envs
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")
    with pytest.raises(ValueError, match="share"):
        venv.set_attr("render_mode", None, indices=[0])
    venv.close()


def test_seed_convention() -> None:
    venv = masenv.sb3_vec_env(num_envs=3)
    n = venv.n_agents
    seeds = venv.seed(100)
    assert seeds == [100 + i // n for i in range(3 * n)]


def test_vec_env_copy_equals_single_env() -> None:
    """Copy b of the vec env is bit-identical to a ConsensusEnv seeded seed + b.

    Runs 2.5 episodes so the automatic resets (continuing the stream) are covered.
    """
    seed, b_copies = 21, 3
    kw = {"horizon": SHORT, "noise_std": 1e-3, "x0_std": 0.05}
    venv = masenv.sb3_vec_env(num_envs=b_copies, seed=seed, **kw)
    n = venv.n_agents
    singles = [ConsensusEnv(**kw) for _ in range(b_copies)]
    obs = venv.reset()
    first = [env.reset(seed=seed + b)[0] for b, env in enumerate(singles)]
    agents = singles[0].possible_agents

    def stacked(obs_dicts: list[dict[str, np.ndarray]]) -> np.ndarray:
        return np.stack([d[a] for d in obs_dicts for a in agents])

    assert np.array_equal(obs, stacked(first))
    rng = np.random.default_rng(0)
    n_done = 0
    for step in range(int(2.5 * HORIZON_STEPS)):
        actions = rng.uniform(-1.0, 1.0, (venv.num_envs, 1)).astype(np.float32)
        obs, rew, dones, infos = venv.step(actions)
        expected, expected_rew = [], []
        for b, env in enumerate(singles):
            acts = dict(zip(agents, actions[b * n : (b + 1) * n], strict=True))
            sobs, srew, _, strunc, sinfo = env.step(acts)
            done = all(strunc.values())
            assert dones[b * n : (b + 1) * n].tolist() == [done] * n
            if done:
                n_done += 1
                for j, a in enumerate(agents):
                    info = infos[b * n + j]
                    assert np.array_equal(info["terminal_observation"], sobs[a])
                    assert info["TimeLimit.truncated"] is True
                    assert info["end_reason"] == sinfo[a]["end_reason"] == END_HORIZON
                    assert info["episode"]["l"] == HORIZON_STEPS
                sobs, _ = env.reset()
            else:
                assert all(infos[b * n + j] == {} for j in range(n))
            expected.append(sobs)
            expected_rew += [srew[a] for a in agents]
        assert np.array_equal(obs, stacked(expected)), step
        assert np.array_equal(rew, np.float32(expected_rew)), step
    assert n_done == 2 * b_copies
    states = venv.state()  # the same global state as each single env's
    assert states.shape == (b_copies, singles[0].state_layout.size)
    for b, env in enumerate(singles):
        assert np.array_equal(states[b], env.state())


def test_episode_stats_and_terminal_observation_at_horizon() -> None:
    venv = masenv.sb3_vec_env(num_envs=2, seed=0, horizon=SHORT)
    venv.reset()
    returns = np.zeros(venv.num_envs)
    last_obs = None
    for step in range(1, HORIZON_STEPS + 1):
        obs, rew, dones, infos = venv.step(np.zeros((venv.num_envs, 1)))
        returns += rew
        if step < HORIZON_STEPS:
            assert not dones.any()
            last_obs = obs
    assert dones.all()
    assert last_obs is not None
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["end_reason"] == END_HORIZON
        term = info["terminal_observation"]
        assert term.shape == venv.observation_space.shape
        assert venv.observation_space.contains(term)
        assert term[-1] == pytest.approx(1.0)  # t / horizon at the horizon
        assert info["episode"]["l"] == HORIZON_STEPS
        assert info["episode"]["r"] == pytest.approx(returns[i], rel=1e-5)
    # the returned obs is the new episode's first one (time feature back to 0)
    assert np.all(obs[:, -1] == 0.0)
    assert not np.array_equal(obs, last_obs)


def test_vec_env_divergence_auto_resets() -> None:
    venv = masenv.sb3_vec_env(num_envs=2, seed=0, state_bound=1e-3)
    venv.reset()
    obs, rew, dones, infos = venv.step(np.zeros((venv.num_envs, 1)))
    assert dones.all()
    assert np.isfinite(obs).all()
    assert np.all(rew == -venv.scenario.reward.reward_clip)  # the penalty
    for info in infos:
        assert info["end_reason"] == END_DIVERGED
        assert info["TimeLimit.truncated"] is False
        assert np.isfinite(info["terminal_observation"]).all()
        assert info["episode"]["l"] == 1
        assert info["episode"]["r"] == -venv.scenario.reward.reward_clip


def test_vec_env_bad_actions() -> None:
    venv = masenv.sb3_vec_env(num_envs=2, seed=0)
    venv.reset()
    x_before = venv.core.x.copy()
    bad = np.zeros((venv.num_envs, 1))
    bad[7] = np.nan
    with pytest.raises(ValueError, match=r"sub-env 7 \(copy 1, follower_2\).*NaN"):
        venv.step(bad)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((venv.num_envs, 2)))
    for value, what in (
        (np.full((venv.num_envs, 1), 1j), "complex"),
        (np.ma.masked_array(np.zeros((venv.num_envs, 1))), "masked"),
        (np.ones((venv.num_envs, 1), bool), "booleans"),
        (None, "None"),
    ):
        with pytest.raises(TypeError, match=rf"actions: .*{what}"):
            venv.step(value)
    with pytest.raises(ValueError, match="seed"):
        venv.seed(-1)
    assert np.array_equal(venv.core.x, x_before)
    wild = np.full((venv.num_envs, 1), 7.0)
    venv.step(wild)
    assert np.all(venv.core.u == venv.scenario.sim.u_max)


def test_ppo_smoke_with_seed() -> None:
    venv = masenv.sb3_vec_env(num_envs=2, horizon=SHORT)
    model = PPO("MlpPolicy", venv, seed=0, verbose=0, **PPO_KW)  # SuperSuit crashes
    before = [p.detach().clone() for p in model.policy.parameters()]
    rollouts = 3
    model.learn(total_timesteps=rollouts * PPO_KW["n_steps"] * venv.num_envs)
    assert model.num_timesteps == rollouts * PPO_KW["n_steps"] * venv.num_envs
    after = list(model.policy.parameters())
    assert all(torch.isfinite(p).all() for p in after)
    assert not all(torch.equal(a, b) for a, b in zip(before, after, strict=True))
    # the episode stats reach SB3's logger buffer (what VecMonitor would provide):
    # 48 steps of 20-step episodes, 10 sub-envs -> 2 finished episodes each
    assert len(model.ep_info_buffer) == 2 * venv.num_envs
    assert all(ep["l"] == HORIZON_STEPS for ep in model.ep_info_buffer)
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (venv.num_envs, 1)


def test_ppo_bootstraps_at_the_time_limit() -> None:
    """SB3 adds gamma * V(terminal_obs) to the reward exactly at horizon steps."""
    venv = RecordRewards(masenv.sb3_vec_env(num_envs=1, horizon=SHORT))
    n_steps = HORIZON_STEPS + 5
    model = PPO("MlpPolicy", venv, seed=0, n_steps=n_steps, batch_size=25, n_epochs=1)
    model.learn(total_timesteps=n_steps * venv.num_envs)
    buffered = model.rollout_buffer.rewards  # (n_steps, num_envs), after bootstrap
    raw = np.stack(venv.rewards[:n_steps])
    diff = np.abs(buffered - raw)
    assert np.all(diff[HORIZON_STEPS - 1] > 0.0)  # bootstrapped at the horizon
    mask = np.ones(n_steps, dtype=bool)
    mask[HORIZON_STEPS - 1] = False
    assert np.all(diff[mask] == 0.0)  # and nowhere else


def _trained_parameters(seed: int) -> list[Any]:
    venv = masenv.sb3_vec_env(num_envs=2, horizon=SHORT)
    model = PPO("MlpPolicy", venv, seed=seed, verbose=0, **PPO_KW)
    model.learn(total_timesteps=2 * PPO_KW["n_steps"] * venv.num_envs)
    return [p.detach().clone() for p in model.policy.parameters()]


def test_ppo_same_seed_same_parameters() -> None:
    first, second = _trained_parameters(0), _trained_parameters(0)
    assert all(torch.equal(a, b) for a, b in zip(first, second, strict=True))
    other = _trained_parameters(1)
    assert not all(torch.equal(a, b) for a, b in zip(first, other, strict=True))


def _supersuit_venv(copies: int, **overrides: Any) -> Any:
    ss = pytest.importorskip("supersuit")
    env = masenv.parallel_env(**overrides)
    env.reset(seed=0)  # seed here, not via PPO(seed=...): SuperSuit crashes there
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(
        venv, copies, num_cpus=0, base_class="stable_baselines3"
    )


def test_supersuit_recipe_flags_survive_the_auto_reset() -> None:
    """SuperSuit merges the reset infos over the final step's: the flags must hold."""
    venv = _supersuit_venv(2, horizon=SHORT)
    n = len(masenv.parallel_env().possible_agents)
    assert venv.num_envs == 2 * n
    venv.reset()
    infos: list[dict[str, Any]] = []
    for step in range(1, HORIZON_STEPS + 1):
        _, _, dones, infos = venv.step(np.zeros((venv.num_envs, 1), np.float32))
        assert dones.all() == (step == HORIZON_STEPS)
        if step < HORIZON_STEPS:
            assert not any(info["TimeLimit.truncated"] for info in infos)
    for info in infos:
        assert info["TimeLimit.truncated"] is True  # our env's flag, passed through
        assert info["end_reason"] == END_HORIZON
        assert "terminal_observation" in info
    diverging = _supersuit_venv(1, state_bound=3.0)
    diverging.reset()
    for _ in range(200):
        _, rew, dones, infos = diverging.step(np.ones((diverging.num_envs, 1)))
        if dones.any():
            break
    assert dones.all()
    for info in infos:
        assert info["end_reason"] == END_DIVERGED
        assert info["TimeLimit.truncated"] is False  # no bootstrap from a divergence
    assert np.all(rew == -masenv.parallel_env().scenario.reward.reward_clip)


def test_supersuit_ppo_bootstraps_at_the_time_limit_only() -> None:
    """The SuperSuit + SB3 PPO recipe: SB3 adds gamma * V(terminal) exactly there."""
    venv = RecordRewards(_supersuit_venv(1, horizon=SHORT))
    n_steps = HORIZON_STEPS + 5
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=25, n_epochs=1)
    model.learn(total_timesteps=n_steps * venv.num_envs)
    assert model.num_timesteps == n_steps * venv.num_envs
    diff = np.abs(model.rollout_buffer.rewards - np.stack(venv.rewards[:n_steps]))
    assert np.all(diff[HORIZON_STEPS - 1] > 0.0)
    mask = np.ones(n_steps, dtype=bool)
    mask[HORIZON_STEPS - 1] = False
    assert np.all(diff[mask] == 0.0)


def test_ppo_never_bootstraps_a_diverged_state() -> None:
    """Our VecEnv: a divergence ends the episode without a bootstrap."""
    venv = RecordRewards(masenv.sb3_vec_env(num_envs=1, seed=0, state_bound=1e-3))
    model = PPO("MlpPolicy", venv, seed=0, n_steps=8, batch_size=40, n_epochs=1)
    model.learn(total_timesteps=8 * venv.num_envs)
    raw = np.stack(venv.rewards[:8])
    assert np.all(raw == -venv.venv.scenario.reward.reward_clip)  # every step diverges
    assert np.array_equal(model.rollout_buffer.rewards, raw)
