"""The RLlib MultiAgentEnv over the batched core: API, equivalence, episode ends."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("ray.rllib")  # the ray extra; skip this module without it
pytest.importorskip("torch")
from ray.rllib.utils.pre_checks.env import check_multiagent_environments

import masenv
from masenv import scenarios
from masenv.clients.infos import END_DIVERGED, END_HORIZON
from masenv.clients.rllib_env import RllibBatchedEnv, agent_id
from masenv.simulator.core import BatchedCore

B = 3


def _actions(env: RllibBatchedEnv, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        a: rng.uniform(-1.2, 1.2, env.core.action_dim).astype(np.float32)
        for a in env.agents
    }


def test_rllib_env_checker_passes() -> None:
    env = RllibBatchedEnv("default", num_copies=2)
    check_multiagent_environments(env)


def test_copy_b_equals_the_pettingzoo_env_seeded_s_times_b_plus_b() -> None:
    env = RllibBatchedEnv("default", num_copies=B)
    obs, _ = env.reset(seed=7)
    twins = [masenv.parallel_env("default") for _ in range(B)]
    twin_obs = [t.reset(seed=7 * B + c)[0] for c, t in enumerate(twins)]
    rng = np.random.default_rng(0)
    for _ in range(25):
        for c in range(B):
            for j, a in enumerate(twins[c].possible_agents):
                np.testing.assert_array_equal(obs[agent_id(c, j)], twin_obs[c][a])
        acts = _actions(env, rng)
        obs, rew, term, trunc, _ = env.step(acts)
        for c, twin in enumerate(twins):
            per = {a: acts[agent_id(c, j)] for j, a in enumerate(twin.possible_agents)}
            twin_obs[c], twin_rew, *_ = twin.step(per)
            for j, a in enumerate(twin.possible_agents):
                assert rew[agent_id(c, j)] == twin_rew[a]
        assert not term["__all__"]
        assert not trunc["__all__"]


def test_horizon_truncates_every_agent_with_an_end_reason_code() -> None:
    env = RllibBatchedEnv("default", num_copies=2, max_episode_steps=3)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(2):
        *_, trunc, _ = env.step(_actions(env, rng))
        assert not any(trunc.values())
    _, _, term, trunc, infos = env.step(_actions(env, rng))
    assert trunc["__all__"]
    assert not term["__all__"]
    assert all(trunc[a] and not term[a] for a in env.possible_agents)
    assert all(infos[a] == {"end_reason": END_HORIZON} for a in env.possible_agents)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


class _DivergeCopy:
    """A BatchedCore whose copy ``copy`` is reported diverged from step ``at`` on."""

    def __init__(self, core: BatchedCore, copy: int, at: int) -> None:
        self._core, self._copy, self._at, self._k = core, copy, at, 0

    def __getattr__(self, name: str):
        return getattr(self._core, name)

    @property
    def diverged(self) -> np.ndarray:
        out = self._core.diverged.copy()
        out[self._copy] |= self._k >= self._at
        return out

    def reset(self, seeds=None, envs=None):
        self._k = 0
        return self._core.reset(seeds, envs)

    def step(self, actions):
        obs, rew, _ = self._core.step(actions)
        self._k += 1
        return obs, rew, self.diverged


def test_a_diverged_copy_terminates_alone_and_leaves_the_episode() -> None:
    core = _DivergeCopy(BatchedCore(scenarios.get("default"), 3), copy=1, at=2)
    env = RllibBatchedEnv(core=core, max_episode_steps=5)
    n = env.n_agents
    env.reset(seed=3)
    rng = np.random.default_rng(2)
    env.step(_actions(env, rng))
    _, _, term, trunc, infos = env.step(_actions(env, rng))
    for j in range(n):
        assert term[agent_id(1, j)]
        assert not trunc[agent_id(1, j)]
        assert infos[agent_id(1, j)] == {"end_reason": END_DIVERGED}
        assert not term[agent_id(0, j)]
        assert not term[agent_id(2, j)]
    assert not term["__all__"]
    assert not trunc["__all__"]
    assert len(env.agents) == 2 * n
    assert agent_id(1, 0) not in env.agents
    assert env.live_copies.tolist() == [True, False, True]
    obs, *_ = env.step(_actions(env, rng))
    assert set(obs) == set(env.agents)
    with pytest.raises(ValueError, match="unknown"):
        env.step({**_actions(env, rng), agent_id(1, 0): np.zeros(1, np.float32)})


def test_all_copies_diverged_terminates_the_episode() -> None:
    core = _DivergeCopy(BatchedCore(scenarios.get("default"), 1), copy=0, at=1)
    env = RllibBatchedEnv(core=core)
    env.reset(seed=0)
    _, _, term, trunc, _ = env.step(_actions(env, np.random.default_rng(0)))
    assert term["__all__"]
    assert not trunc["__all__"]
    assert env.agents == []


def test_bad_action_names_the_agent_and_changes_nothing() -> None:
    env = RllibBatchedEnv("default", num_copies=2)
    twin = RllibBatchedEnv("default", num_copies=2)
    env.reset(seed=5)
    twin.reset(seed=5)
    acts = _actions(env, np.random.default_rng(3))
    bad = dict(acts)
    bad[agent_id(1, 2)] = np.array([np.nan], np.float32)
    with pytest.raises(ValueError, match=r"c1/follower_2"):
        env.step(bad)
    wrong = dict(acts)
    wrong[agent_id(0, 4)] = np.zeros(3, np.float32)
    with pytest.raises(ValueError, match=r"c0/follower_4"):
        env.step(wrong)
    missing = dict(acts)
    del missing[agent_id(0, 0)]
    with pytest.raises(ValueError, match="missing"):
        env.step(missing)
    with pytest.raises(TypeError):
        env.step([0.0])  # type: ignore[arg-type]
    a, b = env.step(acts), twin.step(acts)
    for k in a[0]:
        np.testing.assert_array_equal(a[0][k], b[0][k])
    assert a[1] == b[1]


def test_reset_without_seed_continues_the_streams() -> None:
    env = RllibBatchedEnv("default", num_copies=2, x0_std=0.05)
    first, _ = env.reset(seed=11)
    again, _ = env.reset()
    assert any(not np.array_equal(first[a], again[a]) for a in first)
    replay, _ = env.reset(seed=11)
    for a in first:
        np.testing.assert_array_equal(first[a], replay[a])
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)


def test_reward_normalisation_matches_sb3_vecnormalize() -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    gamma, n_copies = 0.99, 2
    scn = scenarios.get("default")
    scn = scn.replace(sim=dataclasses.replace(scn.sim, x0_std=0.05))
    env = RllibBatchedEnv(scn, num_copies=n_copies, reward_norm_gamma=gamma)
    venv = VecNormalize(
        masenv.sb3_vec_env(scn, num_envs=n_copies),
        norm_obs=False,
        norm_reward=True,
        gamma=gamma,
    )
    env.reset(seed=4)
    venv.seed(4 * n_copies)
    venv.reset()
    rng = np.random.default_rng(5)
    for _ in range(40):
        acts = _actions(env, rng)
        _, rew, *_ = env.step(acts)
        flat = np.stack([acts[a] for a in env.possible_agents])
        _, sb3_rew, _, _ = venv.step(flat)
        mine = np.array([rew[a] for a in env.possible_agents])
        np.testing.assert_allclose(mine, sb3_rew, rtol=2e-6, atol=1e-9)


def test_constructor_rejects_bad_settings() -> None:
    with pytest.raises(ValueError, match="num_copies"):
        RllibBatchedEnv("default", num_copies=0)
    with pytest.raises(TypeError, match="num_copies"):
        RllibBatchedEnv("default", num_copies=2.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reward_norm_gamma"):
        RllibBatchedEnv("default", num_copies=1, reward_norm_gamma=1.5)
    with pytest.raises(TypeError, match="core="):
        RllibBatchedEnv(num_copies=2, core=BatchedCore(scenarios.get("default"), 1))
