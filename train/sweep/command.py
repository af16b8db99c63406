"""``masenv sweep``: a grid of benchmark runs as one pool of tasks, on Ray.

A sweep is the Cartesian product of scenarios and controller-parameter values
(``--set NAME.FIELD=V1,V2,...``), every grid point a full ``masenv bench`` run
(every controller on every seed). Each point is planned by
:func:`train.bench.planning.plan` into the same
:class:`~train.bench.tasks.BenchTask` s the
serial bench runs, so the per-seed numbers of a sweep are the serial bench's, bit
for bit::

    plan = plan_sweep(cfg)                # every point validated, tasks deduplicated
    with RayEngine(RayOptions()) as eng:  # local Ray cluster (or address=...)
        outcome = run_sweep(plan, eng)    # store/<task_id>.npz per task, results/

The parts live in small modules: :mod:`train.sweep.grid` (values, axes, points,
plan), :mod:`train.sweep.store` (results store, code fingerprint),
:mod:`train.sweep.engines` (local and Ray engines, execution statistics) and
:mod:`train.sweep.report` (merged documents and summaries); this module runs them
in order and holds the command line.

Grid
    ``scenarios x axis_1 x axis_2 x ...`` in that order (the last axis varies
    fastest). An axis is one ``--set NAME.FIELD=VALUES`` option; ``VALUES`` is a
    comma list of Python literals and ranges (:func:`parse_values`). Tasks that do
    not depend on an axis (another controller's rows) have the same task id at
    every value of it and run once for all the points that share them.

Output directory ``OUT``::

    OUT/sweep.json              the latest plan: grid, points, task ids (atomic)
    OUT/store/<task_id>.npz     one finished task each (atomic), the results store
    OUT/results/                written atomically once every task is done:
        index.json              grid, points (directory, scenario, options, tasks),
                                the execution statistics of the run
        summary.md, summary.csv one row per (point, controller) / (…, agent, metric)
        <NNN>-<label>/          what ``masenv bench`` writes for that point:
                                results.json / .md / .csv (+ figures), manifest

Faults and restarts
    Every task is a pure function of its content, and its :attr:`task_id` is the
    SHA-256 of that content, so results are idempotent: a task is submitted once
    per run, Ray re-executes it on another worker if its worker process dies
    (``max_retries``), and only the one value Ray returns is written, to
    ``store/<task_id>.npz`` (atomically: temporary file and :func:`os.replace`). A
    rerun of an interrupted (or failed) sweep reads the store and runs only the
    tasks without a valid entry; an entry written by other code (a different
    :func:`code_fingerprint`: sources of ``masenv``, ``controllers``, ``agents``,
    the bench modules that run a task, NumPy/numba versions) is run again. The store
    is a content-addressed cache: a sweep that adds seeds (with the same chunk size)
    or grid values to an earlier one reuses the tasks they share.

Determinism
    Workers rebuild each task from its JSON form and check its id (same masenv
    version) and return their code fingerprint; a result from a worker running
    other code stops the sweep. Env b of a batch is bit-identical to a single env
    seeded alike (:mod:`train.bench.execute`), so which worker runs a task and in
    which order changes no number, only ``wall_s``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from train.bench import cli as bench_cli
from train.bench import settings as bench_settings
from train.bench.settings import BenchError
from train.bench.tasks import BenchTask, TaskResult
from train.common.outputs import figures_skip_reason, write_file_atomic
from train.sweep.engines import (
    DEFAULT_MAX_RETRIES,
    Engine,
    LocalEngine,
    RayEngine,
    RayOptions,
    SweepError,
    execution_stats,
    require_ray,
)
from train.sweep.grid import SweepConfig, SweepPlan, parse_axes, plan_sweep
from train.sweep.report import write_report
from train.sweep.store import (
    MARKER,
    STORE_DIR,
    ResultStore,
    TaskStats,
    check_out,
    code_fingerprint,
    locked,
)

__all__ = [
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "SweepOutcome",
    "add_arguments",
    "cli",
    "config_from_args",
    "run_sweep",
]

#: Exit code of an interrupted sweep (128 + SIGINT, the shell's convention).
EXIT_INTERRUPTED = 130
#: Exit code of a sweep stopped by a failed task.
EXIT_FAILED = 1


# --------------------------------------------------------------------- outcome
@dataclass(frozen=True, slots=True)
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    results : Path
        The merged results directory (``OUT/results``).
    ran : tuple of str
        Task ids run by this call, in the order they finished.
    reused : tuple of str
        Task ids read from the store.
    stale : int
        Store entries of planned tasks that were unreadable or from other code
        (run again).
    execution : dict
        Engine settings and execution statistics (:func:`execution_stats`).
    """

    results: Path
    ran: tuple[str, ...]
    reused: tuple[str, ...]
    stale: int
    execution: dict[str, Any]


