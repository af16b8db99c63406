"""Batched == single bit for bit, and seeding determinism (in and across processes)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from masenv.simulator.config import NoiseBand, Scenario
from masenv.simulator.core import BatchedCore
from tests.children import scaled
from tests.physics.conftest import Trace, get, run_core, with_comm, with_sim

SEEDS = [3, 14, 15, 92]
STEPS = 15
ROOT = Path(__file__).resolve().parents[2]


def _stochastic(model: str) -> Scenario:
    """`default` with every random element on: noise, x0 and delay spread, NoiseBand
    disturbances, a random comm model and a 2-entry message."""
    scn = get("default")
    agents = tuple(
        dataclasses.replace(
            a, noise=(NoiseBand(state=2, std=0.05, freq_max=3.0, components=4),)
        )
        for a in scn.agents
    )
    scn = dataclasses.replace(scn, agents=agents)
    scn = with_sim(scn, noise_std=0.01, x0_std=0.05, delay_spread=0.3)
    return with_comm(scn, model=model, message_dim=2, drop_prob=0.2)


SCENARIOS = {
    "default": lambda: get("default"),
    "comm-delay": lambda: get("comm-delay"),
    "jitter": lambda: _stochastic("jitter"),
    "markov": lambda: _stochastic("markov"),
    "uniform-noisy": lambda: _stochastic("uniform"),
}


def _random_actions(
    scn: Scenario, envs: int, steps: int = STEPS, seed: int = 0
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    acts = rng.uniform(
        -1.0, 1.0, size=(steps, envs, scn.size, 1 + scn.comm.message_dim)
    )
    acts[..., 0] *= 0.05  # commands of +-2.5: exercise backlash without diverging
    return acts


def _assert_traces_equal(a: Trace, b: Trace) -> None:
    for f in dataclasses.fields(Trace):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert np.array_equal(x, y, equal_nan=True), f.name


# ------------------------------------------------------------ 6. batch == single
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_batched_equals_single_env_runs(name: str) -> None:
    """Env b of a batch of 4 equals a batch of 1 with the same seed and actions."""
    scn = SCENARIOS[name]()
    acts = _random_actions(scn, len(SEEDS))
    batched = run_core(scn, acts, seeds=SEEDS)
    for b, seed in enumerate(SEEDS):
        single = run_core(scn, acts[:, b : b + 1], seeds=[seed])
        for f in dataclasses.fields(Trace):
            got, want = getattr(batched, f.name)[:, b : b + 1], getattr(single, f.name)
            assert np.array_equal(got, want), f"{name}: env {b} field {f.name}"
    assert not batched.diverged.any()


def test_batch_envs_with_distinct_seeds_differ() -> None:
    """Guard for the test above: noisy envs in one batch really differ."""
    scn = SCENARIOS["jitter"]()
    acts = _random_actions(scn, len(SEEDS))
    acts[:] = acts[:, :1]  # identical actions: only the seeds differ
    trace = run_core(scn, acts, seeds=SEEDS)
    for b in range(1, len(SEEDS)):
        assert not np.array_equal(trace.x[:, 0], trace.x[:, b])
        assert not np.array_equal(trace.obs[:, 0], trace.obs[:, b])


# ---------------------------------------------------------------- 7. determinism
@pytest.mark.parametrize("name", ["jitter", "markov"])
def test_same_seed_twice_is_bit_identical(name: str) -> None:
    scn = SCENARIOS[name]()
    acts = _random_actions(scn, 2)
    _assert_traces_equal(
        run_core(scn, acts, seeds=[7, 8]), run_core(scn, acts, seeds=[7, 8])
    )


def test_reseeding_a_used_core_equals_a_fresh_core() -> None:
    """reset(seed) clears every state: rings, links, actuators, whatever the tick."""
    scn = SCENARIOS["jitter"]()
    acts = _random_actions(scn, 1)
    fresh = run_core(scn, acts, seeds=[21])
    core = BatchedCore(scn, 1)
    run_core(scn, _random_actions(scn, 1, steps=23, seed=5), seeds=[99], core=core)
    _assert_traces_equal(run_core(scn, acts, seeds=[21], core=core), fresh)


def test_different_seeds_differ_when_noise_is_on() -> None:
    scn = SCENARIOS["uniform-noisy"]()
    acts = _random_actions(scn, 1)
    a, b = run_core(scn, acts, seeds=[1]), run_core(scn, acts, seeds=[2])
    assert not np.array_equal(a.y_meas, b.y_meas)
    assert not np.array_equal(a.x, b.x)


def test_seed_is_irrelevant_without_randomness() -> None:
    """`default` has no noise and comm model "none": every seed gives one trajectory."""
    scn = get("default")
    acts = _random_actions(scn, 1)
    _assert_traces_equal(run_core(scn, acts, seeds=[1]), run_core(scn, acts, seeds=[2]))


def test_unseeded_reset_continues_the_stream() -> None:
    """reset(None) after reset(seed) draws a new episode, reproducible from the seed."""
    scn = SCENARIOS["markov"]()
    acts = _random_actions(scn, 1)

    def two_episodes() -> tuple[Trace, Trace]:
        core = BatchedCore(scn, 1)
        first = run_core(scn, acts, seeds=[42], core=core)
        second = run_core(scn, acts, seeds=[None], core=core)
        return first, second

    first_a, second_a = two_episodes()
    first_b, second_b = two_episodes()
    assert not np.array_equal(first_a.x, second_a.x)
    assert not np.array_equal(first_a.y_meas, second_a.y_meas)
    _assert_traces_equal(first_a, first_b)
    _assert_traces_equal(second_a, second_b)


# The subprocess rebuilds the same scenario and actions from this module, so both
# sides share one definition; the hash covers every recorded array.
_CHILD = textwrap.dedent(
    """
    import hashlib, sys
    sys.path.insert(0, {root!r})
    from tests.physics.test_batch_determinism import SCENARIOS, _random_actions, _digest
    from tests.physics.conftest import run_core
    scn = SCENARIOS["jitter"]()
    print(_digest(run_core(scn, _random_actions(scn, 2), seeds=[5, 6])))
    """
)


def _digest(trace: Trace) -> str:
    h = hashlib.sha256()
    for arr in trace.arrays():
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def test_trajectory_hash_is_identical_across_processes() -> None:
    scn = SCENARIOS["jitter"]()
    here = _digest(run_core(scn, _random_actions(scn, 2), seeds=[5, 6]))
    out = subprocess.run(
        [sys.executable, "-c", _CHILD.format(root=str(ROOT))],
        capture_output=True,
        text=True,
        timeout=scaled(120),
        cwd=ROOT,
        check=True,
    )
    assert out.stdout.strip().splitlines()[-1] == here


@pytest.mark.parametrize("name", ["jitter", "uniform-noisy"])
def test_partial_reset_of_one_env_equals_a_fresh_single_env(name: str) -> None:
    """reset(envs=[1]) mid-episode: env 1 then replays a fresh single-env run, while
    env 0 carries on exactly as if nothing happened."""
    scn = SCENARIOS[name]()
    acts = _random_actions(scn, 2, steps=2 * STEPS)
    core = BatchedCore(scn, 2)
    core.reset(seeds=[1, 2])
    for a in acts[:STEPS]:
        core.step(a)
    core.reset(seeds=[77], envs=[1])
    x1, obs1 = [core.x[1].copy()], [core.obs[1].copy()]
    for a in acts[STEPS:]:
        o, _, _ = core.step(a)
        x1.append(core.x[1].copy())
        obs1.append(o[1])
    fresh = run_core(scn, acts[STEPS:, 1:2], seeds=[77])
    assert np.array_equal(np.array(x1), fresh.x[:, 0])
    assert np.array_equal(np.array(obs1), fresh.obs[:, 0])
    untouched = run_core(scn, acts[:, :1], seeds=[1])
    assert np.array_equal(core.x[0], untouched.x[-1, 0])


@pytest.mark.parametrize(
    "copier", [copy.deepcopy, lambda c: pickle.loads(pickle.dumps(c))]
)
def test_a_copied_core_steps_like_the_original_and_independently(copier) -> None:
    """Regression: the state views did not follow a deepcopy/pickle (SuperSuit's
    vector wrappers deep-copy the env), so the copy stepped without moving."""
    core = BatchedCore(get("default"), 3)
    core.reset([0, 1, 2])
    acts = np.random.default_rng(0).uniform(-1, 1, (5, 3, 5, 1))
    core.step(acts[0])
    twin = copier(core)
    x_before = core.x.copy()
    for a in acts[1:]:
        obs, rew, div = core.step(a)
        tobs, trew, tdiv = twin.step(a)
        assert np.array_equal(obs, tobs)
        assert np.array_equal(rew, trew)
        assert np.array_equal(div, tdiv)
        assert np.array_equal(core.x, twin.x)
    assert not np.array_equal(twin.x, x_before)  # the copy's state moved
    twin.step(acts[0])
    assert not np.array_equal(core.x, twin.x)  # and it is its own
