"""BatchedCore input checks and numerical robustness (hardening of the core).

Each test is the regression test of one defect found in review: it fails on the code
before the fix.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from masenv import scenarios
from masenv.simulator.config import LEADER_KINDS, CommConfig, LeaderConfig, RewardConfig
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import leader_eval
from tests.physics.conftest import get, lin, make_agent, make_scenario


def _snapshot(core: BatchedCore) -> dict[str, np.ndarray]:
    return {
        "sf": core.buffers.sf.copy(),
        "si": core.buffers.si.copy(),
        "obs": core.obs.copy(),
        "rew": core.rew.copy(),
        "tick": np.array(core.tick),
    }


def _assert_unchanged(core: BatchedCore, before: dict[str, np.ndarray]) -> None:
    after = _snapshot(core)
    for key, val in before.items():
        assert np.array_equal(after[key], val, equal_nan=True), key


@pytest.fixture
def core4() -> BatchedCore:
    core = BatchedCore(scenarios.get("default"), 4)
    core.reset([0, 1, 2, 3])
    return core


# ------------------------------------------------------------------- step
@pytest.mark.parametrize(
    "shape", [(1, 5, 1), (4, 5), (4, 5, 2), (4, 4, 1), (5, 5, 1), ()]
)
def test_step_rejects_wrong_shapes_before_reading(core4, shape) -> None:
    """Regression: a (1, 5, 1) batch on a core of 4 read past the array."""
    before = _snapshot(core4)
    with pytest.raises(ValueError, match=r"actions: expected shape \(4, 5, 1\)"):
        core4.step(np.zeros(shape))
    _assert_unchanged(core4, before)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((4, 5, 1), dtype=complex),
        np.full((4, 5, 1), "0.1"),
        np.zeros((4, 5, 1), dtype=bool),
        np.ma.masked_array(np.zeros((4, 5, 1))),
        None,
        np.array([[["a"]] * 5] * 4, dtype=object),
    ],
)
def test_step_rejects_non_real_actions(core4, bad) -> None:
    before = _snapshot(core4)
    with pytest.raises(TypeError, match="actions"):
        core4.step(bad)
    _assert_unchanged(core4, before)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_step_rejects_non_finite_naming_env_and_agent(core4, value) -> None:
    """Regression: NaN actions gave NaN observations with diverged still False."""
    acts = np.zeros((4, 5, 1))
    acts[2, 3, 0] = value
    before = _snapshot(core4)
    with pytest.raises(ValueError, match=r"actions\[2, 3\]: NaN or inf"):
        core4.step(acts)
    _assert_unchanged(core4, before)


def test_step_clips_like_the_env_views(core4) -> None:
    """Out-of-box actions are clipped to [-1, 1] (the views' policy)."""
    twin = BatchedCore(scenarios.get("default"), 4)
    twin.reset([0, 1, 2, 3])
    acts = np.linspace(-3.0, 3.0, 20).reshape(4, 5, 1)
    o1, r1, _ = core4.step(acts)
    o2, r2, _ = twin.step(np.clip(acts, -1.0, 1.0))
    assert np.array_equal(o1, o2)
    assert np.array_equal(r1, r2)
    assert np.abs(core4.u).max() == core4.scenario.sim.u_max


def test_step_unchecked_equals_step(core4) -> None:
    twin = BatchedCore(scenarios.get("default"), 4)
    twin.reset([0, 1, 2, 3])
    rng = np.random.default_rng(1)
    for _ in range(5):
        acts = rng.uniform(-1, 1, size=(4, 5, 1))
        a = core4.step(acts)
        b = twin.step_unchecked(np.ascontiguousarray(acts))
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


def test_step_accepts_float32_and_int_actions(core4) -> None:
    core4.step(np.zeros((4, 5, 1), dtype=np.float32))
    core4.step(np.zeros((4, 5, 1), dtype=np.int64))


# ------------------------------------------------------------------ reset
@pytest.mark.parametrize(
    ("seeds", "envs", "error", "match"),
    [
        ([7, -1], [0, 1], ValueError, r"seeds\[1\]"),
        ([7, 2**63], [0, 1], ValueError, r"seeds\[1\]"),
        ([7, 1.5], [0, 1], TypeError, r"seeds\[1\]"),
        ([7, True], [0, 1], TypeError, r"seeds\[1\]"),
        ([7, "3"], [0, 1], TypeError, r"seeds\[1\]"),
        ([7, 8], [0, 4], ValueError, r"envs\[1\]"),
        ([7, 8], [0, -1], ValueError, r"envs\[1\]"),
        ([7, 8], [0, 1.0], TypeError, r"envs\[1\]"),
        ([7], [0, 1], ValueError, "seeds: got 1 seeds for 2 envs"),
        (7, [0], TypeError, "seeds"),
    ],
)
def test_reset_validates_everything_first(core4, seeds, envs, error, match) -> None:
    """Regression: reset(seeds=[7, -1]) reset env 0 and then raised (half-reset)."""
    for _ in range(3):
        core4.step(np.full((4, 5, 1), 0.01))
    before = _snapshot(core4)
    gens = [g.bit_generator.state if g else None for g in core4.generators]
    with pytest.raises(error, match=match):
        core4.reset(seeds=seeds, envs=envs)
    _assert_unchanged(core4, before)
    assert [g.bit_generator.state if g else None for g in core4.generators] == gens


def test_reset_accepts_numpy_integer_seeds() -> None:
    """Python ints, numpy integers and 0-d integer arrays are the same seed."""
    scn = dataclasses.replace(
        get("default"), sim=dataclasses.replace(get("default").sim, x0_std=0.1)
    )
    ref = BatchedCore(scn, 3)
    ref.reset([3, 3, 3])
    core = BatchedCore(scn, 3)
    core.reset([3, np.int32(3), np.array(3)])
    assert np.array_equal(core.x, ref.x)
    core.reset(np.array([4, 5]), envs=np.array([0, 2]))
    assert not np.array_equal(core.x[0], ref.x[0])


# ------------------------------------------------------ NaN-free kernels
def _unvalidated(obj, **fields):
    """A copy of a frozen config with fields set *without* validation.

    The config layer now refuses the values below (``masenv.simulator.config`` ranges);
    these
    tests keep the kernels' own guarantee (finite rewards and observations) covered
    as a second line of defence.
    """
    out = copy.copy(obj)
    for name, value in fields.items():
        object.__setattr__(out, name, value)
    return out


def test_reward_is_finite_when_a_state_overflows() -> None:
    """Regression: state_bound=1.7e308, lambda_c=0, x0_std=1e160 gave NaN rewards
    (0 * inf in the consensus term)."""
    base = scenarios.get("default")
    scn = base.replace(
        sim=_unvalidated(base.sim, state_bound=1.7e308, x0_std=1e160),
        reward=RewardConfig(lambda_c=0.0),
    )
    core = BatchedCore(scn, 2)
    core.reset([0, 1])
    for _ in range(5):
        obs, rew, _ = core.step(np.full((2, 5, 1), 0.5))
        assert np.isfinite(rew).all()
        assert np.isfinite(obs).all()
        assert (rew >= -scn.reward.reward_clip).all()
    assert (rew == -scn.reward.reward_clip).any()  # the overflowed cost is clipped


def test_observations_stay_finite_float32_for_huge_bounds() -> None:
    """obs_clip and pinning above the float32 maximum: finite observations."""
    base = scenarios.get("default")
    graph = _unvalidated(base.graph, pinning=(1e300, 0.0, 0.0, 1.0, 0.0))
    scn = base.replace(
        sim=_unvalidated(base.sim, obs_clip=1e300, x0_std=1e100),
        graph=graph,
    )
    core = BatchedCore(scn, 1)
    obs = core.reset([0])
    assert np.isfinite(obs).all()
    obs, _, _ = core.step(np.zeros((1, 5, 1)))
    assert np.isfinite(obs).all()


def _raw_leader(kind: str, **fields: object) -> tuple[object, ...]:
    """Kernel arguments of a leader that the config layer would now refuse."""
    base = LeaderConfig(kind=kind)
    values = {
        "amps": np.asarray(base.amplitudes, float),
        "freqs": np.asarray(base.freqs, float),
        "phases": np.asarray(base.phases, float),
        "offset": base.offset,
        "t0": base.t0,
        "rise": base.rise_time,
        "slope": base.slope,
    }
    values.update(fields)
    return (LEADER_KINDS.index(kind), *values.values())


@pytest.mark.parametrize(
    "args",
    [
        _raw_leader("step", rise=1e-170),
        _raw_leader("ramp", slope=1e308),
        _raw_leader("ramp", slope=1e308, rise=1e-170),
        _raw_leader("step", amps=np.zeros(1), freqs=np.zeros(1), rise=1e-300),
        _raw_leader(
            "multisine",
            amps=np.array([1e308, -1e308]),
            freqs=np.array([1e5, 1e5]),
            phases=np.array([0.0, 0.1]),
        ),
    ],
)
def test_leader_kernel_is_finite_for_extreme_parameters(args) -> None:
    """Regression: ZeroDivisionError for rise_time=1e-170, NaN for slope=1e308.

    The config layer now refuses these values (``LeaderConfig`` ranges); the
    compiled leader stays finite anyway, as a second line of defence.
    """
    for t in np.concatenate([np.linspace(0.0, 5.0, 2001), [1.0, 1.0 + 1e-171]]):
        for v in leader_eval(*args, float(t)):
            assert not math.isnan(v)


@pytest.mark.parametrize(
    "fields",
    [
        {"kind": "step", "rise_time": 1e-170},
        {"kind": "ramp", "slope": 1e308},
        {
            "kind": "multisine",
            "amplitudes": (1e308, -1e308),
            "freqs": (1.0, 2.0),
            "phases": (0.0, 0.1),
        },
    ],
)
def test_extreme_leader_configs_are_refused_by_name(fields) -> None:
    with pytest.raises(ValueError, match="LeaderConfig"):
        LeaderConfig(**fields)


# ------------------------------------------------------ buffers by need
def test_comm_none_allocates_no_packet_ring() -> None:
    """Regression: delay_max=1e4 with model="none" allocated 420 MiB of buffers
    (now refused above 10 s; 10 s would still have cost 5003 ring slots)."""
    base = scenarios.get("default")
    scn = base.replace(comm=CommConfig(model="none", delay_max=10.0))
    core = BatchedCore(scn, 4)
    assert core.buffers.sf.nbytes < 4 * 2**20
    core.reset([0, 1, 2, 3])
    core.step(np.zeros((4, 5, 1)))


def test_history_is_sized_by_the_longest_delay() -> None:
    """A state_delay_max far beyond the agents' delays does not grow the history."""
    agent = make_agent([[lin(-1.0, 1, delayed=True)]], delays=(0.01,), x0=(0.2,))
    small = BatchedCore(make_scenario([agent], dt=1e-3, state_delay_max=0.01), 1)
    large = BatchedCore(make_scenario([agent], dt=1e-3, state_delay_max=10.0), 1)
    assert small.hist.shape == large.hist.shape == (13, 1, 1)
