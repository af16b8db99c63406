"""``masenv simulate``: written files, shapes, a differential check, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from masenv import scenarios
from masenv.simulator.config import apply_overrides, scenario_from_json
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import reference
from train.cli import main
from train.simulate import (
    CONTROLLER_SUBSTEPS,
    resolve_scenario,
    rms_tracking_error,
    save_csv,
    simulate,
)

FILES = ("trajectory.npz", "trajectory.csv", "trajectory.png")
HORIZON = 1.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(out: Path, *extra: str) -> int:
    return main(["simulate", "--horizon", str(HORIZON), "--out", str(out), *extra])


@pytest.fixture(scope="module")
def zero_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("zero")
    assert _run(out, "--policy", "zero") == 0
    return out


def test_simulate_writes_three_files(
    zero_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in FILES:
        path = zero_run / name
        assert path.is_file(), name
        assert path.stat().st_size > 0, name
    assert (zero_run / "trajectory.png").read_bytes()[:8] == PNG_MAGIC


def test_summary_names_every_agent_and_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run(tmp_path, "--policy", "zero", "--no-plot", "--format", "npz") == 0
    text = capsys.readouterr().out
    for j in range(scenarios.get("default").size):
        assert f"follower_{j}:" in text
    assert str(tmp_path / "trajectory.npz") in text
    assert not (tmp_path / "trajectory.png").exists()
    assert not (tmp_path / "trajectory.csv").exists()


def test_npz_shapes_are_consistent(zero_run: Path) -> None:
    scn = scenarios.get("default")
    n, steps = scn.size, round(HORIZON / scn.sim.env_dt)
    t_len = steps + 1
    with np.load(zero_run / "trajectory.npz") as d:
        assert d["t"].shape == (t_len,)
        assert d["y_ref"].shape == (t_len,)
        for key in ("y", "u", "w", "reward"):
            assert d[key].shape == (t_len, n), key
        n_max = max(a.order for a in scn.agents)
        assert d["x"].shape == (t_len, n, n_max)
        assert d["obs"].shape[:2] == (t_len, n)
        assert d["obs"].dtype == np.float32
        assert d["actions"].shape == (t_len, n, 1 + scn.comm.message_dim)
        np.testing.assert_allclose(np.diff(d["t"]), scn.sim.env_dt, rtol=1e-9)
        # y is the first state; y_ref is the leader on the same grid
        np.testing.assert_array_equal(d["y"], d["x"][:, :, 0])
        np.testing.assert_array_equal(d["y_ref"], reference(scn.leader, d["t"])[0])
        assert d["orders"].tolist() == [a.order for a in scn.agents]
        loaded = scenario_from_json(str(d["scenario"]))
        assert loaded.sim.horizon == HORIZON
        assert loaded.agents == scn.agents


def test_npz_y_equals_direct_batched_core_run(zero_run: Path) -> None:
    """Differential: the CLI trajectory is the batched core under zero actions."""
    scn = resolve_scenario("default", "zero", horizon=HORIZON)
    core = BatchedCore(scn, 1)
    core.reset([0])
    ys, xs = [core.x[0, :, 0].copy()], [core.x[0].copy()]
    zeros = np.zeros((1, core.n_agents, core.action_dim))
    for _ in range(scn.sim.max_steps):
        core.step(zeros)
        ys.append(core.x[0, :, 0].copy())
        xs.append(core.x[0].copy())
    with np.load(zero_run / "trajectory.npz") as d:
        np.testing.assert_array_equal(d["y"], np.array(ys))
        np.testing.assert_array_equal(d["x"], np.array(xs))
        assert not d["u"].any()
        assert not bool(d["diverged"])
    # the outputs move: the comparison is not between two constant arrays
    assert np.ptp(np.array(ys), axis=0).min() > 0


def test_csv_header_and_values_match_npz(zero_run: Path) -> None:
    with np.load(zero_run / "trajectory.npz") as d:
        t, y, y_ref = d["t"], d["y"], d["y_ref"]
    lines = (zero_run / "trajectory.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["t", "y_ref", "y_follower_0"]
    assert len(lines) == t.shape[0] + 1
    table = np.loadtxt(zero_run / "trajectory.csv", delimiter=",", skiprows=1)
    assert table.shape == (t.shape[0], len(header))
    np.testing.assert_allclose(table[:, 0], t, rtol=1e-9)
    np.testing.assert_allclose(table[:, 1], y_ref, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(table[:, 2 : 2 + y.shape[1]], y, rtol=1e-8)


def test_random_policy_same_seed_gives_identical_files(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert _run(a, "--policy", "random", "--seed", "3") == 0
    assert _run(b, "--policy", "random", "--seed", "3") == 0
    assert _run(c, "--policy", "random", "--seed", "4", "--no-plot") == 0
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    with np.load(a / "trajectory.npz") as da, np.load(c / "trajectory.npz") as dc:
        assert da["u"].any()
        assert not np.array_equal(da["actions"], dc["actions"])
        # the recorded actions are the ones applied: replaying them reproduces y
        assert np.array_equal(_replay(da["actions"], da["scenario"], 3), da["y"])


def _replay(actions: np.ndarray, scenario_json: np.ndarray, seed: int) -> np.ndarray:
    """Outputs of a fresh core fed the recorded actions (rows 1.. of ``actions``)."""
    scn = scenario_from_json(str(scenario_json))
    core = BatchedCore(scn, 1)
    core.reset([seed])
    ys = [core.x[0, :, 0].copy()]
    for a in actions[1:]:
        core.step(a[None])
        ys.append(core.x[0, :, 0].copy())
    return np.array(ys)


def test_unknown_policy_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run(tmp_path, "--policy", "no-such-policy") == 2
    err = capsys.readouterr().err
    assert "unknown policy 'no-such-policy'" in err
    assert "zero" in err
    assert "random" in err
    assert not (tmp_path / "trajectory.npz").exists()
    with pytest.raises(ValueError, match="unknown policy 'no-such-policy'"):
        simulate("default", "no-such-policy", horizon=HORIZON)


def test_unknown_scenario_and_format_are_usage_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run(tmp_path, "--scenario", "nope") == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        _run(tmp_path, "--format", "xlsx")
    assert exc.value.code == 2
    assert "npz, csv" in capsys.readouterr().err


def test_no_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "simulate" in capsys.readouterr().err


def test_controller_names_default_to_one_substep() -> None:
    scn = resolve_scenario("default", "some-controller")
    assert scn.sim.substeps == CONTROLLER_SUBSTEPS
    assert resolve_scenario("default", "zero").sim.substeps == 10
    assert resolve_scenario("default", "random", substeps=2).sim.substeps == 2


def test_diverging_policy_stops_early_and_is_flagged(tmp_path: Path) -> None:
    class Push:
        name = "push"

        def reset(self, num_envs: int) -> None:
            pass

        def act(self, obs: np.ndarray) -> np.ndarray:
            return np.ones((obs.shape[0], obs.shape[1], 1))

    scn = apply_overrides(scenarios.get("default"), {"state_bound": 5.0})
    traj = simulate(scn, Push(), 0)
    assert traj.diverged
    assert traj.num_steps < scn.sim.max_steps
    assert np.isfinite(traj.y).all()
    csv = save_csv(traj, tmp_path / "t.csv")
    assert len(csv.read_text().splitlines()) == traj.num_steps + 2  # header + rows
    # the RMS over the second half of the (shortened) episode, by hand
    late = traj.t >= traj.t[-1] / 2 - 1e-12
    by_hand = np.sqrt(np.mean((traj.y[late] - traj.y_ref[late, None]) ** 2, axis=0))
    np.testing.assert_allclose(rms_tracking_error(traj), by_hand, rtol=1e-12)


def test_policy_returning_nan_is_rejected() -> None:
    class Bad:
        name = "bad"

        def reset(self, num_envs: int) -> None:
            pass

        def act(self, obs: np.ndarray) -> np.ndarray:
            return np.full((obs.shape[0], obs.shape[1], 1), np.nan)

    with pytest.raises(ValueError, match=r"policy 'bad'.*NaN"):
        simulate("default", Bad(), horizon=HORIZON)


def test_controller_policy_from_the_registry_runs_at_the_plant_rate() -> None:
    from train.simulate import controller_names, policy_names

    names = controller_names()
    if "pid" not in names:
        pytest.skip("controllers registry has no 'pid' controller")
    assert set(names) <= set(policy_names())
    traj = simulate("default", "pid", 0, horizon=0.1)
    scn = scenarios.get("default")
    assert traj.dt == scn.sim.dt  # substeps = 1: one 2 ms plant step per action
    assert traj.num_steps == round(0.1 / scn.sim.dt)
    assert traj.policy == "pid"
    assert traj.u[1:].any()
    # u is the applied action in physical units, and replaying the actions
    # through a fresh core reproduces the trajectory
    np.testing.assert_array_equal(traj.u[1:], traj.actions[1:, :, 0] * scn.sim.u_max)
    replay = _replay(traj.actions, np.array(traj.scenario_json), 0)
    np.testing.assert_array_equal(replay, traj.y)
