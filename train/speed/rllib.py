"""Training throughput of RLlib PPO next to SB3 PPO on the same env and budget.

``python -m train.speed.rllib`` builds every case once, then runs them in
interleaved rounds (one PPO update each per round, after one warm-up update) in
this process, so machine load hits every case alike; it prints a markdown table
of medians and writes the raw rounds as JSON.

Cases (the ``masenv train ppo`` defaults for every engine: rollouts of
``n_steps * n_envs * N`` = 256 x 8 x 5 = 10,240 agent steps, minibatches of 512,
10 epochs, 64x64 tanh networks, one torch thread per process):

* ``sb3``: SB3 PPO on :func:`masenv.sb3_vec_env` (8 copies in one batched core);
* ``rllib-pz-R``: RLlib on ``ParallelPettingZooEnv(masenv.parallel_env())`` (one
  copy per env), R remote env runners;
* ``rllib-pz-vecV-R``: the same with RLlib's own multi-agent vectorisation,
  ``num_envs_per_env_runner=V`` (``SyncVectorMultiAgentEnv``);
* ``rllib-batched-R``: RLlib on :class:`masenv.clients.rllib_env.RllibBatchedEnv` with
  ``--copies`` copies per runner, R runners.

Env steps are copy steps (one env step of one copy = N agent steps). For RLlib the
sampling time splits into env stepping, RLModule inference, the two connector
pipelines (RLlib's per-call means times the calls per update) and the rest
(episode bookkeeping, metrics, actor calls). RLlib reserves no CPU for the
runners here (``num_cpus_per_env_runner=0``) so that every case can exist at
once; the OS shares the machine's cores among them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import ray
import torch

from train.learn.config import TrainConfig, replace_dotted
from train.learn.rllib import build_algo_config, init_all_heads, training_scenario
from train.learn.rllib_config import RllibSettings

__all__ = ["RllibCase", "Sb3Case", "main", "run_rounds"]


class Sb3Case:
    """SB3 PPO as ``masenv train ppo`` builds it; one ``update()`` = one rollout."""

    def __init__(self, cfg: TrainConfig) -> None:
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.vec_env import VecNormalize

        from agents.sb3_build import build_ppo, make_vec_env

        scn = training_scenario(cfg)
        ppo = cfg.ppo
        assert ppo.gamma is not None  # resolved
        venv = VecNormalize(
            make_vec_env("ppo", scn, cfg.n_envs)[0],
            norm_obs=ppo.normalize_obs,
            norm_reward=ppo.normalize_reward,
            clip_obs=ppo.clip_obs,
            gamma=ppo.gamma,
        )
        self.model = build_ppo(venv, "ppo", dataclasses.asdict(ppo), seed=cfg.seed)
        self.rollout = ppo.n_steps * cfg.n_envs * scn.size
        self.n_agents = scn.size
        times = self.times = {"collect": 0.0}

        class _Split(BaseCallback):
            def _on_rollout_start(self) -> None:
                self._t = time.perf_counter()

            def _on_rollout_end(self) -> None:
                times["collect"] = time.perf_counter() - self._t

            def _on_step(self) -> bool:
                return True

        self.callback = _Split()
        self._first = True

    def update(self) -> dict[str, float]:
        t0 = time.perf_counter()
        self.model.learn(
            self.rollout, callback=self.callback, reset_num_timesteps=self._first
        )
        self._first = False
        total = time.perf_counter() - t0
        collect = self.times["collect"]
        return {
            "agent_steps": float(self.rollout),
            "env_steps": float(self.rollout / self.n_agents),
            "total_s": total,
            "sample_s": collect,
            "learn_s": total - collect,
        }

    def close(self) -> None:
        env = self.model.get_env()
        if env is not None:
            env.close()


class RllibCase:
    """RLlib PPO built by :func:`train.learn.rllib.build_algo_config`."""

    def __init__(self, cfg: TrainConfig, rl: RllibSettings) -> None:
        scn = training_scenario(cfg)
        self.algo = build_algo_config(cfg, rl, scn).build_algo()
        assert cfg.ppo.log_std_init is not None  # resolved
        init_all_heads(self.algo, cfg.ppo.log_std_init, cfg.ppo.ortho_init)
        self.copies = rl.copies_for(cfg.n_envs)
        self.vector = rl.envs_per_runner
        self.n_agents = scn.size
        self._agent_steps = 0.0
        self._env_calls = 0.0

    def update(self) -> dict[str, float]:
        t0 = time.perf_counter()
        res = self.algo.train()
        total = time.perf_counter() - t0
        er = res["env_runners"]
        agents = float(sum(er["num_module_steps_sampled_lifetime"].values()))
        calls = float(er["num_env_steps_sampled_lifetime"])
        d_agents, d_calls = agents - self._agent_steps, calls - self._env_calls
        self._agent_steps, self._env_calls = agents, calls
        timers = res["timers"]
        out = {
            "agent_steps": d_agents,
            "env_steps": d_agents / self.n_agents,
            "total_s": total,
            "sample_s": float(timers["env_runner_sampling_timer"]),
            "learn_s": float(timers["learner_update_timer"]),
            "sync_s": float(timers.get("synch_weights", 0.0)),
            "env_calls": d_calls,
        }
        # per-call means (RLlib's running means over runners) times the calls of
        # this update per runner; one call steps every env of a runner's vector
        runners = max(1, int(res["fault_tolerance"]["num_healthy_workers"]) or 1)
        per_runner = d_calls / runners / self.vector
        parts = {
            "env_step_s": er.get("env_step_timer"),
            "inference_s": er.get("rlmodule_inference_timer"),
            "env_to_module_s": er.get("env_to_module_connector", {}).get(
                "connector_pipeline_timer"
            ),
            "module_to_env_s": er.get("module_to_env_connector", {}).get(
                "connector_pipeline_timer"
            ),
        }
        for key, mean in parts.items():
            out[key] = float(mean) * per_runner if mean is not None else float("nan")
        return out

    def close(self) -> None:
        self.algo.stop()


def run_rounds(cases: dict[str, Any], rounds: int) -> dict[str, list[dict[str, float]]]:
    """One warm-up update per case, then ``rounds`` interleaved timed updates."""
    for case in cases.values():
        case.update()
    out: dict[str, list[dict[str, float]]] = {k: [] for k in cases}
    for _ in range(rounds):
        for key, case in cases.items():
            out[key].append(case.update())
    return out


def _median(rows: Sequence[dict[str, float]], key: str) -> float:
    vals = [r[key] for r in rows if key in r]
    return statistics.median(vals) if vals else float("nan")


def _fmt(value: float) -> str:
    if value != value:  # nan: not measured for this engine
        return "-"
    return f"{value:,.0f}" if value > 50 else f"{value:.2f}"


def table(results: dict[str, list[dict[str, float]]]) -> str:
    """Markdown table of the medians (noisy: the machine is shared)."""
    head = (
        "| case | env-steps/s | agent-steps/s | sample s | learn s | env step s "
        "| inference s | connectors s | other sampling s |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for key, rows in results.items():
        env_sps = statistics.median(r["env_steps"] / r["total_s"] for r in rows)
        agent_sps = statistics.median(r["agent_steps"] / r["total_s"] for r in rows)
        sample, learn = _median(rows, "sample_s"), _median(rows, "learn_s")
        step, inf = _median(rows, "env_step_s"), _median(rows, "inference_s")
        conn = _median(rows, "env_to_module_s") + _median(rows, "module_to_env_s")
        other = sample - (step + inf + conn) if step == step else float("nan")
        cells = [env_sps, agent_sps, sample, learn, step, inf, conn, other]
        text = " | ".join(_fmt(c) for c in cells)
        lines.append(f"| {key} | {text} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m train.speed.rllib``."""
    parser = argparse.ArgumentParser(prog="python -m train.speed.rllib")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--runners", default="1,2", help="env runner counts")
    parser.add_argument("--copies", default="8", help="batched env: copies per runner")
    parser.add_argument(
        "--vector-envs",
        type=int,
        default=8,
        help="pzvec case: RLlib's num_envs_per_env_runner over the PettingZoo env",
    )
    parser.add_argument("--cases", default="sb3,pz,pzvec,batched")
    parser.add_argument("--out", default="results/rllib_speed.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    cfg = replace_dotted(
        TrainConfig(), {"kind": "ppo", "ppo.normalize_reward": False}
    ).resolved()
    wanted = {c for c in args.cases.split(",") if c}
    runners = [int(r) for r in args.runners.split(",") if r]
    copies = [int(c) for c in args.copies.split(",") if c]
    ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False)
    cases: dict[str, Any] = {}
    try:
        if "sb3" in wanted:
            cases["sb3"] = Sb3Case(cfg)
        for r in runners:
            base = RllibSettings(num_env_runners=r, num_cpus_per_env_runner=0)
            if "pz" in wanted:
                rl = dataclasses.replace(base, env="pettingzoo")
                cases[f"rllib-pz-{r}"] = RllibCase(cfg, rl)
            if "pzvec" in wanted:
                v = args.vector_envs
                rl = dataclasses.replace(base, env="pettingzoo", envs_per_runner=v)
                cases[f"rllib-pz-vec{v}-{r}"] = RllibCase(cfg, rl)
            if "batched" in wanted:
                for c in copies:
                    rl = dataclasses.replace(base, copies=c)
                    cases[f"rllib-batched{c}-{r}"] = RllibCase(cfg, rl)
        results = run_rounds(cases, args.rounds)
    finally:
        for case in cases.values():
            case.close()
        ray.shutdown()
    print(table(results))
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    given = sys.argv[1:] if argv is None else list(argv)
    doc = {
        "command": "python -m train.speed.rllib " + " ".join(given),
        "note": "noisy: shared 2-core machine; medians of interleaved rounds",
        "rounds": results,
    }
    path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
