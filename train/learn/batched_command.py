"""Command lines of the batched PPO trainer (:mod:`train.learn.batched_ppo`).

``masenv train ppo|mappo --engine torch`` (:func:`cli`, the engine's entry in
``train.learn.command.TRAINERS``) and ``python -m train.learn.batched_command``
(:func:`main`, every trainer option as a flag).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from typing import Any

from train.learn.batched_ppo import (
    CRITICS,
    REWARDS,
    BatchedPPOConfig,
    TrainResult,
    train,
)

__all__ = ["cli", "config_from_args", "main", "tuning_record"]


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


#: Method line of the tuning record a run writes into its selected bundle.
METHOD = (
    "batched PPO (torch, {critic} critic), recipe of train/learn/batched_config.py"
    "{changed}, checkpoint chosen on validation seeds by {rule}"
)


def config_from_args(args: Any) -> BatchedPPOConfig:
    """The trainer's config from ``masenv train ppo|mappo --engine torch`` flags.

    ``ppo`` trains IPPO (local critic), ``mappo`` the centralised critic; the
    flags ``--scenario``, ``--timesteps`` (agent-steps), ``--n-envs``, ``--seed``
    and ``--horizon`` (training episode length) map to :class:`BatchedPPOConfig`
    (whose defaults are the shipped recipe), and ``--set FIELD=VALUE`` sets any
    other field (the one ``--set`` grammar).
    """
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
    return BatchedPPOConfig(**kw)


def tuning_record(
    cfg: BatchedPPOConfig, res: TrainResult, cpu_s: float, changed: Sequence[str]
) -> dict[str, Any]:
    """The record ``masenv bench`` prints for the selected bundle: method, budget
    (to the end of the run: the selection saw every validation), selection."""
    scored = [h for h in res.history if math.isfinite(h.get("score", math.nan))]
    chosen = min(scored, key=lambda h: h["score"]) if scored else res.history[-1]
    n_agents = len(chosen["rms"])
    env_steps = res.agent_steps // max(n_agents, 1)
    rule = (
        "the worst ratio to the reference row" if cfg.select_reference else "mean RMS"
    )
    return {
        "method": METHOD.format(
            critic=cfg.critic,
            changed=f" with {', '.join(changed)} changed" if changed else "",
            rule=rule,
        ),
        "budget_env_s": round(env_steps * learner_period_s(cfg), 6),
        "budget_agent_steps": int(res.agent_steps),
        "cpu_s": round(cpu_s, 1),
        "selection_seeds": list(cfg.eval_seeds),
        "selected_at_agent_steps": int(chosen["agent_steps"]),
    }


def learner_period_s(cfg: BatchedPPOConfig) -> float:
    """Seconds of one learner step of ``cfg``'s scenario."""
    from masenv import scenarios

    sim = scenarios.get(cfg.scenario).sim
    return float(sim.dt * sim.substeps)


def cli(args: Any) -> int:
    """``masenv train ppo|mappo --engine torch``: this trainer from the train flags.

    Every option is checked, and ``--out``, before any step. The run directory
    (``best/``, ``last/``, ``history.json``, ``result.json``) is committed
    atomically; ``best/policy.json`` carries the tuning record (method, budget,
    CPU, selection) and the command line.
    """
    from train.common.outputs import RunDirectory, check_target
    from train.common.provenance import command_line, provenance

    cfg = config_from_args(args)
    out = check_target(args.out or f"runs/{cfg.scenario}-{args.kind}-torch")
    command = command_line(args)
    changed = [item.split("=", 1)[0] for item in args.set]
    cpu0 = time.process_time()
    with RunDirectory(out, "train", command=command) as rd:
        res = train(cfg, rd.path, log=print)
        cpu_s = time.process_time() - cpu0
        record = tuning_record(cfg, res, cpu_s, changed)
        meta_path = rd.path / "best" / "policy.json"
        meta = json.loads(meta_path.read_text())
        meta["info"].update({"tuning": record, "command": command})
        meta_path.write_text(json.dumps(meta, indent=1, allow_nan=False) + "\n")
        summary = {
            "kind": args.kind,
            "scenario": cfg.scenario,
            "seed": cfg.seed,
            "timesteps": res.agent_steps,
            "wall_s": res.wall_s,
            "cpu_s": cpu_s,
            "tuning": record,
            "config": cfg.to_dict(),
        }
        (rd.path / "result.json").write_text(json.dumps(summary, indent=1) + "\n")
        (rd.path / "provenance.json").write_text(
            json.dumps({**provenance(command), "cpu_s": cpu_s}, indent=1) + "\n"
        )
        rd.commit()
    print(f"{res.agent_steps} agent-steps in {res.wall_s:.0f} s -> {out}/best")
    return 0
