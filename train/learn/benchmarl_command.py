"""``masenv train ppo|mappo --engine benchmarl``: BenchMARL IPPO or MAPPO.

Trains with BenchMARL (the ``benchmarl`` extra) on
:class:`masenv.clients.benchmarl_task.ConsensusTask` and exports the final
checkpoint as a bundle (:mod:`agents.benchmarl_policy`) in ``OUT/best``, which
``masenv bench --policy OUT/best`` benches as the ``ppo`` (IPPO) or ``mappo`` row.
BenchMARL's own run directory (CSV logs, marl-eval JSON, checkpoints) is
``OUT/benchmarl``.

Flags: ``--scenario``, ``--horizon`` (episode length, s), ``--timesteps``
(agent-steps; BenchMARL counts env steps, so its ``max_n_frames`` is
``timesteps // N``), ``--n-envs`` (BenchMARL's
``on_policy_n_envs_per_worker``), ``--seed``, ``--out``; ``--set KEY=VALUE`` sets
a task key (``task.max_steps=...``, ``task.reward_scale=...``; see the task module),
a field of the algorithm's config (``algorithm.scale_mapping=biased_softplus_0.2``),
``hidden=(64,64)`` (MLP widths, default 256x256), ``threads=N`` (torch threads,
default 1) or any BenchMARL ``ExperimentConfig`` field (``lr=...``,
``on_policy_collected_frames_per_batch=...``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["ALGORITHMS", "cli"]

#: ``masenv train`` kind -> BenchMARL algorithm.
ALGORITHMS = {"ppo": "ippo", "mappo": "mappo"}
#: ``--set`` keys of this command itself, with their defaults: the MLP widths of
#: the policy and critic, and torch's threads (one: more oversubscribe a shared
#: machine, and the env steps on one core anyway).
OWN_DEFAULTS: dict[str, Any] = {"hidden": (256, 256), "threads": 1}
#: ``--set`` prefixes of the task keys and of the algorithm's config fields.
TASK_PREFIX = "task."
ALGORITHM_PREFIX = "algorithm."


def _settings(items: list[str]) -> tuple[dict[str, Any], ...]:
    """``--set`` items split into task keys, algorithm and experiment fields."""
    from train.common.overrides import parse_value, split_assignment

    task: dict[str, Any] = {}
    algorithm: dict[str, Any] = {}
    fields: dict[str, Any] = {}
    for item in items:
        key, text = split_assignment(item)
        value = parse_value(text, key)
        if key.startswith(TASK_PREFIX):
            task[key[len(TASK_PREFIX) :]] = value
        elif key.startswith(ALGORITHM_PREFIX):
            algorithm[key[len(ALGORITHM_PREFIX) :]] = value
        else:
            fields[key] = value
    return task, algorithm, fields


def cli(args: Any) -> int:
    """Train, then write the bundle of the last checkpoint to ``OUT/best``."""
    import time
    from pathlib import Path

    import torch

    from agents.benchmarl_policy import export_bundle
    from masenv import scenarios
    from masenv.clients.benchmarl_task import ConsensusTaskClass, make_experiment
    from masenv.simulator import validation as V
    from train.common.outputs import check_target

    if args.kind not in ALGORITHMS:
        raise ValueError(
            f"--engine benchmarl: trains {sorted(ALGORITHMS)}, not {args.kind!r}"
        )
    scenario = args.scenario or "default"
    out = Path(check_target(args.out or f"runs/{scenario}-{args.kind}-benchmarl"))
    task_config, algorithm_fields, fields = _settings(list(args.set))
    own = {k: fields.pop(k, v) for k, v in OWN_DEFAULTS.items()}
    hidden = own["hidden"]
    hidden = tuple(hidden) if isinstance(hidden, (list, tuple)) else (hidden,)
    threads = V.check_int(own["threads"], "threads", lo=1)
    task_config.setdefault("scenario", scenario)
    if getattr(args, "horizon", None) is not None:
        task_config["overrides"] = {
            **task_config.get("overrides", {}),
            "horizon": args.horizon,
        }
    # the task's name labels BenchMARL's run folder and logs: the scenario's
    name = str(task_config["scenario"]).upper().replace("-", "_")
    task = ConsensusTaskClass(name, task_config)
    n_agents = len(scenarios.get(task.config["scenario"]).agents)
    if args.timesteps is not None:
        steps = V.check_int(args.timesteps, "--timesteps", lo=n_agents)
        fields.setdefault("max_n_frames", steps // n_agents)
    if args.n_envs is not None:
        fields.setdefault("on_policy_n_envs_per_worker", args.n_envs)
    seed = 0 if args.seed is None else args.seed
    runs = out / "benchmarl"
    experiment = make_experiment(
        ALGORITHMS[args.kind],
        task,
        seed=seed,
        hidden=hidden,
        algorithm_fields=algorithm_fields,
        save_folder=str(runs),
        **fields,
    )
    torch.set_num_threads(threads)
    cpu = time.process_time()
    experiment.run()
    ckpts = (experiment.folder_name / "checkpoints").glob("checkpoint_*.pt")
    ckpt = max(ckpts, key=lambda p: int(p.stem.rsplit("_", 1)[-1]))  # the last
    export_bundle(ckpt, out / "best", cpu_s=time.process_time() - cpu)
    print(f"{experiment.total_frames} frames ({ALGORITHMS[args.kind]}) -> {out}/best")
    return 0
