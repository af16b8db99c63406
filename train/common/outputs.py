"""Atomic result directories and files: a run is all there, or not there at all.

A command that writes several artefacts (``masenv bench``: results.json/.md/.csv and
figures; ``masenv simulate``: trajectory.npz/.csv/.png) writes them into a staging
directory next to the target (``.<name>.partial-<run id>``), adds a manifest
(:data:`MANIFEST`: run id, command, every file with its size and SHA-256, and the
:func:`train.common.provenance.provenance` record), and only then moves the staging
directory into place. An interrupted run (SIGINT while the
figures are drawn, a crash, a full disk) removes its staging directory and leaves
the previous results untouched: new ``results.*`` never sit next to old figures.

Replacing an existing target is two renames (old -> ``.<name>.old-<run id>``, staging
-> target) with SIGINT and SIGTERM held back and the target's lock
(``.<name>.lock``, removed after) held, then the old directory is deleted: two
processes committing into one target take turns, each leaving a complete run.
SIGTERM while a run directory is open raises :class:`Terminated` (exit status
143), so its staging directory is removed as on SIGINT. A
target directory is only ever replaced if it is empty or holds a manifest, i.e. was
written by an earlier run; any other directory (``--out .``, ``--out ~``) is refused
before the work starts, so user files are never deleted.

:func:`check_target` runs every check up front (before any simulation);
:class:`RunDirectory` does the staging and the swap; :func:`write_file_atomic`
replaces a single file through a temporary file and :func:`os.replace`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import threading
import time
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from train.common.provenance import provenance as provenance_record

__all__ = [
    "MANIFEST",
    "SIGTERM_STATUS",
    "RunDirectory",
    "Terminated",
    "check_file_target",
    "check_target",
    "figures_skip_reason",
    "lock_path",
    "new_run_id",
    "write_file_atomic",
]

#: Name of the manifest every run directory carries.
MANIFEST = "masenv-run.json"
#: Version of the manifest layout.
MANIFEST_FORMAT = 1


def new_run_id() -> str:
    """A fresh run id: UTC time to the second plus 8 random hex digits."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + uuid.uuid4().hex[:8]


def figures_skip_reason() -> str | None:
    """Why figures cannot be drawn here (``None`` if matplotlib imports).

    Commands call it before their long work and say in one line which extra gives
    the figures, then run and write everything else.
    """
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return "matplotlib is not installed (pip install 'masenv[plot]' adds it)"
    return None


def _writable_ancestor(path: Path, option: str) -> None:
    """The first existing ancestor of ``path`` must be a writable directory."""
    probe = path.parent
    while not probe.exists():
        if probe == probe.parent:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{option}: {probe} is not a directory (needed for {path})")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"{option}: cannot write into {probe}")


def check_target(
    target: str | os.PathLike[str],
    option: str = "--out",
    adopt: tuple[str, ...] = (),
) -> Path:
    """Check an output directory before any work; return it as a :class:`Path`.

    Parameters
    ----------
    target : str or path-like
        The directory.
    option : str
        Option name used in error messages.
    adopt : tuple of str
        File names that make a directory without a manifest replaceable too (a
        shipped model directory made before manifests: ``policy.json``).

    Raises
    ------
    ValueError
        If the path is empty, exists as a file, is a non-empty directory that no
        earlier run wrote (no :data:`MANIFEST`), or cannot be created (the
        message starts with ``option``).

    Notes
    -----
    An existing target is inspected under its commit lock (see
    :meth:`RunDirectory.commit`), so a commit of another process in progress is
    never seen half-way (the target renamed away for an instant).
    """
    text = os.fspath(target)
    if not text.strip():
        raise ValueError(f"{option}: must not be empty")
    path = Path(text).expanduser()
    parent = path.parent
    if parent.is_dir() and os.access(parent, os.W_OK | os.X_OK):
        with _commit_lock(path):
            return _check_target(path, option, adopt)
    return _check_target(path, option, adopt)


def _check_target(path: Path, option: str, adopt: tuple[str, ...] = ()) -> Path:
    """The checks of :func:`check_target` on an expanded path (no lock taken)."""
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise ValueError(f"{option}: {path} exists and is not a directory")
        known = (MANIFEST, *adopt)
        if any(path.iterdir()) and not any((path / f).is_file() for f in known):
            raise ValueError(
                f"{option}: {path} is a non-empty directory that no masenv run wrote "
                f"(no {MANIFEST}); choose a new directory or empty it"
            )
        if not os.access(path.parent, os.W_OK | os.X_OK):
            raise ValueError(f"{option}: cannot replace {path} (parent not writable)")
    else:
        _writable_ancestor(path, option)
    return path


def check_file_target(target: str | os.PathLike[str], option: str) -> Path:
    """Check an output file path before any work (see :func:`write_file_atomic`)."""
    text = os.fspath(target)
    if not text.strip():
        raise ValueError(f"{option}: must not be empty")
    path = Path(text).expanduser()
    if path.is_dir():
        raise ValueError(f"{option}: {path} is a directory")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{option}: {path} is not writable")
    _writable_ancestor(path, option)
    return path


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: Signals held back while a commit swaps directories (an interrupt in between
#: would leave the target missing or an ``.old-*`` directory behind).
_HELD_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})
#: Exit status of a run stopped by SIGTERM (the shell convention 128 + signal).
SIGTERM_STATUS = 128 + signal.SIGTERM


