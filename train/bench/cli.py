"""``masenv bench``: its options, their parsing into a :class:`BenchConfig`, the run."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Any

from train.bench import execute
from train.bench.bundles import available_learned, learned_row, load_checked
from train.bench.decompose import markdown as decomposition_markdown
from train.bench.golden import GOLDEN_PATH, write_golden
from train.bench.merge import figure_traces, merge
from train.bench.pipeline import attach_decomposition
from train.bench.planning import plan
from train.bench.report import claim_lines, markdown_table, tuning_lines, write
from train.bench.settings import (
    DEFAULT_CHUNK,
    DEFAULT_CONTROLLERS,
    MAX_SEEDS,
    BenchConfig,
    BenchError,
    parse_seeds,
)
from train.bench.tuning import is_tuned_dir, shipped_tuned, tuned_options
from train.common.outputs import check_target, figures_skip_reason
from train.common.overrides import controller_field, parse_value, split_assignment

__all__ = ["add_arguments", "cli", "config_from_args", "policy_args", "seeds_from_args"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of ``masenv bench``."""
    parser.add_argument(
        "--scenario",
        default="default",
        help="registered scenario name or a scenario JSON file",
    )
    parser.add_argument(
        "--controllers",
        default=None,
        help="comma list (default: the five scripted controllers, plus ppo and "
        "ppo-residual where a trained policy ships for the scenario)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME.FIELD=VALUE",
        help="override a controller parameter, e.g. atcbaic.observer_init=zero or "
        "pid.backlash_compensation=false (repeatable; fields of the controller's "
        "parameter dataclass; values: JSON literals, tuples, else the text)",
    )
    parser.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="PATH",
        help="trained policy bundle for a learned row (its kind decides the row), or "
        "a masenv tune run directory for atcbaic-tuned / pid-ff (its tuned.json "
        "decides the row); repeatable",
    )
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument(
        "--seeds",
        default=None,
        help="seeds: one seed '7', a list '1,3,7' or a range '100-104' "
        "(default: --num-seeds 5)",
    )
    seeds.add_argument(
        "--num-seeds",
        type=int,
        default=None,
        metavar="K",
        help="the seeds 0..K-1",
    )
    parser.add_argument("--horizon", type=float, default=40.0, help="seconds")
    parser.add_argument(
        "--chunk-size",
        type=int,
        default=DEFAULT_CHUNK,
        help=f"seeds per batch (task); bounds the memory (default {DEFAULT_CHUNK})",
    )
    parser.add_argument("--out", default="results", help="output directory")
    parser.add_argument(
        "--decompose",
        action="store_true",
        help="also print the error decomposition (nocomp / identified / adaptive "
        "inverse and the privileged oracle rows: true inverse, ideal actuators, "
        "true neighbour rates) and each cause's share of the RMS",
    )
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--suite",
        default=None,
        metavar="NAME",
        help="run every row on every condition of a suite (heldout: other leaders, "
        "noise, link delays, worn backlash, large and random graphs; "
        "train/bench/suites.py), learned rows without retraining",
    )
    parser.add_argument(
        "--write-golden",
        action="store_true",
        help="regenerate tests/regression/golden_metrics.json",
    )


def seeds_from_args(args: argparse.Namespace) -> tuple[tuple[int, ...], str]:
    """The seeds of ``--seeds`` / ``--num-seeds`` and how they were given."""
    if args.seeds is not None:
        return parse_seeds(args.seeds), f"--seeds {args.seeds}"
    count = 5 if args.num_seeds is None else args.num_seeds
    if not 1 <= count <= MAX_SEEDS:
        raise BenchError(
            f"--num-seeds: must be in [1, {MAX_SEEDS}], got {count}", "--num-seeds"
        )
    return tuple(range(count)), f"--num-seeds {count}"


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """A checked :class:`BenchConfig` from ``masenv bench`` arguments.

    Every check that does not need a simulation runs here or in :func:`plan`,
    which the CLI calls before any work; errors are :class:`BenchError`.
    """
    seeds, seeds_text = seeds_from_args(args)
    given_tuned = tuned_args([p for p in args.policy if is_tuned_dir(p)])
    policies = policy_args([p for p in args.policy if not is_tuned_dir(p)])
    options = _option_args(args.set)
    names = args.controllers
    if names is None:
        tuned = [
            r
            for r in (*shipped_tuned(args.scenario), *sorted(given_tuned))
            if r not in DEFAULT_CONTROLLERS
        ]
        learned = sorted(set(available_learned(args.scenario)) | set(policies))
        names = ",".join((*DEFAULT_CONTROLLERS, *dict.fromkeys(tuned), *learned))
    listed = tuple(c.strip() for c in names.split(",") if c.strip())
    tuned_paths, tuned_opts = tuned_options(listed, args.scenario, given_tuned)
    for row, opts in tuned_opts.items():  # a --set of the row wins over its file
        options[row] = {**opts, **options.get(row, {})}
    unused = sorted((set(policies) | set(given_tuned)) - set(listed))
    if unused:
        raise BenchError(
            f"bundles for {unused}, which are not benchmarked (add them to "
            "--controllers)",
            "--policy",
        )
    check_target(args.out)
    return BenchConfig(
        scenario=args.scenario,
        controllers=listed,
        policies=policies,
        tuned=tuned_paths,
        controller_options=options,
        seeds=seeds,
        horizon=args.horizon,
        out=args.out,
        figures=not args.no_figures,
        progress=not args.no_progress,
        chunk_size=args.chunk_size,
        decompose=args.decompose,
        command=(
            f"masenv bench --scenario {args.scenario} --controllers "
            f"{names} {seeds_text} --horizon {args.horizon:g}"
            + (
                ""
                if args.chunk_size == DEFAULT_CHUNK
                else f" --chunk-size {args.chunk_size}"
            )
            + "".join(f" --policy {p}" for p in args.policy)
            + "".join(f" --set {o}" for o in args.set)
            + (" --decompose" if args.decompose else "")
        ),
    )


