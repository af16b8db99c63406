"""The centralised Gymnasium view ``CentralizedEnv`` (``masenv/Consensus-v1``)."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import masenv
from masenv.clients.gymnasium_env import CentralizedEnv
from masenv.clients.infos import END_DIVERGED, END_HORIZON, END_RUNNING

SHORT = 0.4  # s: 20 env steps
#: Keys of the Gym view's info at the default level, in order.
GYM_KEYS = (
    "y",
    "y_ref",
    "tracking_error",
    "u",
    "w",
    "x",
    "order",
    "state",
    "action_clipped",
    "TimeLimit.truncated",
    "end_reason",
)


def test_gymnasium_check_env_via_make() -> None:
    env = gymnasium.make("masenv/Consensus-v1")
    assert isinstance(env.unwrapped, CentralizedEnv)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker must not even warn
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize(
    ("scenario", "overrides"),
    [("default", {}), ("comm-delay", {"message_dim": 2})],
)
def test_gymnasium_check_env_direct(scenario, overrides) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(CentralizedEnv(scenario, **overrides), skip_render_check=True)


def test_sb3_check_env() -> None:
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_env_checker.check_env(CentralizedEnv(), warn=True)


def test_make_with_kwargs() -> None:
    env = gymnasium.make("masenv/Consensus-v1", scenario="pi-actuator", horizon=SHORT)
    assert env.unwrapped.scenario.name == "pi-actuator"
    n = env.unwrapped.n_agents
    assert env.action_space.shape == (n,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    assert env.observation_space.contains(obs)


def test_spaces_are_joint_per_agent_spaces() -> None:
    par = masenv.parallel_env("comm-delay", message_dim=2)
    env = CentralizedEnv("comm-delay", message_dim=2)
    n = len(par.possible_agents)
    box = par.observation_space("follower_0")
    assert env.observation_space.shape == (n * box.shape[0],)
    assert np.array_equal(env.observation_space.low, np.tile(box.low, n))
    assert np.array_equal(env.observation_space.high, np.tile(box.high, n))
    assert env.action_space.shape == (n * 3,)
    assert env.observation_space.dtype == env.action_space.dtype == np.float32


def test_matches_parallel_env() -> None:
    """Joint obs = concatenated per-agent obs; reward = mean of agent rewards."""
    env = CentralizedEnv(horizon=SHORT)
    par = masenv.parallel_env(horizon=SHORT)
    obs, info = env.reset(seed=9)
    pobs, pinfo = par.reset(seed=9)
    agents = par.possible_agents
    assert np.array_equal(obs, np.concatenate([pobs[a] for a in agents]))
    rng = np.random.default_rng(9)
    truncated = False
    while not truncated:
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        obs, rew, terminated, truncated, info = env.step(action)
        joint = dict(zip(agents, action[:, None], strict=True))
        pobs, prew, _, ptrunc, pinfo = par.step(joint)
        assert np.array_equal(obs, np.concatenate([pobs[a] for a in agents]))
        assert rew == pytest.approx(np.mean([prew[a] for a in agents]), abs=1e-12)
        assert terminated is False
        assert truncated == all(ptrunc.values())
        assert tuple(info) == GYM_KEYS
        for key in ("y", "y_ref", "tracking_error", "u", "w", "order"):
            assert info[key].shape == (len(agents),)
            assert np.array_equal(info[key], [pinfo[a][key] for a in agents]), key
        assert np.array_equal(info["x"], np.stack([pinfo[a]["x"] for a in agents]))
        assert np.array_equal(info["state"], par.state())
        assert info["end_reason"] == pinfo["follower_0"]["end_reason"]
    assert info["end_reason"] == END_HORIZON
    assert info["TimeLimit.truncated"] is True
    assert env.end_reason == "horizon"
    with pytest.raises(RuntimeError, match="reset"):
        env.step(action)


def test_seed_determinism_and_stream_continuation() -> None:
    kw = {"noise_std": 1e-3, "x0_std": 0.05, "horizon": SHORT}
    env1, env2 = CentralizedEnv(**kw), CentralizedEnv(**kw)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (2, 20, env1.action_space.shape[0]))
    for episode, seed in enumerate((42, None)):
        obs1, _ = env1.reset(seed=seed)
        obs2, _ = env2.reset(seed=seed)
        assert np.array_equal(obs1, obs2)
        for action in actions[episode]:
            out1, out2 = env1.step(action), env2.step(action)
            assert np.array_equal(out1[0], out2[0])
            assert out1[1:4] == out2[1:4]
            for key, value in out1[4].items():
                assert np.array_equal(value, out2[4][key]), key
    assert env1.np_random_seed == env2.np_random_seed == 42
    first, _ = env1.reset(seed=42)
    again, _ = env1.reset(seed=42)
    assert np.array_equal(first, again)
    assert not np.array_equal(env1.reset()[0], first)  # continued, not restarted


def test_bad_actions() -> None:
    env = CentralizedEnv()
    env.reset(seed=0)
    n = env.n_agents
    before = (env.core.x.copy(), env.core.obs.copy(), env.core.t.copy())
    bad = np.zeros(n)
    bad[3] = np.nan
    with pytest.raises(ValueError, match=r"follower_3.*NaN"):
        env.step(bad)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(n + 1))
    for value, what in (
        (np.full(n, 0.5 + 0.5j), "complex"),
        (np.ma.masked_array(np.zeros(n), mask=np.ones(n)), "masked"),
        (None, "None"),
        (np.ones(n, bool), "booleans"),
        (["0.1"] * n, "strings"),
    ):
        with pytest.raises(TypeError, match=rf"action: .*{what}"):
            env.step(value)
    after = (env.core.x, env.core.obs, env.core.t)
    assert all(np.array_equal(b, a) for b, a in zip(before, after, strict=True))
    _, _, _, _, info = env.step(np.full(n, 3.0))
    assert info["action_clipped"].all()
    assert np.array_equal(info["u"], np.full(n, env.scenario.sim.u_max))


def test_divergence_is_a_termination_with_a_penalty() -> None:
    env = CentralizedEnv(state_bound=1e-3)
    _, info = env.reset(seed=0)
    assert tuple(info) == GYM_KEYS
    assert info["end_reason"] == END_RUNNING
    obs, rew, terminated, truncated, info = env.step(env.action_space.sample())
    assert terminated
    assert not truncated
    assert tuple(info) == GYM_KEYS
    assert info["end_reason"] == END_DIVERGED
    assert info["TimeLimit.truncated"] is False
    assert np.isfinite(obs).all()
    assert rew == -env.scenario.reward.reward_clip
    assert env.end_reason == "diverged"
    _, info = env.reset()  # the reset info says how the last episode ended
    assert info["end_reason"] == END_DIVERGED


def test_divergence_flag_through_dummy_vec_env() -> None:
    """Regression: SB3's DummyVecEnv must not mark a diverged step as a time limit."""
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    venv = vec_env.DummyVecEnv(
        [lambda: CentralizedEnv(state_bound=3.0), lambda: CentralizedEnv(horizon=SHORT)]
    )
    venv.seed(0)
    venv.reset()
    ended = {0: None, 1: None}
    action = np.ones((2, venv.action_space.shape[0]), np.float32)
    for _ in range(40):
        _, _, dones, infos = venv.step(action)
        for i in (0, 1):
            if dones[i] and ended[i] is None:
                ended[i] = infos[i]
    assert ended[0] is not None
    assert ended[1] is not None
    assert ended[0]["end_reason"] == END_DIVERGED
    assert ended[0]["TimeLimit.truncated"] is False  # SB3 will not bootstrap
    assert ended[1]["end_reason"] == END_HORIZON
    assert ended[1]["TimeLimit.truncated"] is True
    assert "terminal_observation" in ended[0]
    assert "terminal_observation" in ended[1]


