"""PettingZoo API compliance, determinism, fresh observations and bad input.

Covers issue 2 sections 3-5 for the ``ConsensusEnv`` ParallelEnv and its AEC
version: the official PettingZoo checkers, a multi-step seed test of our own
(``parallel_seed_test`` of pettingzoo 1.27.0 stops after one step), and every
bad-input case (the env must raise, name the culprit and leave its state unchanged).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test

import masenv
from masenv import consensus_v0, scenarios
from masenv.config import ActuatorConfig, GraphConfig
from masenv.env import ConsensusEnv

SEED = 1234
SEED_STEPS = 300
SHORT = 0.4  # s: a 20-step horizon at the default 20 ms env period


def random_actions(env: ConsensusEnv, rng: np.random.Generator) -> dict[str, Any]:
    """Uniform actions in the box, drawn from ``rng`` (float32 like space.sample)."""
    dim = env.core.action_dim
    return {
        a: rng.uniform(-1.0, 1.0, dim).astype(np.float32) for a in env.possible_agents
    }


def snapshot(env: ConsensusEnv) -> dict[str, np.ndarray]:
    """Copies of the core arrays a step may change."""
    core = env.core
    return {
        "x": core.x.copy(),
        "obs": core.obs.copy(),
        "t": core.t.copy(),
        "ag": core.ag.copy(),
        "hist": core.hist.copy(),
        "ev": core.ev.copy(),
    }


def assert_infos_equal(a: dict[str, dict[str, Any]], b: dict[str, dict[str, Any]]):
    assert a.keys() == b.keys()
    for agent in a:
        assert a[agent].keys() == b[agent].keys()
        for key, va in a[agent].items():
            vb = b[agent][key]
            if isinstance(va, np.ndarray):
                assert np.array_equal(va, vb), (agent, key)
            else:
                assert va == vb, (agent, key)


def assert_step_equal(out1: tuple, out2: tuple) -> None:
    obs1, rew1, term1, trunc1, info1 = out1
    obs2, rew2, term2, trunc2, info2 = out2
    assert obs1.keys() == obs2.keys()
    for agent in obs1:
        assert np.array_equal(obs1[agent], obs2[agent]), agent
    assert rew1 == rew2
    assert term1 == term2
    assert trunc1 == trunc2
    assert_infos_equal(info1, info2)


# ----------------------------------------------------------------- official checkers
@pytest.mark.parametrize(
    ("scenario", "overrides"),
    [
        ("default", {}),
        ("comm-delay", {"message_dim": 2}),
        ("pi-actuator", {}),
    ],
)
def test_parallel_api(scenario: str, overrides: dict[str, Any]) -> None:
    env = masenv.parallel_env(scenario, **overrides)
    assert env.action_space("follower_0").shape == (
        1 + overrides.get("message_dim", 0),
    )
    parallel_api_test(env, num_cycles=60)


def test_aec_api() -> None:
    api_test(masenv.env(), num_cycles=20)


def test_max_cycles() -> None:
    # the versioned module exposes parallel_env(max_cycles=) and env(max_cycles=)
    max_cycles_test(consensus_v0)


def test_pettingzoo_registry() -> None:
    env = pettingzoo.make("parallel", "masenv/consensus-v0")
    assert isinstance(env.unwrapped, ConsensusEnv)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(env.possible_agents) == set(infos)
    aec = pettingzoo.make("aec", "masenv/consensus-v0")
    aec.reset(seed=0)
    assert aec.agent_selection == "follower_0"


def test_spaces_are_cached_objects() -> None:
    env = masenv.parallel_env()
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
    assert np.isfinite(env.observation_space("follower_0").low).all()
    assert np.isfinite(env.observation_space("follower_0").high).all()
    with pytest.raises(ValueError, match="follower_99"):
        env.observation_space("follower_99")


def test_obs_in_space_for_a_full_episode() -> None:
    env = masenv.parallel_env(max_cycles=150)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    steps = 0
    while env.agents:
        for a, o in obs.items():
            assert o.dtype == np.float32
            assert env.observation_space(a).contains(o), (steps, a, o)
        obs, rew, term, trunc, infos = env.step(random_actions(env, rng))
        steps += 1
        assert all(np.isfinite(r) for r in rew.values())
    assert steps == 150
    assert all(trunc.values())
    assert not any(term.values())
    for info in infos.values():
        assert info["reason"] == "horizon"
        assert info["TimeLimit.truncated"] is True
    for a, o in obs.items():
        assert env.observation_space(a).contains(o), a


# --------------------------------------------------------------------- determinism
def test_multi_step_seed_determinism() -> None:
    env1, env2 = masenv.parallel_env(), masenv.parallel_env()
    out1, out2 = env1.reset(seed=SEED), env2.reset(seed=SEED)
    for a in env1.possible_agents:
        assert np.array_equal(out1[0][a], out2[0][a])
    assert_infos_equal(out1[1], out2[1])
    rng = np.random.default_rng(7)
    for _ in range(SEED_STEPS):
        actions = random_actions(env1, rng)
        assert_step_equal(env1.step(actions), env2.step(actions))
    assert np.array_equal(env1.state(), env2.state())


def test_different_seeds_differ_under_noise() -> None:
    kw = {"noise_std": 1e-3, "x0_std": 0.05}
    env1, env2 = masenv.parallel_env(**kw), masenv.parallel_env(**kw)
    obs1, _ = env1.reset(seed=1)
    obs2, _ = env2.reset(seed=2)
    assert not np.array_equal(obs1["follower_0"], obs2["follower_0"])


def test_reset_none_continues_stream() -> None:
    kw = {"noise_std": 1e-3, "x0_std": 0.05, "horizon": SHORT}
    env1, env2 = masenv.parallel_env(**kw), masenv.parallel_env(**kw)
    first1, _ = env1.reset(seed=5)
    env2.reset(seed=5)
    second1, _ = env1.reset()
    second2, _ = env2.reset()
    # same stream continued -> identical; a continued stream is not a restart
    for a in env1.possible_agents:
        assert np.array_equal(second1[a], second2[a])
    assert not np.array_equal(second1["follower_0"], first1["follower_0"])


# ----------------------------------------------------------------- fresh arrays
def test_observations_are_fresh_arrays() -> None:
    env, twin = masenv.parallel_env(), masenv.parallel_env()
    obs, _ = env.reset(seed=3)
    twin_obs, _ = twin.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(3):
        for o in obs.values():
            assert not np.shares_memory(o, env.core.obs)
        before_other = obs["follower_1"].copy()
        obs["follower_0"][:] = 1e6  # vandalise one agent's returned observation
        assert np.array_equal(obs["follower_1"], before_other)
        assert np.array_equal(env.core.obs, twin.core.obs)
        actions = random_actions(env, rng)
        obs, *_ = env.step(actions)
        twin_obs, *_ = twin.step(actions)
        for a in env.possible_agents:
            assert np.array_equal(obs[a], twin_obs[a])


def test_info_contents_and_state() -> None:
    env = masenv.parallel_env()
    _, infos = env.reset(seed=0)
    n = env.scenario.size
    n_max = env.core.x.shape[2]
    for j, a in enumerate(env.possible_agents):
        info = infos[a]
        for key in ("y", "y_ref", "tracking_error", "u", "w", "x"):
            assert key in info, key
        assert info["tracking_error"] == info["y"] - info["y_ref"]
        assert info["x"].shape == (env.scenario.agents[j].order,)
        # an episode-end flag: absent at reset (SuperSuit merges reset infos over
        # the last step's infos), present on every step
        assert "TimeLimit.truncated" not in info
    s = env.state()
    assert s.shape == (n * n_max + 2 * n + 3,)
    assert np.isfinite(s).all()
    *_, infos = env.step(random_actions(env, np.random.default_rng(0)))
    assert all(info["TimeLimit.truncated"] is False for info in infos.values())
    s = env.state()
    assert np.isfinite(s).all()
    assert s[-1] == pytest.approx(env.scenario.sim.env_dt)


# ------------------------------------------------------------------- bad input
def _nan(env: ConsensusEnv, acts: dict[str, Any]) -> Any:
    acts["follower_2"] = np.array([np.nan], dtype=np.float32)
    return acts


def _inf(env: ConsensusEnv, acts: dict[str, Any]) -> Any:
    acts["follower_2"] = np.array([np.inf])
    return acts


def _shape(env: ConsensusEnv, acts: dict[str, Any]) -> Any:
    acts["follower_1"] = np.zeros(3, dtype=np.float32)
    return acts


def _missing(env: ConsensusEnv, acts: dict[str, Any]) -> Any:
    del acts["follower_3"]
    return acts


def _extra(env: ConsensusEnv, acts: dict[str, Any]) -> Any:
    acts["follower_99"] = np.zeros(1, dtype=np.float32)
    return acts


def _not_a_dict(env: ConsensusEnv, acts: dict[str, Any]) -> Any:
    return list(acts.values())


@pytest.mark.parametrize(
    ("corrupt", "error", "pattern"),
    [
        (_nan, ValueError, r"follower_2.*NaN"),
        (_inf, ValueError, r"follower_2.*inf"),
        (_shape, ValueError, r"follower_1.*shape"),
        (_missing, ValueError, r"missing agents \['follower_3'\]"),
        (_extra, ValueError, r"unknown agents \['follower_99'\]"),
        (_not_a_dict, TypeError, r"dict"),
    ],
)
def test_bad_action_raises_and_changes_nothing(corrupt, error, pattern) -> None:
    env, twin = masenv.parallel_env(), masenv.parallel_env()
    env.reset(seed=11)
    twin.reset(seed=11)
    rng = np.random.default_rng(11)
    for _ in range(5):  # mid-episode, with some history in the buffers
        actions = random_actions(env, rng)
        env.step(actions)
        twin.step(actions)
    before = snapshot(env)
    agents_before = list(env.agents)
    with pytest.raises(error, match=pattern):
        env.step(corrupt(env, random_actions(env, rng)))
    after = snapshot(env)
    for key in before:
        assert np.array_equal(before[key], after[key]), key
    assert env.agents == agents_before
    for _ in range(3):  # the episode continues exactly like the twin's
        actions = random_actions(env, rng)
        assert_step_equal(env.step(actions), twin.step(actions))


def test_out_of_bounds_actions_are_clipped_and_flagged() -> None:
    env, twin = masenv.parallel_env(), masenv.parallel_env()
    env.reset(seed=2)
    twin.reset(seed=2)
    wild = {a: np.array([5.0 * (-1) ** j]) for j, a in enumerate(env.possible_agents)}
    wild["follower_4"] = np.array([0.5])
    clipped = {a: np.clip(v, -1.0, 1.0) for a, v in wild.items()}
    for _ in range(10):
        obs, rew, _, _, infos = env.step(wild)
        tobs, trew, _, _, tinfos = twin.step(clipped)
        for a in env.possible_agents:
            assert np.array_equal(obs[a], tobs[a])
            assert infos[a]["u"] == tinfos[a]["u"]
            assert tinfos[a]["action_clipped"] is False
        assert rew == trew
        assert [infos[a]["action_clipped"] for a in env.possible_agents] == [
            True,
            True,
            True,
            True,
            False,
        ]
    assert infos["follower_0"]["u"] == env.scenario.sim.u_max
    assert infos["follower_1"]["u"] == -env.scenario.sim.u_max


def test_step_after_episode_end_raises() -> None:
    env = masenv.parallel_env(horizon=SHORT)
    env.reset(seed=0)
    zero = {a: np.zeros(1, dtype=np.float32) for a in env.possible_agents}
    for _ in range(env.max_cycles):
        env.step(zero)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step(zero)
    env.reset()  # and a reset starts a new episode
    env.step(zero)


def test_step_before_reset_raises() -> None:
    env = masenv.parallel_env()
    with pytest.raises(RuntimeError):
        env.step({a: np.zeros(1) for a in env.possible_agents})


# --------------------------------------------------------------- invalid configs
def test_unknown_override_key() -> None:
    with pytest.raises(TypeError, match="no_such_knob"):
        masenv.parallel_env(no_such_knob=1.0)


def _with_agent(j: int, **changes: Any) -> Any:
    scn = scenarios.get("default")
    agents = list(scn.agents)
    agents[j] = dataclasses.replace(agents[j], **changes)
    return scn.replace(agents=tuple(agents))


@pytest.mark.parametrize(
    ("build", "pattern"),
    [
        (lambda: masenv.parallel_env(dt=0.0), r"SimConfig\.dt"),
        (lambda: masenv.parallel_env(dt=-1e-3), r"SimConfig\.dt"),
        (lambda: masenv.parallel_env(substeps=0), r"SimConfig\.substeps"),
        (lambda: masenv.parallel_env(state_delay_max=0.01), r"state_delay_max"),
        (lambda: _with_agent(0, delays=(-0.1, 0.0)), r"delays"),
        (lambda: _with_agent(1, x0=(0.0,)), r"x0"),
        (lambda: _with_agent(0, delays=(0.1,)), r"delays"),
        (lambda: ActuatorConfig(kind="gearbox"), r"ActuatorConfig\.kind"),
        (
            lambda: GraphConfig(adjacency=((0.0, 1.0), (1.0, 0.0)), pinning=(1.0,)),
            r"GraphConfig\.pinning",
        ),
        (
            lambda: masenv.parallel_env(
                scenarios.get("default").replace(
                    graph=GraphConfig(
                        adjacency=scenarios.get("default").graph.adjacency,
                        pinning=(0.0,) * 5,
                    )
                )
            ),
            r"Scenario\.graph: the leader does not reach",
        ),
        (lambda: masenv.parallel_env(message_dim=-1), r"message_dim"),
        (lambda: masenv.parallel_env(delay_min=0.2, delay_max=0.1), r"delay_max"),
    ],
)
def test_invalid_config_names_the_field(build, pattern) -> None:
    with pytest.raises(ValueError, match=pattern):
        build()


def test_unreachable_follower_is_named() -> None:
    scn = scenarios.get("default")
    adj = [list(row) for row in scn.graph.adjacency]
    # cut every edge into follower 2 and its pinning, if any
    adj[2] = [0.0] * len(adj)
    pin = list(scn.graph.pinning)
    pin[2] = 0.0
    graph = GraphConfig(adjacency=tuple(map(tuple, adj)), pinning=tuple(pin))
    with pytest.raises(ValueError, match=r"follower_2"):
        scn.replace(graph=graph)


# ------------------------------------------------------------------- divergence
@pytest.mark.parametrize(
    ("overrides", "command"),
    [
        ({"state_bound": 1e-3}, 0.0),  # the initial state is already out of bounds
        ({"state_bound": 3.0}, 1.0),  # full positive command drives it out
    ],
)
def test_divergence_truncates_everyone_with_finite_values(overrides, command) -> None:
    env = masenv.parallel_env(**overrides)
    obs, _ = env.reset(seed=0)
    act = {a: np.full(1, command, dtype=np.float32) for a in env.possible_agents}
    steps = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(act)
        steps += 1
        for a in env.possible_agents:
            assert np.isfinite(obs[a]).all()
            assert np.isfinite(rew[a])
            assert env.observation_space(a).contains(obs[a])
    assert steps < env.max_cycles
    assert env.diverged
    assert all(trunc.values())
    assert not any(term.values())
    for info in infos.values():
        assert info["reason"] == "diverged"
        assert info["TimeLimit.truncated"] is False
    assert np.isfinite(env.state()).all()
    with pytest.raises(RuntimeError):
        env.step(act)
    env.reset(seed=0)  # a new episode starts cleanly
    assert not env.diverged
