"""Command lines of the batched PPO trainer (:mod:`train.learn.batched_ppo`).

``masenv train ppo|mappo --engine torch`` (:func:`cli`, the engine's entry in
``train.learn.command.TRAINERS``) and ``python -m train.learn.batched_command``
(:func:`main`, every trainer option as a flag).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from train.learn.batched_ppo import CRITICS, REWARDS, BatchedPPOConfig, train

__all__ = ["cli", "main"]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.learn.batched_command``: train, select, write ``OUT/best``."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m train.learn.batched_command", description=main.__doc__
    )
    defaults = BatchedPPOConfig()
    parser.add_argument("--scenario", default=defaults.scenario)
    parser.add_argument("--critic", choices=CRITICS, default=defaults.critic)
    parser.add_argument("--total-steps", type=int, default=defaults.total_steps)
    parser.add_argument("--num-envs", type=int, default=defaults.num_envs)
    parser.add_argument("--reward", choices=REWARDS, default=defaults.reward)
    parser.add_argument("--stagger", action="store_true")
    parser.add_argument("--eval-every", type=int, default=defaults.eval_every)
    parser.add_argument("--threads", type=int, default=defaults.threads)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    try:
        cfg = BatchedPPOConfig(
            scenario=args.scenario,
            critic=args.critic,
            total_steps=args.total_steps,
            num_envs=args.num_envs,
            reward=args.reward,
            stagger=args.stagger,
            eval_every=args.eval_every,
            threads=args.threads,
            seed=args.seed,
        )
    except ValueError as exc:
        parser.error(str(exc))
    res = train(cfg, args.out, log=print)
    print(f"{res.agent_steps} agent-steps in {res.wall_s:.0f} s -> {args.out}/best")
    return 0


def cli(args: Any) -> int:
    """``masenv train ppo|mappo --engine torch``: this trainer from the train flags.

    ``ppo`` trains IPPO (local critic), ``mappo`` the centralised critic; the
    flags ``--scenario``, ``--timesteps`` (agent-steps), ``--n-envs``, ``--seed``,
    ``--horizon`` (training episode length) and ``--out`` map to
    :class:`BatchedPPOConfig` (whose defaults are the shipped recipe), and
    ``--set FIELD=VALUE`` sets any other field (the one ``--set`` grammar).
    ``--out`` is checked first.
    """

    from train.common.outputs import check_target
    from train.common.overrides import parse_value, split_assignment

    fields = {f.name for f in dataclasses.fields(BatchedPPOConfig)}
    kw: dict[str, Any] = {"critic": "central" if args.kind == "mappo" else "local"}
    for name, flag in (
        ("scenario", args.scenario),
        ("total_steps", args.timesteps),
        ("num_envs", args.n_envs),
        ("seed", args.seed),
        ("episode_seconds", getattr(args, "horizon", None)),
    ):
        if flag is not None:
            kw[name] = flag
    for item in args.set:
        key, text = split_assignment(item)
        if key not in fields:
            raise ValueError(f"--set {key}: not a field of the batched trainer")
        value = parse_value(text, key)
        kw[key] = tuple(value) if isinstance(value, list) else value
    cfg = BatchedPPOConfig(**kw)
    out = args.out or f"runs/{cfg.scenario}-{args.kind}-torch"
    check_target(out)
    res = train(cfg, out, log=print)
    print(f"{res.agent_steps} agent-steps in {res.wall_s:.0f} s -> {out}/best")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
