"""``masenv train KIND`` on the SB3 engine: PPO or SAC (from scratch or residual).

``main(cfg)`` trains one policy and writes into ``cfg.out`` (checked before any
work; staged and committed at the end as one run directory with a manifest, see
:class:`train.common.outputs.RunDirectory`, so a refused or interrupted run
leaves ``cfg.out`` as it was)::

    config.json          resolved TrainConfig (every default filled in)
    policy/              the selected bundle (TrainConfig.select)
    last/, best/         final bundle and best-so-far bundle
    checkpoints/step_N/  periodic bundles (agents.sb3_policy.LearnedPolicy.load)
    logs/progress.csv    SB3 scalars + eval/* control metrics (TensorBoard too)
    eval.csv             validation history: timesteps, mean RMS, per-agent RMS, TV(u)
    result.json          summary (timesteps, wall times, best and final metrics)

The evaluation callback runs the current deterministic policy on held-out
validation seeds with :func:`agents.learned_rollout.rollout_learned` (plant-rate
samples, common random numbers) and scores it with the benchmark's metrics
(:func:`train.bench.scoring.evaluate`, second half of the horizon): mean RMS tracking
error, not only reward. What the run does depends on the kind's registry entry
(:mod:`agents.registry`): its family (a residual trains on
:class:`agents.residual.ResidualCore`), its ``algorithm`` (PPO or SAC) and
``central_critic``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents import registry
from agents.policy_input import PolicyInput
from agents.residual import ResidualConfig
from agents.sac import build_sac
from agents.sb3_build import build_ppo, critic_only, make_vec_env
from agents.sb3_policy import BUNDLE_FILES, LearnedPolicy
from masenv.simulator.config import Scenario
from train.common.outputs import RunDirectory, check_target
from train.common.provenance import command_line
from train.learn.config import (
    SAC_ALGORITHM,
    PPOConfig,
    SACConfig,
    TrainConfig,
    add_arguments,
    config_to_dict,
)
from train.learn.selection import is_better, write_eval_csv
from train.learn.shared import (
    TrainResult,
    config_from_args,
    evaluate_policy,
    provenance,
    relocated,
    summary_lines,
    training_scenario,
)

__all__ = [
    "ControlEvalCallback",
    "TrainResult",
    "add_arguments",
    "cli",
    "evaluate_policy",
    "main",
    "plot_learning_curves",
    "provenance",
    "summary_lines",
    "training_scenario",
]

#: Learning-curve axes switch to a log scale when max/min exceeds this.
LOG_SCALE_RANGE = 20.0


class ControlEvalCallback(BaseCallback):
    """Validation rollouts with control metrics, checkpoints and critic warm-up.

    At the end of a rollout (before the PPO update): releases the actor after
    ``warmup`` rollouts; every ``eval_freq`` timesteps evaluates the current
    policy (:func:`evaluate_policy`), records ``eval/rms_mean``,
    ``eval/rms_<agent>``, ``eval/u_tv_mean`` into the SB3 logger (CSV and
    TensorBoard) and keeps the best bundle; every ``checkpoint_freq`` timesteps
    saves a bundle. The policy is also evaluated before the first update and after
    the last one.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        out: Path,
        agents: Sequence[str],
        policy_input: PolicyInput,
    ) -> None:
        super().__init__(verbose=0)
        self.cfg = cfg
        self.policy_input = policy_input
        self.out = out
        self.agents = list(agents)
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self._rollouts = 0
        self._next_eval = cfg.eval_freq
        self._next_ckpt = cfg.checkpoint_freq
        self._warmup = int(cfg.ppo.critic_warmup_rollouts or 0)
        self._tv0: float | None = None

    # ------------------------------------------------------------------ helpers
    def snapshot(self) -> LearnedPolicy:
        """The current model as a bundle (statistics copied)."""
        venv = self.model.get_env()
        assert venv is not None
        cfg = self.cfg
        return LearnedPolicy.from_training(
            self.model,
            venv,
            cfg.policy_kind,
            cfg.scenario,
            cfg.residual if cfg.learner.is_residual else None,
            self.policy_input,
            train_config=_train_config_json(cfg),
            info={"timesteps": int(self.num_timesteps)},
            options=cfg.options,
        )

    def _vecnormalize(self) -> VecNormalize | None:
        venv = self.model.get_env()
        return venv if isinstance(venv, VecNormalize) else None

    def run_eval(self) -> dict[str, Any]:
        """Evaluate now, log, and update the best bundle."""
        cfg = self.cfg
        t0 = time.perf_counter()
        res = evaluate_policy(
            self.snapshot(), cfg.scenario, cfg.eval_seeds, cfg.eval_horizon, cfg.x0_std
        )
        res["timesteps"] = int(self.num_timesteps)
        res["eval_s"] = time.perf_counter() - t0
        self.history.append(res)
        self.logger.record("eval/rms_mean", res["rms_mean"])
        self.logger.record("eval/u_tv_mean", res["u_tv_mean"])
        self.logger.record("eval/diverged", res["diverged"])
        for a, v in zip(self.agents, res["rms"], strict=False):
            self.logger.record(f"eval/rms_{a}", v)
        if self._tv0 is None:
            self._tv0 = float(np.sum(res["u_tv"])) if res["u_tv"] else math.nan
        tv_ratio = float(np.sum(res["u_tv"])) / self._tv0 if res["u_tv"] else math.nan
        res["u_tv_ratio"] = tv_ratio
        if is_better(res, self.best, cfg.select, cfg.select_tv_ratio):
            self.best = res
            self.snapshot().save(self.out / "best", self._vecnormalize())
        return res

    # ------------------------------------------------------------ SB3 hooks
    def _on_training_start(self) -> None:
        if self._warmup > 0:
            critic_only(self.model, True)  # type: ignore[arg-type]
        self.run_eval()
        self.logger.dump(self.num_timesteps)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._rollouts += 1
        if self._warmup > 0 and self._rollouts == self._warmup + 1:
            critic_only(self.model, False)  # type: ignore[arg-type]
        self.logger.record("train/actor_frozen", int(self._rollouts <= self._warmup))
        cfg = self.cfg
        if cfg.eval_freq > 0 and self.num_timesteps >= self._next_eval:
            self.run_eval()
            while self._next_eval <= self.num_timesteps:
                self._next_eval += cfg.eval_freq
        if cfg.checkpoint_freq > 0 and self.num_timesteps >= self._next_ckpt:
            step = int(self.num_timesteps)
            self.snapshot().save(
                self.out / "checkpoints" / f"step_{step}", self._vecnormalize()
            )
            while self._next_ckpt <= self.num_timesteps:
                self._next_ckpt += cfg.checkpoint_freq


