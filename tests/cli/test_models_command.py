"""``masenv models``: the manifest matches models/, every command is valid, and a
re-make installs atomically (a failed command leaves the shipped model as it was)."""

from __future__ import annotations

import argparse
import importlib
import json
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from train import cli as masenv_cli
from train.common.outputs import MANIFEST
from train.common.provenance import ARGV_ATTR, command_line
from train.learn.command import trainer_of
from train.ship import command as models_command
from train.ship.install import check_run, install
from train.ship.manifest import SHIPPED, ShippedModel, by_path

REPO = Path(__file__).resolve().parents[2]
MODELS = REPO / "models"


def _parse(argv: tuple[str, ...]) -> argparse.Namespace:
    return masenv_cli.build_parser().parse_args(list(argv))


def test_manifest_and_models_directory_agree() -> None:
    assert models_command.check(MODELS) == []


def test_check_names_an_unlisted_and_a_missing_directory(tmp_path: Path) -> None:
    root = tmp_path / "models"
    shutil.copytree(MODELS / "default" / "pid-ff", root / "default" / "pid-ff")
    stray = root / "default" / "mystery"
    stray.mkdir(parents=True)
    (stray / "policy.json").write_text("{}")
    problems = models_command.check(root)
    assert any(p.startswith("default/mystery: in models/") for p in problems)
    assert any(p.startswith("default/ars: listed but not") for p in problems)
    assert not any(p.startswith("default/pid-ff") for p in problems)


def test_check_finds_a_command_that_differs_from_the_recorded_one(
    tmp_path: Path,
) -> None:
    root = tmp_path / "models"
    dst = root / "default" / "pid-ff"
    shutil.copytree(MODELS / "default" / "pid-ff", dst)
    doc = json.loads((dst / "tuned.json").read_text())
    doc["provenance"]["command"] = "masenv tune pid-ff --seed 3"
    (dst / "tuned.json").write_text(json.dumps(doc))
    problems = models_command.check(root)
    assert any("default/pid-ff: recorded command" in p for p in problems)


@pytest.mark.parametrize("entry", SHIPPED, ids=lambda e: e.path)
@pytest.mark.parametrize("smoke", [False, True], ids=["full", "smoke"])
def test_every_command_parses_and_builds_its_config(
    entry: ShippedModel, smoke: bool
) -> None:
    """The v1 commands' ``True`` is refused by today's --set grammar: a manifest
    line that no longer runs is caught here, without training."""
    args = _parse(entry.command("/tmp/unused-out", smoke=smoke))
    if args.command == "tune":
        from train.learn.tune import config_from_args
    else:
        config_from_args = importlib.import_module(trainer_of(args)).config_from_args
    cfg = config_from_args(args)
    assert cfg is not None


def test_entries_are_validated() -> None:
    with pytest.raises(ValueError, match=r"ShippedModel\.path"):
        ShippedModel("default", "train ppo", "run")
    with pytest.raises(ValueError, match=r"ShippedModel\.install"):
        ShippedModel("default/x", "train ppo", "copy")
    with pytest.raises(ValueError, match="--out is set"):
        ShippedModel("default/x", "train ppo --out /tmp/x", "run")
    with pytest.raises(ValueError, match=r"ShippedModel\.line"):
        ShippedModel("default/x", "bench --seeds 0", "run")
    with pytest.raises(ValueError, match=r"ShippedModel\.bundle"):
        ShippedModel("default/x", "train ppo", "run", bundle="../elsewhere")
    with pytest.raises(ValueError, match="--only: no shipped model"):
        by_path("default/nothing")


