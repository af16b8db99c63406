"""``masenv sweep`` with the in-process engine: equal to the serial bench, resumes.

The Ray engine is tested in ``tests/ray/test_sweep.py``; everything here runs
without Ray. Each grid point's files are compared with what ``masenv bench``
writes when run with that point's own bench command.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from tests.sweep_helpers import StopAfter
from train.bench import execute, scoring
from train.bench import settings as bench_settings
from train.bench import tasks as bench_tasks
from train.cli import main
from train.sweep import command as sweep_mod
from train.sweep.engines import LocalEngine, SweepError
from train.sweep.grid import Axis, SweepConfig, plan_sweep
from train.sweep.store import ResultStore

GRID = [
    "--scenarios",
    "default,comm-delay",
    "--controllers",
    "atcbaic,pid",
    "--set",
    "atcbaic.iota=0.01,0.05",
    "--seeds",
    "3,0,7",
    "--chunk-size",
    "2",
    "--horizon",
    "1",
    "--no-progress",
]


class Tripwire(AssertionError):
    """Raised if the sweep starts simulating although its inputs are invalid."""


def _bench_files(command: str, out: Path) -> dict[str, str]:
    """Run a point's bench command serially; its results.csv and results.md."""
    argv = [*shlex.split(command)[1:], "--out", str(out), "--no-figures"]
    assert main([*argv, "--no-progress"]) == 0
    return {n: (out / n).read_text() for n in ("results.csv", "results.md")}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "out"
    assert main(["sweep", *GRID, "--engine", "local", "--out", str(out)]) == 0
    return out


def test_every_point_equals_its_serial_bench(
    local_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    index = json.loads((local_sweep / "results" / "index.json").read_text())
    assert len(index["points"]) == 4
    assert index["tasks_total"] == 2 * 2 * 2 + 2 * 2  # atcbaic per iota, pid shared
    for point in index["points"]:
        serial = _bench_files(point["bench_command"], tmp_path / point["dir"])
        here = local_sweep / "results" / point["dir"]
        for name, text in serial.items():
            assert (here / name).read_text() == text, (point["dir"], name)
        doc = json.loads((here / "results.json").read_text())
        assert doc["tasks"] == point["tasks"]
        assert doc["scenario_source"] == point["scenario"]
    capsys.readouterr()


def test_summary_rows_are_the_point_means(local_sweep: Path) -> None:
    res = local_sweep / "results"
    index = json.loads((res / "index.json").read_text())
    rows = index["summary"]
    assert len(rows) == 4 * 2
    for row in rows:
        doc = json.loads((res / row["dir"] / "results.json").read_text())
        agents = doc["controllers"][row["controller"]]["agents"]
        rms = np.mean([np.mean(a["rms"]["per_seed"]) for a in agents.values()])
        assert row["rms"] == pytest.approx(rms, rel=1e-12)
    csv_lines = (res / "summary.csv").read_text().splitlines()
    assert csv_lines[0].startswith("point,dir,scenario,atcbaic.iota,controller,")
    n_metrics = len(scoring.METRICS)
    assert len(csv_lines) == 1 + 4 * 2 * 5 * n_metrics  # points x ctrl x agents x m
    table = (res / "summary.md").read_text()
    assert table.count("\n| [") == 8


def test_rerun_reads_everything_from_the_store(
    local_sweep: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = {p.name: p.stat().st_mtime_ns for p in (local_sweep / "store").iterdir()}
    assert main(["sweep", *GRID, "--engine", "local", "--out", str(local_sweep)]) == 0
    out = capsys.readouterr().out
    assert "0 tasks run on local" in out
    assert "12 from the store" in out
    after = {p.name: p.stat().st_mtime_ns for p in (local_sweep / "store").iterdir()}
    assert after == before  # nothing rewritten


def _plan(out: Path) -> tuple[SweepConfig, object]:
    cfg = SweepConfig(
        scenarios=("default",),
        controllers=("atcbaic", "pid"),
        axes=(Axis("atcbaic", "iota", (0.01, 0.05)),),
        seeds=(0, 1, 2, 3),
        chunk_size=1,
        horizon=0.5,
        out=str(out),
    )
    return cfg, plan_sweep(cfg)


def test_interrupted_sweep_resumes_with_the_missing_tasks(tmp_path: Path) -> None:
    _, plan = _plan(tmp_path / "out")
    ids = [t.task_id for t in plan.tasks]  # type: ignore[attr-defined]
    with pytest.raises(KeyboardInterrupt):
        sweep_mod.run_sweep(plan, LocalEngine(), StopAfter(5))  # type: ignore[arg-type]
    store = ResultStore(tmp_path / "out" / "store")
    first = store.entries()
    assert first == sorted(ids[:5])  # the local engine runs in plan order
    assert not (tmp_path / "out" / "results").exists()  # nothing half-merged
    outcome = sweep_mod.run_sweep(plan, LocalEngine())  # type: ignore[arg-type]
    assert sorted(outcome.ran) == sorted(ids[5:])
    assert sorted(outcome.reused) == sorted(ids[:5])
    assert outcome.execution["tasks_run"] == len(ids) - 5


def test_broken_and_deleted_entries_run_again(tmp_path: Path) -> None:
    _, plan = _plan(tmp_path / "out")
    sweep_mod.run_sweep(plan, LocalEngine())  # type: ignore[arg-type]
    store = ResultStore(tmp_path / "out" / "store")
    ids = [t.task_id for t in plan.tasks]  # type: ignore[attr-defined]
    first = tmp_path / "out" / "results" / "000-default-atcbaic.iota=0.01"
    reference = (first / "results.csv").read_text()
    store.path(ids[1]).unlink()
    data = store.path(ids[2]).read_bytes()
    store.path(ids[2]).write_bytes(data[:100])
    outcome = sweep_mod.run_sweep(plan, LocalEngine())  # type: ignore[arg-type]
    assert sorted(outcome.ran) == sorted([ids[1], ids[2]])
    assert outcome.stale == 1
    assert (first / "results.csv").read_text() == reference


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    def trip(*args: object, **kwargs: object) -> None:
        raise Tripwire("the sweep started simulating")

    monkeypatch.setattr(execute, "run_task", trip)


@pytest.mark.usefixtures("no_simulation")
@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--scenarios", "default,nope"], "--scenarios"),
        (["--scenarios", "default,default"], "--scenarios"),
        (["--controllers", "pid,nope"], "--controllers"),
        (["--set", "pid.nope=1,2"], "--set"),
        (["--set", "pid.t_f=0.1,0.1"], "--set"),
        (["--set", "pid.t_f=linspace(0,1)"], "--set"),
        (["--set", "pid.t_f=-1,0.1"], "--set"),
        (["--set", "lk.iota=0.1"], "--set"),  # lk is not swept
        (["--set", "pid.t_f"], "--set"),
        (["--seeds", "0,0"], "--seeds"),
        (["--num-seeds", "0"], "--num-seeds"),
        (["--chunk-size", "0"], "--chunk-size"),
        (["--horizon", "nan"], "--horizon"),
        (["--engine", "local", "--num-cpus", "2"], "--engine"),
        (["--engine", "local", "--address", "auto"], "--engine"),
        (["--engine", "local", "--num-workers", "2"], "--engine"),
        (["--out", ""], "--out"),
    ],
)
def test_usage_errors_are_one_line_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], option: str
) -> None:
    argv = ["sweep", "--controllers", "pid", "--horizon", "1", "--engine", "local"]
    argv += ["--out", str(tmp_path / "out"), *extra]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert option in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.usefixtures("no_simulation")
