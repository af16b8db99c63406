"""The ``masenv`` console script: ``masenv <command> [options]``.

Commands are registered by one function each::

    @register_command
    def _add_bench(sub):
        p = sub.add_parser("bench", help="...")
        p.add_argument(...)
        p.set_defaults(handler=_run_bench)   # handler(args) -> exit code

so adding a command (``bench``, ``train``) touches nothing else. Handlers return
an exit code. Handlers check every input before any long work; a
:class:`~masenv.simulator.validation.OptionError` (or another :class:`ValueError`)
raised by a
handler (unknown scenario or policy, invalid option values, an output path that
cannot be written) is printed as one line, ``masenv <command>: error: <option>:
...``, and gives exit code 2, like argparse's own usage errors (which are one line
too here: the usage text is left to ``--help``).

This is the only module of the package that prints.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

__all__ = ["build_parser", "main", "register_command"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (``prog: error: message``, exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


#: Exit code of usage errors (argparse's convention).
EXIT_USAGE = 2

SubParsers = Any  # argparse._SubParsersAction, private in typeshed
Registrar = Callable[[SubParsers], None]

_REGISTRARS: list[Registrar] = []


def register_command(fn: Registrar) -> Registrar:
    """Register a function that adds one sub-command to the parser.

    Parameters
    ----------
    fn : callable
        ``fn(subparsers)``: calls ``subparsers.add_parser(name, ...)``, adds the
        options and sets ``handler=callable(args) -> int`` with ``set_defaults``.

    Returns
    -------
    callable
        ``fn`` itself (usable as a decorator).
    """
    _REGISTRARS.append(fn)
    return fn


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered sub-command."""
    from masenv import __version__

    parser = _Parser(
        prog="masenv",
        description="Heterogeneous multi-agent consensus with state delays and "
        "motor backlash: simulator and benchmark.",
    )
    parser.add_argument("--version", action="version", version=f"masenv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for registrar in _REGISTRARS:
        registrar(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``masenv`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success, 2 on usage errors (argparse's own usage errors
        raise :class:`SystemExit` with code 2).
    """
    from train.common.provenance import ARGV_ATTR

    parser = build_parser()
    given = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(given)
    setattr(args, ARGV_ATTR, tuple(given))
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    from masenv.simulator.validation import OptionError

    try:
        return int(handler(args))
    except OptionError as exc:
        print(f"masenv {args.command}: error: {exc.line()}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as exc:
        print(f"masenv {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


# ------------------------------------------------------------------------ simulate
def _formats(text: str) -> tuple[str, ...]:
    from train.simulate import WRITERS

    items = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in items if s not in WRITERS or s == "png"]
    if bad or not items:
        raise argparse.ArgumentTypeError(
            f"expected a comma list of npz, csv (got {text!r}); the PNG is "
            "controlled by --no-plot"
        )
    return items


@register_command
def _add_simulate(sub: SubParsers) -> None:
    p = sub.add_parser(
        "simulate",
        help="run one episode and write trajectory.npz/.csv/.png",
        description="Run one episode of a scenario on the batched core (B=1) under "
        "a policy and write trajectory.npz, trajectory.csv and trajectory.png. "
        "Controller policies default to --substeps 1: the paper's controller runs "
        "at the 2 ms plant rate; zero/random keep the scenario's substeps (10, "
        "the 20 ms RL period).",
    )
    p.add_argument(
        "--scenario",
        default="default",
        help="registered scenario name or a scenario JSON file",
    )
    p.add_argument(
        "--policy",
        default="zero",
        help="zero, random, or a controller name of the controllers registry",
    )
    p.add_argument("--seed", type=int, default=0, help="environment seed, 0 .. 2**63-1")
    p.add_argument(
        "--horizon", type=float, default=None, help="episode length in seconds"
    )
    p.add_argument(
        "--substeps", type=int, default=None, help="plant steps per env step"
    )
    p.add_argument(
        "--out",
        default="out/simulate",
        help="output directory (new, empty, or an earlier masenv run's; replaced "
        "atomically)",
    )
    p.add_argument("--no-plot", action="store_true", help="skip trajectory.png")
    p.add_argument(
        "--format",
        type=_formats,
        default=("npz", "csv"),
        help="comma list of data files to write: npz, csv (default: npz,csv)",
    )
    p.set_defaults(handler=_run_simulate)


def _run_simulate(args: argparse.Namespace) -> int:
    from train.common.outputs import check_target, figures_skip_reason
    from train.simulate import prepare, rms_tracking_error, simulate, write_outputs

    # every check before the episode: seed, scenario, overrides, policy, size, --out
    prep = prepare(
        args.scenario,
        args.policy,
        args.seed,
        horizon=args.horizon,
        substeps=args.substeps,
    )
    out = check_target(args.out)
    formats = tuple(args.format)
    if not args.no_plot:
        reason = figures_skip_reason()
        if reason is None:
            formats += ("png",)
        else:
            print(f"masenv simulate: trajectory.png skipped: {reason}", file=sys.stderr)
    t0 = time.perf_counter()
    traj = simulate(prep.scenario, prep.policy, prep.seed, steps=prep.steps)
    wall = time.perf_counter() - t0
    command = "masenv simulate " + " ".join(
        f"--{k} {v}"
        for k, v in (
            ("scenario", args.scenario),
            ("policy", args.policy),
            ("seed", args.seed),
            ("horizon", args.horizon),
            ("substeps", args.substeps),
        )
        if v is not None
    )
    paths = write_outputs(traj, out, formats, command=command)
    err = rms_tracking_error(traj)
    status = " (stopped: state diverged)" if traj.diverged else ""
    print(
        f"scenario {prep.scenario.name}, policy {traj.policy}, seed {traj.seed}: "
        f"{traj.num_steps} env steps of {traj.dt * 1e3:g} ms = "
        f"{traj.t[-1]:g} s simulated in {wall:.2f} s{status}"
    )
    if traj.clipped_steps:
        print(f"actions clipped to [-1, 1] in {traj.clipped_steps} steps")
    print("RMS tracking error |y_j - y_r| over the second half:")
    for name, value in zip(traj.agents, err.tolist(), strict=True):
        print(f"  {name}: {value:.4g}")
    for path in paths:
        print(f"wrote {path}")
    return 0


# --------------------------------------------------------------------------- speed
def _case_list(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


@register_command
def _add_speed(sub: SubParsers) -> None:
    p = sub.add_parser(
        "speed",
        help="throughput benchmark (ParallelEnv, mpe2, batched core, floor)",
        description="Throughput benchmark on the default scenario: cases "
        "interleaved in one process, presampled actions, medians with spread "
        "(max-min)/median, a Python calibration loop, and a memory check.",
    )
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds")
    p.add_argument(
        "--seconds", type=float, default=2.0, help="duration of one repeat per case"
    )
    p.add_argument("--batch", type=int, default=1024, help="B of the batched case")
    p.add_argument("--scenario", default="default", help="scenario name")
    p.add_argument(
        "--cases",
        type=_case_list,
        default=None,
        help="comma list of case keys (default: all default cases)",
    )
    p.add_argument(
        "--memory-steps",
        type=int,
        default=1000,
        help="episode length L of the memory check (0 skips it)",
    )
    p.add_argument(
        "--ppo",
        action="store_true",
        help="run the PPO cases instead: end-to-end PPO fps with ATCBAIC in the loop "
        "(residual env) next to a zero-cost env, SB3 defaults and n_envs=8 (needs "
        "the rl extra; ~1 min per repeat, use --repeats 2)",
    )
    p.add_argument("--json", default=None, help="also write the results as JSON")
    p.add_argument(
        "--out",
        default=None,
        help="also write DIR/results.md (the tables printed) and DIR/results.json, "
        "committed as one run directory (what `masenv report` stores)",
    )
    p.set_defaults(handler=_run_speed)


def speed_command(args: argparse.Namespace) -> str:
    """The ``masenv speed`` command line of ``args``, without where it writes
    (``--out``, ``--json``): what a run directory's manifest records."""
    parts = [
        "masenv speed",
        f"--repeats {args.repeats}",
        f"--seconds {args.seconds:g}",
        f"--batch {args.batch}",
        f"--scenario {shlex.quote(args.scenario)}",
        f"--memory-steps {args.memory_steps}",
    ]
    if args.cases:
        parts.append("--cases " + ",".join(args.cases))
    if args.ppo:
        parts.append("--ppo")
    return " ".join(parts)


def _run_speed(args: argparse.Namespace) -> int:
    from train.speed.command import run_speed
    from train.speed.markdown import format_markdown
    from train.speed.ppo_cases import PPO_CASES
    from train.speed.registry import BenchSettings

    # closed-loop controller cases live in train/ (they need the controllers)
    with contextlib.suppress(ImportError):
        import train.speed.cases  # noqa: F401
    importlib.import_module("train.speed.clients")  # client cases (skip w/o torchrl)

    cases = args.cases
    if args.ppo:
        cases = (*(cases or ()), *PPO_CASES)
    settings = BenchSettings(
        repeats=args.repeats,
        seconds=args.seconds,
        batch=args.batch,
        scenario=args.scenario,
        memory_steps=args.memory_steps,
        cases=cases,
    )
    from train.common.outputs import (
        RunDirectory,
        check_file_target,
        check_target,
        write_file_atomic,
    )

    path = None if args.json is None else check_file_target(args.json, "--json")
    out = None if args.out is None else check_target(args.out)
    result = run_speed(settings)
    text = format_markdown(result)
    print(text)
    data = json.dumps(result, indent=1) + "\n"
    if path is not None:
        write_file_atomic(path, data)
        print(f"\nwrote {path}")
    if out is not None:
        command = speed_command(args)
        with RunDirectory(out, "speed", command=command) as run_dir:
            (run_dir.path / "results.md").write_text(text + "\n")
            (run_dir.path / "results.json").write_text(data)
            final = run_dir.commit()
        print(f"\nresults in {final}")
    return 0


# --------------------------------------------------------------------------- bench
@register_command
def _add_bench(sub: SubParsers) -> None:
    from train.bench.cli import add_arguments, cli

    p = sub.add_parser(
        "bench",
        help="benchmark controllers on seeds with common random numbers",
        description="Run every controller on every seed (common random numbers: "
        "same disturbances, noise, delays and initial conditions), print the "
        "metrics table and the paper-claim lines, and write results.json/.md/.csv "
        "and figures into --out.",
    )
    add_arguments(p)
    p.set_defaults(handler=cli)


# --------------------------------------------------------------------------- sweep
@register_command
def _add_sweep(sub: SubParsers) -> None:
    from train.sweep.command import add_arguments, cli  # no ray: the engine imports it

    p = sub.add_parser(
        "sweep",
        help="benchmark a grid of scenarios x controller parameters on Ray",
        description="Run masenv bench at every point of a grid (scenarios x "
        "--set parameter values) as one pool of seed-chunk tasks on a local or "
        "joined Ray cluster. Finished tasks are stored one by one in OUT/store, "
        "so rerunning the same command resumes; OUT/results holds each point's "
        "bench results (results.json/.md/.csv, bit-identical per seed to the "
        "serial bench) and summary.md/.csv/index.json across the grid.",
    )
    add_arguments(p)
    p.set_defaults(handler=cli)


# --------------------------------------------------------------------------- train
@register_command
def _add_train(sub: SubParsers) -> None:
    p = sub.add_parser(
        "train",
        help="train a PPO policy (from scratch or residual on ATCBAIC/PID)",
        description="Train PPO with parameter sharing on a scenario: 'ppo' learns "
        "the env's own action from scratch, 'residual' learns a correction "
        "u = sat(u_base + beta a_res) on top of the base controller running at "
        "its 2 ms design rate inside each 20 ms RL step. Writes config.json, "
        "policy/ (loadable bundle), checkpoints/, logs/ (CSV, TensorBoard), "
        "eval.csv and result.json into --out. Needs the 'rl' extra.",
    )
    from train.learn.config import add_arguments  # no torch: the handler imports SB3
    from train.learn.rllib_config import add_arguments as add_engine_arguments  # no ray

    add_arguments(p)
    add_engine_arguments(p)
    p.set_defaults(handler=_run_train)


def _run_train(args: argparse.Namespace) -> int:
    from train.learn.command import cli

    return cli(args)


# ---------------------------------------------------------------------------- tune
@register_command
def _add_tune(sub: SubParsers) -> None:
    from train.learn.tune import add_arguments, cli

    p = sub.add_parser(
        "tune",
        help="tune a scripted row's design constants with ARS (atcbaic, pid-ff, "
        "inverse)",
        description="Tune the design constants of ATCBAIC (row atcbaic-tuned) or of "
        "the consensus PID with feed-forward (row pid-ff) in log space around "
        "their defaults, or identify ATCBAIC's per-agent backlash inverse (slope, "
        "right and left crossing; row atcbaic-ars-inverse) around the designer's, "
        "with the ARS update and episode cost of masenv train ars, "
        "within a budget of simulated env-seconds (training seeds 1000+, "
        "selection on seeds 100-104). Writes tuned.json (the values and the "
        "tuning record the bench loads), history.json and checkpoints/.",
    )
    add_arguments(p)
    p.set_defaults(handler=cli)


# -------------------------------------------------------------------------- report
@register_command
def _add_report(sub: SubParsers) -> None:
    from train.report.command import add_arguments, cli

    p = sub.add_parser(
        "report",
        help="re-make (or --check) every generated README table from its command",
        description="Run the command of every generated table (bench, speed), store "
        "its output under docs/report/NAME/ and rewrite the marked blocks of "
        "README.md and docs/*.md; --check compares without running.",
    )
    add_arguments(p)
    p.set_defaults(handler=cli)


# -------------------------------------------------------------------------- models
@register_command
def _add_models(sub: SubParsers) -> None:
    from train.ship.command import add_arguments, cli

    p = sub.add_parser(
        "models",
        help="list, check or re-make the shipped models (then the README tables)",
        description="Every directory of models/ has one training command in "
        "train/ship/manifest.py. `remake` runs them, installs each result "
        "atomically with a generated PROVENANCE.md, then runs `masenv report`; "
        "`check` verifies that models/ and the manifest agree.",
    )
    add_arguments(p)
    p.set_defaults(handler=cli)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
