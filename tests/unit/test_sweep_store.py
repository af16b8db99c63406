"""The sweep's results store, its directory checks and execution statistics."""

from __future__ import annotations

import json
import math
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from train.bench import execute as bench_execute
from train.bench import planning
from train.bench.settings import BenchConfig
from train.bench.tasks import TaskResult
from train.sweep.engines import execute, execution_stats
from train.sweep.store import (
    MARKER,
    ResultStore,
    TaskStats,
    check_out,
    code_fingerprint,
    entry_digest,
    locked,
)


@pytest.fixture(scope="module")
def recorded() -> tuple[TaskResult, TaskStats]:
    """A real recording task (the first chunk keeps its first-seed trajectory)."""
    cfg = BenchConfig(
        controllers=("pid",), seeds=(4, 2), horizon=0.5, progress=False, figures=False
    )
    (task,) = planning.plan(cfg)
    assert task.record
    return execute(task.to_dict())


def _stats(task_id: str, **kw: object) -> TaskStats:
    base = {
        "task_id": task_id,
        "start": 10.0,
        "end": 11.5,
        "cpu_s": 1.25,
        "pid": 7,
        "node": "n",
        "fingerprint": code_fingerprint(),
    }
    return TaskStats(**{**base, **kw})  # type: ignore[arg-type]


def _same(a: TaskResult, b: TaskResult, walls: bool = True) -> None:
    assert (a.task_id, a.controller, a.seeds) == (b.task_id, b.controller, b.seeds)
    assert list(a.metrics) == list(b.metrics)
    for k in a.metrics:  # bit for bit, nan in the same places
        assert a.metrics[k].tobytes() == b.metrics[k].tobytes(), k
        assert a.metrics[k].dtype == b.metrics[k].dtype == np.float64
    assert a.diverged.tobytes() == b.diverged.tobytes()
    assert (a.trajectory is None) == (b.trajectory is None)
    if a.trajectory is not None and b.trajectory is not None:
        for k in ("t", "y", "y_ref", "u", "w", "diverged"):
            assert (
                getattr(a.trajectory, k).tobytes() == getattr(b.trajectory, k).tobytes()
            )
        assert not walls or a.trajectory.wall == b.trajectory.wall
    assert not walls or a.wall_s == b.wall_s


def test_execute_matches_run_task(recorded: tuple[TaskResult, TaskStats]) -> None:
    result, stats = recorded
    cfg = BenchConfig(
        controllers=("pid",), seeds=(4, 2), horizon=0.5, progress=False, figures=False
    )
    (task,) = planning.plan(cfg)
    _same(result, bench_execute.run_task(task), walls=False)
    assert stats.task_id == task.task_id
    assert stats.pid == os.getpid()
    assert stats.fingerprint == code_fingerprint()
    assert stats.wall_s > 0
    assert stats.cpu_s >= 0


def test_round_trip_is_exact(
    tmp_path: Path, recorded: tuple[TaskResult, TaskStats]
) -> None:
    result, stats = recorded
    store = ResultStore(tmp_path / "store")
    path = store.save(result, stats)
    assert path == tmp_path / "store" / f"{result.task_id}.npz"
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]  # no temp
    loaded = store.load(result.task_id)
    assert loaded is not None
    _same(loaded[0], result)
    assert loaded[1] == stats
    assert store.valid(result.task_id)
    assert store.entries() == [result.task_id]


def test_nan_metrics_and_divergence_survive(tmp_path: Path) -> None:
    tid = "0123456789abcdef01234567"
    res = TaskResult(
        task_id=tid,
        controller="pid",
        seeds=(5, 9),
        metrics={
            "rms": np.array([[np.nan, np.nan], [0.1, 1e-300]]),
            "phase_lag_deg@0.5": np.array([[np.nan, np.nan], [-0.0, 3.0]]),
        },
        diverged=np.array([True, False]),
        wall_s=0.25,
    )
    store = ResultStore(tmp_path)
    store.save(res, _stats(tid))
    loaded = store.load(tid)
    assert loaded is not None
    _same(loaded[0], res)
    assert math.copysign(1.0, loaded[0].metrics["phase_lag_deg@0.5"][1, 0]) == -1.0


