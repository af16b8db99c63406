"""``masenv sweep`` on a local 2-CPU Ray cluster: equal to the serial bench bit for
bit, a worker killed mid-task, an interrupted sweep resumed.

One Ray instance (2 CPUs, no dashboard) serves the module. The worker to kill is
found through Ray's own task table (the GCS task events behind ``ray list
tasks``: task name, state and worker PID), never by a process-name pattern.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("ray")  # the ray extra; skip this module without it
import itertools

import ray

from tests.children import python_module, scaled
from tests.sweep_helpers import StopAfter
from train.bench import execute, pipeline
from train.bench import report as bench_report
from train.bench import tasks as bench_tasks
from train.sweep.command import run_sweep
from train.sweep.engines import RayEngine, RayOptions, SweepError
from train.sweep.engines import execute as execute_task
from train.sweep.grid import Axis, SweepConfig, SweepPlan, plan_sweep
from train.sweep.store import ResultStore

ROOT = Path(__file__).resolve().parents[2]
#: Task names of the sweep's Ray tasks start with this.
TASK_PREFIX = "masenv-sweep:"


@pytest.fixture(scope="module")
def cluster() -> Any:
    """A local Ray cluster of 2 CPUs that reports task states every 100 ms."""
    if ray.is_initialized():  # another module's instance: start our own
        ray.shutdown()
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        _system_config={"task_events_report_interval_ms": 100},
    )
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def _grid(out: Path, **kw: Any) -> SweepPlan:
    settings: dict[str, Any] = {
        "scenarios": ("default", "comm-delay"),
        "controllers": ("atcbaic", "pid"),
        "axes": (Axis("atcbaic", "iota", (0.01, 0.05)),),
        "seeds": (5, 0, 3, 8, 1, 2),
        "chunk_size": 2,
        "horizon": 3.0,
        "out": str(out),
        **kw,
    }
    return plan_sweep(SweepConfig(**settings))


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The serial bench document of every grid point, by point directory."""
    plan = _grid(tmp_path_factory.mktemp("unused"))
    return {
        p.dirname: pipeline.run(cfg)[0]
        for p, cfg in zip(plan.points, plan.configs, strict=True)
    }


def _assert_equal_docs(doc: dict[str, Any], ref: dict[str, Any]) -> None:
    """Per-seed values bit for bit (nan in the same places) and the same tables."""
    assert doc["seeds"] == ref["seeds"]
    assert doc["tasks"] == ref["tasks"]
    assert list(doc["controllers"]) == list(ref["controllers"])
    for name, res in ref["controllers"].items():
        got = doc["controllers"][name]
        assert got["diverged"] == res["diverged"]
        for agent, mets in res["agents"].items():
            for metric, st in mets.items():
                a = np.array(got["agents"][agent][metric]["per_seed"])
                b = np.array(st["per_seed"])
                assert a.tobytes() == b.tobytes(), (name, agent, metric)
    assert bench_report.csv_text(doc) == bench_report.csv_text(ref)
    assert bench_report.markdown_table(doc) == bench_report.markdown_table(ref)
    assert doc["claims"] == ref["claims"]


def _point_docs(results: Path) -> dict[str, dict[str, Any]]:
    index = json.loads((results / "index.json").read_text())
    return {
        p["dir"]: json.loads((results / p["dir"] / "results.json").read_text())
        for p in index["points"]
    }


def test_two_workers_equal_the_serial_bench(
    cluster: Any, serial: dict[str, dict[str, Any]], tmp_path: Path
) -> None:
    plan = _grid(tmp_path / "out")
    with RayEngine(RayOptions(num_workers=2)) as engine:
        assert engine.slots == 2
        assert engine.window == 4
        outcome = run_sweep(plan, engine)
    assert sorted(outcome.ran) == sorted(t.task_id for t in plan.tasks)
    assert outcome.execution["worker_processes"] >= 2  # really ran on two workers
    docs = _point_docs(outcome.results)
    assert list(docs) == list(serial)
    for name, doc in docs.items():
        _assert_equal_docs(doc, serial[name])


def test_one_worker_runs_one_task_at_a_time(cluster: Any, tmp_path: Path) -> None:
    plan = _grid(tmp_path / "out", scenarios=("default",), axes=(), seeds=(0, 1, 2))
    with RayEngine(RayOptions(num_workers=1)) as engine:
        assert engine.slots == 1
        assert engine.window == 1
        outcome = run_sweep(plan, engine)
    store = ResultStore(tmp_path / "out" / "store")
    spans = sorted(
        (stats.start, stats.end)
        for tid in outcome.ran
        if (entry := store.load(tid)) is not None
        for stats in [entry[1]]
    )
    assert len(spans) == len(plan.tasks)
    assert all(b[0] >= a[1] for a, b in itertools.pairwise(spans))  # no overlap


