"""Rooms stay small: no module over 900 lines, no function over 150 lines.

A function's length is counted from its first statement after the docstring to its
last line (decorators, signature and docstring excluded). A function may be longer
only if its docstring says why, on a line containing ``Long because`` (for
instance "Long because the fused loop must stay one compiled body"). Modules have
no such escape: split them along a seam and re-export the public names.

:data:`PENDING` lists the modules and functions of the upper floors that are known
to be over the limits and are being split; an entry that is back under the limit
fails the test too, so the list only shrinks.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: Source trees checked (the tests are checked as well).
TREES = ("masenv", "controllers", "agents", "train", "tests")
MAX_MODULE_LINES = 900
MAX_FUNCTION_LINES = 150
#: The docstring phrase that allows a longer function.
LONG_BECAUSE = "Long because"
#: Known breaches of the upper floors, waiting for their split: path or
#: ``path::function``.
PENDING: frozenset[str] = frozenset()


def sources(root: Path) -> Iterator[Path]:
    """Every ``.py`` file of :data:`TREES` under ``root``."""
    for tree in TREES:
        if (root / tree).is_dir():
            yield from sorted((root / tree).rglob("*.py"))


def body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of a function from its first statement after the docstring."""
    first = node.body[0]
    has_doc = isinstance(first, ast.Expr) and isinstance(
        getattr(first, "value", None), ast.Constant
    )
    if has_doc and isinstance(first.value.value, str) and len(node.body) > 1:
        first = node.body[1]
    end = node.end_lineno or node.lineno
    return end - first.lineno + 1


def breaches(root: Path) -> set[str]:
    """Modules and functions over the limits (``path`` or ``path::function``)."""
    out: set[str] = set()
    for path in sources(root):
        rel = path.relative_to(root).as_posix()
        text = path.read_text()
        if len(text.splitlines()) > MAX_MODULE_LINES:
            out.add(rel)
        for node in ast.walk(ast.parse(text, filename=rel)):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            doc = ast.get_docstring(node) or ""
            if body_lines(node) > MAX_FUNCTION_LINES and LONG_BECAUSE not in doc:
                out.add(f"{rel}::{node.name}")
    return out


def test_no_room_is_too_long() -> None:
    new = sorted(breaches(ROOT) - PENDING)
    assert not new, (
        f"over {MAX_MODULE_LINES} lines per module or {MAX_FUNCTION_LINES} per "
        f"function (say '{LONG_BECAUSE} ...' in the docstring if it must be): {new}"
    )


def test_pending_list_only_shrinks() -> None:
    done = sorted(PENDING - breaches(ROOT))
    assert not done, f"back under the limits, remove from PENDING: {done}"


# ------------------------------------------------------------ the checker itself
def _write(tmp_path: Path, rel: str, text: str) -> Path:
    path = tmp_path / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return tmp_path


def _function(name: str, lines: int, doc: str = "A function.") -> str:
    body = "".join(f"    x{k} = {k}\n" for k in range(lines))
    return f'def {name}() -> None:\n    """{doc}"""\n{body}'


def test_checker_counts_the_body_without_the_docstring(tmp_path: Path) -> None:
    long_doc = "A function.\n\n" + "    words\n" * 40 + "    "
    root = _write(
        tmp_path,
        "masenv/a.py",
        _function("fits", MAX_FUNCTION_LINES, long_doc)
        + _function("too_long", MAX_FUNCTION_LINES + 1),
    )
    assert breaches(root) == {"masenv/a.py::too_long"}


def test_checker_accepts_a_stated_reason(tmp_path: Path) -> None:
    reason = "One loop.\n\n    Long because the loop must stay one body.\n    "
    root = _write(
        tmp_path, "controllers/k.py", _function("kernel", MAX_FUNCTION_LINES, reason)
    )
    assert breaches(root) == set()
    root = _write(
        tmp_path, "controllers/k.py", _function("kernel", MAX_FUNCTION_LINES + 5)
    )
    assert breaches(root) == {"controllers/k.py::kernel"}


def test_checker_flags_long_modules_and_methods(tmp_path: Path) -> None:
    method = "class C:\n    def m(self) -> None:\n" + "        y = 1\n" * (
        MAX_FUNCTION_LINES + 1
    )
    root = _write(tmp_path, "train/c.py", method)
    root = _write(tmp_path, "agents/big.py", "x = 1\n" * (MAX_MODULE_LINES + 1))
    root = _write(tmp_path, "agents/ok.py", "x = 1\n" * MAX_MODULE_LINES)
    assert breaches(root) == {"train/c.py::m", "agents/big.py"}
