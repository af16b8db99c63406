"""PettingZoo API compliance, determinism, fresh observations and bad input.

Covers the PettingZoo API requirements for the ``ConsensusEnv`` ParallelEnv and its AEC
version: the official PettingZoo checkers, a multi-step seed test of our own
(``parallel_seed_test`` of pettingzoo 1.27.0 stops after one step), and every
bad-input case (the env must raise, name the culprit and leave its state unchanged).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, state_test

import masenv
from masenv import consensus_v1, scenarios
from masenv.clients.infos import END_DIVERGED, END_HORIZON, END_RUNNING, FULL_KEYS
from masenv.clients.pettingzoo_env import ConsensusEnv
from masenv.simulator.config import ActuatorConfig, GraphConfig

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


@pytest.mark.parametrize("scenario", ["default", "homogeneous", "comm-delay"])
def test_state_test_and_state_space(scenario: str) -> None:
    """PettingZoo's own state checker, on the AEC and the parallel env."""
    state_test(masenv.env(scenario), masenv.parallel_env(scenario), num_cycles=30)
    env = masenv.parallel_env(scenario)
    env.reset(seed=0)
    assert env.state_space.shape == env.state().shape == (env.state_layout.size,)
    assert env.state_space.dtype == env.state().dtype == np.float32
    assert len(env.state_layout.names()) == env.state_layout.size


def test_max_cycles() -> None:
    # the versioned module exposes parallel_env(max_cycles=) and env(max_cycles=)
    max_cycles_test(consensus_v1)


def test_pettingzoo_registry() -> None:
    env = pettingzoo.make("parallel", "masenv/consensus-v1")
    assert isinstance(env.unwrapped, ConsensusEnv)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(env.possible_agents) == set(infos)
    aec = pettingzoo.make("aec", "masenv/consensus-v1")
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
        assert info["end_reason"] == END_HORIZON
        assert info["TimeLimit.truncated"] is True
    assert env.end_reason == "horizon"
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
    """Infos: the same keys with one numeric shape per key, at reset and every step."""
    env = masenv.parallel_env(horizon=SHORT)
    n = env.scenario.size
    n_max = env.core.x.shape[2]
    rng = np.random.default_rng(0)

    def check(infos: dict[str, dict[str, Any]], truncated: bool, code: int) -> None:
        assert list(infos) == env.possible_agents
        for j, a in enumerate(env.possible_agents):
            info = infos[a]
            assert tuple(info) == FULL_KEYS
            assert all(not isinstance(v, str) for v in info.values())
            order = env.scenario.agents[j].order
            assert info["order"] == order
            assert info["x"].shape == (n_max,)
            assert np.array_equal(info["x"], env.core.x[0, j])
            assert not np.shares_memory(info["x"], env.core.x)
            assert np.all(info["x"][order:] == 0.0)
            assert info["y"] == info["x"][0] == env.core.x[0, j, 0]
            assert info["u"] == env.core.u[0, j]
            assert info["w"] == env.core.w[0, j]
            assert info["y_ref"] == env.core.reference()[0][0]
            assert info["tracking_error"] == info["y"] - info["y_ref"]
            assert info["TimeLimit.truncated"] is truncated
            assert info["end_reason"] == code

    _, infos = env.reset(seed=0)
    check(infos, False, END_RUNNING)  # fresh env: no previous episode
    for step in range(1, env.max_cycles + 1):
        *_, infos = env.step(random_actions(env, rng))
        last = step == env.max_cycles
        check(infos, last, END_HORIZON if last else END_RUNNING)
    # at reset the episode-end flags repeat how the previous episode ended, so
    # SuperSuit's merge of reset infos over the final infos keeps them
    _, infos = env.reset()
    check(infos, True, END_HORIZON)
    *_, infos = env.step(random_actions(env, rng))
    check(infos, False, END_RUNNING)
    s = env.state()
    lay = env.state_layout
    assert s.shape == (n * n_max + 2 * n + 3,)
    assert np.array_equal(s[lay.X], env.core.x[0].ravel().astype(np.float32))
    assert np.array_equal(s[lay.W], env.core.w[0].astype(np.float32))
    assert np.array_equal(s[lay.U], env.core.u[0].astype(np.float32))
    y_r, yd_r, _ = env.core.reference()
    assert s[lay.Y_REF] == np.float32(y_r[0])
    assert s[lay.YD_REF] == np.float32(yd_r[0])
    assert s[lay.TIME] == pytest.approx(env.scenario.sim.env_dt)
    assert env.state_space.contains(s)