# ------------------------------------------------------------------ orchestration
#: Progress callback: (tasks done, tasks total, the task just finished or None).
OnProgress = Callable[[int, int, "BenchTask | None"], None]


def run_sweep(
    plan: SweepPlan,
    engine: Engine,
    progress: OnProgress | None = None,
) -> SweepOutcome:
    """Run the tasks of ``plan`` that the store lacks, then write the results.

    Finished tasks are stored one by one as they arrive, so an interrupted call
    (``KeyboardInterrupt``) or a failed task (:class:`SweepError`) loses only the
    tasks in flight; calling again with the same plan runs only the rest.
    """
    cfg = plan.cfg
    out = check_out(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    with locked(out):
        write_file_atomic(out / MARKER, json.dumps(plan.to_dict(), indent=1) + "\n")
        store = ResultStore(out / STORE_DIR)
        fingerprint = code_fingerprint()
        results: dict[str, TaskResult] = {}
        stale = 0
        present = set(store.entries())
        for task in plan.tasks:
            entry = store.load(task.task_id) if task.task_id in present else None
            if entry is not None:
                results[task.task_id] = entry[0]
            elif task.task_id in present:
                stale += 1
        reused = tuple(results)
        todo = [t for t in plan.tasks if t.task_id not in results]
        total = len(plan.tasks)
        by_id = {t.task_id: t for t in todo}
        ran: list[str] = []
        done_stats: list[TaskStats] = []
        if progress is not None:
            progress(len(results), total, None)

        def on_done(result: TaskResult, stats: TaskStats) -> None:
            if stats.fingerprint != fingerprint:
                raise SweepError(
                    f"a worker (node {stats.node}, pid {stats.pid}) runs other code "
                    f"(fingerprint {stats.fingerprint}, driver {fingerprint}); "
                    "install the same checkout and versions on every node"
                )
            if result.task_id not in by_id or result.task_id in results:
                raise SweepError(f"unexpected or repeated result {result.task_id}")
            store.save(result, stats)
            results[result.task_id] = result
            ran.append(result.task_id)
            done_stats.append(stats)
            if progress is not None:
                progress(len(results), total, by_id[result.task_id])

        start, cpu = time.time(), time.process_time()
        engine.run(todo, on_done)
        end = time.time()
        execution = {
            **engine.describe(),
            "tasks_run": len(ran),
            "tasks_reused": len(reused),
            "tasks_stale": stale,
            "driver_cpu_s": time.process_time() - cpu,
            **execution_stats(done_stats, engine.slots, start, end),
        }
        path = write_report(plan, results, out, execution, cfg.figures)
    return SweepOutcome(path, tuple(ran), reused, stale, execution)


# --------------------------------------------------------------------------- CLI
class _Progress:
    """One bar over all tasks (tqdm if installed, else a line every 10 %)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._bar: Any = None
        self._next = 0.0
        self._start = time.perf_counter()
        self._first = 0

    def __call__(self, done: int, total: int, task: BenchTask | None) -> None:
        if not self.enabled:
            return
        if task is None:  # the start: `done` tasks come from the store
            self._first = done
            try:
                from tqdm import tqdm

                self._bar = tqdm(
                    total=total,
                    initial=done,
                    unit="task",
                    file=sys.stderr,
                    desc="sweep",
                )
            except ImportError:
                self._bar = None
            return
        if self._bar is not None:
            self._bar.set_postfix_str(task.controller, refresh=False)
            self._bar.update(1)
        elif done / total >= self._next or done == total:
            self._next = done / total + 0.1
            rate = (done - self._first) / max(time.perf_counter() - self._start, 1e-9)
            eta = (total - done) / rate if rate > 0 else math.inf
            print(f"sweep: {done}/{total} tasks, ETA {eta:.0f} s", file=sys.stderr)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of ``masenv sweep``."""
    parser.add_argument(
        "--scenarios",
        default="default",
        help="comma list of registered scenario names and scenario JSON files",
    )
    parser.add_argument(
        "--controllers",
        default=",".join(bench_settings.DEFAULT_CONTROLLERS),
        help="comma list run at every grid point (default: the five scripted "
        "controllers; ppo / ppo-residual use the shipped or --policy bundles)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME.FIELD=VALUES",
        help="a grid axis over one controller parameter: a comma list of values "
        "and ranges, e.g. atcbaic.iota=0.01,0.02,0.05, atcbaic.c=linspace(2,6,5), "
        "atcbaic.iota=geomspace(0.005,0.08,5), atcbaic.rbf_nodes=range(5,13,2), "
        "pid.kp=(8,8,4,2),(4,4,2,1) (repeatable; the grid is the product)",
    )
    parser.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="PATH",
        help="trained policy bundle for the ppo / ppo-residual row at every point",
    )
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument(
        "--seeds", default=None, help="seeds '7', '1,3,7' or '100-199' (default: 0-4)"
    )
    seeds.add_argument("--num-seeds", type=int, default=None, metavar="K")
    parser.add_argument("--horizon", type=float, default=40.0, help="seconds")
    parser.add_argument(
        "--chunk-size",
        type=int,
        default=bench_settings.DEFAULT_CHUNK,
        help=f"seeds per task (default {bench_settings.DEFAULT_CHUNK}); results do not "
        "depend on it, stored tasks are reused only at the same chunk size",
    )
    parser.add_argument(
        "--out",
        default="out/sweep",
        help="sweep directory: store/ (finished tasks) and results/; rerunning into "
        "the same directory resumes",
    )
    parser.add_argument(
        "--engine",
        choices=("ray", "local"),
        default="ray",
        help="ray: tasks on a Ray cluster (default); local: in this process",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="join this Ray cluster ('auto' on a cluster node, HOST:PORT, "
        "ray://HOST:PORT); default: start a local one",
    )
    parser.add_argument(
        "--num-cpus",
        type=int,
        default=None,
        help="CPUs of the local Ray cluster (default: every core)",
    )
    parser.add_argument(
        "--num-workers",
        type=int,
        default=None,
        help="tasks running at once (default: every CPU of the cluster)",
    )
    parser.add_argument(
        "--max-retries",
        type=int,
        default=DEFAULT_MAX_RETRIES,
        help="re-executions of a task whose worker died (default "
        f"{DEFAULT_MAX_RETRIES})",
    )
    parser.add_argument(
        "--figures", action="store_true", help="draw every point's bench figures"
    )
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print the grid and how many tasks are stored, run nothing",
    )


