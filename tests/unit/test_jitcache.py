"""numba's on-disk cache: keyed on the dependencies, reused by new processes, announced.

The processes here are real subprocesses (a new interpreter is the only way to see
what is loaded from disk and what is compiled). The package ``pkgx`` written into a
temporary directory is registered as a project root; its kernel inlines a helper
from another file, the case numba's own cache key (the defining file's text) misses.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest

from masenv.simulator import jitcache

HELPER = """
from numba import njit

SCALE = {scale}


@njit(cache=True, inline="always")
def scaled(x):
    return SCALE * x
"""

KERNEL = """
from numba import njit

from pkgx.helper import scaled


@njit(cache=True)
def offset(x):
    return x + 1.0


@njit(cache=True)
def kern(x):
    return offset(scaled(x))
"""

RUN_PKGX = """
import json, sys
from masenv.simulator import jitcache
jitcache.add_root(sys.argv[1])
sys.path.insert(0, sys.argv[2])
from pkgx import kern as k
value = k.kern(2.0)
stats = {{d.py_func.__name__: [sum(d.stats.cache_hits.values()),
                              sum(d.stats.cache_misses.values())]
         for d in (k.kern, k.offset)}}
print(json.dumps({{"value": value, "stats": stats,
                  "count": jitcache.compile_count()}}))
"""


def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(cache)
    return env


def _write_pkg(base: Path, scale: float) -> Path:
    pkg = base / "pkgx"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text(HELPER.format(scale=scale))
    (pkg / "kern.py").write_text(KERNEL)
    return pkg


def _run_pkgx(base: Path, cache: Path) -> tuple[dict[str, Any], str]:
    script = textwrap.dedent(RUN_PKGX.format())
    proc = subprocess.run(
        [sys.executable, "-c", script, str(base / "pkgx"), str(base)],
        env=_env(cache),
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def test_digest_changes_with_any_edit_and_only_then(tmp_path: Path) -> None:
    pkg = _write_pkg(tmp_path, 2.0)
    first = jitcache.dependency_digest([pkg])
    assert jitcache.dependency_digest([pkg]) == first
    (pkg / "helper.py").write_text(HELPER.format(scale=3.0))  # same size
    edited = jitcache.dependency_digest([pkg])
    assert edited != first
    (pkg / "extra.py").write_text("X = 1\n")
    assert jitcache.dependency_digest([pkg]) not in (first, edited)


def test_new_process_loads_and_an_inlined_helper_edit_recompiles(
    tmp_path: Path,
) -> None:
    cache = tmp_path / "cache"
    # masenv's own typed-up-front helpers compile when it is imported: cache them
    # first, so that what follows sees only pkgx
    subprocess.run([sys.executable, "-c", "import masenv"], env=_env(cache), check=True)
    _write_pkg(tmp_path, 2.0)
    out, err = _run_pkgx(tmp_path, cache)
    assert out["value"] == 5.0
    assert out["stats"] == {"kern": [0, 1], "offset": [0, 1]}  # compiled
    assert out["count"] == 2  # the counter sees both compiles
    notice = [line for line in err.splitlines() if line.startswith("masenv: compiling")]
    assert notice == [jitcache.COMPILE_NOTICE.format(name="kern.kern")]  # once
    out, err = _run_pkgx(tmp_path, cache)
    # loaded from disk; the loaded kern holds offset's code, so offset is not needed
    assert out["stats"] == {"kern": [1, 0], "offset": [0, 0]}
    assert out["count"] == 0
    assert "compiling" not in err  # a cache load is silent
    # edit only the helper that kern inlines: kern.py's text is unchanged
    (tmp_path / "pkgx" / "helper.py").write_text(HELPER.format(scale=3.0))
    out, err = _run_pkgx(tmp_path, cache)
    assert out["value"] == 7.0  # not the stale 5.0
    assert out["stats"]["kern"] == [0, 1]
    assert err.count("masenv: compiling the simulator/controller kernels") == 1


def test_add_root_rejects_a_missing_directory(tmp_path: Path) -> None:
    before = jitcache.roots()
    with pytest.raises(ValueError, match="add_root: path"):
        jitcache.add_root(tmp_path / "missing")
    assert jitcache.roots() == before


def test_project_files_use_the_dependency_locator() -> None:
    from masenv.simulator import kernels

    dispatcher: Any = kernels.scan_actions
    locator = dispatcher._cache._impl.locator
    assert isinstance(locator, jitcache._DependencyStampMixin)
    stamp = locator.get_source_stamp()
    assert stamp[1] == jitcache.dependency_digest()


RUN_LOOP = """
import gc, json
import numpy as np
from numba.core.registry import CPUDispatcher
import masenv
from masenv.simulator import jitcache, kernels
from masenv.simulator.core import BatchedCore
import controllers
from controllers.base import ControlContext

scn = masenv.scenarios.get("default")
core = BatchedCore(scn, num_envs=1)
core.reset([0])
ctl = controllers.make("{name}", ControlContext.from_scenario(scn))
ctl.reset(1)
core.run_closed_loop(ctl, 2)
loop = kernels.closed_loop_for(ctl.kernel, single=True)  # the loop of one env
misses = {{}}
for d in gc.get_objects():
    if isinstance(d, CPUDispatcher) and jitcache.project_root_of(
        d.py_func.__code__.co_filename
    ):
        n = sum(d.stats.cache_misses.values())
        if n:
            misses[d.py_func.__qualname__] = n
