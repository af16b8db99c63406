"""Scaling figures of ``masenv sweep`` on a local Ray cluster.

Two measurements, both through the real sweep path
(:func:`train.sweep.command.run_sweep`
with :class:`~train.sweep.engines.RayEngine`, store and report written to a
temporary directory)::

    python -m train.sweep.scaling workers --workers 1,2 --rounds 3
    python -m train.sweep.scaling workers --workers 1,2 --rounds 3 --cold
    python -m train.sweep.scaling task-size --chunks 1,4,16 --horizons 5,40

``workers``
    The same grid at each worker count, rounds interleaved (1, 2, 1, 2, ...),
    each run on a fresh local cluster of that many CPUs whose workers were
    warmed first (numba's cache loaded, so the figures compare steady
    scheduling, not process start; ``--cold`` skips the warm-up, so each worker's
    first task also pays its process start and loading the kernels from disk).
    Per run: the makespan (driver wall time from
    the first submission to the last result), the sum of the tasks' wall and
    CPU times inside the workers, utilisation and overhead
    (:func:`train.sweep.engines.execution_stats`).

    The wall-time speedup ``M_1 / M_W`` is what a quiet machine shows; on a
    shared machine other jobs stretch every wall time. The *load-corrected*
    speedup rescales each makespan by the tasks' CPU/wall ratio (the share of
    the wall time the tasks actually got a core)::

        M*_W = M_W * C_W / T_W,   S*_W = M*_1 / M*_W = W (C_1 / C_W) (U_W / U_1)

    with ``C`` the summed task CPU time, ``T`` the summed task wall time and
    ``U = T / (W M)`` the utilisation: it keeps the costs the sweep itself causes
    (scheduling gaps, idle workers in the last wave, two workers slowing each
    other through shared caches, which raises ``C_W``) and removes the time
    other processes took the cores away.

``task-size``
    On one warm cluster, grids of ``--tasks`` equal tasks per (seeds per task,
    horizon): the overhead ``1 - U`` (everything that is not a task running
    while the sweep runs) and its steady-state part, the gap between two tasks
    of one worker. The smallest task size whose overhead stays below 5 % is
    reported.

Both print a Markdown table and write the raw numbers as JSON (``--json``).
Numbers taken on a shared machine are noisy: the load average is recorded with
each run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from train.bench import settings as bench_settings
from train.common.outputs import write_file_atomic
from train.sweep.command import run_sweep
from train.sweep.engines import RayEngine, RayOptions, require_ray
from train.sweep.grid import SweepConfig, SweepPlan, plan_sweep

__all__ = ["main", "measure_task_sizes", "measure_workers"]

#: Overhead bound of the task-size question (at most 5 % of the wall time).
OVERHEAD_TARGET = 0.05


@contextlib.contextmanager
def _cluster(num_cpus: int, warm: bool = True) -> Iterator[None]:
    """A fresh local Ray cluster of ``num_cpus`` CPUs, warmed (every worker has
    imported masenv and loaded the compiled kernels) unless ``warm`` is False:
    then the first task of each worker pays its process start and the load of
    the kernels from numba's on-disk cache (a cold worker; nothing is compiled
    when the cache is warm, ``tests/ray/test_sweep.py`` counts it)."""
    ray = require_ray()
    if ray.is_initialized():
        ray.shutdown()
    ray.init(
        num_cpus=num_cpus,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
    )
    try:
        with tempfile.TemporaryDirectory() as tmp:
            if not warm:
                yield
                return
            warm_plan = _plan(
                Path(tmp) / "warm",
                scenarios=("default",),
                controllers=bench_settings.DEFAULT_CONTROLLERS,
                seeds=tuple(range(num_cpus)),
                chunk_size=1,
                horizon=0.2,
            )
            with RayEngine(RayOptions()) as engine:
                run_sweep(warm_plan, engine)
        yield
    finally:
        ray.shutdown()


def _plan(out: Path, **kw: Any) -> SweepPlan:
    return plan_sweep(SweepConfig(out=str(out), **kw))


def _tree_cpu() -> dict[int, float]:
    """CPU seconds (user + system) of this process and all its descendants.

    Linux only (reads ``/proc``): a local Ray cluster's GCS, raylet and workers
    are all descendants of the driver that started it. Empty where ``/proc`` is
    missing.
    """
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # exited meanwhile, or no /proc
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm)"
        pid = int(entry.name)
        parent[pid] = int(fields[1])
        cpu[pid] = (int(fields[11]) + int(fields[12])) / tick
    mine = {os.getpid()}
    grew = True
    while grew:
        new = {p for p, pp in parent.items() if pp in mine and p not in mine}
        mine |= new
        grew = bool(new)
    return {p: cpu[p] for p in mine if p in cpu}


def _timed_run(plan: SweepPlan, num_workers: int | None = None) -> dict[str, Any]:
    """One sweep on the running cluster: execution stats, end-to-end time and the
    CPU time of the driver and the whole local cluster over the run."""
    load = os.getloadavg()[0]
    before = _tree_cpu()
    begin = time.perf_counter()
    with RayEngine(RayOptions(num_workers=num_workers)) as engine:
        outcome = run_sweep(plan, engine)
    ex = dict(outcome.execution)
    ex["end_to_end_s"] = time.perf_counter() - begin  # + store scan and report
    after = _tree_cpu()
    # processes alive at both ends (the warm workers, GCS, raylet, the driver)
    ex["cluster_cpu_s"] = sum(after[p] - before[p] for p in after if p in before)
    ex["infra_cpu_s"] = ex["cluster_cpu_s"] - ex["task_cpu_s"]
    ex["load_before"] = load
    ex["load_after"] = os.getloadavg()[0]
    return ex


def measure_workers(
    workers: Sequence[int], rounds: int, grid: dict[str, Any], cold: bool = False
) -> list[dict[str, Any]]:
    """Interleaved runs of one grid at each worker count (see module docstring);
    ``cold``: the workers are not warmed first."""
    runs = []
    for r in range(rounds):
        for w in workers:
            with _cluster(w, warm=not cold), tempfile.TemporaryDirectory() as tmp:
                plan = _plan(Path(tmp) / "out", **grid)
                ex = _timed_run(plan)
            ex["round"], ex["workers"] = r, w
            runs.append(ex)
            print(
                f"round {r} workers {w}: makespan {ex['makespan_s']:.1f} s, "
                f"task cpu {ex['task_cpu_s']:.1f} s, utilisation "
                f"{ex['utilisation']:.3f}, load {ex['load_before']:.1f}",
                file=sys.stderr,
            )
    return runs


def summarize_workers(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Medians over rounds per worker count, speedups against the smallest."""
    counts = sorted({r["workers"] for r in runs})
    rows = []
    for w in counts:
        mine = [r for r in runs if r["workers"] == w]

        def med(key: str, mine: list[dict[str, Any]] = mine) -> float:
            return statistics.median(r[key] for r in mine)

        makespan = med("makespan_s")
        corrected = statistics.median(
            r["makespan_s"] * r["task_cpu_s"] / r["task_wall_s"] for r in mine
        )
        rows.append(
            {
                "workers": w,
                "runs": len(mine),
                "tasks": mine[0]["tasks"],
                "makespan_s": makespan,
                "makespan_min_s": min(r["makespan_s"] for r in mine),
                "makespan_max_s": max(r["makespan_s"] for r in mine),
                "end_to_end_s": med("end_to_end_s"),
                "task_cpu_s": med("task_cpu_s"),
                "task_wall_s": med("task_wall_s"),
                "utilisation": med("utilisation"),
                "gap_overhead": med("gap_overhead"),
                "gap_ms_median": med("gap_ms_median"),
                "corrected_makespan_s": corrected,
                "infra_cpu_s": med("infra_cpu_s"),
                "infra_share": statistics.median(
                    r["infra_cpu_s"] / r["cluster_cpu_s"] for r in mine
                ),
                "load": med("load_before"),
            }
        )
    base = rows[0]
    for row in rows:
        row["speedup"] = base["makespan_s"] / row["makespan_s"]
        row["speedup_load_corrected"] = (
            base["corrected_makespan_s"] / row["corrected_makespan_s"]
        )
    return rows