def config_from_args(args: argparse.Namespace) -> tuple[SweepConfig, RayOptions | None]:
    """A checked :class:`SweepConfig` (and the Ray options) from CLI arguments."""
    seeds, seeds_text = bench_cli.seeds_from_args(args)
    policies = bench_cli.policy_args(args.policy)
    listed = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    unused = sorted(set(policies) - set(listed))
    if unused:
        raise BenchError(
            f"bundles for {unused}, which are not swept (add them to --controllers)",
            "--policy",
        )
    axes = parse_axes(args.set)
    scenario_list = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    command = " ".join(
        [
            "masenv sweep",
            f"--scenarios {shlex.quote(','.join(scenario_list))}",
            f"--controllers {','.join(listed)}",
            seeds_text,
            f"--horizon {args.horizon:g}",
            f"--chunk-size {args.chunk_size}",
            *(f"--set {shlex.quote(item)}" for item in args.set),
            *(f"--policy {shlex.quote(p)}" for p in args.policy),
        ]
    )
    cfg = SweepConfig(
        scenarios=scenario_list,
        controllers=listed,
        axes=axes,
        seeds=seeds,
        seeds_text=seeds_text,
        horizon=args.horizon,
        chunk_size=args.chunk_size,
        policies=policies,
        out=args.out,
        figures=args.figures,
        command=command,
    )
    check_out(cfg.out)
    options = None
    if args.engine == "ray":
        options = RayOptions(
            address=args.address,
            num_cpus=args.num_cpus,
            num_workers=args.num_workers,
            max_retries=args.max_retries,
        )
        require_ray()
    elif any(v is not None for v in (args.address, args.num_cpus, args.num_workers)):
        raise BenchError(
            "--address / --num-cpus / --num-workers configure the ray engine",
            "--engine",
        )
    return cfg, options


