"""The scaling harness's summaries (``train/sweep/scaling.py``) on known runs.

The measurements themselves need a Ray cluster and minutes of CPU; what is
checked here is the arithmetic that turns runs into the published figures.
"""

from __future__ import annotations

from typing import Any

import pytest

from train.sweep import scaling
from train.sweep.scaling import summarize_workers, task_size_markdown


def _run(workers: int, makespan: float, cpu: float, wall: float) -> dict[str, Any]:
    return {
        "workers": workers,
        "tasks": 20,
        "makespan_s": makespan,
        "end_to_end_s": makespan + 1.0,
        "task_cpu_s": cpu,
        "task_wall_s": wall,
        "utilisation": wall / (workers * makespan),
        "gap_overhead": 0.01,
        "gap_ms_median": 5.0,
        "infra_cpu_s": 1.0,
        "cluster_cpu_s": cpu + 1.0,
        "load_before": 3.0,
    }


def test_load_corrected_speedup_removes_time_other_jobs_took() -> None:
    # 1 worker on a quiet core: 10 s of tasks, all of it CPU.
    # 2 workers sharing the cores with other jobs: every task got half a core,
    # so the tasks' wall time doubled (20 s) and the makespan did not improve.
    runs = [_run(1, 10.0, 10.0, 10.0), _run(2, 10.0, 10.0, 20.0)]
    one, two = summarize_workers(runs)
    assert one["speedup"] == pytest.approx(1.0)
    assert two["speedup"] == pytest.approx(1.0)  # wall clock: no gain seen
    # M* = M C / T: 10 s at one worker, 5 s at two, i.e. two full cores
    assert two["corrected_makespan_s"] == pytest.approx(5.0)
    assert two["speedup_load_corrected"] == pytest.approx(2.0)
    # tasks costing more CPU at two workers (shared caches) lower it
    slower = summarize_workers([_run(1, 10.0, 10.0, 10.0), _run(2, 10.0, 11.0, 20.0)])
    assert slower[1]["speedup_load_corrected"] == pytest.approx(10.0 / 5.5)


def test_rounds_are_summarised_by_their_median() -> None:
    runs = [_run(1, m, 10.0, 10.0) for m in (10.0, 30.0, 11.0)]
    (row,) = summarize_workers(runs)
    assert row["runs"] == 3
    assert row["makespan_s"] == 11.0
    assert (row["makespan_min_s"], row["makespan_max_s"]) == (10.0, 30.0)


def test_task_size_table_names_the_smallest_task_under_the_bound() -> None:
    def row(chunk: int, horizon: float, wall: float, overhead: float) -> dict:
        return {
            "seeds_per_task": chunk,
            "horizon": horizon,
            "task_wall_s_median": wall,
            "task_cpu_s": 16 * wall,
            "tasks": 16,
            "overhead": overhead,
            "gap_overhead": overhead / 2,
            "gap_ms_median": 6.0,
            "infra_cpu_s": 0.1,
            "load_before": 3.0,
        }

    rows = [
        row(1, 5.0, 0.03, 0.20),
        row(8, 5.0, 0.28, 0.042),
        row(1, 40.0, 0.29, 0.056),  # bigger than the first but over 5 %
        row(16, 40.0, 4.6, 0.009),
    ]
    text = task_size_markdown(rows)
    lines = text.splitlines()
    assert sum(line.startswith("| ") for line in lines) == len(rows) + 1  # + header
    assert text.endswith(
        "Smallest task with overhead < 5 %: 8 seeds x 5 s (280 ms per task)."
    )
    assert "Smallest" not in task_size_markdown(rows[:1])


class _FakeRay:
    """The three calls of ``ray`` that ``_cluster`` makes, recorded."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def is_initialized(self) -> bool:
        return False

    def init(self, **kwargs: object) -> None:
        self.calls.append("init")

    def shutdown(self) -> None:
        self.calls.append("shutdown")


class _FakeEngine:
    def __init__(self, options: object) -> None:
        del options

    def __enter__(self) -> _FakeEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        return None


@pytest.mark.parametrize("warm", [True, False])
def test_a_cold_cluster_skips_the_warm_up_sweep(
    warm: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = _FakeRay()
    swept: list[object] = []
    monkeypatch.setattr(scaling, "require_ray", lambda: fake)
    monkeypatch.setattr(scaling, "RayEngine", _FakeEngine)
    monkeypatch.setattr(scaling, "run_sweep", lambda plan, engine: swept.append(plan))
    with scaling._cluster(2, warm=warm):
        assert fake.calls == ["init"]
        assert len(swept) == (1 if warm else 0)
    assert fake.calls == ["init", "shutdown"]