def workers_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The worker-count table."""
    head = (
        "| workers | tasks | makespan (s), median [min, max] | speedup | "
        "task CPU (s) | utilisation | gap overhead | driver + Ray CPU | "
        "load-corrected speedup | load avg |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['workers']} | {r['tasks']} | {r['makespan_s']:.1f} "
            f"[{r['makespan_min_s']:.1f}, {r['makespan_max_s']:.1f}] | "
            f"{r['speedup']:.2f}x | {r['task_cpu_s']:.1f} | "
            f"{100 * r['utilisation']:.1f} % | {100 * r['gap_overhead']:.2f} % | "
            f"{r['infra_cpu_s']:.1f} s ({100 * r['infra_share']:.1f} %) | "
            f"{r['speedup_load_corrected']:.2f}x | {r['load']:.1f} |"
        )
    return "\n".join(lines)


def measure_task_sizes(
    chunks: Sequence[int],
    horizons: Sequence[float],
    tasks: int,
    workers: int,
    controller: str,
) -> list[dict[str, Any]]:
    """Overhead per task size on one warm cluster (see module docstring)."""
    rows = []
    with _cluster(workers):
        for horizon in horizons:
            for chunk in chunks:
                with tempfile.TemporaryDirectory() as tmp:
                    plan = _plan(
                        Path(tmp) / "out",
                        scenarios=("default",),
                        controllers=(controller,),
                        seeds=tuple(range(tasks * chunk)),
                        chunk_size=chunk,
                        horizon=horizon,
                    )
                    ex = _timed_run(plan)
                ex["seeds_per_task"], ex["horizon"] = chunk, horizon
                rows.append(ex)
                print(
                    f"chunk {chunk} horizon {horizon:g}: task "
                    f"{ex['task_wall_s_median'] * 1e3:.0f} ms, overhead "
                    f"{100 * ex['overhead']:.1f} %, gap {ex['gap_ms_median']:.1f} ms",
                    file=sys.stderr,
                )
    return rows


def task_size_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The task-size table."""
    lines = [
        "| seeds per task | horizon (s) | task wall, median (ms) | task CPU, "
        "mean (ms) | overhead 1-U | gap overhead | gap, median (ms) | "
        "driver + Ray CPU per task (ms) | load avg |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seeds_per_task']} | {r['horizon']:g} | "
            f"{1e3 * r['task_wall_s_median']:.0f} | "
            f"{1e3 * r['task_cpu_s'] / r['tasks']:.0f} | "
            f"{100 * r['overhead']:.1f} % | {100 * r['gap_overhead']:.2f} % | "
            f"{r['gap_ms_median']:.1f} | {1e3 * r['infra_cpu_s'] / r['tasks']:.1f} | "
            f"{r['load_before']:.1f} |"
        )
    ok = [r for r in rows if r["overhead"] < OVERHEAD_TARGET]
    if ok:
        best = min(ok, key=lambda r: r["task_wall_s_median"])
        lines.append(
            f"\nSmallest task with overhead < {100 * OVERHEAD_TARGET:.0f} %: "
            f"{best['seeds_per_task']} seeds x {best['horizon']:g} s "
            f"({1e3 * best['task_wall_s_median']:.0f} ms per task)."
        )
    return "\n".join(lines)