def test_foreign_and_broken_entries_are_not_results(
    tmp_path: Path, recorded: tuple[TaskResult, TaskStats]
) -> None:
    result, stats = recorded
    store = ResultStore(tmp_path)
    good = store.save(result, stats)
    tid = result.task_id
    assert store.load(tid, fingerprint="0" * 16) is None  # computed by other code
    assert not store.valid(tid, fingerprint="0" * 16)
    other = "f" * 24
    store.path(other).write_bytes(good.read_bytes())  # an entry under another id
    assert store.load(other) is None
    assert not store.valid(other)
    data = good.read_bytes()
    good.write_bytes(data[: len(data) // 2])  # truncated (a crash mid-copy)
    assert store.load(tid) is None
    assert not store.valid(tid)
    good.write_bytes(b"")
    assert store.load(tid) is None
    with zipfile.ZipFile(good, "w") as zf:  # a zip without the arrays
        zf.writestr("meta.npy", b"junk")
    assert store.load(tid) is None
    assert store.load("a" * 24) is None  # missing
    with pytest.raises(ValueError, match="not a task id"):
        store.path("../evil")


def test_old_store_format_is_not_read(
    tmp_path: Path, recorded: tuple[TaskResult, TaskStats]
) -> None:
    result, stats = recorded
    store = ResultStore(tmp_path)
    path = store.save(result, stats)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    meta["format"] = 0
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path.with_suffix(""), **arrays)  # type: ignore[arg-type]
    assert store.load(result.task_id) is None


def _rewrite(path: Path, change, redigest: bool = False) -> None:  # type: ignore[no-untyped-def]
    """Rewrite an entry in place with ``change(arrays)`` applied to its arrays."""
    with np.load(path) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    change(arrays)
    if redigest:
        meta["digest"] = entry_digest(meta, arrays)
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path.with_suffix(""), **arrays)  # type: ignore[arg-type]


def test_an_entry_with_altered_values_is_refused(
    tmp_path: Path, recorded: tuple[TaskResult, TaskStats]
) -> None:
    result, stats = recorded
    store = ResultStore(tmp_path)
    path = store.save(result, stats)
    tid = result.task_id
    name = next(k for k in result.metrics if np.isfinite(result.metrics[k]).any())

    def halve(arrays: dict[str, np.ndarray]) -> None:
        arrays[f"metric:{name}"] = arrays[f"metric:{name}"] / 2

    _rewrite(path, halve)
    assert store.load(tid) is None  # same id and fingerprint, other values
    assert not store.valid(tid)

    def flip(arrays: dict[str, np.ndarray]) -> None:
        arrays["diverged"] = ~arrays["diverged"]

    store.save(result, stats)
    _rewrite(path, flip)
    assert store.load(tid) is None
    # the digest is a checksum, not a signature: recomputed, the entry is read
    store.save(result, stats)
    _rewrite(path, halve, redigest=True)
    loaded = store.load(tid)
    assert loaded is not None
    assert np.array_equal(
        loaded[0].metrics[name], result.metrics[name] / 2, equal_nan=True
    )


def test_sweep_directory_checks(tmp_path: Path) -> None:
    assert check_out(tmp_path / "new" / "deep") == tmp_path / "new" / "deep"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_out(empty) == empty
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match=r"--out: .* no masenv sweep wrote"):
        check_out(mine)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        check_out(tmp_path / "afile")
    with pytest.raises(ValueError, match="must not be empty"):
        check_out(" ")
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / MARKER).write_text("{}")
    (sweep / "store").mkdir()
    assert check_out(sweep) == sweep


def test_one_sweep_at_a_time_per_directory(tmp_path: Path) -> None:
    with (
        locked(tmp_path),
        pytest.raises(ValueError, match="another masenv sweep"),
        locked(tmp_path),
    ):
        pass
    with locked(tmp_path):  # released again
        pass


def test_execution_stats_known_answer() -> None:
    # worker A runs [0, 2] and [2.5, 4]; worker B runs [0.5, 3.5]
    stats = [
        _stats("a" * 24, start=100.0, end=102.0, cpu_s=1.5, pid=1),
        _stats("b" * 24, start=100.5, end=103.5, cpu_s=2.0, pid=2),
        _stats("c" * 24, start=102.5, end=104.0, cpu_s=1.0, pid=1),
    ]
    ex = execution_stats(stats, slots=2, start=100.0, end=105.0)
    assert ex["tasks"] == 3
    assert ex["task_wall_s"] == pytest.approx(6.5)
    assert ex["task_cpu_s"] == pytest.approx(4.5)
    assert ex["utilisation"] == pytest.approx(6.5 / 10.0)
    assert ex["overhead"] == pytest.approx(1 - 0.65)
    assert ex["worker_processes"] == 2
    # gaps: worker A 0.5 s over its 4 s span; worker B none over 3 s
    assert ex["gap_overhead"] == pytest.approx(0.5 / 7.0)
    assert ex["gap_ms_median"] == pytest.approx(500.0)
    empty = execution_stats([], slots=2, start=0.0, end=1.0)
    assert empty["utilisation"] is None
    assert empty["gap_overhead"] is None
    json.dumps(empty, allow_nan=False)  # valid JSON without tasks too