def test_y_ref_past_the_tabulated_episode(monkeypatch) -> None:
    # masenv.env is also the name of the AEC factory: patch the module object
    monkeypatch.setattr(
        sys.modules["masenv.clients.pettingzoo_env"], "Y_REF_TABLE_MAX", 3
    )
    env = masenv.parallel_env(max_cycles=6)
    env.reset(seed=0)
    for _ in range(6):
        *_, infos = env.step(random_actions(env, np.random.default_rng(0)))
        assert infos["follower_0"]["y_ref"] == env.core.reference()[0][0]


@pytest.mark.parametrize(
    ("level", "keys"),
    [
        ("episode", ("action_clipped", "TimeLimit.truncated", "end_reason")),
        ("none", ()),
    ],
)
def test_info_levels_keep_the_episode_flags(level: str, keys: tuple) -> None:
    full = masenv.parallel_env(horizon=SHORT)
    lean = masenv.parallel_env(horizon=SHORT, info_level=level)
    _, _info_full = full.reset(seed=4)
    _, _info_lean = lean.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(full.max_cycles):
        actions = random_actions(full, rng)
        actions["follower_1"] = np.array([3.0], np.float32)
        out_full, out_lean = full.step(actions), lean.step(actions)
        for a in full.possible_agents:
            assert np.array_equal(out_full[0][a], out_lean[0][a])
            assert tuple(out_lean[4][a]) == keys
            for k in keys:
                assert out_lean[4][a][k] == out_full[4][a][k]
        assert out_full[1:4] == out_lean[1:4]
    assert all(out_lean[3].values())  # the episode ended at the limit in both
    assert "episode" not in keys or out_lean[4]["follower_1"]["action_clipped"]
    with pytest.raises(ValueError, match="info_level"):
        masenv.parallel_env(info_level="all")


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


def _setter(agent: str, value: Any):
    def corrupt(env: ConsensusEnv, acts: dict[str, Any]) -> Any:
        acts[agent] = value
        return acts

    return corrupt


#: Values that are not real numbers: each must be refused naming the agent, never
#: cast (a complex action would lose its imaginary part, a masked one its mask).
NOT_REAL = [
    (np.array([0.5 + 0.5j]), "complex"),
    (np.array(["0.5"]), "strings"),
    ("0.5", "str"),
    (np.ma.masked_array([0.5], mask=[True]), "masked"),
    (None, "None"),
    (True, "booleans"),
    (np.array([True]), "booleans"),
    ([object()], "object"),
    (np.array([None], dtype=object), "NoneType"),  # numpy would make it NaN
    (np.array([0.5, None], dtype=object)[1:], "NoneType"),
]