# ------------------------------------------------------------------ kill a worker
def _task_attempts() -> dict[str, dict[int, tuple[dict[int, int], int]]]:
    """Ray's task table of the sweep's tasks: name -> attempt -> (state -> time
    in ns, worker PID)."""
    # Read from the GCS (ray._private.state: the task events behind `ray list
    # tasks`, which needs the dashboard this cluster runs without). Events reach
    # the GCS with a delay (100 ms here), so a state seen here may be stale.
    from ray._private.state import state

    out: dict[str, dict[int, tuple[dict[int, int], int]]] = {}
    for ev in state._get_all_task_events():
        name = ev.task_info.name
        if not name.startswith(TASK_PREFIX):
            continue
        states, pid = out.setdefault(name, {}).get(ev.attempt_number, ({}, 0))
        states = {**states, **dict(ev.state_updates.state_ts_ns)}
        out[name][ev.attempt_number] = (states, ev.state_updates.worker_pid or pid)
    return out


def _status(name: str) -> int:
    from ray.core.generated import common_pb2

    return int(common_pb2.TaskStatus.Value(name))


def _wait_for(names: set[str], final: str, timeout: float = 60.0) -> dict[str, Any]:
    """The task table once every task of ``names`` has an attempt in ``final``."""
    deadline = time.monotonic() + scaled(timeout)
    while True:
        table = _task_attempts()
        if all(
            any(_status(final) in st for st, _ in table.get(n, {}).values())
            for n in names
        ):
            return table
        assert time.monotonic() < deadline, f"not all of {names} reported {final}"
        time.sleep(0.1)


#: Sweeps the kill test may run: Ray's task events reach the GCS late (see
#: :func:`_task_attempts`), so a task seen running may have just finished and its
#: worker be killed idle; then nothing is retried and the test runs a new sweep.
KILL_ATTEMPTS = 3


def _sweep_with_a_kill(out: Path, seeds: tuple[int, ...]) -> tuple[Any, ...]:
    """One sweep of 6 tasks (2 controllers x 12 seeds x 40 s, about 2 s of CPU
    each: long enough to be caught running) during which the worker running the
    task that started last is killed; returns (plan, store, outcome, killed pid)."""
    plan = _grid(
        out,
        scenarios=("default",),
        axes=(),
        seeds=seeds,
        chunk_size=12,
        horizon=40.0,
    )
    store = ResultStore(out / "store")
    killed: list[int] = []
    running, finished = _status("RUNNING"), {_status("FINISHED"), _status("FAILED")}

    def killer() -> None:
        deadline = time.monotonic() + scaled(300)
        while time.monotonic() < deadline and not killed:
            done = set(store.entries())
            if done:  # the workers are warm: kill the one that started last
                busy = [
                    (states[running], pid)
                    for name, attempts in _task_attempts().items()
                    if name.removeprefix(TASK_PREFIX) not in done
                    for states, pid in attempts.values()
                    if running in states and not states.keys() & finished and pid
                ]
                if busy:
                    pid = max(busy)[1]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
            time.sleep(0.05)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    with RayEngine(RayOptions(max_retries=2)) as engine:
        outcome = run_sweep(plan, engine)
    thread.join(timeout=scaled(30))
    assert killed, "no running sweep task was found to kill"
    return plan, store, outcome, killed[0]


def test_killed_worker_task_is_retried_and_counted_once(
    cluster: Any, tmp_path: Path
) -> None:
    victims: list[str] = []
    for attempt in range(KILL_ATTEMPTS):
        seeds = tuple(range(36 * attempt, 36 * (attempt + 1)))  # new task ids
        plan, store, outcome, pid = _sweep_with_a_kill(
            tmp_path / f"out{attempt}", seeds
        )
        # every task was received, stored and merged exactly once, kill or not
        ids = [t.task_id for t in plan.tasks]
        assert sorted(outcome.ran) == sorted(ids)
        assert len(set(outcome.ran)) == len(ids)
        assert store.entries() == sorted(ids)
        names = {TASK_PREFIX + t.task_id for t in plan.tasks}
        table = _wait_for(names, "FINISHED")
        # the attempt that ran in the killed process did not finish ...
        victims = [
            name
            for name in names
            for attempt_no, (states, p) in table[name].items()
            if p == pid and _status("FINISHED") not in states
        ]
        if victims:
            break
    assert len(victims) == 1, table
    name = victims[0]
    task_id = name.removeprefix(TASK_PREFIX)
    # ... Ray re-executed that task in another worker, which finished it
    assert any(
        a > 0 and _status("FINISHED") in st and p != pid
        for a, (st, p) in table[name].items()
    )
    entry = store.load(task_id)
    assert entry is not None
    assert entry[1].pid != pid
    # the retried task's numbers are the serial ones
    task = next(t for t in plan.tasks if t.task_id == task_id)
    ref = execute.run_task(task)
    for metric, values in ref.metrics.items():
        assert entry[0].metrics[metric].tobytes() == values.tobytes()
    doc = _point_docs(outcome.results)["000-default"]
    assert doc["tasks"] == ids