def _tasks(n: int) -> str:
    return f"{n} task" if n == 1 else f"{n} tasks"


def _stored(plan: SweepPlan) -> int:
    """Planned tasks with a valid store entry."""
    store = ResultStore(Path(plan.cfg.out).expanduser() / STORE_DIR)
    present = set(store.entries())
    return sum(1 for t in plan.tasks if t.task_id in present and store.valid(t.task_id))


def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv sweep``.

    Every input (grid values, every point's scenario, controllers, options,
    policy bundles, the output directory, the Ray extra) is checked before Ray
    starts. Exit codes: 0 done, 1 a task failed (finished tasks stay stored),
    2 bad input, 130 interrupted (rerun the same command to resume).
    """
    cfg, ray_options = config_from_args(args)
    plan = plan_sweep(cfg)
    if cfg.figures and (reason := figures_skip_reason()) is not None:
        print(f"masenv sweep: figures skipped: {reason}", file=sys.stderr)
        cfg = dataclasses.replace(cfg, figures=False)
        plan = dataclasses.replace(plan, cfg=cfg)
    refs = sum(len(ids) for ids in plan.point_tasks)
    stored = _stored(plan)
    print(
        f"masenv sweep: {len(plan.points)} points x {len(cfg.controllers)} "
        f"controllers x {len(cfg.seeds)} seeds = {refs} tasks of <= "
        f"{cfg.chunk_size} seeds ({len(plan.tasks)} distinct, {stored} stored)",
        file=sys.stderr,
    )
    if args.dry_run:
        for point, ids in zip(plan.points, plan.point_tasks, strict=True):
            print(f"{point.dirname}: {len(ids)} tasks")
        return 0
    bar = _Progress(not args.no_progress)
    engine: Any = LocalEngine()
    if ray_options is not None and stored < len(plan.tasks):  # no Ray for nothing
        engine = RayEngine(ray_options)
    begin = time.perf_counter()
    try:
        with engine:
            outcome = run_sweep(plan, engine, bar)
    except KeyboardInterrupt:
        bar.close()
        print(
            f"masenv sweep: interrupted; {_stored(plan)} of {len(plan.tasks)} tasks "
            f"are stored in {Path(cfg.out) / STORE_DIR}; rerun the same command to "
            "resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except SweepError as exc:
        bar.close()
        print(
            f"masenv sweep: error: {exc}\n{_stored(plan)} of {len(plan.tasks)} "
            "tasks are stored; rerun to resume",
            file=sys.stderr,
        )
        return EXIT_FAILED
    bar.close()
    ex = outcome.execution
    table = (Path(outcome.results) / "summary.md").read_text()
    print(table)
    print(
        f"{_tasks(len(outcome.ran))} run on {ex['engine']} ({ex['slots']} at once), "
        f"{len(outcome.reused)} from the store"
        + (f", {outcome.stale} stale entries rerun" if outcome.stale else "")
        + (
            f"; utilisation {100 * ex['utilisation']:.1f} %"
            if ex["utilisation"] is not None
            else ""
        )
        + f"; {time.perf_counter() - begin:.1f} s; results in {outcome.results}"
    )
    return 0


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m train.sweep.command")
    add_arguments(_parser)
    raise SystemExit(cli(_parser.parse_args()))
