"""Where a result comes from: the command, the code and the versions that made it.

:func:`provenance` is the one record every command that writes results stores
(``masenv bench`` and ``masenv simulate`` in their run manifest, every point of
``masenv sweep`` likewise, ``masenv train`` as ``provenance.json``): the command
line, the git commit, whether the checkout was dirty and which files differ, the
SHA-256 of every source file, and the versions of Python and the libraries that
decide the numbers.

Source files are hashed, not only named by commit: a controller may be edited
without a commit while it is tuned, and the kernels are split over many modules,
so a hand-kept list of "the files that matter" would miss one.
"""

from __future__ import annotations

import datetime
import hashlib
import importlib.metadata
import os
import platform
import shlex
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "ARGV_ATTR",
    "REPO_ROOT",
    "SOURCE_PACKAGES",
    "VERSIONED",
    "command_line",
    "git",
    "provenance",
    "source_files",
    "source_hashes",
    "versions",
]

#: The checkout: the directory that holds ``masenv/``, ``controllers/``, ...
REPO_ROOT = Path(__file__).resolve().parents[2]
#: Attribute of the parsed arguments that holds the ``masenv`` argv
#: (:func:`train.cli.main` sets it; :func:`command_line` reads it).
ARGV_ATTR = "masenv_argv"
#: First-party packages whose every ``.py`` file is hashed.
SOURCE_PACKAGES = ("masenv", "controllers", "agents", "train")
#: Distributions whose versions are recorded (``None`` when not installed).
VERSIONED = (
    "numpy",
    "numba",
    "gymnasium",
    "pettingzoo",
    "torch",
    "stable-baselines3",
    "torchrl",
    "ray",
    "matplotlib",
)


def source_files(
    sources: Sequence[str] = SOURCE_PACKAGES, root: Path = REPO_ROOT
) -> list[Path]:
    """Every ``.py`` file of ``sources`` (directories or files relative to ``root``).

    Raises
    ------
    ValueError
        If a source does not exist: a moved module must not silently drop out of
        a hash.
    """
    files: list[Path] = []
    for source in sources:
        path = root / source
        if path.is_file():
            files.append(path)
        elif path.is_dir():
            files.extend(sorted(path.rglob("*.py")))
        else:
            raise ValueError(f"sources: {source!r} does not exist under {root}")
    return files


def source_hashes(
    sources: Sequence[str] = SOURCE_PACKAGES, root: Path = REPO_ROOT
) -> dict[str, str]:
    """SHA-256 of every file of :func:`source_files`, by path relative to ``root``."""
    return {
        str(f.relative_to(root)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in source_files(sources, root)
    }


def git(*args: str, cwd: Path = REPO_ROOT) -> str | None:
    """Output of ``git *args`` in ``cwd`` (``None`` without git or outside a repo)."""
    try:
        res = subprocess.run(
            ["git", *args], capture_output=True, text=True, check=True, cwd=cwd
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return res.stdout.strip()


def versions() -> dict[str, str | None]:
    """Python and :data:`VERSIONED` versions (read from metadata: nothing imported)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for dist in VERSIONED:
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def provenance(command: str | None = None) -> dict[str, Any]:
    """The provenance record of a result written now.

    Parameters
    ----------
    command : str, optional
        The command line that produced the result.

    Returns
    -------
    dict
        ``command``; ``git_commit`` (``None`` outside a git checkout);
        ``dirty`` (``True`` if tracked or untracked files differ from the commit,
        ``None`` without git) and ``git_dirty`` (the ``git status --porcelain``
        lines); ``sha256`` (every source file, :func:`source_hashes`);
        ``versions`` (:func:`versions`); ``utc`` and ``machine``.
    """
    status = git("--no-optional-locks", "status", "--porcelain")
    dirty = None if status is None else status.splitlines()
    return {
        "command": command,
        "git_commit": git("rev-parse", "HEAD") or None,
        "dirty": None if dirty is None else bool(dirty),
        "git_dirty": dirty,
        "sha256": source_hashes(),
        "versions": versions(),
        "utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds"
        ),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
    }


def command_line(args: Any) -> str:
    """The command line a parsed ``masenv`` call came from, re-typable in a shell.

    Parameters
    ----------
    args : argparse.Namespace
        Arguments parsed by :func:`train.cli.main` (which records the argv it was
        given, not the process's ``sys.argv``: a call from Python records its own).

    Returns
    -------
    str
        ``masenv`` and the arguments, each quoted for a POSIX shell
        (:func:`shlex.join`), so ``--set 'key={"a": 1}'`` survives a copy and paste.
    """
    argv = getattr(args, ARGV_ATTR, None)
    if argv is None:
        return ""
    return shlex.join(("masenv", *argv))