def _ints(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s.strip()]


def _floats(text: str) -> list[float]:
    return [float(s) for s in text.split(",") if s.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``workers`` or ``task-size`` (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m train.sweep.scaling")
    sub = parser.add_subparsers(dest="study", required=True)
    w = sub.add_parser("workers", help="sweep wall time at each worker count")
    w.add_argument("--workers", type=_ints, default=[1, 2])
    w.add_argument("--rounds", type=int, default=3)
    w.add_argument(
        "--cold",
        action="store_true",
        help="do not warm the workers first (each pays its start and cache load)",
    )
    w.add_argument("--scenarios", default="default,comm-delay")
    w.add_argument(
        "--controllers", default=",".join(bench_settings.DEFAULT_CONTROLLERS)
    )
    w.add_argument("--num-seeds", type=int, default=32)
    w.add_argument("--chunk-size", type=int, default=bench_settings.DEFAULT_CHUNK)
    w.add_argument("--horizon", type=float, default=40.0)
    t = sub.add_parser("task-size", help="scheduling overhead per task size")
    t.add_argument("--chunks", type=_ints, default=[1, 2, 4, 8, 16])
    t.add_argument("--horizons", type=_floats, default=[5.0, 10.0, 40.0])
    t.add_argument("--tasks", type=int, default=16, help="tasks per configuration")
    t.add_argument("--workers", type=int, default=2)
    t.add_argument("--controller", default="atcbaic")
    for p in (w, t):
        p.add_argument("--json", default=None, help="write the raw numbers here")
    args = parser.parse_args(argv)
    if args.study == "workers":
        grid = {
            "scenarios": tuple(args.scenarios.split(",")),
            "controllers": tuple(args.controllers.split(",")),
            "seeds": tuple(range(args.num_seeds)),
            "chunk_size": args.chunk_size,
            "horizon": args.horizon,
        }
        runs = measure_workers(args.workers, args.rounds, grid, cold=args.cold)
        rows = summarize_workers(runs)
        print(workers_markdown(rows))
        result: dict[str, Any] = {"grid": grid, "runs": runs, "summary": rows}
    else:
        runs = measure_task_sizes(
            args.chunks, args.horizons, args.tasks, args.workers, args.controller
        )
        print(task_size_markdown(runs))
        result = {"runs": runs}
    result["machine"] = f"{os.cpu_count()} cores"
    if args.json:
        write_file_atomic(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
