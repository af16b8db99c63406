"""The ``slow`` marker is real: the README lists exactly the tests that carry it,
and ``.ci/run`` runs them after the Quickstart's ``-m "not slow"`` suite."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _is_slow_mark(node: ast.expr) -> bool:
    return ast.unparse(node) == "pytest.mark.slow"


def _marked_slow() -> set[str]:
    found = set()
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and any(
                _is_slow_mark(d) for d in node.decorator_list
            ):
                found.add(f"{path.relative_to(ROOT).as_posix()}::{node.name}")
    return found


def _documented() -> set[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- slow-set -->\n(.*?)<!-- /slow-set -->", text, re.S)
    assert block, "README has no slow-set block"
    return set(re.findall(r"^- `([^`]+)`", block.group(1), re.M))


def test_the_slow_set_is_marked_documented_and_run_by_ci() -> None:
    marked = _marked_slow()
    assert marked, "no test is marked slow: -m 'not slow' would deselect nothing"
    assert marked == _documented()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pytest -q -m slow" in ci
    assert 'pytest -q -m "not slow"' in ci