def test_out_must_be_a_sweep_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep")
    code = main(["sweep", "--engine", "local", "--horizon", "1", "--out", str(mine)])
    assert code == 2
    assert "no masenv sweep wrote" in capsys.readouterr().err
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]


@pytest.mark.usefixtures("no_simulation")
def test_dry_run_lists_the_grid(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["sweep", *GRID, "--engine", "local", "--dry-run"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 0
    captured = capsys.readouterr()
    assert "4 points x 2 controllers x 3 seeds = 16 tasks" in captured.err
    assert "(12 distinct, 0 stored)" in captured.err
    assert captured.out.splitlines()[0] == "000-default-atcbaic.iota=0.01: 4 tasks"
    assert not (tmp_path / "o").exists()


@pytest.mark.usefixtures("no_simulation")
def test_dry_run_of_too_many_tasks_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["sweep", "--controllers", "pid", "--engine", "local", "--dry-run"]
    argv += [
        "--set",
        "pid.t_f=linspace(0.01, 0.1, 1000)",
        "--num-seeds",
        "1000",
        "--chunk-size",
        "1",
    ]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "--seeds" in err[0]
    assert "--chunk-size" in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--num-workers", "0"], "--num-workers"),
        (["--num-cpus", "0"], "--num-cpus"),
        (["--address", "auto", "--num-cpus", "2"], "--num-cpus"),
        (["--address", " "], "--address"),
        (["--max-retries", "-1"], "--max-retries"),
    ],
)
@pytest.mark.usefixtures("no_simulation")
def test_ray_options_are_checked_before_ray_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], option: str
) -> None:
    argv = ["sweep", "--controllers", "pid", "--horizon", "1", "--engine", "ray"]
    code = main([*argv, "--out", str(tmp_path / "out"), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert option in err[0], err
    assert not (tmp_path / "out").exists()


def test_failed_task_stops_the_sweep_and_keeps_the_finished_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    real = execute.run_task

    def atcbaic_fails(task: bench_tasks.BenchTask) -> bench_tasks.TaskResult:
        if task.controller == "atcbaic" and task.seeds[0] == 2:
            raise ValueError("the observer diverged (simulated bug)")
        return real(task)

    monkeypatch.setattr(execute, "run_task", atcbaic_fails)
    argv = ["sweep", "--engine", "local", "--controllers", "pid,atcbaic"]
    argv += ["--seeds", "0-3", "--chunk-size", "2", "--horizon", "0.5"]
    argv += ["--no-progress", "--out", str(tmp_path / "out")]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "(atcbaic, seeds 2..3) failed: ValueError: the observer diverged" in err
    assert "3 of 4 tasks are stored; rerun to resume" in err
    assert len(ResultStore(tmp_path / "out" / "store").entries()) == 3
    assert not (tmp_path / "out" / "results").exists()
    monkeypatch.setattr(execute, "run_task", real)  # the bug fixed: resume
    assert main(argv) == 0
    assert (
        "1 task run on local (1 at once), 3 from the store" in capsys.readouterr().out
    )


def test_results_from_other_code_stop_the_sweep(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import train.sweep.engines as engines

    _, plan = _plan(tmp_path / "out")
    monkeypatch.setattr(engines, "code_fingerprint", lambda: "0123456789abcdef")
    with pytest.raises(SweepError, match="runs other code"):
        sweep_mod.run_sweep(plan, LocalEngine())  # type: ignore[arg-type]
    assert ResultStore(tmp_path / "out" / "store").entries() == []


def test_figures_are_drawn_per_point(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    argv = ["sweep", "--engine", "local", "--scenarios", "default,comm-delay"]
    argv += ["--controllers", "pid", "--seeds", "1", "--horizon", "0.5"]
    argv += ["--figures", "--no-progress", "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    for point in ("000-default", "001-comm-delay"):
        names = {p.name for p in (tmp_path / "o" / "results" / point).iterdir()}
        assert {"trajectories_pid.png", "comparison.png"} <= names


class _UnreachableRay:
    """Stands in for the ``ray`` module: ``ray.init`` fails as it does when no
    cluster answers at the address (there it takes minutes of retries)."""

    def __init__(self) -> None:
        self.calls: list[dict[str, object]] = []

    def is_initialized(self) -> bool:
        return False

    def init(self, **kwargs: object) -> None:
        self.calls.append(kwargs)
        raise ConnectionError("Could not find any running Ray instance.\nmore")


@pytest.mark.parametrize(
    ("address", "option", "what"),
    [
        ("10.0.0.1:6379", "--address", "join the Ray cluster at 10.0.0.1:6379"),
        (None, "--engine", "start Ray"),
    ],
)
def test_a_ray_cluster_that_cannot_be_reached_is_a_named_error(
    monkeypatch: pytest.MonkeyPatch, address: str | None, option: str, what: str
) -> None:
    import train.sweep.engines as engines

    fake = _UnreachableRay()
    monkeypatch.setattr(engines, "require_ray", lambda: fake)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    engine = engines.RayEngine(engines.RayOptions(address=address))
    with pytest.raises(bench_settings.BenchError) as info:
        engine.__enter__()
    assert info.value.option == option
    assert str(info.value) == (
        f"could not {what}: ConnectionError: Could not find any running Ray instance."
    )
    assert [c["address"] for c in fake.calls] == [address]
    assert engine.slots == 0  # nothing was started


class _MisbehavingEngine(LocalEngine):
    """The local engine, but it delivers one result twice or a foreign one."""

    def __init__(self, mode: str, after: int) -> None:
        self.mode, self.after = mode, after

    def run(self, tasks, on_done) -> None:  # type: ignore[no-untyped-def]
        delivered = []

        def deliver(result, stats) -> None:  # type: ignore[no-untyped-def]
            on_done(result, stats)
            delivered.append(result)
            if len(delivered) == self.after:
                if self.mode == "duplicate":
                    on_done(delivered[0], stats)
                else:  # a result of a task this sweep never planned
                    foreign = dataclasses.replace(result, task_id="f" * 16)
                    on_done(foreign, stats)

        super().run(tasks, deliver)


@pytest.mark.parametrize("mode", ["duplicate", "foreign"])
def test_a_repeated_or_foreign_result_stops_the_sweep(
    tmp_path: Path, mode: str
) -> None:
    """Delivered after 2 good results: refused, never stored, no report written."""
    _, plan = _plan(tmp_path / "out")
    with pytest.raises(SweepError, match="unexpected or repeated result"):
        sweep_mod.run_sweep(plan, _MisbehavingEngine(mode, after=2))  # type: ignore[arg-type]
    store = ResultStore(tmp_path / "out" / "store")
    assert len(store.entries()) == 2
    assert "f" * 16 not in store.entries()
    assert not (tmp_path / "out" / "results").exists()
