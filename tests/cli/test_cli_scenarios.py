"""A scenario JSON file works wherever a scenario name does (simulate, bench, train)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from masenv import scenarios
from masenv.simulator.config import scenario_from_json, scenario_to_json
from train.cli import main


@pytest.fixture
def custom(tmp_path: Path) -> tuple[Path, object]:
    base = scenarios.get("default")
    scn = base.replace(
        name="custom", sim=dataclasses.replace(base.sim, u_max=20.0, noise_std=1e-3)
    )
    path = tmp_path / "custom.json"
    path.write_text(scenario_to_json(scn))
    return path, scn


def test_simulate_runs_a_scenario_file(tmp_path: Path, custom) -> None:
    path, scn = custom
    out = tmp_path / "sim"
    argv = ["simulate", "--scenario", str(path), "--horizon", "0.2", "--out", str(out)]
    assert main([*argv, "--no-plot"]) == 0
    with np.load(out / "trajectory.npz") as d:
        used = scenario_from_json(str(d["scenario"]))
    assert used.name == "custom"
    assert used.sim.u_max == 20.0
    assert used.agents == scn.agents


def test_random_scenario_round_trips_through_a_file(tmp_path: Path) -> None:
    scn = scenarios.random_scenario(7, 11, pinned=2, max_in_degree=2, cycles=1)
    path = tmp_path / "random7.json"
    path.write_text(scenario_to_json(scn))
    assert scenarios.resolve(path) == scn
    out = tmp_path / "sim"
    argv = ["simulate", "--scenario", str(path), "--policy", "pid", "--horizon", "0.1"]
    assert main([*argv, "--out", str(out), "--no-plot"]) == 0
    with np.load(out / "trajectory.npz") as d:
        assert d["y"].shape[1] == 7
        assert np.isfinite(d["y"]).all()


def test_train_accepts_a_scenario_file(tmp_path: Path, custom) -> None:
    pytest.importorskip("stable_baselines3")
    from train.learn.config import TrainConfig
    from train.learn.sb3 import training_scenario

    path, scn = custom
    cfg = TrainConfig(scenario=str(path), horizon=2.0, out=str(tmp_path / "run"))
    got = training_scenario(cfg)
    assert got.agents == scn.agents
    assert got.sim.u_max == 20.0
    assert got.sim.horizon == 2.0
    with pytest.raises(ValueError, match=r"TrainConfig\.scenario: unknown scenario"):
        TrainConfig(scenario=str(tmp_path / "missing.json"))


@pytest.fixture
def deep(tmp_path: Path) -> Path:
    """A scenario file whose agents field nests far deeper than any scenario."""
    path = tmp_path / "deep.json"
    depth = 100_000
    path.write_text('{"name": "deep", "agents": ' + "[" * depth + "]" * depth + "}")
    return path


def test_a_deeply_nested_file_is_a_named_value_error(deep: Path) -> None:
    with pytest.raises(ValueError, match=r"deep\.json: .*nested 100001 levels"):
        scenarios.resolve(deep)


def test_nesting_is_counted_outside_strings() -> None:
    from masenv.simulator.config import MAX_JSON_DEPTH, json_depth

    assert json_depth('{"a": [1, [2], "]]\\"[[["]}') == 3
    deep_name = '{"name": "' + "[" * (2 * MAX_JSON_DEPTH) + '"}'
    assert json_depth(deep_name) == 1
    assert json_depth(scenario_to_json(scenarios.get("large-20"))) <= MAX_JSON_DEPTH


@pytest.mark.parametrize(
    ("command", "option"),
    [
        (["bench", "--controllers", "pid", "--no-figures", "--scenario"], "--scenario"),
        (["simulate", "--no-plot", "--scenario"], "--scenario"),
        (["sweep", "--controllers", "pid", "--engine", "local", "--scenarios"], ""),
    ],
)
def test_commands_refuse_a_deeply_nested_file_in_one_line(
    tmp_path: Path,
    deep: Path,
    capsys: pytest.CaptureFixture[str],
    command: list[str],
    option: str,
) -> None:
    out = tmp_path / "out"
    code = main([*command, str(deep), "--horizon", "1", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert "deep.json" in err[0]
    assert "nested" in err[0]
    assert option in err[0]
    assert not out.exists()