def _train_config_json(cfg: TrainConfig) -> dict[str, Any]:
    data = config_to_dict(cfg)
    scn = training_scenario(cfg)
    data["period"] = (
        cfg.residual.period_of(scn) if cfg.learner.is_residual else scn.sim.substeps
    )
    return data


def main(cfg: TrainConfig, command: str | None = None) -> TrainResult:
    """Train one policy as configured; write every artefact into ``cfg.out``.

    Parameters
    ----------
    cfg : TrainConfig
        Run configuration (resolved here).
    command : str, optional
        The command line that started the run (recorded in ``provenance.json``).

    Returns
    -------
    TrainResult
        Paths, wall times and the validation history.
    """
    start = time.perf_counter()
    # provenance of the code the run imports, taken before training: a checkout
    # that moves during a long run (a merge) must not be recorded as its source
    prov = provenance(command)
    cfg = cfg.resolved()
    target = check_target(cfg.out)
    torch.set_num_threads(cfg.torch_threads)
    scn = training_scenario(cfg)
    residual: ResidualConfig | None = cfg.residual if cfg.learner.is_residual else None
    venv: VecEnv
    venv, policy_input = make_vec_env(
        cfg.policy_kind,
        scn,
        cfg.n_envs,
        residual,
        entries=cfg.policy_entries,
        max_neighbours=cfg.max_neighbours,
        options=cfg.options,
        critic_state=cfg.learner.central_critic,
    )
    try:
        with RunDirectory(target, "train", command=command or "") as run:
            res = _train(cfg, scn, venv, policy_input, run.path, prov, start, command)
            final = run.commit()
    finally:
        venv.close()
    return relocated(res, final)