def test_sb3_make_vec_env_with_the_registered_id() -> None:
    """Regression: SB3's most common entry point passes render_mode="rgb_array"."""
    env_util = pytest.importorskip("stable_baselines3.common.env_util")
    venv = env_util.make_vec_env("masenv/Consensus-v1", n_envs=2, seed=0)
    obs = venv.reset()
    assert obs.shape == (2, *venv.observation_space.shape)
    assert venv.get_attr("render_mode") == ["rgb_array", "rgb_array"]
    obs, rew, dones, _infos = venv.step(np.zeros((2, venv.action_space.shape[0])))
    assert rew.shape == (2,)
    assert not dones.any()
    pytest.importorskip("matplotlib")
    frames = venv.get_images()
    assert all(f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3 for f in frames)
    venv.close()


def test_rgb_array_frames_show_the_episode() -> None:
    pytest.importorskip("matplotlib")
    env = CentralizedEnv(horizon=SHORT, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(10):
        env.step(np.ones(env.action_space.shape))
    later = env.render()
    assert first.dtype == later.dtype == np.uint8
    assert first.shape == later.shape
    assert first.shape[2] == 3
    assert not np.array_equal(first, later)  # the outputs moved on the plot
    env.close()
    assert CentralizedEnv().render() is None


def test_unknown_override() -> None:
    with pytest.raises(TypeError, match="bogus"):
        CentralizedEnv(bogus=1)
    with pytest.raises(ValueError, match="render_mode"):
        CentralizedEnv(render_mode="ansi")
    with pytest.raises(ValueError, match="max_episode_steps"):
        CentralizedEnv(max_episode_steps=0)
    env = CentralizedEnv()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(env.action_space.shape))
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed=2.0)
