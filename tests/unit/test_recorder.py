"""The trajectory recorder: what one sample holds, capacity, fused records, errors."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from masenv.simulator.recorder import TrajectoryRecorder

S, N, ORDER = 2, 3, 2


@dataclass
class FakeCore:
    """A core whose signals are set by the test (seeded values)."""

    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    x: np.ndarray = field(default_factory=lambda: np.zeros((S, N, ORDER)))
    u: np.ndarray = field(default_factory=lambda: np.zeros((S, N)))
    w: np.ndarray = field(default_factory=lambda: np.zeros((S, N)))
    t: np.ndarray = field(default_factory=lambda: np.zeros(S))

    def advance(self) -> None:
        self.x = self.rng.normal(size=(S, N, ORDER))
        self.u = self.rng.normal(size=(S, N))
        self.w = self.rng.normal(size=(S, N))
        self.t = self.t + 0.002


def test_record_takes_output_command_actuator_and_optionally_states() -> None:
    core = FakeCore()
    plain = TrajectoryRecorder(S, N, 4)
    full = TrajectoryRecorder(S, N, 4, n_states=ORDER)
    snapshots = []
    for _ in range(3):
        core.advance()
        plain.record(core)
        full.record(core)
        snapshots.append((core.x.copy(), core.u.copy(), core.w.copy(), core.t.copy()))
    assert plain.count == full.count == 3
    assert plain.t is None
    assert plain.x is None
    assert full.t is not None
    assert full.x is not None
    for k, (x, u, w, t) in enumerate(snapshots):
        np.testing.assert_array_equal(plain.y[:, k], x[:, :, 0])
        np.testing.assert_array_equal(plain.u[:, k], u)
        np.testing.assert_array_equal(plain.w[:, k], w)
        np.testing.assert_array_equal(full.x[:, k], x)
        np.testing.assert_array_equal(full.t[:, k], t)
    np.testing.assert_array_equal(plain.y[:, 3], 0.0)  # not yet recorded


def test_samples_beyond_the_capacity_are_dropped() -> None:
    core = FakeCore()
    rec = TrajectoryRecorder(S, N, 2)
    for _ in range(5):
        core.advance()
        rec.record(core)
    assert rec.count == rec.capacity == 2
    assert rec.y.shape == (S, 2, N)


def test_extend_lays_fused_records_out_like_record() -> None:
    """Fused loops record (m, S, N); the recorder stores (S, T, N) in order."""
    core = FakeCore()
    by_step = TrajectoryRecorder(S, N, 5)
    fused = TrajectoryRecorder(S, N, 5)
    by_step.record(core)
    fused.record(core)
    chunk: dict[str, list[np.ndarray]] = {"y": [], "u": [], "w": []}
    for _ in range(4):
        core.advance()
        by_step.record(core)
        chunk["y"].append(core.x[:, :, 0].copy())
        chunk["u"].append(core.u.copy())
        chunk["w"].append(core.w.copy())
    fused.extend({k: np.stack(v[:2]) for k, v in chunk.items()})
    fused.extend({k: np.stack(v[2:]) for k, v in chunk.items()})
    assert fused.count == by_step.count == 5
    for name in ("y", "u", "w"):
        np.testing.assert_array_equal(getattr(fused, name), getattr(by_step, name))


def test_extend_refuses_overflow_and_state_recorders() -> None:
    rec = TrajectoryRecorder(S, N, 2)
    block = {k: np.ones((3, S, N)) for k in ("y", "u", "w")}
    with pytest.raises(ValueError, match="capacity"):
        rec.extend(block)
    assert rec.count == 0
    np.testing.assert_array_equal(rec.y, 0.0)  # a rejected call changes nothing
    with pytest.raises(ValueError, match="states"):
        TrajectoryRecorder(S, N, 5, n_states=ORDER).extend(block)


@pytest.mark.parametrize(
    ("args", "field_name"),
    [
        ((0, N, 1), "num_envs"),
        ((S, 0, 1), "n_agents"),
        ((S, N, -1), "n_samples"),
        ((S, N, 1.5), "n_samples"),
        ((S, True, 1), "n_agents"),
    ],
)
def test_bad_sizes_name_the_field(args: tuple, field_name: str) -> None:
    with pytest.raises(ValueError, match=field_name):
        TrajectoryRecorder(*args)


def test_numpy_integers_are_sizes() -> None:
    rec = TrajectoryRecorder(np.int64(S), np.int32(N), np.int64(3))
    assert rec.y.shape == (S, 3, N)


def test_bad_state_count_names_the_field() -> None:
    with pytest.raises(ValueError, match="n_states"):
        TrajectoryRecorder(S, N, 1, n_states=0)
