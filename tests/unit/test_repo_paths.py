"""Paths the train commands derive from their own file point into the repository.

Regression: after ``train/`` was split into command packages, four roots computed
as ``Path(__file__).parent.parent`` landed on ``train/`` instead of the repository
root, so the golden file and the shipped models were "missing", the sweep store's
code fingerprint hashed no source file and model provenance recorded no hashes.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from train.bench import bundles, golden
from train.learn import sb3
from train.sweep import store

ROOT = Path(__file__).resolve().parents[2]


def test_bench_paths_exist() -> None:
    assert golden.GOLDEN_PATH.is_file()
    assert bundles.MODELS_DIR.is_dir()
    assert bundles.MODELS_DIR.parent == ROOT


def test_fingerprint_covers_the_result_sources(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Changing a result source must change the fingerprint."""
    real = Path.read_bytes
    store.code_fingerprint.cache_clear()
    before = store.code_fingerprint()

    def edited(self: Path) -> bytes:
        data = real(self)
        return data + b"#" if self.name == "kernels.py" else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    store.code_fingerprint.cache_clear()
    try:
        assert store.code_fingerprint() != before
    finally:
        monkeypatch.undo()
        store.code_fingerprint.cache_clear()


def test_provenance_hashes_the_packages() -> None:
    hashes = sb3.provenance()["sha256"]
    assert "controllers/base.py" in hashes
    assert "masenv/simulator/kernels.py" in hashes