def _train(
    cfg: TrainConfig,
    scn: Scenario,
    venv: VecEnv,
    policy_input: PolicyInput,
    out: Path,
    prov: dict[str, Any],
    start: float,
    command: str | None,
) -> TrainResult:
    """The body of :func:`main`: train and write every artefact into ``out``."""
    (out / "config.json").write_text(json.dumps(config_to_dict(cfg), indent=1) + "\n")
    agents = [f"follower_{j}" for j in range(scn.size)]
    learner = cfg.learner
    sac = learner.algorithm == SAC_ALGORITHM
    hp: PPOConfig | SACConfig = cfg.sac if sac else cfg.ppo
    assert hp.gamma is not None  # resolved
    if hp.normalize_obs or hp.normalize_reward:
        venv = VecNormalize(
            venv,
            norm_obs=hp.normalize_obs,
            norm_reward=hp.normalize_reward,
            clip_obs=hp.clip_obs,
            gamma=hp.gamma,
        )
    seed = cfg.seed_offset + cfg.seed
    model: BaseAlgorithm
    if sac:
        model = build_sac(venv, cfg.sac.sb3_kwargs(), seed=seed)
    else:
        model = build_ppo(
            venv,
            cfg.policy_kind,
            dataclasses.asdict(cfg.ppo),
            seed=seed,
            actor_dim=policy_input.size,
        )
    formats = ["csv"] + (["tensorboard"] if cfg.tensorboard else [])
    model.set_logger(configure(str(out / "logs"), formats))
    callback = ControlEvalCallback(cfg, out, agents, policy_input)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    model.learn(
        total_timesteps=cfg.timesteps,
        callback=CallbackList([callback]),
        progress_bar=cfg.progress_bar,
    )
    learn_s = time.perf_counter() - t0
    learn_cpu_s = time.process_time() - cpu0
    eval_s = sum(h.get("eval_s", 0.0) for h in callback.history)
    final = callback.run_eval()
    model.logger.dump(model.num_timesteps)
    last = callback.snapshot()
    vecnorm = venv if isinstance(venv, VecNormalize) else None
    last.save(out / "last", vecnorm)
    use_best = cfg.select in ("best", "best-tv")
    chosen = out / ("best" if use_best else "last")
    policy_dir = out / "policy"
    info = {
        "timesteps": int(model.num_timesteps),
        "learn_s": learn_s,
        "selected": cfg.select,
        "selected_timesteps": (callback.best or final)["timesteps"]
        if use_best
        else final["timesteps"],
        "validation": (callback.best or final) if use_best else final,
        "git_commit": prov["git_commit"],
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "stable_baselines3": _sb3_version(),
            "numpy": np.__version__,
        },
    }
    if policy_dir.exists():
        shutil.rmtree(policy_dir)
    shutil.copytree(chosen, policy_dir)
    meta_path = policy_dir / BUNDLE_FILES["meta"]
    meta = json.loads(meta_path.read_text())
    meta["info"].update(info)
    meta_path.write_text(json.dumps(meta, indent=1) + "\n")
    write_eval_csv(out / "eval.csv", callback.history, agents)
    wall = time.perf_counter() - start
    result = TrainResult(
        out=out,
        policy_path=policy_dir,
        timesteps=int(model.num_timesteps),
        wall_s=wall,
        learn_s=learn_s,
        history=callback.history,
        best=callback.best,
        final=final,
    )
    summary = {
        "kind": cfg.kind,
        "scenario": cfg.scenario,
        "seed": cfg.seed,
        "timesteps": result.timesteps,
        "wall_s": wall,
        "learn_s": learn_s,
        "learn_cpu_s": learn_cpu_s,
        "eval_s_in_learn": eval_s,
        "fps_e2e": result.timesteps / learn_s if learn_s > 0 else None,
        "env_steps_per_s": result.timesteps / scn.size / learn_s
        if learn_s > 0
        else None,
        "best": callback.best,
        "final": final,
        "git_commit": info["git_commit"],
    }
    (out / "result.json").write_text(json.dumps(summary, indent=1) + "\n")
    after = provenance(command)
    changed = sorted(
        f
        for f in {*prov["sha256"], *after["sha256"]}
        if prov["sha256"].get(f) != after["sha256"].get(f)
    )
    prov.update(
        seed=cfg.seed,
        wall_s=wall,
        learn_s=learn_s,
        learn_cpu_s=learn_cpu_s,
        cpu_s=time.process_time(),
        timesteps=result.timesteps,
    )
    prov["sources_changed_during_run"] = changed
    text = json.dumps(prov, indent=1) + "\n"
    (out / "provenance.json").write_text(text)
    (policy_dir / "provenance.json").write_text(text)
    return result


def _sb3_version() -> str:
    import stable_baselines3

    return str(stable_baselines3.__version__)


