"""``masenv report``: re-make every generated README table, or check them.

::

    masenv report                 # run every block's command, rewrite the marked text
    masenv report --only NAME,..  # the named blocks only
    masenv report --check         # compare the marked text with the stored outputs
    masenv report --list          # the blocks and their commands

Each block's command runs as its own ``masenv`` process (exactly what a user would
type, printed first) and writes ``docs/report/NAME/`` atomically; the marked text
of README.md and every ``docs/*.md`` page is then rewritten from it. ``--check``
runs nothing: it fails when a marked text differs from what its stored output
renders to, when a marker names no block, or when a block is marked nowhere.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from train.report.blocks import BLOCKS, ReportBlock, block_names
from train.report.markers import Marked, find_blocks, render, replace_blocks

__all__ = ["add_arguments", "check", "cli", "documents", "select"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``masenv report``."""
    parser.add_argument(
        "--only", default=None, help="comma-separated block names (default: all)"
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--check",
        action="store_true",
        help="compare, do not run (exit 1 on a difference)",
    )
    mode.add_argument("--list", action="store_true", help="print the blocks and exit")
    parser.add_argument(
        "--root", default=".", help="repository root (default: the current directory)"
    )


def select(only: str | None) -> tuple[ReportBlock, ...]:
    """The blocks named by ``--only`` (all when None).

    Raises
    ------
    ValueError
        ``--only: ...`` naming an unknown block.
    """
    if only is None:
        return BLOCKS
    names = [n.strip() for n in only.split(",") if n.strip()]
    unknown = sorted(set(names) - set(block_names()))
    if not names or unknown:
        known = ", ".join(block_names())
        raise ValueError(
            f"--only: unknown block(s) {unknown or [only]}; known: {known}"
        )
    return tuple(b for b in BLOCKS if b.name in names)


def documents(root: Path) -> list[Path]:
    """Markdown files whose marked blocks the report owns."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def _expected(block: ReportBlock, root: Path) -> str | None:
    shown = block.out_dir(root) / block.show
    return render(block.command(), shown.read_text()) if shown.is_file() else None


def check(root: Path) -> list[str]:
    """Every difference between the marked texts and the stored outputs."""
    by_name = {b.name: b for b in BLOCKS}
    problems: list[str] = []
    seen: set[str] = set()
    marked: list[Marked] = []
    for doc in documents(root):
        if doc.is_file():
            try:
                marked.extend(find_blocks(doc))
            except ValueError as exc:
                problems.append(str(exc))
    for m in marked:
        where = f"{m.path.relative_to(root)}: block {m.name!r}"
        block = by_name.get(m.name)
        if block is None:
            problems.append(f"{where}: no such block in train/report/blocks.py")
            continue
        seen.add(m.name)
        want = _expected(block, root)
        if want is None:
            problems.append(
                f"{where}: no stored output {block.out_dir(root) / block.show}"
            )
        elif m.body != want:
            line = _first_difference(m.body, want)
            problems.append(f"{where}: differs from `{block.command()}` at line {line}")
    problems += [
        f"block {b.name!r} is marked in no document"
        for b in BLOCKS
        if b.name not in seen
    ]
    return problems


def _first_difference(a: str, b: str) -> int:
    for i, (x, y) in enumerate(zip(a.splitlines(), b.splitlines(), strict=False), 1):
        if x != y:
            return i
    return min(len(a.splitlines()), len(b.splitlines())) + 1


def _run(block: ReportBlock, root: Path) -> None:
    out = block.out_dir(root)
    out.parent.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "train.cli", *block.argv, "--out", str(out)]
    print(f"masenv report: {block.command()}", flush=True)
    subprocess.run(argv, cwd=root, check=True)


def cli(args: argparse.Namespace) -> int:
    """Run ``masenv report``; return the exit code."""
    root = Path(args.root).resolve()
    blocks = select(args.only)  # every check before any run
    if args.list:
        for b in blocks:
            print(f"{b.name}: {b.command()}")
        return 0
    if args.check:
        problems = check(root)
        for p in problems:
            print(f"masenv report: {p}", file=sys.stderr)
        print(
            f"masenv report: {len(problems)} difference(s)"
            if problems
            else "masenv report: ok"
        )
        return 1 if problems else 0
    for b in blocks:
        _run(b, root)
    bodies = {b.name: text for b in blocks if (text := _expected(b, root)) is not None}
    for doc in documents(root):
        if doc.is_file() and replace_blocks(doc, bodies):
            print(f"masenv report: rewrote {doc.relative_to(root)}")
    return 0
