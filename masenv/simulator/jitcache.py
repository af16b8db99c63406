"""numba's on-disk cache keyed on the kernels' dependencies, and a first-compile notice.

numba invalidates a cached function when the text of the file that *defines* it
changes. Our kernels inline helpers and fold constants from other modules (the plant
step of :mod:`masenv.simulator.plant` inside :mod:`masenv.simulator.kernels`, the
actuator models inside the controllers' compensators), so an edit of a helper's file
would leave a stale
kernel in the cache. :func:`install` puts cache locators in front of numba's own
for every function defined under a *project root* (the ``masenv``, ``controllers``
and ``agents`` packages, plus roots added with :func:`add_root`): they store the
cache in the same place numba would, but their source stamp is numba's stamp of the
defining file together with a digest of every Python file under the project roots.
Any edit of any of those files therefore invalidates every project kernel's index,
and the next call compiles afresh; an unchanged tree loads from disk in every new
process (a Ray worker, a resumed sweep).

The same module installs a listener on numba's compile events that writes one line
to stderr at the first real compile (not a cache load) of a project function in a
process, so that a cold first run does not sit silent.

Setting ``NUMBA_CACHE_LOCATOR_CLASSES`` replaces numba's locator list, and then
these locators are not used.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TextIO

from numba.core import caching, event

__all__ = [
    "COMPILE_NOTICE",
    "PROJECT_PACKAGES",
    "add_root",
    "compile_count",
    "dependency_digest",
    "install",
    "project_root_of",
    "roots",
]

#: Top-level packages whose numba functions are keyed on the project digest.
PROJECT_PACKAGES = ("masenv", "controllers", "agents")
#: The line written to stderr at the first real compile of a process; formatted with
#: the name of the function being compiled.
COMPILE_NOTICE = (
    "masenv: compiling the simulator/controller kernels with numba (first: {name}); "
    "on an empty cache this takes about a CPU-minute for the simulator and one or two "
    "controllers (two for the full benchmark), later runs load it from disk"
)
#: Source files taken into the digest.
_SOURCE_SUFFIX = ".py"

_extra_roots: list[Path] = []


def _package_dir(name: str) -> Path | None:
    """Directory of top-level package ``name`` without importing it (None if absent)."""
    if name == (__package__ or "").split(".")[0]:  # this file's own top package
        return Path(__file__).resolve().parents[1]
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations))).resolve()


@functools.cache
def _project_roots() -> tuple[Path, ...]:
    """Directories of the :data:`PROJECT_PACKAGES` that are importable."""
    dirs = (_package_dir(name) for name in PROJECT_PACKAGES)
    return tuple(d for d in dirs if d is not None)


def roots() -> tuple[Path, ...]:
    """Every project root: the project packages, then those of :func:`add_root`."""
    return _project_roots() + tuple(_extra_roots)


def add_root(path: str | os.PathLike[str]) -> None:
    """Key the numba functions defined under directory ``path`` on the digest too.

    For packages outside the project whose kernels inline project helpers (a
    plug-in controller). Call it before the package's modules are imported: numba
    reads a function's source stamp when the function is decorated.

    Parameters
    ----------
    path : str or PathLike
        An existing directory.

    Raises
    ------
    ValueError
        If ``path`` is not a directory.
    """
    root = Path(path).resolve()
    if not root.is_dir():
        raise ValueError(f"add_root: path {str(path)!r} is not a directory")
    if root not in roots():
        _extra_roots.append(root)


def project_root_of(py_file: str | os.PathLike[str]) -> Path | None:
    """The project root that contains ``py_file``, or None."""
    try:
        p = Path(py_file).resolve()
    except (OSError, RuntimeError):
        return None
    for root in roots():
        if p.is_relative_to(root):
            return root
    return None


def _files(root: Path) -> Iterable[Path]:
    """Python source files under ``root`` (sorted, cache directories skipped)."""
    return sorted(
        p
        for p in root.rglob("*" + _SOURCE_SUFFIX)
        if "__pycache__" not in p.relative_to(root).parts
    )


def dependency_digest(root_dirs: Iterable[Path] | None = None) -> str:
    """SHA-256 over the relative paths and contents of every source file of the roots.

    Parameters
    ----------
    root_dirs : iterable of Path, optional
        Directories to hash (default: :func:`roots`).

    Returns
    -------
    str
        Hex digest; changes whenever a file under a root is edited, added, removed
        or renamed (for the default roots: as seen by the first call of the
        process).
    """
    if root_dirs is None:
        return _project_digest(roots())
    dirs = tuple(Path(d).resolve() for d in root_dirs)
    return _digest(dirs, _tree_stamp(dirs))


@functools.lru_cache(maxsize=4)
def _project_digest(dirs: tuple[Path, ...]) -> str:
    """Digest of the project roots, computed once per process and set of roots.

    numba asks for the stamp of every function it decorates (~100 at import);
    walking the tree each time would cost seconds. A process therefore keys all its
    kernels on the tree as it was when the first one was decorated.
    """
    return _digest(dirs, _tree_stamp(dirs))


def _tree_stamp(dirs: tuple[Path, ...]) -> tuple[tuple[str, int, int], ...]:
    """(path, mtime_ns, size) of every file: the memo key of :func:`_digest`."""
    out = []
    for root in dirs:
        for p in _files(Path(root).resolve()):
            st = p.stat()
            out.append((str(p), st.st_mtime_ns, st.st_size))
    return tuple(out)


@functools.lru_cache(maxsize=8)
def _digest(dirs: tuple[Path, ...], stamp: tuple[tuple[str, int, int], ...]) -> str:
    """Digest of the files listed in ``stamp`` (memoised on their mtimes and sizes)."""
    h = hashlib.sha256()
    for root in dirs:
        for p in _files(root):
            h.update(f"{root.name}/{p.relative_to(root).as_posix()}\0".encode())
            h.update(p.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


class _DependencyStampMixin:
    """Locator mixin: only project files, stamp = (numba's stamp, project digest)."""

    _py_file: str

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        """A locator for ``py_func`` if its file is under a project root, else None."""
        if project_root_of(py_file) is None:
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]

    def get_source_stamp(self) -> Any:
        """numba's stamp of the defining file plus the digest of the project roots."""
        own = super().get_source_stamp()  # type: ignore[misc]
        return (own, dependency_digest())


