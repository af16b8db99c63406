"""``.ci/run`` tests every kernel freshly compiled: a new numba cache per run."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / ".ci" / "run"


def _dry_run(env_cache: Path) -> Path:
    env = {**os.environ, "MASENV_CI_DRY_RUN": "1", "NUMBA_CACHE_DIR": str(env_cache)}
    out = subprocess.run(
        ["bash", str(SCRIPT)], env=env, capture_output=True, text=True, check=True
    )
    match = re.search(r"ci: fresh numba cache (\S+)", out.stdout)
    assert match, out.stdout
    return Path(match.group(1))


@pytest.mark.skipif(not SCRIPT.exists(), reason="no .ci/run in this checkout")
def test_every_ci_run_uses_a_new_numba_cache_and_removes_it(tmp_path: Path) -> None:
    stale = tmp_path / "stale_cache"
    stale.mkdir()
    (stale / "plant.step_rk4-1.py311.nbi").write_text("a kernel of older code")
    first, second = _dry_run(stale), _dry_run(stale)
    assert stale not in (first, second)  # the inherited cache is not used
    assert ROOT / ".numba_cache" not in (first, second)  # nor one kept in the tree
    assert first != second  # one per run
    assert not first.exists()  # removed at exit
    assert not second.exists()
    assert (stale / "plant.step_rk4-1.py311.nbi").exists()  # nothing else touched
