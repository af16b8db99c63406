"""``masenv bench --suite NAME``: the options of a suite run, then the run."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from train.bench.settings import DEFAULT_CHUNK, BenchError
from train.bench.suite_report import markdown, write
from train.bench.suite_run import TRAINED_ON, SuiteConfig, default_rows, run_suite
from train.bench.suites import get_suite
from train.bench.tuning import tuned_options
from train.common.outputs import check_target, figures_skip_reason

__all__ = ["run_suite_command", "suite_config"]

#: Bench options a suite run refuses (each condition sets its own scenario).
_REFUSED = (("decompose", "--decompose"), ("write_golden", "--write-golden"))


def suite_config(
    args: argparse.Namespace,
    seeds: tuple[tuple[int, ...], str],
    policies: dict[str, str],
    options: dict[str, dict[str, Any]],
    given_tuned: dict[str, str] | None = None,
) -> SuiteConfig:
    """A checked :class:`SuiteConfig` from ``masenv bench --suite`` arguments.

    A tuned row (``atcbaic-tuned``, ``pid-ff``) runs, on every condition, the
    values tuned on the suite's training scenario (its shipped ``tuned.json``, or
    a ``--policy`` tuning run), never its specification constants; a ``--set`` of
    the row wins over the file, as in the bench.
    """
    given_tuned = {} if given_tuned is None else given_tuned
    try:
        get_suite(args.suite)
    except ValueError as exc:
        raise BenchError(str(exc), "--suite") from None
    if args.scenario != "default":
        raise BenchError(
            "--suite: the conditions set the scenarios; drop --scenario", "--scenario"
        )
    for attr, option in _REFUSED:
        if getattr(args, attr, False):
            raise BenchError(f"--suite: {option} is not available", option)
    if args.controllers is None:
        rows = default_rows()
        names = ",".join(rows)
    else:
        names = args.controllers
        rows = tuple(c.strip() for c in names.split(",") if c.strip())
    unused = sorted((set(policies) | set(given_tuned)) - set(rows))
    if unused:
        raise BenchError(f"bundles for {unused}, which are not benchmarked", "--policy")
    tuned_paths, tuned_opts = tuned_options(rows, TRAINED_ON, given_tuned)
    options = dict(options)
    for row, opts in tuned_opts.items():  # a --set of the row wins over its file
        options[row] = {**opts, **options.get(row, {})}
    seed_list, seeds_text = seeds
    check_target(args.out)
    return SuiteConfig(
        suite=args.suite,
        controllers=rows,
        seeds=seed_list,
        horizon=args.horizon,
        chunk_size=args.chunk_size,
        policies=policies,
        tuned=tuned_paths,
        controller_options=options,
        out=args.out,
        figures=not args.no_figures,
        progress=not args.no_progress,
        command=(
            f"masenv bench --suite {args.suite} --controllers {names} {seeds_text} "
            f"--horizon {args.horizon:g}"
            + (
                ""
                if args.chunk_size == DEFAULT_CHUNK
                else f" --chunk-size {args.chunk_size}"
            )
            + "".join(f" --policy {p}" for p in args.policy)
            + "".join(f" --set {o}" for o in args.set)
        ),
    )


def run_suite_command(
    args: argparse.Namespace,
    seeds: tuple[tuple[int, ...], str],
    policies: dict[str, str],
    options: dict[str, dict[str, Any]],
    tuned: dict[str, str] | None = None,
) -> int:
    """Run the suite, write its outputs, print its table; return the exit code."""
    cfg = suite_config(args, seeds, policies, options, tuned)
    figures = cfg.figures
    if figures and (reason := figures_skip_reason()) is not None:
        print(f"masenv bench: figure skipped: {reason}", file=sys.stderr)
        figures = False
    start = time.perf_counter()
    doc = run_suite(cfg)
    out = write(doc, cfg.out, figures=figures)
    print(markdown(doc))
    print(
        f"{len(cfg.controllers)} rows x {len(doc['conditions'])} conditions x "
        f"{len(cfg.seeds)} seeds x {cfg.horizon:g} s: {doc['cpu_s']:.0f} CPU-s, "
        f"{time.perf_counter() - start:.0f} s; results in {out}"
    )
    return 0