def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv bench`` (prints the table and the claim lines).

    Every input is checked (seeds, controllers, options, policy bundles, scenario,
    output directory, window, memory) before the first simulation; an error is one
    line naming the option (exit code 2 via :func:`train.cli.main`).
    """
    if args.write_golden:
        write_golden()
        print(f"wrote {GOLDEN_PATH}")
        return 0
    if args.suite is not None:
        from train.bench.suite_command import run_suite_command

        seeds = seeds_from_args(args)
        tuned = tuned_args([p for p in args.policy if is_tuned_dir(p)])
        return run_suite_command(
            args,
            seeds,
            policy_args([p for p in args.policy if not is_tuned_dir(p)]),
            _option_args(args.set),
            tuned,
        )
    cfg = config_from_args(args)  # OptionError: one line via train.cli.main
    tasks = plan(cfg)
    figures = cfg.figures
    if figures and (reason := figures_skip_reason()) is not None:
        print(f"masenv bench: figures skipped: {reason}", file=sys.stderr)
        figures = False
    start = time.perf_counter()
    results = execute.run_serial(tasks, cfg.progress)
    doc = attach_decomposition(cfg, merge(cfg, results))
    out = write(doc, figure_traces(results), cfg.out, figures=figures)
    print(markdown_table(doc))
    print()
    for line in tuning_lines(doc):
        print(line)
    for line in claim_lines(doc):
        print(line)
    if "decomposition" in doc:
        print()
        print(decomposition_markdown(doc["decomposition"]))
    print(
        f"\n{len(cfg.controllers)} controllers x {len(cfg.seeds)} seeds x "
        f"{cfg.horizon:g} s in {len(tasks)} tasks, "
        f"{time.perf_counter() - start:.1f} s; results in {out}"
    )
    return 0


def _option_args(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Parse ``--set name.field=value`` (:func:`train.common.overrides.parse_value`)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, text = split_assignment(item, "NAME.FIELD=VALUE")
        name, fld = controller_field(key, item)
        if fld in out.get(name, {}):
            raise BenchError(f"--set: {name}.{fld} given twice", "--set")
        out.setdefault(name, {})[fld] = parse_value(text, key)
    return out


def tuned_args(paths: Sequence[str]) -> dict[str, str]:
    """Map ``--policy`` tuning-run directories to their rows (by ``tuned.json``)."""
    from train.learn.tune import load_tuned

    out: dict[str, str] = {}
    for path in paths:
        try:
            row = str(load_tuned(path)["row"])
        except ValueError as exc:
            raise BenchError(str(exc), "--policy") from None
        if row in out:
            raise BenchError(
                f"--policy: two {row} tuned rows given ({out[row]}, {path})", "--policy"
            )
        out[row] = path
    return out


def policy_args(paths: Sequence[str]) -> dict[str, str]:
    """Map ``--policy`` paths to their rows by the kind stored in each bundle.

    Every bundle is loaded here, before any simulation.
    """
    out: dict[str, str] = {}
    for path in paths:
        pol, _ = load_checked(path)
        kind = learned_row(pol)
        if kind in out:
            raise BenchError(
                f"--policy: two {kind} policies given ({out[kind]}, {path})", "--policy"
            )
        out[kind] = path
    return out


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m train.bench.cli")
    add_arguments(_parser)
    raise SystemExit(cli(_parser.parse_args()))
