"""``masenv bench`` output checked against a direct rollout, and the task API.

The reference rollout steps :class:`masenv.simulator.core.BatchedCore` with the
controller's
``act`` from Python (not the bench's fused loop) and computes the metrics with
plain numpy from their definitions (docs/model.md §11) and the leader written out by
hand, so neither the bench's task code nor :mod:`masenv.simulator.metrics` checks
itself.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import random
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import controllers
from masenv import scenarios
from masenv.simulator.config import LeaderConfig, scenario_to_json
from masenv.simulator.core import BatchedCore
from train.bench import execute, pipeline, planning, report
from train.bench import merge as bench_merge
from train.bench import settings as bench_settings
from train.bench import tasks as bench_tasks
from train.cli import main
from train.common.outputs import MANIFEST

HORIZON = 1.5
SEEDS = (3, 0)  # deliberately not sorted: the output keeps this order
X0_STD = 0.05  # the bench's default jitter (agents.rollout.BENCH_X0_STD)


def direct_rollout(
    controller: str, seeds: tuple[int, ...], horizon: float, **options: object
) -> dict[str, np.ndarray]:
    """Per-seed, per-agent RMS, max |e| and TV(u) over [T/2, T], by hand."""
    base = scenarios.get("default")
    sim = dataclasses.replace(base.sim, substeps=1, horizon=horizon, x0_std=X0_STD)
    scn = base.replace(sim=sim)
    ctx = controllers.ControlContext.from_scenario(scn)
    ctrl = controllers.make(controller, ctx, **options)
    core = BatchedCore(scn, len(seeds))
    obs = core.reset(list(seeds))
    ctrl.reset(len(seeds))
    steps = round(horizon / sim.dt)
    y, u = [core.x[:, :, 0].copy()], [core.u.copy()]
    for _ in range(steps):
        obs, _, _ = core.step(ctrl.act(obs.astype(np.float64)))
        y.append(core.x[:, :, 0].copy())
        u.append(core.u.copy())
    t = np.arange(steps + 1) * sim.dt
    y_arr, u_arr = np.stack(y, axis=1), np.stack(u, axis=1)  # (S, T, N)
    y_ref = np.sin(0.5 * t)  # default leader: sin(0.5 t)
    win = t >= horizon / 2 - 1e-9
    e = y_arr[:, win] - y_ref[win, None]
    return {
        "rms": np.sqrt(np.mean(e**2, axis=1)),
        "max_abs": np.max(np.abs(e), axis=1),
        "u_tv": np.sum(np.abs(np.diff(u_arr[:, win], axis=1)), axis=1),
    }


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("bench") / "res"
    argv = [
        "bench",
        "--controllers",
        "pid,atcbaic",
        "--seeds",
        ",".join(map(str, SEEDS)),
        "--horizon",
        str(HORIZON),
        "--chunk-size",
        "1",
        "--set",
        "pid.backlash_compensation=false",
        "--out",
        str(out),
        "--no-progress",
    ]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    return out, buf.getvalue()


def _doc(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


def test_results_json_matches_a_direct_rollout(bench_run: tuple[Path, str]) -> None:
    doc = _doc(bench_run[0])
    assert doc["seeds"] == list(SEEDS)
    assert doc["horizon"] == HORIZON
    assert list(doc["controllers"]) == ["pid", "atcbaic"]
    assert len(doc["tasks"]) == 4  # 2 controllers x 2 chunks of one seed
    for name, opts in (("pid", {"backlash_compensation": False}), ("atcbaic", {})):
        ref = direct_rollout(name, SEEDS, HORIZON, **opts)
        res = doc["controllers"][name]
        assert res["diverged"] == 0
        for metric, values in ref.items():
            for j, agent in enumerate(doc["agents"]):
                got = res["agents"][agent][metric]["per_seed"]
                np.testing.assert_allclose(
                    got, values[:, j], rtol=1e-9, err_msg=f"{name}/{agent}/{metric}"
                )
                assert res["agents"][agent][metric]["mean"] == pytest.approx(
                    float(np.mean(values[:, j])), rel=1e-12
                )
    # --set mattered: the default PID (with the inverse) gives other numbers
    default_pid = direct_rollout("pid", SEEDS, HORIZON)
    got = doc["controllers"]["pid"]["agents"]["follower_0"]["rms"]["per_seed"]
    assert not np.allclose(got, default_pid["rms"][:, 0], rtol=1e-6)


def test_results_csv_and_md_agree_with_the_json(bench_run: tuple[Path, str]) -> None:
    out, stdout = bench_run
    doc = _doc(out)
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    n_metrics = len(doc["metrics"])
    assert len(rows) == 2 * 5 * n_metrics * len(SEEDS)
    for row in rows:
        st = doc["controllers"][row["controller"]]["agents"][row["agent"]]
        value = st[row["metric"]]["per_seed"][SEEDS.index(int(row["seed"]))]
        assert row["agent_name"] == doc["agents"][row["agent"]]
        if math.isnan(value):
            assert row["value"] == "nan"
        else:
            assert float(row["value"]) == value  # repr: exact
    # the claim line, recomputed by hand from the per-seed lags
    lag = {
        name: np.array(
            [
                np.mean(
                    doc["controllers"][name]["agents"][a]["phase_lag_deg"]["per_seed"]
                )
                for a in doc["agents"]
            ]
        )
        for name in ("pid", "atcbaic")
    }
    reduction = float(np.mean(1.0 - np.abs(lag["atcbaic"]) / np.abs(lag["pid"])))
    claim = (
        f"phase-lag reduction of atcbaic vs pid: {100 * reduction:.1f} % (paper: 20 %)"
    )
    md = (out / "results.md").read_text()
    assert claim in md
    assert claim in stdout
    rms_mm = 1e3 * doc["controllers"]["pid"]["agents"]["follower_1"]["rms"]["mean"]
    assert "| pid | RMS (mm) | " in md
    assert f"{rms_mm:.2f} ±" in md.split("| pid | RMS (mm) |")[1].splitlines()[0]
    assert doc["claims"]["phase_lag_reduction_vs_pid"] == pytest.approx(reduction)


def test_manifest_and_run_id_on_every_artefact(bench_run: tuple[Path, str]) -> None:
    import hashlib

    out = bench_run[0]
    manifest = json.loads((out / MANIFEST).read_text())
    doc = _doc(out)
    assert manifest["run_id"] == doc["run_id"]
    assert manifest["kind"] == "bench"
    names = sorted(p.name for p in out.iterdir() if p.name != MANIFEST)
    assert sorted(manifest["files"]) == names
    assert {"results.json", "results.md", "results.csv", "comparison.png"} <= set(names)
    for name, meta in manifest["files"].items():
        data = (out / name).read_bytes()
        assert meta["sha256"] == hashlib.sha256(data).hexdigest()
        if name.endswith(".png"):
            assert doc["run_id"].encode() in data  # PNG text chunk "masenv-run"


def _small(**kw: object) -> bench_settings.BenchConfig:
    base = {"controllers": ("pid",), "seeds": (0, 1, 2), "horizon": 1.0}
    return bench_settings.BenchConfig(progress=False, figures=False, **{**base, **kw})


def test_per_seed_results_do_not_depend_on_the_chunk_size() -> None:
    runs = {}
    for chunk in (1, 2, 3):
        tasks = planning.plan(_small(chunk_size=chunk))
        assert len(tasks) == math.ceil(3 / chunk)
        runs[chunk] = [execute.run_task(t) for t in tasks]
    for chunk in (2, 3):
        for metric in runs[1][0].metrics:
            a = np.concatenate([r.metrics[metric] for r in runs[1]])
            b = np.concatenate([r.metrics[metric] for r in runs[chunk]])
            assert np.array_equal(a, b, equal_nan=True), (chunk, metric)
        traj_a, traj_b = runs[1][0].trajectory, runs[chunk][0].trajectory
        assert traj_a is not None
        assert traj_b is not None
        assert np.array_equal(traj_a.y, traj_b.y)


def test_merge_is_order_independent_and_refuses_bad_sets() -> None:
    cfg = _small(chunk_size=1)
    results = execute.run_serial(planning.plan(cfg))
    doc = bench_merge.merge(cfg, results)
    shuffled = list(results)
    random.Random(0).shuffle(shuffled)
    other = bench_merge.merge(cfg, shuffled)
    for d in (doc, other):
        for res in d["controllers"].values():
            res.pop("wall_s")
    assert other == doc
    with pytest.raises(ValueError, match="two results for task"):
        bench_merge.merge(cfg, [*results, results[0]])
    with pytest.raises(ValueError, match="1 of 3 tasks have no result"):
        bench_merge.merge(cfg, results[1:])
    foreign = execute.run_serial(planning.plan(_small(seeds=(7,))))
    with pytest.raises(ValueError, match="unknown task"):
        bench_merge.merge(cfg, [*results, *foreign])


def test_tasks_and_results_round_trip_through_json() -> None:
    cfg = _small(chunk_size=2, controller_options={"pid": {"kp": [1.0, 2.0, 3.0, 4.0]}})
    tasks = planning.plan(cfg)
    assert len({t.task_id for t in tasks}) == len(tasks)
    assert [t.task_id for t in planning.plan(cfg)] == [t.task_id for t in tasks]
    for task in tasks:
        again = bench_tasks.BenchTask.from_dict(json.loads(json.dumps(task.to_dict())))
        assert again == task
        assert again.task_id == task.task_id
    assert tasks[0].options == (("kp", (1.0, 2.0, 3.0, 4.0)),)
    tampered = {**tasks[0].to_dict(), "seeds": [5]}
    with pytest.raises(ValueError, match="does not match"):
        bench_tasks.BenchTask.from_dict(tampered)
    # a different chunking or option changes the ids
    assert tasks[0].task_id not in {t.task_id for t in planning.plan(_small())}
    res = execute.run_task(tasks[0])
    back = bench_tasks.TaskResult.from_dict(json.loads(json.dumps(res.to_dict())))
    assert back.task_id == res.task_id
    for m in res.metrics:
        assert np.array_equal(back.metrics[m], res.metrics[m], equal_nan=True)
    assert res.trajectory is not None
    assert back.trajectory is not None
    assert np.array_equal(back.trajectory.y, res.trajectory.y)
    assert np.array_equal(back.diverged, res.diverged)


def _peak_bytes(cfg: bench_settings.BenchConfig) -> int:
    tasks = planning.plan(cfg)
    execute.run_task(tasks[0])  # compile and warm every cache outside the trace
    tracemalloc.start()
    try:
        execute.run_serial(tasks)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_bench_memory_is_bounded_in_the_number_of_seeds() -> None:
    kw = {"horizon": 2.0}
    chunked_many = _peak_bytes(_small(seeds=tuple(range(48)), chunk_size=4, **kw))
    chunked_few = _peak_bytes(_small(seeds=tuple(range(8)), chunk_size=4, **kw))
    one_batch = _peak_bytes(_small(seeds=tuple(range(48)), chunk_size=48, **kw))
    # 6x the seeds at a fixed chunk: about the same peak (only the per-seed metric
    # values grow); the same seeds in one batch: several times the peak
    assert chunked_many < 1.5 * chunked_few, (chunked_many, chunked_few)
    assert one_batch > 4 * chunked_many, (one_batch, chunked_many)


def test_multisine_scenario_file_reports_every_component(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = scenarios.get("default")
    leader = LeaderConfig(
        kind="multisine", amplitudes=(0.3, 1.0), freqs=(2.0, 0.5), phases=(0.0, 0.0)
    )
    path = tmp_path / "multi.json"
    path.write_text(scenario_to_json(base.replace(name="multi", leader=leader)))
    out = tmp_path / "res"
    argv = ["bench", "--scenario", str(path), "--controllers", "pid", "--seeds", "0"]
    argv += ["--horizon", "4", "--out", str(out), "--no-figures", "--no-progress"]
    assert main(argv) == 0
    doc = _doc(out)
    assert doc["scenario"] == "multi"
    assert doc["scenario_source"] == str(path)
    assert {"phase_lag_deg@0.5", "phase_lag_deg@2", "amplitude_ratio@2"} <= set(
        doc["metrics"]
    )
    agents = doc["controllers"]["pid"]["agents"]
    for a in agents:  # the summary lag is the dominant (A = 1.0, 0.5 rad/s) one
        assert agents[a]["phase_lag_deg"] == agents[a]["phase_lag_deg@0.5"]
    md = (out / "results.md").read_text()
    assert "lag at 0.5 rad/s (deg)" in md
    assert "lag at 2 rad/s (deg)" in md
    assert "lag, dominant (deg)" in md


def _refuse_constant(name: str) -> float:
    raise ValueError(f"results.json holds the non-JSON literal {name}")


def test_results_json_is_strict_json_when_a_row_has_nan(tmp_path: Path) -> None:
    """A diverged row's NaN metrics are written as null, never as a NaN literal."""
    doc, rolls = pipeline.run(_small())
    agents = doc["controllers"]["pid"]["agents"]
    agents["follower_0"]["rms"]["mean"] = float("nan")
    agents["follower_1"]["rms"]["per_seed"][0] = float("inf")
    out = report.write(doc, rolls, tmp_path / "res", figures=False)
    text = (Path(out) / "results.json").read_text()
    strict = json.loads(text, parse_constant=_refuse_constant)
    written = strict["controllers"]["pid"]["agents"]
    assert written["follower_0"]["rms"]["mean"] is None
    assert written["follower_1"]["rms"]["per_seed"][0] is None
    assert written["follower_2"]["rms"]["mean"] == agents["follower_2"]["rms"]["mean"]


def test_every_row_carries_its_tuning_budget(bench_run: tuple[Path, str]) -> None:
    """results.json: a tuning record per row; the printed table: a tuning column."""
    from train.bench.tuning_info import NOT_RECORDED, SPECIFICATION, TUNING_FIELDS

    out, printed = bench_run
    doc = _doc(out)
    spec = doc["controllers"]["atcbaic"]["tuning"]
    assert list(spec) == list(TUNING_FIELDS)
    assert spec["method"] == SPECIFICATION
    assert spec["budget_env_s"] == 0
    hand = doc["controllers"]["pid"]["tuning"]  # --set pid.backlash_compensation
    assert "--set" in hand["method"]
    assert hand["budget_env_s"] == NOT_RECORDED
    head = printed.splitlines()[0]
    assert head.rstrip().endswith("| diverged | tuning |")
    first = [ln for ln in printed.splitlines() if ln.startswith("| atcbaic | RMS")]
    assert first
    assert first[0].rstrip().endswith(f"| {SPECIFICATION}, 0 env-s |")