print(json.dumps({{"loop_hits": sum(loop.stats.cache_hits.values()),
                  "loop_misses": sum(loop.stats.cache_misses.values()),
                  "misses": misses}}))
"""


@pytest.mark.parametrize("name", ["pid"])
def test_fresh_process_loads_the_fused_closed_loop_from_disk(name: str) -> None:
    # the test session's own cache (NUMBA_CACHE_DIR is inherited): this process
    # compiles or loads the closed loop, which leaves it on disk; a new one must
    # then load everything and compile nothing
    import controllers
    from controllers.base import ControlContext
    from masenv import scenarios
    from masenv.simulator.core import BatchedCore

    scn = scenarios.get("default")
    core = BatchedCore(scn, num_envs=1)
    core.reset([0])
    ctl = controllers.make(name, ControlContext.from_scenario(scn))
    ctl.reset(1)
    core.run_closed_loop(ctl, 2)
    proc = subprocess.run(
        [sys.executable, "-c", RUN_LOOP.format(name=name)],
        capture_output=True,
        text=True,
        check=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["loop_misses"] == 0
    assert out["loop_hits"] == 1
    assert out["misses"] == {}  # nothing of the project compiled in a new process
    assert "compiling" not in proc.stderr


def test_closed_loop_for_one_cached_loop_per_kernel() -> None:
    from controllers.atcbaic import atcbaic_step
    from controllers.pid import pid_step
    from masenv.simulator import kernels

    loop = kernels.closed_loop_for(pid_step)
    assert kernels.closed_loop_for(pid_step) is loop
    other = kernels.closed_loop_for(atcbaic_step)
    assert other is not loop
    names = {d.py_func.__qualname__ for d in (loop, other)}
    assert names == {
        "closed_loop__controllers_pid__pid_step",
        "closed_loop__controllers_atcbaic_kernel__atcbaic_step",
    }
    # the controller is bound in each copy's globals, not shared
    assert loop.py_func.__globals__["_kernel"] is pid_step
    assert other.py_func.__globals__["_kernel"] is atcbaic_step
    assert isinstance(loop._cache._impl.locator, jitcache._DependencyStampMixin)
    # the single-env loop is its own specialisation over the width-1 chunk step
    single = kernels.closed_loop_for(pid_step, single=True)
    assert single is not loop
    assert kernels.closed_loop_for(pid_step, single=True) is single
    name = single.py_func.__qualname__
    assert name == "closed_loop__controllers_pid__pid_step__single"
    assert single.py_func.__globals__["_chunk_step"] is kernels._chunk_step_single
    assert loop.py_func.__globals__["_chunk_step"] is kernels._chunk_step
    assert isinstance(single._cache._impl.locator, jitcache._DependencyStampMixin)


def test_closed_loop_for_rejects_what_it_cannot_cache() -> None:
    from numba import njit

    from masenv.simulator import kernels

    with pytest.raises(TypeError, match="closed_loop_for: kernel"):
        kernels.closed_loop_for(lambda *a: None)

    @njit
    def local_kernel(obs, out, state, ticks, par, cfg):  # type: ignore[no-untyped-def]
        return None

    with pytest.raises(TypeError, match="module-level"):
        kernels.closed_loop_for(local_kernel)


PROBE = """
import json
from numba import njit
from numba.core import types
import numpy as np
from controllers.atcbaic.kernel import lk_damping_gain
from controllers.compensator import compensate
from controllers.rbf import gaussian_chain
from masenv.simulator import arrays, plant


@njit
def probe(w, row, pf, pi):
    # constant arguments, as the kernels' own call sites pass them
    plant._acc_g(0, w, 0, 1, 1.0, -1, 2)
    plant._acc_g(1, w, 0, 1, 1.0, 3, 2)
    plant._g_into(2, w, 0, 1, 2)
    plant._mul_g(1, w, 0, 1, 2)
    gaussian_chain(row, 0, 3, 1, 0.25, 0.5, 1, 0.5, 2.0, 0.1)
    s = lk_damping_gain(3, 1, row, 1, 0.25, 10.0)
    s += compensate(0.5, 1.0, row, 7, row, 0)
    return s + arrays._f1(pf, pi, 0)[0] + arrays._dims(pi, 0, 0)


probe(np.zeros((4, 2)), np.zeros(64), np.zeros(4), np.array([0, 1, 4], np.int64))
out = {{}}
for d in (plant._acc_g, plant._g_into, plant._mul_g, gaussian_chain,
          lk_damping_gain, compensate, arrays._f1, arrays._dims):
    out[d.py_func.__name__] = [
        str(sig) for sig in d.overloads
        if any(isinstance(t, types.Literal) for t in sig)
    ]
print(json.dumps(out))
"""


def test_constant_arguments_compile_no_literal_specialisation(tmp_path: Path) -> None:
    # a function typed for Literal[int] arguments is compiled once per distinct
    # constant of its call sites (five copies of the plant's row helper did that)
    proc = subprocess.run(
        [sys.executable, "-c", PROBE.format()],
        env=_env(tmp_path / "cache"),
        capture_output=True,
        text=True,
        check=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(out) == 8
    assert out == {name: [] for name in out}
