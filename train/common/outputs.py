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
-> target) with SIGINT held back in between, then the old directory is deleted. A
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
    "RunDirectory",
    "check_file_target",
    "check_target",
    "figures_skip_reason",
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


def check_target(target: str | os.PathLike[str], option: str = "--out") -> Path:
    """Check an output directory before any work; return it as a :class:`Path`.

    Raises
    ------
    ValueError
        If the path is empty, exists as a file, is a non-empty directory that no
        earlier run wrote (no :data:`MANIFEST`), or cannot be created (the
        message starts with ``option``).
    """
    text = os.fspath(target)
    if not text.strip():
        raise ValueError(f"{option}: must not be empty")
    path = Path(text).expanduser()
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise ValueError(f"{option}: {path} exists and is not a directory")
        if any(path.iterdir()) and not (path / MANIFEST).is_file():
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


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """Hold SIGINT back (main thread only) while a few renames run."""
    main = threading.current_thread() is threading.main_thread()
    if main and hasattr(signal, "pthread_sigmask"):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    else:
        yield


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
    ) -> None:
        self.target = check_target(target, option)
        self.provenance = provenance
        self.kind = kind
        self.command = command
        self.run_id = new_run_id() if run_id is None else run_id
        self.path = self.target.parent / f".{self.target.name}.partial-{self.run_id}"
        self._committed = False

    def __enter__(self) -> RunDirectory:
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.path.mkdir()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._committed:
            shutil.rmtree(self.path, ignore_errors=True)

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
        """Write the manifest and move the staged directory onto the target."""
        (self.path / MANIFEST).write_text(json.dumps(self.manifest(), indent=1) + "\n")
        old = self.target.parent / f".{self.target.name}.old-{self.run_id}"
        with _sigint_held():
            replaced = self.target.exists()
            if replaced:
                os.rename(self.target, old)
            try:
                os.rename(self.path, self.target)
            except OSError:
                if replaced:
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
