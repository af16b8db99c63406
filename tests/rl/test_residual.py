"""ResidualCore / HoldCore: exact base-controller equivalence, resets, spaces."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import short_scenario

import controllers
from agents.residual import HoldCore, ResidualConfig, ResidualCore
from agents.scripted import ScriptedPolicy
from masenv.clients.gymnasium_env import CentralizedEnv
from masenv.clients.sb3_vec_env import Sb3VecEnv
from masenv.simulator.core import BatchedCore

SEEDS = [0, 3, 11]


def base_trajectory(name: str, base: str, seeds: list[int], horizon: float):
    """States after every plant step of the base controller alone (benchmark way)."""
    scn = short_scenario(name, horizon, substeps=1)
    core = BatchedCore(scn, len(seeds))
    obs = core.reset(seeds)
    policy = ScriptedPolicy(
        controllers.make(base, controllers.ControlContext.from_scenario(scn))
    )
    policy.reset(num_envs=len(seeds))
    xs = [core.x.copy()]
    for _ in range(scn.sim.max_steps):
        obs, _, _ = core.step(policy.act(obs))
        xs.append(core.x.copy())
    return xs


@pytest.mark.parametrize(
    ("name", "base", "engage", "hold"),
    [
        ("backlash-mismatch", "atcbaic", 0.0, "zoh"),
        ("backlash-mismatch", "atcbaic", 0.4, "ramp"),
        ("default", "atcbaic", 0.2, "zoh"),
        ("default", "pid", 0.0, "zoh"),
    ],
)
def test_zero_residual_is_bit_identical_to_base(name, base, engage, hold) -> None:
    horizon = 1.0
    ref = base_trajectory(name, base, SEEDS, horizon)
    cfg = ResidualConfig(base=base, engage_time=engage, hold=hold, lambda_tv=0.1)
    rc = ResidualCore(short_scenario(name, horizon), len(SEEDS), cfg)
    rc.reset(SEEDS)
    assert np.array_equal(rc.x, ref[rc.engage_steps])
    for k in range(rc.max_steps):
        _, reward, diverged = rc.step(np.zeros((len(SEEDS), rc.n_agents, 1)))
        assert np.array_equal(rc.x, ref[rc.engage_steps + (k + 1) * rc.period])
        assert np.isfinite(reward).all()
        assert not diverged.any()


def test_residual_changes_the_command_by_beta() -> None:
    scn = short_scenario("default", 0.2)
    cfg = ResidualConfig(engage_time=0.0, beta=0.25)
    rc = ResidualCore(scn, 1, cfg)
    zero = ResidualCore(scn, 1, cfg)
    rc.reset([0])
    zero.reset([0])
    rc.step(np.full((1, 5, 1), 0.5))
    zero.step(np.zeros((1, 5, 1)))
    # same base command at the first plant step; the residual adds beta * a
    assert not np.array_equal(rc.x, zero.x)
    rc2 = ResidualCore(scn, 1, cfg)
    rc2.reset([0])
    rc2.step(np.full((1, 5, 1), 5.0))  # clipped to 1
    rc3 = ResidualCore(scn, 1, cfg)
    rc3.reset([0])
    rc3.step(np.ones((1, 5, 1)))
    assert np.array_equal(rc2.x, rc3.x)


def test_hold_core_equals_core_at_substeps() -> None:
    scn = short_scenario("backlash-mismatch", 1.0)
    core = BatchedCore(scn, 3)
    hold = HoldCore(scn, 3)
    assert np.array_equal(core.reset(SEEDS), hold.reset(SEEDS))
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.uniform(-0.05, 0.05, (3, 5, 1))
        o1, _, _ = core.step(a)
        o2, _, _ = hold.step(a)
        assert np.array_equal(o1, o2)
        assert np.array_equal(core.x, hold.x)


def test_partial_reset_resets_controller_and_gates_residual() -> None:
    engage = 0.1
    scn = short_scenario("default", 1.0)
    rc = ResidualCore(scn, 2, ResidualConfig(engage_time=engage))
    rc.reset([0, 1])
    for _ in range(5):
        rc.step(np.full((2, 5, 1), 0.3))
    rc.reset(seeds=[7], envs=[1])
    ref = base_trajectory("default", "atcbaic", [7], 1.0)
    gated = round(engage / scn.sim.dt) // rc.period
    for k in range(gated):
        _, reward, _ = rc.step(np.full((2, 5, 1), 0.3))  # env 1: residual ignored
        assert np.array_equal(rc.x[1], ref[(k + 1) * rc.period][0])
        assert np.all(reward[1] == 0.0)
    rc.step(np.full((2, 5, 1), 0.3))  # engaged now
    assert not np.array_equal(rc.x[1], ref[(gated + 1) * rc.period][0])


def test_observation_layout_and_bounds() -> None:
    scn = short_scenario("default", 12.0)
    rc = ResidualCore(scn, 2)
    lo, hi = rc.observation_bounds()
    obs = rc.reset([0, 1])
    assert obs.dtype == np.float32
    assert obs.shape == (2, 5, rc.layout.size + rc.n_extras)
    assert lo.shape == hi.shape == (obs.shape[-1],)
    assert len(rc.extra_names()) == rc.n_extras
    for _ in range(3):
        obs, _, _ = rc.step(np.random.default_rng(0).uniform(-1, 1, (2, 5, 1)))
        assert np.all(obs >= lo)
        assert np.all(obs <= hi)
    # t = engage_time after the warm-up: the time feature says so
    assert np.allclose(rc.t, 10.0 + 3 * rc.period * scn.sim.dt)


def test_config_validation_and_defaults() -> None:
    scn = short_scenario("default", 1.0)
    assert np.allclose(ResidualConfig().betas(scn), 5.0)
    beta = ResidualConfig(beta=None).betas(scn)
    gaps = [
        max(abs(n.actuator.gap_right), abs(n.actuator.gap_left)) for n in scn.nominal
    ]
    assert np.allclose(beta, np.maximum(1.5 * np.array(gaps), 0.1))
    assert np.allclose(ResidualConfig(beta=(1, 2, 3, 4, 5)).betas(scn), [1, 2, 3, 4, 5])
    with pytest.raises(ValueError, match="beta"):
        ResidualConfig(beta=(1.0, 2.0)).betas(scn)
    with pytest.raises(ValueError, match="base"):
        ResidualConfig(base="lqr")
    with pytest.raises(ValueError, match="obs_extras"):
        ResidualConfig(obs_extras=("nonsense",))
    with pytest.raises(ValueError, match="team_weight"):
        ResidualConfig(team_weight=2.0)
    cfg = ResidualConfig(
        base_options={"regressor_lags": [0.1, 0.2]}, beta=(1, 2, 3, 4, 5)
    )
    assert cfg.base_options["regressor_lags"] == (0.1, 0.2)
    assert ResidualConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(TypeError, match="unknown"):
        ResidualConfig.from_dict({"gain": 1})
    with pytest.raises(ValueError, match="engage_time"):
        ResidualCore(scn, 1)  # 10 s engage > 1 s horizon


def test_check_env_on_centralised_residual_view() -> None:
    from stable_baselines3.common.env_checker import check_env

    scn = short_scenario("backlash-mismatch", 1.0)
    env = CentralizedEnv(core=ResidualCore(scn, 1, ResidualConfig(engage_time=0.4)))
    assert env.action_space.shape == (5,)
    assert env.max_episode_steps == 30
    check_env(env, warn=True, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    steps = 0
    truncated = False
    while not truncated:
        obs, _, _, truncated, info = env.step(env.action_space.sample())
        steps += 1
    assert steps == 30
    assert info["TimeLimit.truncated"]


def test_injected_stepper_rejects_scenario_arguments() -> None:
    rc = ResidualCore(short_scenario("default", 1.0), 1, ResidualConfig(engage_time=0))
    with pytest.raises(TypeError, match="core"):
        Sb3VecEnv("no-delay", core=rc)
    with pytest.raises(TypeError, match="core"):
        CentralizedEnv(core=rc, horizon=2.0)
    with pytest.raises(ValueError, match="num_envs"):
        CentralizedEnv(core=ResidualCore(short_scenario("default", 12.0), 2))


def test_sb3_vec_env_over_residual_core_with_ppo_seed() -> None:
    from stable_baselines3 import PPO

    scn = short_scenario("default", 0.6)
    rc = ResidualCore(scn, 2, ResidualConfig(engage_time=0.2))
    venv = Sb3VecEnv(core=rc)
    assert venv.num_envs == 10
    assert venv.max_episode_steps == rc.max_steps == 20
    assert venv.action_space.shape == (1,)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0)
    model.learn(320)
    assert model.num_timesteps == 320
    # auto-reset at the horizon: terminal observations and bootstrapping flags
    venv.seed(5)
    venv.reset()
    for _ in range(rc.max_steps - 1):
        _, _, dones, _ = venv.step(np.zeros((10, 1)))
        assert not dones.any()
    obs, _, dones, infos = venv.step(np.zeros((10, 1)))
    assert dones.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    assert infos[0]["terminal_observation"].shape == obs.shape[1:]
    assert np.allclose(rc.t, 0.2)  # the batched reset ran the warm-up again