# --------------------------------------------------------------- learning curve
def wide_range(series: Sequence[Any]) -> bool:
    """True if the positive data of ``series`` spans more than
    :data:`LOG_SCALE_RANGE` (max/min): the curve axes then use a log scale. The
    data's range, not the axis limits (their autoscale margin goes below 0)."""
    parts = [np.asarray(y, dtype=float).ravel() for y in series]
    data = np.concatenate(parts) if parts else np.zeros(0)
    data = data[np.isfinite(data)]
    if data.size == 0 or data.min() <= 0:
        return False
    return bool(data.max() / data.min() > LOG_SCALE_RANGE)


def plot_learning_curves(
    runs: Sequence[str | Path], out: str | Path, labels: Sequence[str] | None = None
) -> Path:
    """Validation mean RMS and TV(u) versus timesteps of training runs (PNG).

    Parameters
    ----------
    runs : sequence of path
        Run directories of :func:`main` (their ``eval.csv`` and ``config.json``).
    out : path
        PNG to write.
    labels : sequence of str, optional
        Legend entries (default ``<kind> on <scenario>``).

    Returns
    -------
    Path
        ``out``.
    """
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_rms, ax_tv) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, run in enumerate(runs):
        root = Path(run)
        cfg = json.loads((root / "config.json").read_text())
        rows = list(csv.DictReader((root / "eval.csv").open()))
        steps = np.array([int(r["timesteps"]) for r in rows])
        order = np.argsort(steps, kind="stable")
        rms = np.array([float(r["rms_mean"]) for r in rows])[order] * 1e3
        tv = np.array([float(r["u_tv_mean"]) for r in rows])[order]
        label = labels[i] if labels else f"{cfg['kind']} on {cfg['scenario']}"
        (line,) = ax_rms.plot(steps[order], rms, marker=".", label=label)
        ax_tv.plot(steps[order], tv, marker=".", color=line.get_color())
        chosen = _selected_timesteps(root)
        if chosen is not None and chosen in set(steps.tolist()):
            k = int(np.flatnonzero(steps[order] == chosen)[-1])
            for ax, ys in ((ax_rms, rms), (ax_tv, tv)):
                ax.plot(chosen, ys[k], marker="*", ms=12, color=line.get_color(), ls="")
        kind = cfg["kind"]
        residual = kind in registry.commands() and registry.by_command(kind).is_residual
        if residual:  # step 0 is the base controller exactly
            base = cfg["residual"]["base"]
            ax_rms.axhline(rms[0], color=line.get_color(), ls=":", lw=1)
            ax_rms.annotate(
                f"{base} alone",
                (steps[order][-1], rms[0]),
                fontsize=7,
                color=line.get_color(),
                ha="right",
                va="bottom",
            )
    ax_rms.plot([], [], marker="*", ms=10, color="gray", ls="", label="selected")
    ax_rms.set_ylabel("validation mean RMS (mm)")
    ax_rms.legend(fontsize=8)
    ax_tv.set_ylabel("validation mean TV(u)")
    for ax in (ax_rms, ax_tv):  # log only for wide ranges (PPO from scratch)
        if wide_range([ln.get_ydata() for ln in ax.get_lines()]):
            ax.set_yscale("log")
    ax_tv.set_xlabel("timesteps")
    fig.suptitle("masenv train: held-out validation seeds, second half of 40 s")
    fig.tight_layout()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _selected_timesteps(root: Path) -> int | None:
    """Timesteps of the bundle a run selected (``policy.json`` info), if known."""
    for meta in (root / BUNDLE_FILES["meta"], root / "policy" / BUNDLE_FILES["meta"]):
        if meta.exists():
            value = (
                json.loads(meta.read_text()).get("info", {}).get("selected_timesteps")
            )
            return None if value is None else int(value)
    return None


# ---------------------------------------------------------------------- CLI
def cli(args: argparse.Namespace) -> int:
    """``masenv train KIND`` on the SB3 engine (prints a short summary).

    Called by :func:`train.learn.command.cli`, which handles ``curve`` and picks
    the engine.
    """
    cfg = config_from_args(args)
    if args.out is None and not any(s.startswith("out=") for s in args.set):
        cfg = dataclasses.replace(cfg, out=f"runs/{cfg.scenario}-{cfg.kind}")
    res = main(cfg, command=command_line(args) or None)
    print(
        f"masenv train {cfg.kind} on {cfg.scenario}: {res.timesteps} timesteps in "
        f"{res.learn_s:.1f} s learn / {res.wall_s:.1f} s total "
        f"({res.timesteps / max(res.learn_s, 1e-9):.0f} fps end-to-end)"
    )
    print("\n".join(summary_lines(res)))
    return 0