class _UserProvidedDeps(_DependencyStampMixin, caching.UserProvidedCacheLocator):
    """``NUMBA_CACHE_DIR`` set: the cache lives there."""


class _InTreeDeps(_DependencyStampMixin, caching.InTreeCacheLocator):
    """Next to the source, in ``__pycache__``."""


class _UserWideDeps(_DependencyStampMixin, caching.UserWideCacheLocator):
    """The per-user cache directory (read-only installs)."""


_LOCATORS = (_UserProvidedDeps, _InTreeDeps, _UserWideDeps)


class _CompileNotice(event.Listener):
    """Counts real compiles of project functions; announces the first one.

    Writes :data:`COMPILE_NOTICE` to stderr at the first compile of a process.
    """

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream
        self.count = 0

    def on_start(self, ev: event.Event) -> None:
        """Count a project compile; print the notice if it is the first."""
        data = ev.data or {}
        func = getattr(data.get("dispatcher"), "py_func", None)
        code = getattr(func, "__code__", None)
        if code is None or project_root_of(code.co_filename) is None:
            return
        self.count += 1
        if self.count > 1:
            return
        stream = self.stream if self.stream is not None else sys.stderr
        module = getattr(func, "__module__", "?").rpartition(".")[2]
        name = f"{module}.{getattr(func, '__qualname__', '?')}"
        print(COMPILE_NOTICE.format(name=name), file=stream, flush=True)

    def on_end(self, ev: event.Event) -> None:
        """Nothing: the notice is one line."""


_NOTICE = _CompileNotice()
_installed = False


def compile_count() -> int:
    """Real compiles (not cache loads) of project functions in this process so far.

    One per function and signature, the functions a compiled caller pulls in
    included.
    """
    return _NOTICE.count


def install() -> None:
    """Put the dependency-keyed locators first and register the compile notice.

    Idempotent; called when :mod:`masenv` is imported, before any kernel is
    decorated.
    """
    global _installed
    if _installed:
        return
    classes = caching.CacheImpl._locator_classes
    for cls in reversed(_LOCATORS):
        if cls not in classes:
            classes.insert(0, cls)
    event.register("numba:compile", _NOTICE)
    _installed = True


install()
