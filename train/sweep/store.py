"""The results store of a sweep: one file per finished task, written atomically.

``OUT/store/<task_id>.npz`` holds a :class:`~train.bench.tasks.TaskResult` (metrics
and divergence flags exactly, the first-seed trajectory of a recording task) and
its :class:`TaskStats` (where and how long it ran). The store is keyed by the
task id, the SHA-256 of the task's content, so it is idempotent (writing a
result twice writes the same file) and content-addressed (any later sweep with
the same task reuses it). An entry counts only if it was computed by the same
code (:func:`code_fingerprint`); an unreadable or foreign entry is run again.

Trust model. The store trusts whoever can write into the sweep directory, as it
trusts the code it runs: entries are loaded without pickles (plain arrays and a
JSON header), so a hostile file can at worst supply wrong numbers, never run
code. Against wrong numbers each entry carries a SHA-256 digest of its header
and of every stored array (name, dtype, shape and bytes), checked on every read:
an entry whose values were rewritten, truncated or bit-rotted without its digest
being recomputed is refused and its task runs again. The digest is a checksum,
not a signature: someone who deliberately recomputes it is not detected.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import io
import json
import os
import platform
import re
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.rollout import Rollout
from train.bench.tasks import TaskResult
from train.common.outputs import write_file_atomic
from train.common.provenance import REPO_ROOT, source_files

__all__ = [
    "MARKER",
    "STORE_DIR",
    "ResultStore",
    "TaskStats",
    "check_out",
    "code_fingerprint",
    "entry_digest",
    "locked",
]

#: Version of a store entry's layout (2: the header carries a digest of the values).
STORE_FORMAT = 2
#: The plan file that marks a directory as a sweep directory.
MARKER = "sweep.json"
#: Sub-directory of the results store.
STORE_DIR = "store"
#: Lock file held while a sweep writes into its directory.
LOCK = ".sweep.lock"
#: Sources whose content decides a task's numbers (see :func:`code_fingerprint`).
RESULT_SOURCES = (
    "masenv",
    "controllers",
    "agents",
    "train/bench/settings.py",
    "train/bench/scoring.py",
    "train/bench/bundles.py",
    "train/bench/tasks.py",
    "train/bench/execute.py",
)


# ------------------------------------------------------------------- fingerprint
@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the code that decides a task's numbers.

    Covers every ``.py`` file of :data:`RESULT_SOURCES` (relative path and bytes),
    the NumPy, numba and Python versions and the machine type: two processes with
    equal fingerprints compute equal results for equal tasks.
    """
    import numba

    h = hashlib.sha256()
    for f in source_files(RESULT_SOURCES):
        h.update(str(f.relative_to(REPO_ROOT)).encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    versions = (np.__version__, numba.__version__, platform.python_version())
    h.update(("|".join((*versions, platform.machine()))).encode())
    return h.hexdigest()[:16]


# ------------------------------------------------------------------------ store
@dataclass(frozen=True, slots=True)
class TaskStats:
    """Where and how long one task ran (worker clock for start / end).

    Attributes
    ----------
    task_id : str
        Id of the task.
    start, end : float
        Wall-clock time (``time.time()``, s) at which the worker began and
        finished the task.
    cpu_s : float
        CPU time of the worker process over the task (``time.process_time``).
    pid : int
        Worker process id.
    node : str
        Ray node id of the worker (``"local"`` in the local engine).
    fingerprint : str
        :func:`code_fingerprint` of the worker.
    compiles : int
        numba compiles of project functions in the worker during the task (0 when
        every kernel came from the on-disk cache or was already loaded).
    """

    task_id: str
    start: float
    end: float
    cpu_s: float
    pid: int
    node: str
    fingerprint: str
    compiles: int = 0

    @property
    def wall_s(self) -> float:
        """Wall time inside the worker (s)."""
        return self.end - self.start


_ROLLOUT_ARRAYS = ("t", "y", "y_ref", "u", "w", "diverged")
#: What reading a truncated, foreign or hand-edited entry can raise.
_UNREADABLE = (
    OSError,
    ValueError,
    KeyError,
    TypeError,
    AttributeError,
    EOFError,
    zipfile.BadZipFile,
)


def entry_digest(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 of an entry: its header (without ``digest``) and every array.

    Each array enters with its name, dtype, shape and C-order bytes, in name order,
    so a changed value, a changed type or a renamed array changes the digest.
    """
    h = hashlib.sha256()
    head = {k: v for k, v in meta.items() if k != "digest"}
    h.update(json.dumps(head, sort_keys=True).encode() + b"\0")
    for name in sorted(arrays):
        value = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{value.dtype.str}|{value.shape}".encode() + b"\0")
        h.update(value.tobytes() + b"\0")
    return h.hexdigest()


class ResultStore:
    """Finished tasks, one ``<task_id>.npz`` file each, written atomically.

    An entry holds the :class:`~train.bench.tasks.TaskResult` (metrics and
    divergence flags as float64 / bool arrays, exactly; the first-seed trajectory
    of a recording task), its :class:`TaskStats` and a digest of both
    (:func:`entry_digest`). :meth:`load` returns ``None`` for a missing,
    unreadable, foreign (another task id, another store format, another code
    fingerprint) or altered (digest mismatch) entry, which the sweep then runs
    again.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    def path(self, task_id: str) -> Path:
        """File of the entry of ``task_id``."""
        if not re.fullmatch(r"[0-9a-f]{24}", task_id):
            raise ValueError(f"ResultStore: not a task id: {task_id!r}")
        return self.root / f"{task_id}.npz"

    def save(self, result: TaskResult, stats: TaskStats) -> Path:
        """Write the entry of ``result`` (replacing an older one atomically)."""
        arrays: dict[str, np.ndarray] = {
            f"metric:{k}": np.asarray(v, dtype=np.float64)
            for k, v in result.metrics.items()
        }
        arrays["diverged"] = np.asarray(result.diverged, dtype=bool)
        ro = result.trajectory
        if ro is not None:
            for k in _ROLLOUT_ARRAYS:
                arrays[f"trajectory:{k}"] = np.asarray(getattr(ro, k))
        meta = {
            "format": STORE_FORMAT,
            "task_id": result.task_id,
            "controller": result.controller,
            "seeds": list(result.seeds),
            "wall_s": result.wall_s,
            "metrics": list(result.metrics),
            "trajectory_wall": None if ro is None else ro.wall,
            "stats": dataclasses.asdict(stats),
        }
        meta["digest"] = entry_digest(meta, arrays)
        arrays["meta"] = np.array(json.dumps(meta))
        buf = io.BytesIO()
        np.savez(buf, **arrays)  # type: ignore[arg-type]
        return write_file_atomic(self.path(result.task_id), buf.getvalue())

    def _meta(self, data: Any, task_id: str, fingerprint: str | None) -> Any:
        """The entry's metadata if it is this task's, by this code; else None."""
        meta = json.loads(str(data["meta"]))
        want = code_fingerprint() if fingerprint is None else fingerprint
        if (
            not isinstance(meta, dict)
            or meta.get("format") != STORE_FORMAT
            or meta.get("task_id") != task_id
            or meta["stats"].get("fingerprint") != want
        ):
            return None
        values = {k: data[k] for k in data.files if k != "meta"}
        if meta.get("digest") != entry_digest(meta, values):
            return None  # values rewritten after the entry was written
        return meta

    def valid(self, task_id: str, fingerprint: str | None = None) -> bool:
        """Whether ``task_id`` has an entry by this code with intact values."""
        path = self.path(task_id)
        if not path.is_file():
            return False
        try:
            with np.load(path, allow_pickle=False) as data:
                return self._meta(data, task_id, fingerprint) is not None
        except _UNREADABLE:
            return False

    def load(
        self, task_id: str, fingerprint: str | None = None
    ) -> tuple[TaskResult, TaskStats] | None:
        """The entry of ``task_id``, or ``None`` if missing, unreadable or foreign.

        ``fingerprint`` (default: this process's :func:`code_fingerprint`) must
        match the one the entry was computed with.
        """
        path = self.path(task_id)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = self._meta(data, task_id, fingerprint)
                if meta is None:
                    return None
                seeds = tuple(int(s) for s in meta["seeds"])
                metrics = {m: np.array(data[f"metric:{m}"]) for m in meta["metrics"]}
                diverged = np.array(data["diverged"])
                traj = None
                if meta["trajectory_wall"] is not None:
                    traj = Rollout(
                        **{
                            k: np.array(data[f"trajectory:{k}"])
                            for k in _ROLLOUT_ARRAYS
                        },
                        wall=float(meta["trajectory_wall"]),
                    )
                stats = TaskStats(**meta["stats"])
        except _UNREADABLE:
            return None  # truncated or foreign file: the task runs again
        if diverged.shape != (len(seeds),) or any(
            v.shape[:1] != (len(seeds),) for v in metrics.values()
        ):
            return None
        result = TaskResult(
            task_id=task_id,
            controller=str(meta["controller"]),
            seeds=seeds,
            metrics=metrics,
            diverged=diverged,
            wall_s=float(meta["wall_s"]),
            trajectory=traj,
        )
        return result, stats

    def entries(self) -> list[str]:
        """Task ids with a file in the store (valid or not)."""
        if not self.root.is_dir():
            return []
        return sorted(
            p.stem
            for p in self.root.glob("*.npz")
            if re.fullmatch(r"[0-9a-f]{24}", p.stem)
        )


# -------------------------------------------------------------------- directory
def check_out(target: str | os.PathLike[str]) -> Path:
    """A sweep directory: new, empty, or an earlier sweep's (holds :data:`MARKER`).

    Raises
    ------
    ValueError
        For a file, a non-empty directory that no sweep wrote, or a place that
        cannot be written (the message starts with ``--out``).
    """
    text = os.fspath(target)
    if not text.strip():
        raise ValueError("--out: must not be empty")
    path = Path(text).expanduser()
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise ValueError(f"--out: {path} exists and is not a directory")
        if any(path.iterdir()) and not (path / MARKER).is_file():
            raise ValueError(
                f"--out: {path} is a non-empty directory that no masenv sweep wrote "
                f"(no {MARKER}); choose a new directory"
            )
        if not os.access(path, os.W_OK | os.X_OK):
            raise ValueError(f"--out: cannot write into {path}")
    else:
        probe = path.parent
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
            raise ValueError(f"--out: cannot create {path} (in {probe})")
    return path


@contextlib.contextmanager
def locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out`` (one sweep writes into it at a time)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with (out / LOCK).open("a") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ValueError(
                f"--out: another masenv sweep is writing into {out}"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
