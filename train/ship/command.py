"""``masenv models``: list, check and re-make the shipped models.

::

    masenv models list                 # every shipped model and its command
    masenv models check                # models/ and the manifest agree
    masenv models remake               # train every model again, install, report
    masenv models remake --only default/ars,default/pid-ff --no-report
    masenv models remake --smoke --models-root /tmp/m --no-report   # seconds

``remake`` runs each entry's command (:mod:`train.ship.manifest`) as its own
``masenv`` process writing to ``--work/SCENARIO--ROW``, installs the result into
``models/`` atomically (:func:`train.ship.install.install`) and then, unless
``--no-report``, runs ``masenv report`` so every README table is made from the new
models. Every check (the selection, the work and model directories) runs before
the first command; an interrupted or failed command leaves its shipped model as
it was.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

from train.common.outputs import check_target
from train.ship.install import install
from train.ship.manifest import (
    MODELS_DIR,
    SHIPPED,
    ShippedModel,
    by_path,
    listed_dirs,
    model_dirs,
)

__all__ = ["add_arguments", "check", "cli", "recorded_command", "select"]

#: Default directory of the training runs of ``remake`` (git-ignored ``runs/``).
WORK_DIR = Path("runs") / "remake"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``masenv models``."""
    parser.add_argument("action", choices=("list", "check", "remake"))
    parser.add_argument(
        "--only", default=None, help="comma-separated SCENARIO/ROW (default: all)"
    )
    parser.add_argument(
        "--root", default=".", help="repository root (default: the current directory)"
    )
    parser.add_argument(
        "--models-root",
        default=None,
        help="where models are installed (default: ROOT/models)",
    )
    parser.add_argument(
        "--work", default=None, help=f"training runs (default: ROOT/{WORK_DIR})"
    )
    parser.add_argument(
        "--smoke",
        action="store_true",
        help="tiny budgets (checks the pipeline; needs --models-root elsewhere)",
    )
    parser.add_argument(
        "--no-report", action="store_true", help="do not run `masenv report` after"
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="print the commands, run nothing"
    )


def select(only: str | None) -> tuple[ShippedModel, ...]:
    """The entries named by ``--only`` (all when None); unknown names raise."""
    if only is None:
        return SHIPPED
    names = [n.strip() for n in only.split(",") if n.strip()]
    if not names:
        raise ValueError("--only: give at least one SCENARIO/ROW")
    wanted = {by_path(n).path for n in names}
    return tuple(e for e in SHIPPED if e.path in wanted)


#: Where each install kind records the command that made it (file, JSON keys).
_RECORDED: dict[str, tuple[str, tuple[str, ...]]] = {
    "run": ("provenance.json", ("command",)),
    "batched": ("policy.json", ("info", "command")),
    "tuned": ("tuned.json", ("provenance", "command")),
    "ars": ("policy.json", ("info", "provenance", "command")),
}


def recorded_command(entry: ShippedModel, model: Path) -> str | None:
    """The command recorded in a shipped directory's provenance (None if none)."""
    name, keys = _RECORDED[entry.install]
    path = model / name
    if not path.is_file():
        return None
    doc: Any = json.loads(path.read_text())
    for k in keys:
        doc = doc.get(k) if isinstance(doc, dict) else None
    return doc if isinstance(doc, str) else None


def _without_out(words: list[str]) -> list[str]:
    if "--out" in words:
        i = words.index("--out")
        del words[i : i + 2]
    return words


def check(models_root: Path) -> list[str]:
    """Every disagreement between ``models_root`` and :data:`SHIPPED`.

    A directory holding a bundle but no entry, an entry without its directory,
    and an entry whose line is not the command recorded in the directory's
    provenance (unless the entry says why) are problems. Commands recorded before
    they were shell-quoted are compared word by word on whitespace.
    """
    on_disk, listed = set(model_dirs(models_root)), set(listed_dirs())
    problems = [
        f"{d}: in {MODELS_DIR}/ but not in train/ship/manifest.py"
        for d in sorted(on_disk - listed)
    ]
    problems += [
        f"{d}: listed but not in {MODELS_DIR}/" for d in sorted(listed - on_disk)
    ]
    for entry in SHIPPED:
        if entry.path not in on_disk or entry.recorded_differs:
            continue
        recorded = recorded_command(entry, models_root / entry.path)
        if recorded is None:
            problems.append(f"{entry.path}: no recorded command")
            continue
        want = " ".join(("masenv", *entry.argv)).split()
        if _without_out(recorded.split()) != want and _without_out(
            shlex.split(recorded)
        ) != ["masenv", *entry.argv]:
            problems.append(
                f"{entry.path}: recorded command {recorded!r} is not the manifest's "
                f"`masenv {entry.line}`"
            )
    return problems


def _paths(args: argparse.Namespace) -> tuple[Path, Path, Path]:
    root = Path(args.root).resolve()
    models = Path(args.models_root).resolve() if args.models_root else root / MODELS_DIR
    work = Path(args.work).resolve() if args.work else root / WORK_DIR
    return root, models, work


def _remake(args: argparse.Namespace, entries: tuple[ShippedModel, ...]) -> int:
    root, models, work = _paths(args)
    if args.smoke and models == (root / MODELS_DIR).resolve():
        raise ValueError("--smoke: give --models-root outside the repository's models/")
    if args.smoke and not args.no_report:
        raise ValueError(
            "--smoke: the report is made from real models (add --no-report)"
        )
    outs = {e.path: work / e.slug for e in entries}
    for e in entries:  # every target checked before the first (long) command
        check_target(outs[e.path], "--work")
        check_target(models / e.path, "--models-root", ("policy.json", "tuned.json"))
    for e in entries:
        argv = e.command(outs[e.path], smoke=args.smoke)
        line = shlex.join(("masenv", *argv))
        print(f"masenv models: {line}", flush=True)
        if args.dry_run:
            continue
        subprocess.run([sys.executable, "-m", "train.cli", *argv], cwd=root, check=True)
        done = install(e, outs[e.path], models, command=line, smoke=args.smoke)
        print(f"masenv models: installed {done}", flush=True)
    if not args.no_report and not args.dry_run:
        print("masenv models: masenv report", flush=True)
        subprocess.run(
            [sys.executable, "-m", "train.cli", "report"], cwd=root, check=True
        )
    return 0


def cli(args: argparse.Namespace) -> int:
    """Run ``masenv models``; return the exit code."""
    entries = select(args.only)
    _, models, _ = _paths(args)
    if args.action == "list":
        for e in entries:
            print(f"{e.path}: masenv {e.line}")
        return 0
    if args.action == "check":
        problems = check(models)
        for p in problems:
            print(f"masenv models: {p}", file=sys.stderr)
        print(
            f"masenv models: {len(problems)} problem(s)"
            if problems
            else "masenv models: ok"
        )
        return 1 if problems else 0
    return _remake(args, entries)
