"""``masenv train``: the learning curves, or one run on the SB3 or the RLlib engine."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from train.learn import sb3
from train.learn.config import config_from_args
from train.learn.rllib_config import engine_of

__all__ = ["cli"]


def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv train`` (prints a short summary)."""
    if args.kind == "curve":
        runs = [r for r in args.runs.split(",") if r]
        if not runs:
            raise ValueError("curve: pass --runs DIR[,DIR...]")
        labels = [s for s in args.labels.split(",") if s] or None
        if labels is not None and len(labels) != len(runs):
            raise ValueError("curve: --labels needs one label per run")
        out = sb3.plot_learning_curves(runs, args.out or "learning_curve.png", labels)
        print(f"wrote {out}")
        return 0
    if engine_of(args) == "rllib":  # the RLlib engine (ray extra)
        from train.learn.rllib import cli as rllib_cli

        return rllib_cli(args)
    cfg = config_from_args(args)
    if args.out is None and not any(s.startswith("out=") for s in args.set):
        cfg = dataclasses.replace(cfg, out=f"runs/{cfg.scenario}-{cfg.kind}")
    command = "masenv " + " ".join(sys.argv[1:]) if sys.argv else None
    res = sb3.main(cfg, command=command)
    print(
        f"masenv train {cfg.kind} on {cfg.scenario}: {res.timesteps} timesteps in "
        f"{res.learn_s:.1f} s learn / {res.wall_s:.1f} s total "
        f"({res.timesteps / max(res.learn_s, 1e-9):.0f} fps end-to-end)"
    )
    print("\n".join(sb3.summary_lines(res)))
    return 0