@pytest.mark.parametrize(
    ("corrupt", "error", "pattern"),
    [
        (_nan, ValueError, r"follower_2.*NaN"),
        (_inf, ValueError, r"follower_2.*inf"),
        (_shape, ValueError, r"follower_1.*shape"),
        (_setter("follower_2", 10**400), ValueError, r"follower_2.*too large"),
        (_setter("follower_2", [10**400]), ValueError, r"follower_2.*too large"),
        (_setter("follower_2", [0.5, 10**400]), ValueError, r"follower_2.*too large"),
        (_missing, ValueError, r"missing agents \['follower_3'\]"),
        (_extra, ValueError, r"unknown agents \['follower_99'\]"),
        (_not_a_dict, TypeError, r"dict"),
        *[
            (_setter("follower_3", value), TypeError, rf"follower_3.*{what}")
            for value, what in NOT_REAL
        ],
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
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({a: np.zeros(1) for a in env.possible_agents})


def test_aec_step_before_reset_raises_like_the_parallel_env() -> None:
    """Regression: the AEC env raised PettingZoo's bare AssertionError here."""
    aec = masenv.env()
    with pytest.raises(RuntimeError, match="before reset"):
        aec.step(np.zeros(1, np.float32))
    aec.reset(seed=0)  # the rejected call left it usable
    aec.step(np.zeros(1, np.float32))
    assert aec.agent_selection == aec.possible_agents[1]


def test_scalar_and_list_actions_are_accepted_for_one_entry() -> None:
    env, twin = masenv.parallel_env(), masenv.parallel_env()
    env.reset(seed=6)
    twin.reset(seed=6)
    values = [0.25, -0.5, np.float32(0.75), [0.1], np.array(-0.2)]
    plain = dict(zip(env.possible_agents, values, strict=True))
    arrays = {a: np.atleast_1d(np.asarray(v, np.float64)) for a, v in plain.items()}
    assert_step_equal(env.step(plain), twin.step(arrays))


@pytest.mark.parametrize(
    ("value", "error", "pattern"),
    [
        (0, ValueError, r"max_cycles: must be in \[1, inf\], got 0"),
        (-1, ValueError, r"max_cycles: must be in \[1, inf\], got -1"),
        (1.5, TypeError, r"max_cycles: expected an int"),
        (True, TypeError, r"max_cycles: expected an int"),
    ],
)
def test_max_cycles_is_validated(value, error, pattern) -> None:
    with pytest.raises(error, match=pattern):
        masenv.parallel_env(max_cycles=value)
    with pytest.raises(error, match=pattern):
        masenv.env(max_cycles=value)
    assert masenv.parallel_env(max_cycles=np.int64(3)).max_cycles == 3


def test_numpy_seeds_equal_python_seeds() -> None:
    ref = masenv.parallel_env(x0_std=0.05)
    obs_ref, _ = ref.reset(seed=3)
    for seed in (np.int64(3), np.uint8(3), np.array(3)):
        env = masenv.parallel_env(x0_std=0.05)
        obs, _ = env.reset(seed=seed)
        for a in env.possible_agents:
            assert np.array_equal(obs[a], obs_ref[a]), type(seed)


@pytest.mark.parametrize(
    ("seed", "error", "pattern"),
    [
        (-1, ValueError, r"seed: must be in \[0, 9223372036854775807\], got -1"),
        (2**64, ValueError, r"seed: must be in"),
        (1.5, TypeError, r"seed: expected an int, got float"),
        (True, TypeError, r"seed: expected an int, got bool"),
        ("3", TypeError, r"seed: expected an int, got str"),
        (np.array([3]), TypeError, r"seed: expected an int, got ndarray"),
    ],
)
def test_bad_seed_raises_and_changes_nothing(seed, error, pattern) -> None:
    env, twin = masenv.parallel_env(x0_std=0.05), masenv.parallel_env(x0_std=0.05)
    env.reset(seed=8)
    twin.reset(seed=8)
    rng = np.random.default_rng(8)
    for _ in range(3):
        actions = random_actions(env, rng)
        env.step(actions)
        twin.step(actions)
    before = snapshot(env)
    with pytest.raises(error, match=pattern):
        env.reset(seed=seed)
    after = snapshot(env)
    assert all(np.array_equal(before[k], after[k]) for k in before)
    for _ in range(3):  # same episode, same stream as the twin
        actions = random_actions(env, rng)
        assert_step_equal(env.step(actions), twin.step(actions))
    out, twin_out = env.reset(), twin.reset()  # the stream was not reseeded
    for a in env.possible_agents:
        assert np.array_equal(out[0][a], twin_out[0][a])


# ------------------------------------------------------------------------- AEC
def test_aec_rejects_a_bad_action_at_its_own_turn_and_stores_nothing() -> None:
    """Regression: a NaN from follower_2 was reported at follower_4's turn and stayed
    stored, so every later cycle raised until reset."""
    aec, twin = masenv.env(), masenv.env()
    aec.reset(seed=5)
    twin.reset(seed=5)
    rng = np.random.default_rng(5)

    def act(env: Any, value: Any) -> None:
        env.step(value)

    for cycle in range(3):
        for j, agent in enumerate(aec.possible_agents):
            assert aec.agent_selection == agent
            value = rng.uniform(-1.0, 1.0, 1).astype(np.float32)
            if cycle == 1 and j == 2:
                for bad, error in (
                    (np.array([np.nan]), ValueError),
                    (np.zeros(3), ValueError),
                    (np.array([1j]), TypeError),
                    (None, TypeError),
                ):
                    with pytest.raises(error, match="follower_2"):
                        act(aec, bad)
                    assert aec.agent_selection == "follower_2"  # still its turn
            mutable = value.copy()
            act(aec, mutable)
            mutable[:] = 0.9  # changing the caller's array afterwards has no effect
            act(twin, value)
        obs, rew, term, trunc, _info = aec.last()
        tobs, trew, tterm, ttrunc, _tinfo = twin.last()
        assert np.array_equal(obs, tobs)
        assert (rew, term, trunc) == (trew, tterm, ttrunc)
    assert np.array_equal(aec.state(), twin.state())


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
def test_divergence_terminates_everyone_with_a_penalty(overrides, command) -> None:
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
    assert env.end_reason == "diverged"
    assert all(term.values())  # a termination: nothing to bootstrap
    assert not any(trunc.values())
    assert rew == dict.fromkeys(env.possible_agents, -env.scenario.reward.reward_clip)
    for info in infos.values():
        assert info["end_reason"] == END_DIVERGED
        assert info["TimeLimit.truncated"] is False
        assert info["y_ref"] == env.core.reference()[0][0]  # at the frozen time
    assert np.isfinite(env.state()).all()
    assert env.state_space.contains(env.state())
    with pytest.raises(RuntimeError):
        env.step(act)
    env.reset(seed=0)  # a new episode starts cleanly
    assert not env.diverged


@pytest.mark.parametrize(
    "call",
    [
        lambda e: e.step(np.zeros(1, np.float32)),
        lambda e: e.observe(e.possible_agents[0]),
        lambda e: e.last(),
        lambda e: e.state(),
        lambda e: e.render(),
    ],
    ids=["step", "observe", "last", "state", "render"],
)
@pytest.mark.parametrize("refused_reset", [False, True])
def test_aec_calls_before_a_successful_reset_raise_by_name(call, refused_reset) -> None:
    """Not zeros, AttributeError or AssertionError: a RuntimeError asking for reset."""
    aec = masenv.env()
    if refused_reset:
        with pytest.raises(ValueError, match="seed"):
            aec.reset(seed=-1)
    with pytest.raises(RuntimeError, match=r"called before reset\(\)"):
        call(aec)
    aec.reset(seed=0)
    call(aec)  # usable once reset


def test_aec_refused_reset_keeps_the_running_episode() -> None:
    aec, twin = masenv.env(x0_std=0.05), masenv.env(x0_std=0.05)
    for e in (aec, twin):
        e.reset(seed=4)
        e.step(np.full(1, 0.5, np.float32))
    with pytest.raises(ValueError, match="seed"):
        aec.reset(seed=-1)
    assert aec.agent_selection == twin.agent_selection
    for e in (aec, twin):
        e.step(np.full(1, -0.5, np.float32))
    assert np.array_equal(aec.state(), twin.state())
    assert np.array_equal(aec.last()[0], twin.last()[0])