def test_main_records_the_argv_it_was_given_shell_quoted(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``main(argv)`` records its own argv (the old code joined ``sys.argv``,
    i.e. pytest's, unquoted, so a JSON ``--set`` did not survive a paste)."""
    seen: list[str] = []

    def fake(args: argparse.Namespace) -> int:
        seen.append(command_line(args))
        return 0

    monkeypatch.setattr("train.report.command.cli", fake)
    value = 'tv_weight_by_kind=[["ugv",0.05]]'
    assert masenv_cli.main(["report", "--only", value]) == 0
    assert shlex.split(seen[0]) == ["masenv", "report", "--only", value]
    assert command_line(argparse.Namespace()) == ""
    assert ARGV_ATTR == "masenv_argv"


def _fake_tune_run(run: Path) -> None:
    run.mkdir(parents=True)
    shutil.copy(MODELS / "default" / "pid-ff" / "tuned.json", run / "tuned.json")
    shutil.copy(
        MODELS / "default" / "pid-ff" / "validation_history.json", run / "history.json"
    )


def test_install_adopts_an_old_model_directory_and_writes_provenance(
    tmp_path: Path,
) -> None:
    entry = by_path("default/pid-ff")
    root = tmp_path / "models"
    shutil.copytree(MODELS / "default" / "pid-ff", root / "default" / "pid-ff")
    (root / "default" / "pid-ff" / "stale.txt").write_text("old")
    run = tmp_path / "run"
    _fake_tune_run(run)
    (run / "checkpoints").mkdir()  # run files that are not shipped stay behind
    done = install(entry, run, root, command="masenv tune pid-ff --seed 0")
    names = sorted(p.name for p in done.iterdir())
    assert names == [
        "PROVENANCE.md",
        MANIFEST,
        "tuned.json",
        "validation_history.json",
    ]
    text = (done / "PROVENANCE.md").read_text()
    assert "masenv tune pid-ff --seed 0" in text
    assert "masenv models remake --only default/pid-ff" in text
    assert json.loads((done / "tuned.json").read_text()) == json.loads(
        (MODELS / "default" / "pid-ff" / "tuned.json").read_text()
    )


def test_install_refuses_a_foreign_directory_and_an_unfinished_run(
    tmp_path: Path,
) -> None:
    entry = by_path("default/pid-ff")
    root = tmp_path / "models"
    foreign = root / "default" / "pid-ff"
    foreign.mkdir(parents=True)
    (foreign / "notes.txt").write_text("mine")
    run = tmp_path / "run"
    _fake_tune_run(run)
    with pytest.raises(ValueError, match="no masenv run wrote"):
        install(entry, run, root)
    assert (foreign / "notes.txt").read_text() == "mine"
    (run / "tuned.json").unlink()
    with pytest.raises(ValueError, match="run: default/pid-ff: no"):
        check_run(entry, run)


def test_a_failed_command_leaves_the_shipped_model_unchanged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "models"
    shutil.copytree(MODELS / "default" / "pid-ff", root / "default" / "pid-ff")
    before = {p.name: p.read_bytes() for p in (root / "default" / "pid-ff").iterdir()}

    def fail(*args: object, **kwargs: object) -> None:
        raise subprocess.CalledProcessError(1, "masenv tune")

    monkeypatch.setattr(models_command.subprocess, "run", fail)
    argv = ["models", "remake", "--only", "default/pid-ff", "--no-report"]
    argv += ["--models-root", str(root), "--work", str(tmp_path / "work")]
    with pytest.raises(subprocess.CalledProcessError):
        masenv_cli.main(argv)
    after = {p.name: p.read_bytes() for p in (root / "default" / "pid-ff").iterdir()}
    assert after == before


def test_smoke_into_the_repository_models_is_refused(tmp_path: Path) -> None:
    argv = ["models", "remake", "--smoke", "--no-report", "--root", str(REPO)]
    assert masenv_cli.main([*argv, "--work", str(tmp_path)]) == 2
    argv = ["models", "remake", "--smoke", "--models-root", str(tmp_path / "m")]
    assert masenv_cli.main([*argv, "--work", str(tmp_path / "w")]) == 2


def test_remake_smoke_trains_and_installs_a_tuned_row(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """End to end through the subprocess: the tune command runs with the smoke
    budget, its result is installed and loads as the bench loads it."""
    from train.learn.tune import load_tuned

    root = tmp_path / "models"
    argv = ["models", "remake", "--smoke", "--no-report", "--only", "default/pid-ff"]
    argv += ["--root", str(REPO), "--models-root", str(root)]
    assert masenv_cli.main([*argv, "--work", str(tmp_path / "work")]) == 0
    model = root / "default" / "pid-ff"
    doc = load_tuned(model / "tuned.json")
    assert doc["row"] == "pid-ff"
    assert doc["tuning"]["budget_env_s"] <= 300
    assert "Smoke run" in (model / "PROVENANCE.md").read_text()
    assert "installed" in capsys.readouterr().out


def test_remake_smoke_installs_the_batched_ppo_with_its_record(
    tmp_path: Path,
) -> None:
    """The batched trainer's run directory is committed with a tuning record and
    the command in ``best/policy.json`` (before, both were typed in by hand)."""
    from train.bench.tuning_info import bundle_tuning

    root = tmp_path / "models"
    argv = ["models", "remake", "--smoke", "--no-report", "--only", "default/ppo"]
    argv += ["--root", str(REPO), "--models-root", str(root)]
    assert masenv_cli.main([*argv, "--work", str(tmp_path / "work")]) == 0
    model = root / "default" / "ppo"
    record = bundle_tuning(model, "ppo")
    result = json.loads((model / "result.json").read_text())
    assert record["budget_agent_steps"] == result["timesteps"] > 0
    assert record["selection_seeds"] == [100, 101, 102, 103, 104]
    entry = by_path("default/ppo")
    recorded = models_command.recorded_command(entry, model)
    assert recorded is not None
    assert shlex.split(recorded)[:-2] == ["masenv", *entry.argv, *entry.smoke]
    assert (model / "validation_history.json").is_file()
    assert (tmp_path / "work" / "default--ppo" / MANIFEST).is_file()