# ------------------------------------------------------------------------ resume
def test_interrupted_sweep_resumes_from_the_store(
    cluster: Any, serial: dict[str, dict[str, Any]], tmp_path: Path
) -> None:
    plan = _grid(tmp_path / "out")
    with pytest.raises(KeyboardInterrupt), RayEngine(RayOptions()) as engine:
        run_sweep(plan, engine, StopAfter(5))
    store = ResultStore(tmp_path / "out" / "store")
    first = set(store.entries())
    assert len(first) == 5
    assert not (tmp_path / "out" / "results").exists()
    with RayEngine(RayOptions()) as engine:
        outcome = run_sweep(plan, engine)
    ids = {t.task_id for t in plan.tasks}
    assert set(outcome.reused) == first
    assert set(outcome.ran) == ids - first
    assert len(outcome.ran) == len(ids) - 5
    for name, doc in _point_docs(outcome.results).items():
        _assert_equal_docs(doc, serial[name])


#: Seeds per controller of the interrupted sweep: 2 x 8 one-seed tasks of 20 s,
#: SIGINT after the third is stored (a dozen still to run, each far longer than
#: the 50 ms poll).
SIGINT_SEEDS = 8


def test_cli_interrupted_by_sigint_resumes(cluster: str, tmp_path: Path) -> None:
    """The real command, joined to the running cluster (--address), stopped by
    SIGINT once some tasks are stored, then rerun to completion."""
    out = tmp_path / "out"
    argv = python_module(
        "train.cli",
        "sweep",
        "--address",
        cluster,
        "--scenarios",
        "default",
        "--controllers",
        "atcbaic,pid",
        "--num-seeds",
        str(SIGINT_SEEDS),
        "--chunk-size",
        "1",
        "--horizon",
        "20",
        "--no-progress",
        "--out",
        str(out),
    )
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        argv,
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    store = ResultStore(out / "store")
    deadline = time.monotonic() + scaled(300)
    while len(store.entries()) < 3 and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=scaled(120))
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr
    assert "rerun the same command" in stderr
    assert not (out / "results").exists()
    first = set(store.entries())
    total = 2 * SIGINT_SEEDS
    assert 3 <= len(first) < total
    rerun = subprocess.run(
        argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=scaled(300)
    )
    assert rerun.returncode == 0, rerun.stderr
    assert f"{total - len(first)} tasks run on ray" in rerun.stdout
    assert f"{len(first)} from the store" in rerun.stdout
    index = json.loads((out / "results" / "index.json").read_text())
    assert index["execution"]["tasks_run"] == total - len(first)
    assert set(store.entries()) == set(index["points"][0]["tasks"])


def test_a_task_that_raises_is_not_retried(cluster: Any, tmp_path: Path) -> None:
    """Exceptions are deterministic: Ray does not re-run them; the sweep stops
    with the task named, and the results received before stay stored."""
    plan = _grid(tmp_path / "out", scenarios=("default",), axes=(), seeds=(0, 1))
    good = plan.tasks[0]
    bad = bench_tasks.BenchTask(  # a learned row whose bundle has disappeared
        scenario_json=good.scenario_json,
        controller="ppo",
        policy=str(tmp_path / "no-such-bundle"),
        policy_digest="0" * 64,
        seeds=(0,),
        horizon=1.0,
        window=(0.5, 1.0),
        x0_std=good.x0_std,
    )
    received: list[str] = []
    with (
        RayEngine(RayOptions(num_workers=1, max_retries=3)) as engine,
        pytest.raises(SweepError, match=rf"task {bad.task_id} \(ppo, seeds 0..0\)"),
    ):
        engine.run([good, bad], lambda res, st: received.append(res.task_id))
    assert received == [good.task_id]
    name = TASK_PREFIX + bad.task_id
    assert set(_wait_for({name}, "FAILED")[name]) == {0}  # not retried


def test_a_fresh_worker_loads_every_kernel_from_disk(
    cluster: Any, tmp_path: Path
) -> None:
    # one task per controller family; the driver runs each first, which compiles
    # (or loads) every kernel and leaves it in the on-disk cache the workers share
    plan = _grid(tmp_path / "out", scenarios=("default",), axes=(), seeds=(0,))
    tasks = {t.controller: t for t in plan.tasks}
    assert sorted(tasks) == ["atcbaic", "pid"]
    for task in tasks.values():
        execute.run_task(task)
    # max_calls=1: every task runs in a new worker process, which exits after it
    remote = ray.remote(num_cpus=1, max_calls=1)(execute_task)
    refs = [remote.remote(t.to_dict()) for t in tasks.values() for _ in range(2)]
    stats = [s for _, s in ray.get(refs)]
    assert len({s.pid for s in stats}) == len(stats)  # all fresh workers
    assert [s.compiles for s in stats] == [0] * len(stats)
