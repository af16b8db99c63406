"""``masenv train``: pick the engine of a learner and hand the run to its trainer.

``masenv train KIND`` looks ``KIND`` up in the learner registry
(:func:`agents.registry.by_command`), takes ``--engine`` (default: the kind's
first engine) and calls the ``cli(args)`` of that engine's trainer module in
:data:`TRAINERS`; ``masenv train curve`` plots learning curves. The trainers
share their helpers through :mod:`train.learn.shared` and never import each other.
"""

from __future__ import annotations

import argparse
import importlib

from agents import registry
from train.learn.rllib_config import engine_of

__all__ = ["TRAINERS", "cli", "curve_cli"]

#: Trainer module of each engine (its ``cli(args)`` runs ``masenv train``); the
#: module is imported only when a run uses it (SB3: the ``rl`` extra, RLlib: ``ray``).
TRAINERS: dict[str, str] = {
    "sb3": "train.learn.sb3",
    "rllib": "train.learn.rllib",
    "linear": "train.learn.ars",
    "torch": "train.learn.batched_command",
    "benchmarl": "train.learn.benchmarl_command",
}


def curve_cli(args: argparse.Namespace) -> int:
    """``masenv train curve``: the learning curves of ``--runs`` as one PNG."""
    runs = [r for r in args.runs.split(",") if r]
    if not runs:
        raise ValueError("curve: pass --runs DIR[,DIR...]")
    labels = [s for s in args.labels.split(",") if s] or None
    if labels is not None and len(labels) != len(runs):
        raise ValueError("curve: --labels needs one label per run")
    from train.learn.sb3 import plot_learning_curves

    out = plot_learning_curves(runs, args.out or "learning_curve.png", labels)
    print(f"wrote {out}")
    return 0


def trainer_of(args: argparse.Namespace) -> str:
    """The trainer module of parsed ``masenv train KIND`` arguments.

    Raises
    ------
    ValueError
        For an unknown kind, an engine the kind has no bundles of (naming both)
        or an engine without a trainer.
    """
    learner = registry.by_command(args.kind)
    engine = engine_of(args, learner.engines[0])
    if engine not in learner.engines:
        raise ValueError(
            f"--engine {engine}: {args.kind!r} trains on {', '.join(learner.engines)}"
        )
    if engine not in TRAINERS:
        raise ValueError(f"--engine {engine}: no trainer (known: {tuple(TRAINERS)})")
    return TRAINERS[engine]


def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv train`` (the trainer prints a short summary)."""
    if args.kind == "curve":
        return curve_cli(args)
    trainer = importlib.import_module(trainer_of(args))
    status: int = trainer.cli(args)
    return status
