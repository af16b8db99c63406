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
