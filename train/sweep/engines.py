"""Engines of a sweep: tasks in this process or as Ray tasks on a cluster.

An engine runs :class:`~train.bench.tasks.BenchTask` s and hands every result to a
callback in the driver as it arrives (which stores it). :func:`execute` is what a
worker runs: it rebuilds the task from its JSON form (checking its id), runs
:func:`train.bench.execute.run_task` and returns the result with its
:class:`~train.sweep.store.TaskStats`. :class:`RayEngine` submits one Ray task
per BenchTask (one CPU each, ``max_retries`` re-executions when the worker
process dies, none for exceptions, which are deterministic) and keeps a bounded
number in flight. :func:`execution_stats` measures utilisation and scheduling
overhead from the workers' own clocks.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from masenv.simulator import jitcache
from masenv.simulator.validation import check_int
from train.bench import execute as bench_execute
from train.bench.settings import BenchError
from train.bench.tasks import BenchTask, TaskResult
from train.sweep.store import TaskStats, code_fingerprint

__all__ = [
    "DEFAULT_MAX_RETRIES",
    "Engine",
    "LocalEngine",
    "RayEngine",
    "RayOptions",
    "SweepError",
    "execute",
    "execution_stats",
    "require_ray",
]

#: Ray's default number of re-executions of a task whose worker died.
DEFAULT_MAX_RETRIES = 3


class SweepError(RuntimeError):
    """A sweep stopped by a failed task or an inconsistent worker (not bad input)."""


# --------------------------------------------------------------------- execution
def _node_id() -> str:
    try:
        import ray

        if ray.is_initialized():
            return str(ray.get_runtime_context().get_node_id())
    except ImportError:
        pass
    return "local"


def execute(task_data: Mapping[str, Any]) -> tuple[TaskResult, TaskStats]:
    """Run one task from its JSON form (what a worker runs).

    The task is rebuilt with :meth:`BenchTask.from_dict`, which checks its id
    against its content (a worker with another masenv version fails here).
    """
    start, cpu = time.time(), time.process_time()
    compiles = jitcache.compile_count()
    task = BenchTask.from_dict(task_data)
    result = bench_execute.run_task(task)
    stats = TaskStats(
        task_id=task.task_id,
        start=start,
        end=time.time(),
        cpu_s=time.process_time() - cpu,
        pid=os.getpid(),
        node=_node_id(),
        fingerprint=code_fingerprint(),
        compiles=jitcache.compile_count() - compiles,
    )
    return result, stats


#: Called by an engine for every finished task, in the driver.
OnDone = Callable[[TaskResult, TaskStats], None]


class Engine(Protocol):
    """Runs tasks and reports each result as it arrives.

    ``slots`` is the number of tasks it runs at once (after entering it).
    """

    name: str
    slots: int

    def run(self, tasks: Sequence[BenchTask], on_done: OnDone) -> None:
        """Run every task once; call ``on_done`` in this process per result."""
        ...

    def describe(self) -> dict[str, Any]:
        """Engine settings for ``index.json``."""
        ...


class LocalEngine:
    """Every task in this process, one after the other (no Ray needed)."""

    name = "local"
    slots = 1

    def __enter__(self) -> LocalEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, tasks: Sequence[BenchTask], on_done: OnDone) -> None:
        """Run the tasks in order; a task that raises stops with :class:`SweepError`."""
        for task in tasks:
            try:
                result, stats = execute(task.to_dict())
            except Exception as exc:
                raise _failed(task, exc) from exc
            on_done(result, stats)

    def describe(self) -> dict[str, Any]:
        """Engine settings."""
        return {"engine": self.name, "slots": self.slots}


@dataclass(frozen=True, slots=True, kw_only=True)
class RayOptions:
    """How the Ray engine connects and how many tasks it runs at once.

    Attributes
    ----------
    address : str or None
        Ray cluster to join (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``); ``None``
        starts a local cluster (or joins ``RAY_ADDRESS`` if that is set, as
        :func:`ray.init` does).
    num_cpus : int or None
        CPUs of the local cluster (default: every core); only without ``address``.
    num_workers : int or None
        Tasks running at once (default: every CPU of the cluster). Below the
        cluster's CPUs the engine keeps exactly this many tasks in flight; at or
        above, twice as many are queued so that a worker never waits for the
        driver.
    max_retries : int
        Re-executions of a task whose worker process died (Ray ``max_retries``);
        exceptions raised by a task are not retried (they are deterministic).
    """

    address: str | None = None
    num_cpus: int | None = None
    num_workers: int | None = None
    max_retries: int = DEFAULT_MAX_RETRIES

    def __post_init__(self) -> None:
        if self.address is not None and not str(self.address).strip():
            raise BenchError("RayOptions.address: must not be empty", "--address")
        if self.num_cpus is not None:
            if self.address is not None:
                raise BenchError(
                    "RayOptions.num_cpus: sets the size of a local cluster; a joined "
                    "cluster (--address) has its own",
                    "--num-cpus",
                )
            _positive(self.num_cpus, "RayOptions.num_cpus", "--num-cpus")
        if self.num_workers is not None:
            _positive(self.num_workers, "RayOptions.num_workers", "--num-workers")
        try:
            check_int(self.max_retries, "RayOptions.max_retries", 0, 100)
        except (TypeError, ValueError) as exc:
            raise BenchError(str(exc), "--max-retries") from None


def _positive(value: Any, name: str, option: str) -> None:
    try:
        check_int(value, name, 1, 4096)
    except (TypeError, ValueError) as exc:
        raise BenchError(str(exc), option) from None


def require_ray() -> Any:
    """Import Ray, or raise a :class:`BenchError` naming the extra."""
    try:
        import ray
    except ImportError:
        raise BenchError(
            "the ray engine needs the 'ray' extra (pip install -c constraints.txt "
            "-e '.[ray]'); --engine local runs the sweep in this process",
            "--engine",
        ) from None
    return ray


class RayEngine:
    """Tasks as Ray tasks (one CPU each) on a local or joined cluster.

    Use as a context manager: entering starts (or joins) Ray, leaving cancels
    the tasks still in flight and shuts down a cluster this engine started. A
    task whose worker dies is re-executed by Ray up to ``max_retries`` times; a
    task that raises stops the sweep (:class:`SweepError`) after the results
    already received are stored.
    """

    name = "ray"

    def __init__(self, options: RayOptions) -> None:
        self.options = options
        self.slots = 0
        self.cluster_cpus = 0
        self._ray: Any = None
        self._started = False
        self._inflight: dict[Any, BenchTask] = {}

    def __enter__(self) -> RayEngine:
        ray = self._ray = require_ray()
        opts = self.options
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {
                "address": opts.address,
                "include_dashboard": False,
                "log_to_driver": False,
                "configure_logging": False,
            }
            if opts.num_cpus is not None:
                kwargs["num_cpus"] = opts.num_cpus
            try:
                ray.init(**kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = opts.address or os.environ.get("RAY_ADDRESS")
                what = f"join the Ray cluster at {where}" if where else "start Ray"
                lines = [s for s in str(exc).splitlines() if s.strip()]
                raise BenchError(
                    f"could not {what}: {type(exc).__name__}: "
                    f"{lines[0] if lines else ''}",
                    "--address" if where else "--engine",
                ) from None
            self._started = True
        self.cluster_cpus = int(ray.cluster_resources().get("CPU", 0))
        if self.cluster_cpus < 1:
            self.__exit__(None, None, None)
            raise SweepError("the Ray cluster has no CPU to run tasks on")
        self.slots = min(opts.num_workers or self.cluster_cpus, self.cluster_cpus)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None = None,
        exc: BaseException | None = None,
        tb: TracebackType | None = None,
    ) -> None:
        ray = self._ray
        if ray is None:
            return
        for ref in list(self._inflight):
            with contextlib.suppress(Exception):
                ray.cancel(ref)
        self._inflight.clear()
        if self._started:
            ray.shutdown()
            self._started = False

    @property
    def window(self) -> int:
        """Tasks kept in flight (submitted, not yet received)."""
        if self.slots < self.cluster_cpus:
            return self.slots  # the window is the concurrency limit
        return 2 * self.slots  # Ray's CPU accounting limits: one queued per worker

    def describe(self) -> dict[str, Any]:
        """Engine settings."""
        return {
            "engine": self.name,
            "address": self.options.address,
            "cluster_cpus": self.cluster_cpus,
            "slots": self.slots,
            "window": self.window,
            "max_retries": self.options.max_retries,
        }

    def run(self, tasks: Sequence[BenchTask], on_done: OnDone) -> None:
        """Submit the tasks (at most :attr:`window` in flight) and collect them."""
        ray = self._ray
        if ray is None:
            raise RuntimeError("RayEngine.run: use the engine as a context manager")
        remote = ray.remote(
            num_cpus=1, max_retries=self.options.max_retries, retry_exceptions=False
        )(execute)
        queue = list(reversed(tasks))
        inflight = self._inflight
        while queue or inflight:
            while queue and len(inflight) < self.window:
                task = queue.pop()
                ref = remote.options(name=f"masenv-sweep:{task.task_id}").remote(
                    task.to_dict()
                )
                inflight[ref] = task
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
            for ref in ready:
                task = inflight.pop(ref)
                try:
                    result, stats = ray.get(ref)
                except Exception as exc:  # RayTaskError, WorkerCrashedError, OOM...
                    raise _failed(task, exc) from exc
                on_done(result, stats)


def _failed(task: BenchTask, exc: BaseException) -> SweepError:
    """The error of a failed task: its id, row and seeds, and the cause's last line
    (Ray's task errors carry the worker's traceback before it)."""
    lines = [s for s in str(exc).splitlines() if s.strip()]
    return SweepError(
        f"task {task.task_id} ({task.controller}, seeds {task.seeds[0]}.."
        f"{task.seeds[-1]}) failed: {type(exc).__name__}: "
        f"{lines[-1] if lines else ''}"
    )


def execution_stats(
    stats: Sequence[TaskStats], slots: int, start: float, end: float
) -> dict[str, Any]:
    """Utilisation and scheduling overhead of the tasks run by one sweep call.

    * ``utilisation`` = sum of task wall times inside the workers /
      (``slots`` x the driver's wall time from the first submission to the last
      result); ``overhead`` = 1 - utilisation: everything that is not a task
      running (worker start, dispatch, result transfer, the last wave's idle
      workers);
    * ``gap_overhead``: per worker process, the idle time between the end of one
      task and the start of its next over that worker's busy span (the steady
      state cost of scheduling one task), and ``gap_ms_median``;
    * CPU times: ``task_cpu_s`` (the workers', robust to other load on the
      machine) next to ``task_wall_s``.
    """
    makespan = max(end - start, 1e-12)
    wall = sum(s.wall_s for s in stats)
    by_worker: dict[tuple[str, int], list[TaskStats]] = {}
    for s in stats:
        by_worker.setdefault((s.node, s.pid), []).append(s)
    gaps, spans = [], 0.0
    for runs in by_worker.values():
        runs.sort(key=lambda s: s.start)
        spans += runs[-1].end - runs[0].start
        gaps += [max(0.0, b.start - a.end) for a, b in itertools.pairwise(runs)]
    out: dict[str, Any] = {
        "tasks": len(stats),
        "slots": slots,
        "makespan_s": makespan,
        "task_wall_s": wall,
        "task_cpu_s": sum(s.cpu_s for s in stats),
        "task_wall_s_median": _median([s.wall_s for s in stats]),
        "utilisation": wall / (slots * makespan) if stats else None,
        "overhead": 1.0 - wall / (slots * makespan) if stats else None,
        "worker_processes": len(by_worker),
        "gap_overhead": sum(gaps) / spans if spans > 0 else None,
        "gap_ms_median": 1e3 * float(np.median(gaps)) if gaps else None,
    }
    return out


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if len(values) else None
