"""CLI errors: one line on stderr naming the option, exit code 2, nothing written,
and nothing simulated (the simulation entry points are replaced by tripwires)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from train import simulate as simulate_mod
from train.bench import bundles, execute
from train.cli import main

MODELS = Path(bundles.MODELS_DIR)


class Tripwire(AssertionError):
    """Raised if a command starts simulating although its inputs are invalid."""


@pytest.fixture(autouse=True)
def _no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    def trip(*args: object, **kwargs: object) -> None:
        raise Tripwire("the command started simulating")

    monkeypatch.setattr(execute, "run_task", trip)
    monkeypatch.setattr(simulate_mod, "BatchedCore", trip)


def _snapshot(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()
    }


def _fails(
    argv: list[str], option: str, root: Path, capsys: pytest.CaptureFixture[str]
) -> str:
    before = _snapshot(root)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert option in lines[0], lines[0]
    assert _snapshot(root) == before  # nothing written, nothing removed
    return lines[0]


def _truncated_bundle(root: Path, model: str, weights: str) -> Path:
    """A copy of shipped bundle ``model`` whose weights file is cut in half."""
    bundle = root / f"truncated-{model.replace('/', '-')}"
    shutil.copytree(MODELS / model, bundle)
    data = (bundle / weights).read_bytes()
    (bundle / weights).write_bytes(data[: len(data) // 2])
    return bundle


def _bundle_without_kind(root: Path) -> Path:
    bundle = root / "nokind"
    shutil.copytree(MODELS / "default" / "ppo", bundle)
    meta = json.loads((bundle / "policy.json").read_text())
    del meta["kind"]
    (bundle / "policy.json").write_text(json.dumps(meta))
    return bundle


BENCH = ["bench", "--no-progress", "--horizon", "1", "--controllers", "pid"]


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--seeds", "18446744073709551616"], "--seeds"),
        (["--seeds", "-3"], "--seeds"),
        (["--seeds", "0,1,0"], "--seeds"),
        (["--seeds", "5-2"], "--seeds"),
        (["--seeds", "a,b"], "--seeds"),
        (["--num-seeds", "0"], "--num-seeds"),
        (["--seeds", "1", "--num-seeds", "3"], "--num-seeds"),
        (["--controllers", "pid,pid"], "--controllers"),
        (["--controllers", "pid,nope"], "--controllers"),
        (["--set", "pid.nope=1"], "--set"),
        (["--set", "lk.kappa_max=1"], "--set"),  # lk is not benchmarked
        (["--set", "pidnope"], "--set"),
        (["--scenario", "no-such-scenario"], "--scenario"),
        (["--horizon", "1e300"], "--horizon"),
        (["--horizon", "nan"], "--horizon"),
        (["--chunk-size", "0"], "--chunk-size"),
        (["--out", ""], "--out"),
        (["--horizon", "3600", "--num-seeds", "10", "--chunk-size", "10"], "--chunk-"),
        (["--horizon", "86400"], "--horizon"),  # one seed would record 5 GB
    ],
)
def test_bench_usage_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], option: str
) -> None:
    argv = [*BENCH, "--out", str(tmp_path / "res"), *extra]
    _fails(argv, option, tmp_path, capsys)


def test_bench_out_checked_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    afile = tmp_path / "results.txt"
    afile.write_text("mine")
    line = _fails([*BENCH, "--out", str(afile)], "--out", tmp_path, capsys)
    assert "not a directory" in line
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "cat.jpg").write_bytes(b"\xff\xd8")
    line = _fails([*BENCH, "--out", str(foreign)], "--out", tmp_path, capsys)
    assert "no masenv run wrote" in line
    under_file = afile / "sub"
    _fails([*BENCH, "--out", str(under_file)], "--out", tmp_path, capsys)


def test_bench_policy_bundles_load_before_any_simulation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("stable_baselines3")
    bundles = (
        _truncated_bundle(tmp_path, "default/ppo-residual", "model.zip"),  # SB3
        _truncated_bundle(tmp_path, "default/ppo", "actor.npz"),  # batched torch
        _bundle_without_kind(tmp_path),
    )
    for bundle in bundles:
        argv = [*BENCH, "--out", str(tmp_path / "res"), "--policy", str(bundle)]
        line = _fails(argv, "--policy", tmp_path, capsys)
        assert str(bundle) in line
    argv = [*BENCH, "--out", str(tmp_path / "res"), "--policy", str(tmp_path / "none")]
    _fails(argv, "--policy", tmp_path, capsys)


def test_bench_scenario_file_errors_name_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from masenv import scenarios
    from masenv.simulator.config import scenario_to_json

    data = json.loads(scenario_to_json(scenarios.get("default")))
    data["agents"][2]["actuator"]["slope"] = "steep"
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(data))
    argv = [*BENCH, "--out", str(tmp_path / "res"), "--scenario", str(path)]
    line = _fails(argv, "--scenario", tmp_path, capsys)
    assert "Scenario.agents[2].actuator.slope" in line


SIM = ["simulate", "--horizon", "0.2"]


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--seed", str(2**64)], "--seed"),
        (["--seed", str(2**63)], "--seed"),
        (["--seed", "-1"], "--seed"),
        (["--scenario", "nope"], "--scenario"),
        (["--policy", "nope"], "--policy"),
        (["--substeps", "0"], "--substeps"),
        (["--substeps", "20000"], "--substeps"),
        (["--horizon", "-1"], "--horizon"),
        (["--horizon", "86400", "--substeps", "1"], "--horizon"),  # 20 GiB record
        (["--out", ""], "--out"),
        (["--format", "pdf"], "--format"),
    ],
)
def test_simulate_usage_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], option: str
) -> None:
    argv = [*SIM, "--out", str(tmp_path / "sim"), *extra]
    _fails(argv, option, tmp_path, capsys)


def test_simulate_out_pointing_at_a_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    afile = tmp_path / "traj"
    afile.write_text("mine")
    _fails([*SIM, "--out", str(afile)], "--out", tmp_path, capsys)


def test_speed_json_checked_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import train.speed.command

    def trip(*args: object, **kwargs: object) -> None:
        raise Tripwire("speed started")

    monkeypatch.setattr(train.speed.command, "run_speed", trip)
    _fails(["speed", "--json", str(tmp_path)], "--json", tmp_path, capsys)
    afile = tmp_path / "f"
    afile.write_text("x")
    _fails(["speed", "--json", str(afile / "x.json")], "--json", tmp_path, capsys)