class Terminated(SystemExit):
    """Raised in the main thread when SIGTERM arrives while a run directory is open.

    A :class:`SystemExit` (status :data:`SIGTERM_STATUS`), so ``except Exception``
    handlers let it through while ``with`` blocks still clean up their staging.
    """

    def __init__(self) -> None:
        super().__init__(SIGTERM_STATUS)


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back (main thread only) while a few renames run."""
    main = threading.current_thread() is threading.main_thread()
    if main and hasattr(signal, "pthread_sigmask"):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD_SIGNALS)
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    else:
        yield


def lock_path(target: Path) -> Path:
    """The lock file of a commit into ``target``: ``.<name>.lock`` next to it."""
    return target.parent / f".{target.name}.lock"


@contextlib.contextmanager
def _commit_lock(target: Path) -> Iterator[None]:
    """Hold the exclusive lock of commits into ``target`` (waits for another commit).

    The lock is an ``flock`` on :func:`lock_path`, removed again by its holder.
    A waiter that wakes on a lock file its holder has just removed (another
    inode than the path now names) opens the path again, so two commits never
    hold the lock at once and no lock file is left behind.
    """
    try:
        import fcntl
    except ImportError:  # not POSIX: commits are not serialised
        yield
        return
    path = lock_path(target)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                current = os.stat(path).st_ino
            except FileNotFoundError:
                current = None
            if current == os.fstat(fd).st_ino:
                break
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)  # a stale lock file: try the current one
    try:
        yield
    finally:
        path.unlink(missing_ok=True)
        os.close(fd)


class RunDirectory:
    """Stage a run's files and move them into place atomically on :meth:`commit`.

    Parameters
    ----------
    target : str or path-like
        Final directory (checked with :func:`check_target`).
    kind : str
        What wrote it (``"bench"``, ``"simulate"``), stored in the manifest.
    command : str, optional
        Command line that produced it, stored in the manifest.
    run_id : str, optional
        Default :func:`new_run_id`.
    option : str, optional
        Option name used in error messages.
    provenance : mapping, optional
        The provenance record stored in the manifest (default: taken when the
        manifest is written; a caller writing many directories passes one).
    adopt : tuple of str, optional
        See :func:`check_target`.

    Examples
    --------
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> with RunDirectory(root / "res", "demo") as run:
    ...     _ = (run.path / "a.txt").write_text("hello")
    ...     final = run.commit()
    >>> sorted(p.name for p in final.iterdir())
    ['a.txt', 'masenv-run.json']
    """

    def __init__(
        self,
        target: str | os.PathLike[str],
        kind: str,
        command: str = "",
        run_id: str | None = None,
        option: str = "--out",
        provenance: Mapping[str, Any] | None = None,
        adopt: tuple[str, ...] = (),
    ) -> None:
        self.adopt = adopt
        self.target = check_target(target, option, adopt)
        self.provenance = provenance
        self.option = option
        self.kind = kind
        self.command = command
        self.run_id = new_run_id() if run_id is None else run_id
        self.path = self.target.parent / f".{self.target.name}.partial-{self.run_id}"
        self._committed = False
        self._term_handler: Any = None

    def __enter__(self) -> RunDirectory:
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.path.mkdir()
        if (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
        ):  # SIGTERM, like SIGINT, unwinds through __exit__ (a staging cleanup)
            self._term_handler = signal.signal(signal.SIGTERM, _raise_terminated)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if not self._committed:
                shutil.rmtree(self.path, ignore_errors=True)
        finally:
            if self._term_handler is not None:
                signal.signal(signal.SIGTERM, self._term_handler)
                self._term_handler = None

    def manifest(self) -> dict[str, Any]:
        """The manifest of the staged files (name, size, SHA-256)."""
        files = {
            p.name: {"bytes": p.stat().st_size, "sha256": _digest(p)}
            for p in sorted(self.path.iterdir())
            if p.is_file() and p.name != MANIFEST
        }
        return {
            "format": MANIFEST_FORMAT,
            "kind": self.kind,
            "run_id": self.run_id,
            "command": self.command,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "files": files,
            "provenance": dict(
                provenance_record(self.command or None)
                if self.provenance is None
                else self.provenance
            ),
        }

    def commit(self) -> Path:
        """Write the manifest and move the staged directory onto the target.

        Commits into one target are serialised by a lock (:func:`lock_path`): a
        second process waits for the first commit to finish, then replaces its
        result (each commit is one complete run). Under the lock the target is
        checked again, so a foreign directory that appeared there during the
        run is refused, not replaced.

        Raises
        ------
        ValueError
            If the target became a file or a directory no masenv run wrote
            (the message starts with the option); the staged files are removed
            on leaving the ``with`` block.
        """
        (self.path / MANIFEST).write_text(json.dumps(self.manifest(), indent=1) + "\n")
        old = self.target.parent / f".{self.target.name}.old-{self.run_id}"
        with _signals_held(), _commit_lock(self.target):
            _check_target(self.target, self.option, self.adopt)
            replaced = self.target.exists()
            try:
                if replaced:
                    os.rename(self.target, old)
                os.rename(self.path, self.target)
            except BaseException:
                if replaced and old.exists() and not self.target.exists():
                    os.rename(old, self.target)
                raise
            self._committed = True
            if replaced:
                shutil.rmtree(old, ignore_errors=True)
        return self.target


def write_file_atomic(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and :func:`os.replace`."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"
    try:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
