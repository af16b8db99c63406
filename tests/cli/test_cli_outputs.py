"""Atomic outputs (an interrupted run never mixes old and new files) and runs
without matplotlib (figures skipped with one line, said before the work)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from tests.children import SIGINT_PRELUDE, scaled
from train import simulate as simulate_mod
from train.bench import execute
from train.bench import report as bench_report
from train.cli import main
from train.common import outputs

ROOT = Path(__file__).resolve().parents[2]
BENCH = ["bench", "--controllers", "pid", "--seeds", "0", "--horizon", "0.5"]
BENCH += ["--no-progress"]
SIM = ["simulate", "--horizon", "0.2"]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()
    }


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if ".partial-" in p.name)


def test_interrupt_while_figures_are_written_keeps_the_old_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "res"
    assert main([*BENCH, "--out", str(out)]) == 0
    before = _snapshot(out)
    assert "results.json" in before
    assert "trajectories_pid.png" in before

    real = bench_report.write_figures

    def interrupted(doc, rolls, stage, run_id=""):  # type: ignore[no-untyped-def]
        real(doc, rolls, stage, run_id)  # every figure written, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(bench_report, "write_figures", interrupted)
    with pytest.raises(KeyboardInterrupt):
        main([*BENCH, "--seeds", "1", "--out", str(out)])
    assert _snapshot(out) == before  # old results.* with old figures, nothing new
    assert _leftovers(tmp_path) == []

    monkeypatch.setattr(bench_report, "write_figures", real)
    assert main([*BENCH, "--seeds", "1", "--out", str(out)]) == 0  # replaces it
    doc = json.loads((out / "results.json").read_text())
    assert doc["seeds"] == [1]
    manifest = json.loads((out / outputs.MANIFEST).read_text())
    assert manifest["run_id"] == doc["run_id"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_sigint_during_a_run_directory_leaves_the_target_untouched(
    tmp_path: Path,
) -> None:
    target = tmp_path / "res"
    target.mkdir()
    (target / outputs.MANIFEST).write_text("{}")
    (target / "results.json").write_text("old")
    script = SIGINT_PRELUDE + textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from train.common.outputs import RunDirectory
        with RunDirectory({str(target)!r}, "test") as run:
            (run.path / "results.json").write_text("new")
            print("staged", flush=True)
            time.sleep(60)
            run.commit()
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "staged"
    assert len(_leftovers(tmp_path)) == 1  # the staging directory exists now
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=scaled(60))
    assert proc.returncode != 0
    assert (target / "results.json").read_text() == "old"
    assert _leftovers(tmp_path) == []


def test_sigterm_during_a_run_directory_leaves_the_target_untouched(
    tmp_path: Path,
) -> None:
    target = tmp_path / "res"
    target.mkdir()
    (target / outputs.MANIFEST).write_text("{}")
    (target / "results.json").write_text("old")
    script = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from train.common.outputs import RunDirectory
        with RunDirectory({str(target)!r}, "test") as run:
            (run.path / "results.json").write_text("new")
            print("staged", flush=True)
            time.sleep(60)
            run.commit()
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "staged"
    assert len(_leftovers(tmp_path)) == 1  # the staging directory exists now
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=scaled(60))
    assert proc.returncode == outputs.SIGTERM_STATUS
    assert (target / "results.json").read_text() == "old"
    assert _leftovers(tmp_path) == []


def test_a_run_directory_restores_the_sigterm_handler(tmp_path: Path) -> None:
    before = signal.getsignal(signal.SIGTERM)
    with outputs.RunDirectory(tmp_path / "res", "test") as run:
        assert signal.getsignal(signal.SIGTERM) != before
        run.commit()
    assert signal.getsignal(signal.SIGTERM) == before


RACERS = 4
ROUNDS = 60
PROCESS_ROUNDS = 1000
NO_PROVENANCE: dict[str, str] = {}


def test_concurrent_commits_take_turns(tmp_path: Path) -> None:
    """Racing commits into one target: no error, one complete run, nothing left."""

    target = tmp_path / "res"
    barrier = threading.Barrier(RACERS)
    errors: list[BaseException] = []
    committed: list[str] = []

    def racer(k: int) -> None:
        for r in range(ROUNDS):
            try:
                with outputs.RunDirectory(
                    target, "test", run_id=f"r{r}-t{k}", provenance=NO_PROVENANCE
                ) as run:
                    (run.path / "who.txt").write_text(run.run_id)
                    barrier.wait(timeout=scaled(60))
                    run.commit()
                    committed.append(run.run_id)
            except BaseException as exc:
                errors.append(exc)
                barrier.abort()
                return

    threads = [threading.Thread(target=racer, args=(k,)) for k in range(RACERS)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert errors == []
    assert len(committed) == RACERS * ROUNDS
    manifest = json.loads((target / outputs.MANIFEST).read_text())
    assert (target / "who.txt").read_text() == manifest["run_id"]
    assert manifest["run_id"] in committed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_two_processes_committing_into_one_out(tmp_path: Path) -> None:
    """Two real processes racing commits: both exit 0, one complete run is left.

    Both start committing together (each waits for the other's ready file, so the
    interpreter start-up does not keep them apart) and pass their own provenance
    (none taken per commit), so nearly all of each round is the commit itself.
    """
    target = tmp_path / "out" / "res"
    sync = tmp_path / "sync"
    sync.mkdir()
    script = textwrap.dedent(
        f"""
        import sys, time
        from pathlib import Path
        sys.path.insert(0, {str(ROOT)!r})
        from train.common.outputs import RunDirectory
        k, sync, target = sys.argv[1], Path({str(sync)!r}), {str(target)!r}
        (sync / k).touch()
        deadline = time.monotonic() + {scaled(60)}
        while len(list(sync.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(1e-3)
        for r in range({PROCESS_ROUNDS}):
            run_id = f"p{{k}}-r{{r}}"
            with RunDirectory(target, "test", run_id=run_id, provenance={{}}) as run:
                (run.path / "who.txt").write_text(run_id)
                run.commit()
        """
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", script, str(k)], stderr=subprocess.PIPE)
        for k in range(2)
    ]
    errs = [p.communicate(timeout=scaled(120))[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    manifest = json.loads((target / outputs.MANIFEST).read_text())
    assert (target / "who.txt").read_text() == manifest["run_id"]
    assert manifest["run_id"] in {f"p{k}-r{PROCESS_ROUNDS - 1}" for k in range(2)}
    assert sorted(p.name for p in target.parent.iterdir()) == ["res"]


def test_a_foreign_directory_appearing_during_the_run_is_not_replaced(
    tmp_path: Path,
) -> None:
    target = tmp_path / "res"
    with outputs.RunDirectory(target, "test") as run:
        (run.path / "results.json").write_text("new")
        target.mkdir()
        (target / "thesis.tex").write_text("mine")
        with pytest.raises(ValueError, match=r"--out: .*no masenv run wrote"):
            run.commit()
    assert [p.name for p in target.iterdir()] == ["thesis.tex"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_simulate_outputs_are_atomic(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "sim"
    assert main([*SIM, "--out", str(out), "--no-plot"]) == 0
    before = _snapshot(out)
    assert {"trajectory.npz", "trajectory.csv", outputs.MANIFEST} == set(before)

    def broken(traj, path):  # type: ignore[no-untyped-def]
        Path(path).write_text("half a CSV")
        raise OSError("disk full")

    writers = dict(simulate_mod.WRITERS)
    writers["csv"] = broken
    monkeypatch.setattr(simulate_mod, "WRITERS", writers)
    with pytest.raises(OSError, match="disk full"):
        main([*SIM, "--seed", "5", "--out", str(out), "--no-plot"])
    assert _snapshot(out) == before
    assert _leftovers(tmp_path) == []


def test_a_foreign_directory_is_never_replaced(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="no masenv run wrote"):
        outputs.RunDirectory(tmp_path, "bench")
    assert (tmp_path / "notes.txt").read_text() == "mine"


def _without_matplotlib(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import raises ImportError


def test_bench_without_matplotlib_skips_figures_before_the_run(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _without_matplotlib(monkeypatch)
    seen: list[str] = []
    real = execute.run_serial

    def spy(tasks, progress=False):  # type: ignore[no-untyped-def]
        seen.append(capsys.readouterr().err)  # what was said before the work
        return real(tasks, progress)

    monkeypatch.setattr(execute, "run_serial", spy)
    out = tmp_path / "res"
    assert main([*BENCH, "--out", str(out)]) == 0
    assert seen == [
        "masenv bench: figures skipped: matplotlib is not installed "
        "(pip install 'masenv[plot]' adds it)\n"
    ]
    names = {p.name for p in out.iterdir()}
    assert names == {"results.json", "results.md", "results.csv", outputs.MANIFEST}


def test_simulate_without_matplotlib_skips_the_plot_before_the_run(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _without_matplotlib(monkeypatch)
    seen: list[str] = []
    real = simulate_mod.simulate

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(capsys.readouterr().err)
        return real(*args, **kwargs)

    monkeypatch.setattr(simulate_mod, "simulate", spy)
    out = tmp_path / "sim"
    assert main([*SIM, "--out", str(out)]) == 0
    assert len(seen) == 1
    assert "trajectory.png skipped: matplotlib is not installed" in seen[0]
    assert "masenv[plot]" in seen[0]
    assert {p.name for p in out.iterdir()} == {
        "trajectory.npz",
        "trajectory.csv",
        outputs.MANIFEST,
    }


def test_write_file_atomic_replaces_in_one_step(tmp_path: Path) -> None:
    path = tmp_path / "speed.json"
    path.write_text("old")
    outputs.write_file_atomic(path, "new")
    assert path.read_text() == "new"
    assert sorted(os.listdir(tmp_path)) == ["speed.json"]  # no temporary left
