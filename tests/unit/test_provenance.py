"""One provenance record for every command that writes results."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from train.common.outputs import MANIFEST, RunDirectory
from train.common.provenance import (
    REPO_ROOT,
    SOURCE_PACKAGES,
    provenance,
    source_files,
)
from train.sweep.store import RESULT_SOURCES


def test_every_source_file_is_hashed() -> None:
    """Regression: after the move of the commands into train/<command>/, the hash
    list was rooted at train/ and named no file at all (and before that, three
    masenv files only)."""
    hashed = set(provenance("test")["sha256"])
    for pkg in SOURCE_PACKAGES:
        files = list((REPO_ROOT / pkg).rglob("*.py"))
        assert files
        for f in files:
            assert str(f.relative_to(REPO_ROOT)) in hashed
    for module in ("plant", "history", "observe", "compile", "leader", "kernels"):
        assert f"masenv/simulator/{module}.py" in hashed
    assert "train/bench/execute.py" in hashed


def test_record_names_command_commit_dirty_flag_and_versions() -> None:
    prov = provenance("masenv bench --seeds 0")
    assert prov["command"] == "masenv bench --seeds 0"
    assert prov["git_commit"] is None or len(prov["git_commit"]) == 40
    if prov["git_dirty"] is None:
        assert prov["dirty"] is None
    else:
        assert prov["dirty"] is bool(prov["git_dirty"])
    assert prov["versions"]["numpy"] == __import__("numpy").__version__
    assert "python" in prov["versions"]


def test_a_missing_source_is_an_error_not_an_empty_hash(tmp_path: Path) -> None:
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text("x = 1\n")
    assert source_files(["pkg"], tmp_path) == [tmp_path / "pkg" / "a.py"]
    with pytest.raises(ValueError, match=r"'gone\.py' does not exist"):
        source_files(["pkg", "gone.py"], tmp_path)


def test_sweep_fingerprint_covers_the_task_code() -> None:
    """Regression: the fingerprint's root pointed into train/ and hashed no source,
    so a sweep reused store entries computed by other code."""
    names = {str(f.relative_to(REPO_ROOT)) for f in source_files(RESULT_SOURCES)}
    assert {"train/bench/execute.py", "masenv/simulator/kernels.py"} <= names
    assert "controllers/atcbaic.py" in names or any(
        n.startswith("controllers/atcbaic/") for n in names
    )


def test_every_run_manifest_carries_the_record(tmp_path: Path) -> None:
    with RunDirectory(tmp_path / "res", "demo", command="masenv demo") as run:
        (run.path / "a.txt").write_text("x")
        out = run.commit()
    prov = json.loads((out / MANIFEST).read_text())["provenance"]
    assert prov["command"] == "masenv demo"
    assert "train/common/outputs.py" in prov["sha256"]
    given = {"command": "given", "sha256": {}}
    with RunDirectory(tmp_path / "res2", "demo", provenance=given) as run:
        out = run.commit()
    assert json.loads((out / MANIFEST).read_text())["provenance"] == given
