"""``masenv train ppo --engine rllib``: RLlib 2.58 multi-agent PPO (new API stack).

``main(cfg, rl)`` trains PPO from scratch on the env's own action with RLlib and
writes into ``cfg.out`` the same artefacts as the SB3 path (:mod:`train.learn.sb3`),
staged and committed as one run directory (a refused or interrupted run leaves
``cfg.out`` as it was)::

    config.json          resolved TrainConfig + "engine": "rllib" + RLlib settings
    policy/              the selected checkpoint (TrainConfig.select)
    last/, best/         final and best-so-far checkpoints
    checkpoints/step_N/  periodic checkpoints
    logs/progress.csv    one row per RLlib iteration: samples, wall time and where
                         it went (sampling, learning, env step, inference)
    eval.csv             validation history (the SB3 path's columns)
    result.json          summary; provenance.json: command, seed, commit, wall time

Every checkpoint is an RLlib Algorithm checkpoint (``Algorithm.from_checkpoint``
resumes training) with a ``policy.json`` beside it, so ``masenv bench --policy
DIR`` runs it as the ``ppo`` row (:func:`agents.policies.load_policy`).

Design (decisions and why):

* **Env glue.** By default :class:`masenv.clients.rllib_env.RllibBatchedEnv`: ``copies``
  simulated copies per env runner stepped in one compiled call, one RLlib agent per
  (copy, follower). RLlib's cost is mostly per ``env.step`` call (connector
  pipelines, one module forward pass, metrics), so batching copies amortises it;
  ``--rllib-env pettingzoo`` uses RLlib's ``ParallelPettingZooEnv`` over
  :func:`masenv.parallel_env` instead (one copy per env), kept for comparison.
* **Policies.** ``shared`` (default): one RLModule for every agent, which tells the
  agent types apart by the observation's type one-hot (as the SB3 policies do);
  ``per-type``: one RLModule per agent type present in the scenario.
* **What the networks see.** Actor and critic both see only the agent's own
  observation, normalised per module by :class:`agents.rllib_policy.
  ModuleObsNormalizer` (SB3's ``VecNormalize`` rule). No privileged input.
* **Batch sizes count agent steps** (``count_steps_by="agent_steps"``): one PPO
  update uses ``ppo.n_steps * n_envs * N`` agent steps and minibatches of
  ``ppo.batch_size`` rows, exactly the SB3 path's rollout, whatever the number of
  env runners.
* **Seeds.** ``config.debugging(seed=seed_offset + seed)`` seeds torch, numpy and
  the env runners (runner w gets ``seed + w``); the batched env seeds copy b of
  runner w with ``(seed + w) * copies + b``. Evaluations run with the global
  random streams saved and restored (:func:`isolated_rng`), so they do not
  change the run.
* **What RLlib does not make deterministic.** RLlib iterates *sets* of agent ids
  when it batches observations for the RLModule, so which agent receives which
  exploration draw follows Python's string hashing (``PYTHONHASHSEED``, random
  per process by default). Ray's workers get the driver's ``PYTHONHASHSEED`` (or
  ``0``) through the job's ``runtime_env``; with ``PYTHONHASHSEED`` exported for
  the driver too, runs with 0, 1 and 2 env runners repeat bit for bit (checked
  in separate processes). Without it, a run repeats only within one process.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import math
import os
import platform
import random
import shutil
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import ray
import torch
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.env_context import EnvContext
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.tune.registry import register_env

from agents import registry
from agents.policy_input import (
    FeatureStepper,
    PolicyInput,
    PolicyInputParallelEnv,
    default_entries,
    entries_of,
)
from agents.rllib_policy import (
    ENGINE,
    ModuleObsNormalizer,
    RllibPolicy,
    bundle_metadata,
    module_paths,
    normalizer_stats,
    write_metadata,
)
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator.config import AGENT_KINDS, Scenario
from masenv.simulator.core import BatchedCore
from train.common.outputs import RunDirectory, check_target
from train.common.provenance import command_line, provenance
from train.learn.config import TrainConfig, config_from_args, config_to_dict
from train.learn.rllib_config import RllibSettings, settings_from_args
from train.learn.selection import is_better, write_eval_csv
from train.learn.shared import (
    TrainResult,
    evaluate_policy,
    relocated,
    summary_lines,
    training_scenario,
)

__all__ = [
    "ENV_NAME",
    "AgentModuleMap",
    "build_algo_config",
    "check_supported",
    "cli",
    "init_all_heads",
    "init_heads",
    "main",
    "module_of_kind",
    "save_checkpoint",
]

#: Name the env creator is registered under with Ray Tune's registry.
ENV_NAME = "masenv-consensus"
#: Columns of ``logs/progress.csv``.
PROGRESS_COLUMNS = (
    "iteration",
    "agent_steps",
    "env_steps",
    "wall_s",
    "iter_s",
    "sample_s",
    "learn_s",
    "sync_s",
    "env_step_ms",
    "inference_ms",
    "env_to_module_ms",
    "module_to_env_ms",
    "episode_return_mean",
)


# ------------------------------------------------------------------ mapping
def module_of_kind(scn: Scenario, policies: str) -> dict[str, str]:
    """Agent type -> module id for every type present in ``scn``."""
    kinds = sorted({a.kind for a in scn.agents}, key=AGENT_KINDS.index)
    if policies == "shared":
        return dict.fromkeys(kinds, "shared")
    return {k: k for k in kinds}


class AgentModuleMap:
    """RLlib ``policy_mapping_fn``: agent id -> module id by the follower's type.

    Agent ids end in ``follower_{j}`` in both env glues (``"follower_3"``,
    ``"c2/follower_3"``); follower j's type comes from the training scenario.
    """

    def __init__(self, kinds: list[str], mapping: Mapping[str, str]) -> None:
        self.kinds = list(kinds)
        self.mapping = dict(mapping)

    def __call__(self, agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
        j = int(str(agent_id).rsplit("_", 1)[1])
        return self.mapping[self.kinds[j]]


def _make_env(env_config: EnvContext | Mapping[str, Any]) -> MultiAgentEnv:
    """Env creator run in every env runner (also pins torch's thread count there)."""
    torch.set_num_threads(int(env_config["torch_threads"]))
    scn = env_config["scenario"]
    pin = PolicyInput.from_dict(env_config["policy_input"])
    if env_config["env"] == "pettingzoo":
        from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

        import masenv

        par = masenv.parallel_env(scn)
        return ParallelPettingZooEnv(
            PolicyInputParallelEnv(par, pin.bind(par.layout.entries(), scn))
        )
    from masenv.clients.rllib_env import RllibBatchedEnv

    core = BatchedCore(scn, int(env_config["copies"]))
    return RllibBatchedEnv(
        core=FeatureStepper(core, pin.bind(entries_of(core), scn)),
        reward_norm_gamma=env_config["reward_norm_gamma"],
        reward_clip=float(env_config["reward_clip"]),
    )


def policy_input_for(scn: Scenario) -> PolicyInput:
    """What an RLlib policy reads: the SB3 ``"ppo"`` policy's default input."""
    core = BatchedCore(scn, 1)
    return PolicyInput.for_source(default_entries("ppo", core), entries_of(core), scn)


# ------------------------------------------------------------------- heads
#: Orthogonal gains of the output layers at the start (SB3's ``ActorCriticPolicy``
#: with ``ortho_init``: 0.01 for the action mean, so the first policy commands
#: ~0 instead of RLlib's default-initialised mean; 1 for the value).
PI_GAIN, VF_GAIN = 0.01, 1.0


def _last_linear(net: torch.nn.Module, name: str) -> torch.nn.Linear:
    layers = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    if not layers:
        raise TypeError(f"RLModule head {name!r} has no linear output layer")
    return layers[-1]


def init_heads(module: Any, log_std_init: float, ortho: bool) -> None:
    """Start a PPO RLModule the way SB3 starts its policy.

    The action head's log-std is RLlib's state-independent parameter
    (``free_log_std``), set to ``log_std_init``; with ``ortho`` the mean and value
    output layers get orthogonal weights with gains :data:`PI_GAIN` and
    :data:`VF_GAIN` and zero biases.
    """
    pi, vf = getattr(module, "pi", None), getattr(module, "vf", None)
    log_std = getattr(pi, "log_std", None)
    if pi is None or vf is None or not isinstance(log_std, torch.nn.Parameter):
        raise TypeError("expected RLlib's default PPO RLModule with free_log_std")
    with torch.no_grad():
        log_std.fill_(log_std_init)
        if ortho:
            for head, gain, name in ((pi, PI_GAIN, "pi"), (vf, VF_GAIN, "vf")):
                layer = _last_linear(head, name)
                torch.nn.init.orthogonal_(layer.weight, gain=gain)
                layer.bias.zero_()


def init_all_heads(algo: Algorithm, log_std_init: float, ortho: bool) -> None:
    """:func:`init_heads` on the learner's modules, then onto every env runner."""

    def apply(learner: Any) -> None:
        learner.module.foreach_module(
            lambda mid, mod: init_heads(mod, log_std_init, ortho)
        )

    algo.learner_group.foreach_learner(apply)
    # synchronously (RLlib's own sync_weights only queues the update for remote
    # runners): every runner acts with these weights from its first sample on
    state = algo.learner_group.get_state(
        components="learner/rl_module", inference_only=True
    )["learner"]
    algo.env_runner_group.foreach_env_runner(
        lambda runner: runner.set_state(state), local_env_runner=True
    )


# ------------------------------------------------------------------- config
def raw_env_config(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with the raw env view, which is what the RLlib engine trains on.

    The learner-view options (``env.*``: command scale, features, actuator
    inverse, reward terms) wrap the SB3 VecEnv only. Left unset they resolve to
    :data:`train.learn.config.LEARNER_PRESET` for scratch kinds, which RLlib would then
    silently not apply; so an unset view becomes the raw env here (and the saved
    config says so), and a view set by the user is refused.

    Raises
    ------
    ValueError
        Naming ``TrainConfig.env`` when learner-view options were set.
    """
    if cfg.env is not None and not cfg.env.is_identity:
        raise ValueError(
            "TrainConfig.env: --engine rllib trains on the raw env; the learner-view "
            "options (--set env.*) apply to the SB3 engine only"
        )
    return dataclasses.replace(cfg, env=LearnerOptions())


def check_supported(cfg: TrainConfig, rl: RllibSettings) -> None:
    """Refuse settings the RLlib engine cannot honour (before any work).

    Raises
    ------
    ValueError
        Naming the field: residual training, ``target_kl`` (RLlib has a KL
        penalty, not SB3's early stop), a critic architecture other than the
        actor's, critic warm-up, or reward normalisation on the pettingzoo env.
    """
    if ENGINE not in cfg.learner.engines:
        known = tuple(
            e.command for e in registry.LEARNERS.values() if ENGINE in e.engines
        )
        raise ValueError(
            f"TrainConfig.kind: --engine rllib trains {known} only, got {cfg.kind!r}"
        )
    ppo = cfg.ppo
    problems = {
        "ppo.target_kl": ppo.target_kl is not None,
        "ppo.vf_arch": ppo.vf_arch is not None and ppo.vf_arch != ppo.net_arch,
        "ppo.critic_warmup_rollouts": bool(ppo.critic_warmup_rollouts),
        "ppo.normalize_reward": ppo.normalize_reward and rl.env == "pettingzoo",
    }
    bad = [k for k, v in problems.items() if v]
    if bad:
        raise ValueError(
            f"--engine rllib does not support {', '.join(bad)} as set "
            "(see train.learn.rllib.check_supported)"
        )


def build_algo_config(cfg: TrainConfig, rl: RllibSettings, scn: Scenario) -> PPOConfig:
    """RLlib ``PPOConfig`` of a resolved run configuration.

    :class:`~train.learn.config.PPOConfig` field -> RLlib: ``learning_rate`` -> ``lr``;
    ``n_steps * n_envs * N`` -> ``train_batch_size_per_learner`` (agent steps);
    ``batch_size`` -> ``minibatch_size``; ``n_epochs`` -> ``num_epochs``;
    ``gamma``; ``gae_lambda`` -> ``lambda_``; ``clip_range`` -> ``clip_param``;
    ``ent_coef`` -> ``entropy_coeff``; ``vf_coef`` -> ``vf_loss_coeff``;
    ``max_grad_norm`` -> ``grad_clip`` (global norm); ``net_arch``/``activation``
    -> ``fcnet_hiddens``/``fcnet_activation`` with separate actor and critic
    networks; ``log_std_init`` -> a state-independent log-std (``free_log_std``,
    set by :func:`init_heads`); ``ortho_init`` -> orthogonal hidden layers (gain
    sqrt 2) and output layers (gains 0.01 and 1, :func:`init_heads`), as SB3;
    ``normalize_obs``/``clip_obs`` ->
    :class:`~agents.rllib_policy.ModuleObsNormalizer`; ``normalize_reward`` ->
    the batched env's return scaling. RLlib's KL penalty is off (SB3 has none).
    """
    ppo = cfg.ppo
    mapping = module_of_kind(scn, rl.policies)
    modules = sorted(set(mapping.values()))
    kinds = [a.kind for a in scn.agents]
    copies = rl.copies_for(cfg.n_envs)
    batch = ppo.n_steps * cfg.n_envs * scn.size
    register_env(ENV_NAME, _make_env)
    env_config = {
        "scenario": scn,
        "policy_input": policy_input_for(scn).to_dict(),
        "env": rl.env,
        "copies": copies,
        "reward_norm_gamma": ppo.gamma if ppo.normalize_reward else None,
        "reward_clip": ppo.clip_obs,
        "torch_threads": cfg.torch_threads,
    }
    model = DefaultModelConfig(
        fcnet_hiddens=list(ppo.net_arch),
        fcnet_activation=ppo.activation,
        vf_share_layers=False,
        free_log_std=True,
        fcnet_kernel_initializer="orthogonal_" if ppo.ortho_init else None,
        fcnet_kernel_initializer_kwargs={"gain": math.sqrt(2.0)}
        if ppo.ortho_init
        else None,
    )
    clip_obs = ppo.clip_obs

    def obs_connector(env: Any = None, spaces: Any = None, device: Any = None) -> Any:
        return [ModuleObsNormalizer(clip=clip_obs)] if ppo.normalize_obs else []

    return (
        PPOConfig()
        .environment(
            ENV_NAME,
            env_config=env_config,
            disable_env_checking=True,
            # the envs validate and clip actions to their [-1, 1] box themselves
            # (as SB3 clips before env.step); RLlib's per-agent unsquash/clip of
            # an identity range costs ~30 us per agent step
            normalize_actions=False,
            clip_actions=False,
        )
        .framework("torch")
        .env_runners(
            num_env_runners=rl.num_env_runners,
            num_envs_per_env_runner=rl.envs_per_runner,
            num_cpus_per_env_runner=rl.num_cpus_per_env_runner,
            env_to_module_connector=obs_connector,
            rollout_fragment_length="auto",
        )
        .learners(num_learners=0)
        .multi_agent(
            policies=set(modules),
            policy_mapping_fn=AgentModuleMap(kinds, mapping),
            count_steps_by="agent_steps",
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={m: RLModuleSpec() for m in modules}
            ),
            model_config=model,
        )
        .training(
            lr=ppo.learning_rate,
            gamma=ppo.gamma,
            lambda_=ppo.gae_lambda,
            clip_param=ppo.clip_range,
            entropy_coeff=ppo.ent_coef,
            vf_loss_coeff=ppo.vf_coef,
            vf_clip_param=float("inf")
            if rl.vf_clip_param is None
            else rl.vf_clip_param,
            grad_clip=ppo.max_grad_norm,
            grad_clip_by="global_norm",
            use_kl_loss=False,
            train_batch_size_per_learner=batch,
            minibatch_size=ppo.batch_size,
            num_epochs=ppo.n_epochs,
        )
        .reporting(metrics_num_episodes_for_smoothing=10)
        .debugging(seed=cfg.seed_offset + cfg.seed, log_level="ERROR")
    )


# ----------------------------------------------------------------- snapshots
def _count(value: Any) -> int | None:
    """A step counter of RLlib's results as an int (None if missing or not finite)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return int(number) if math.isfinite(number) else None


def _agent_steps(result: Mapping[str, Any], previous: int = 0) -> int:
    """Agent steps sampled so far (``previous`` when RLlib reports no count)."""
    per_module = result.get("env_runners", {}).get("num_module_steps_sampled_lifetime")
    counts = [_count(v) for v in (per_module or {}).values()]
    if not counts or any(c is None for c in counts):
        return previous
    return max(previous, sum(c for c in counts if c is not None))


def _normalizer_state(algo: Algorithm) -> dict[str, Any] | None:
    """The (merged) observation statistics of the local env runner."""
    state = algo.env_runner.get_state(components="env_to_module_connector")
    pipeline = state.get("env_to_module_connector", {})
    for key, value in pipeline.items():
        if key.startswith(ModuleObsNormalizer.__name__):
            return dict(value)
    return None


def save_checkpoint(
    algo: Algorithm,
    path: Path,
    cfg: TrainConfig,
    scn: Scenario,
    mapping: Mapping[str, str],
    info: Mapping[str, Any],
) -> Path:
    """An Algorithm checkpoint at ``path`` (replaced) with its ``policy.json``."""
    if path.exists():
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    algo.save_to_path(str(path))
    pin = policy_input_for(scn)
    state = _normalizer_state(algo)
    modules = sorted(set(mapping.values()))
    train_config = config_to_dict(cfg)
    train_config["period"] = scn.sim.substeps
    meta = bundle_metadata(
        module_paths=module_paths(modules),
        module_of_kind=mapping,
        scenario=cfg.scenario,
        policy_input=pin,
        action_dim=1 + scn.comm.message_dim,
        obs_norm=None if state is None else normalizer_stats(state, modules, pin.size),
        clip_obs=cfg.ppo.clip_obs,
        train_config=train_config,
        info=info,
    )
    write_metadata(path, meta)
    return path


def _progress_row(
    it: int, result: Mapping[str, Any], wall: float, copies: int, steps: int
) -> dict[str, Any]:
    timers = result.get("timers", {})
    er = result.get("env_runners", {})

    def ms(value: Any) -> float:
        return math.nan if value is None else 1e3 * float(value)

    e2m = er.get("env_to_module_connector", {}).get("connector_pipeline_timer")
    m2e = er.get("module_to_env_connector", {}).get("connector_pipeline_timer")
    return {
        "iteration": it,
        "agent_steps": steps,
        "env_steps": (_count(er.get("num_env_steps_sampled_lifetime")) or 0) * copies,
        "wall_s": wall,
        "iter_s": float(result.get("time_this_iter_s", math.nan)),
        "sample_s": float(timers.get("env_runner_sampling_timer", math.nan)),
        "learn_s": float(timers.get("learner_update_timer", math.nan)),
        "sync_s": float(timers.get("synch_weights", math.nan)),
        "env_step_ms": ms(er.get("env_step_timer")),
        "inference_ms": ms(er.get("rlmodule_inference_timer")),
        "env_to_module_ms": ms(e2m),
        "module_to_env_ms": ms(m2e),
        "episode_return_mean": float(er.get("episode_return_mean", math.nan)),
    }


@contextlib.contextmanager
def isolated_rng() -> Iterator[None]:
    """Leave the global torch, NumPy and ``random`` streams as they were.

    RLlib draws exploration noise and minibatch orders from the global streams
    (seeded once by ``config.debugging(seed=...)``); evaluating or loading a
    policy inside this block therefore does not change the training run.
    """
    np_state = np.random.get_state()  # noqa: NPY002
    py_state = random.getstate()
    with torch.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            np.random.set_state(np_state)  # noqa: NPY002
            random.setstate(py_state)


def worker_hash_seed() -> str:
    """``PYTHONHASHSEED`` for Ray's workers: the driver's, else ``"0"``.

    RLlib iterates sets of agent ids when it batches observations for the
    RLModule, so which agent gets which exploration draw follows Python's string
    hashing; a fixed hash seed makes the env runners' sampling reproducible.
    """
    return os.environ.get("PYTHONHASHSEED", "0")


def init_ray(address: str | None) -> bool:
    """Join ``address`` or start a local Ray; True if this call started it.

    The job's workers get ``PYTHONHASHSEED`` (:func:`worker_hash_seed`).
    """
    if ray.is_initialized():
        return False
    ray.init(
        address=address,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        runtime_env={"env_vars": {"PYTHONHASHSEED": worker_hash_seed()}},
    )
    return True


# ---------------------------------------------------------------------- main
def main(
    cfg: TrainConfig, rl: RllibSettings, command: str | None = None
) -> TrainResult:
    """Train one RLlib PPO policy as configured; write every artefact into ``cfg.out``.

    Parameters
    ----------
    cfg : TrainConfig
        Run configuration (resolved here; ``kind`` must be ``"ppo"``).
    rl : RllibSettings
        Engine settings.
    command : str, optional
        The command line that started the run (``provenance.json``).

    Returns
    -------
    TrainResult
        Paths, wall times and the validation history.
    """
    start = time.perf_counter()
    cfg = raw_env_config(cfg).resolved()
    check_supported(cfg, rl)
    target = check_target(cfg.out)
    torch.set_num_threads(cfg.torch_threads)
    scn = training_scenario(cfg)
    mapping = module_of_kind(scn, rl.policies)
    algo_config = build_algo_config(cfg, rl, scn)
    with RunDirectory(target, "train", command=command or "") as run:
        res = _train(cfg, rl, scn, mapping, algo_config, run.path, start, command)
        final = run.commit()
    return relocated(res, final)


def _train(
    cfg: TrainConfig,
    rl: RllibSettings,
    scn: Scenario,
    mapping: dict[str, str],
    algo_config: PPOConfig,
    out: Path,
    start: float,
    command: str | None,
) -> TrainResult:
    """The body of :func:`main`: train and write every artefact into ``out``."""
    agents = [f"follower_{j}" for j in range(scn.size)]
    copies = rl.copies_for(cfg.n_envs)
    _write_config(out, cfg, rl, copies, mapping, algo_config)
    started = init_ray(rl.address)
    try:
        algo = algo_config.build_algo()
    except BaseException:
        if started:
            ray.shutdown()
        raise
    history: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    tv0: float | None = None

    def run_eval(step: int) -> dict[str, Any]:
        nonlocal best, tv0
        t0 = time.perf_counter()
        staging = save_checkpoint(
            algo, out / ".eval", cfg, scn, mapping, {"timesteps": step}
        )
        with isolated_rng():  # loading modules draws initial weights
            res = evaluate_policy(
                RllibPolicy.load(staging),
                cfg.scenario,
                cfg.eval_seeds,
                cfg.eval_horizon,
                cfg.x0_std,
            )
        res["timesteps"] = step
        res["eval_s"] = time.perf_counter() - t0
        if tv0 is None:
            tv0 = float(np.sum(res["u_tv"])) if res["u_tv"] else math.nan
        res["u_tv_ratio"] = (
            float(np.sum(res["u_tv"])) / tv0 if res["u_tv"] else math.nan
        )
        history.append(res)
        if is_better(res, best, cfg.select, cfg.select_tv_ratio):
            best = res
            if (out / "best").exists():
                shutil.rmtree(out / "best")
            shutil.copytree(staging, out / "best")
        return res

    progress = _ProgressLog(out / "logs" / "progress.csv")
    learn_s = 0.0
    steps = 0
    try:
        assert cfg.ppo.log_std_init is not None  # resolved
        init_all_heads(algo, cfg.ppo.log_std_init, cfg.ppo.ortho_init)
        run_eval(0)
        next_eval, next_ckpt = cfg.eval_freq, cfg.checkpoint_freq
        it = 0
        t_learn = time.perf_counter()
        while steps < cfg.timesteps:
            result = algo.train()
            it += 1
            steps = _agent_steps(result, steps)
            elapsed = time.perf_counter() - start
            progress.write(_progress_row(it, result, elapsed, copies, steps))
            if cfg.eval_freq > 0 and steps >= next_eval and steps < cfg.timesteps:
                run_eval(steps)
                while next_eval <= steps:
                    next_eval += cfg.eval_freq
            if cfg.checkpoint_freq > 0 and steps >= next_ckpt:
                save_checkpoint(
                    algo,
                    out / "checkpoints" / f"step_{steps}",
                    cfg,
                    scn,
                    mapping,
                    {"timesteps": steps},
                )
                while next_ckpt <= steps:
                    next_ckpt += cfg.checkpoint_freq
        learn_s = time.perf_counter() - t_learn
        final = run_eval(steps)
        info = {
            "timesteps": steps,
            "learn_s": learn_s,
            "engine": "rllib",
            "versions": {
                "python": platform.python_version(),
                "torch": torch.__version__,
                "ray": ray.__version__,
                "numpy": np.__version__,
            },
        }
        save_checkpoint(algo, out / "last", cfg, scn, mapping, info)
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    policy_dir = _select_policy(out, cfg, best, final, info)
    shutil.rmtree(out / ".eval", ignore_errors=True)
    write_eval_csv(out / "eval.csv", history, agents)
    wall = time.perf_counter() - start
    _write_records(
        out,
        policy_dir,
        cfg,
        command,
        {"timesteps": steps, "wall_s": wall, "learn_s": learn_s},
        best,
        final,
    )
    return TrainResult(
        out=out,
        policy_path=policy_dir,
        timesteps=steps,
        wall_s=wall,
        learn_s=learn_s,
        history=history,
        best=best,
        final=final,
    )


def _write_config(
    out: Path,
    cfg: TrainConfig,
    rl: RllibSettings,
    copies: int,
    mapping: dict[str, str],
    algo_config: Any,
) -> None:
    """``config.json``: the resolved config with the engine's settings."""
    doc = config_to_dict(cfg)
    doc["engine"] = "rllib"
    doc["rllib"] = dataclasses.asdict(rl)
    doc["rllib"]["copies_per_env"] = copies
    doc["rllib"]["module_of_kind"] = mapping
    doc["rllib"]["train_batch_agent_steps"] = algo_config.train_batch_size_per_learner
    (out / "config.json").write_text(json.dumps(doc, indent=1) + "\n")


def _select_policy(
    out: Path,
    cfg: TrainConfig,
    best: dict[str, Any] | None,
    final: dict[str, Any],
    info: dict[str, Any],
) -> Path:
    """Copy the selected checkpoint (``cfg.select``) to ``out/policy``; return it."""
    use_best = cfg.select in ("best", "best-tv")
    chosen = out / ("best" if use_best else "last")
    policy_dir = out / "policy"
    if policy_dir.exists():
        shutil.rmtree(policy_dir)
    shutil.copytree(chosen, policy_dir)
    selected = (best or final) if use_best else final
    meta_path = policy_dir / "policy.json"
    meta = json.loads(meta_path.read_text())
    meta["info"].update(
        info,
        selected=cfg.select,
        selected_timesteps=selected["timesteps"],
        validation=selected,
    )
    write_metadata(policy_dir, meta)
    return policy_dir


def _write_records(
    out: Path,
    policy_dir: Path,
    cfg: TrainConfig,
    command: str | None,
    run: dict[str, Any],
    best: dict[str, Any] | None,
    final: dict[str, Any],
) -> None:
    """``result.json`` and ``provenance.json`` (``run``: timesteps, wall_s, learn_s)."""
    steps, learn_s = run["timesteps"], run["learn_s"]
    commit = provenance(command)
    summary = {
        "kind": cfg.kind,
        "engine": "rllib",
        "scenario": cfg.scenario,
        "seed": cfg.seed,
        "timesteps": steps,
        "wall_s": run["wall_s"],
        "learn_s": learn_s,
        "fps_e2e": steps / learn_s if learn_s > 0 else None,
        "best": best,
        "final": final,
        "git_commit": commit["git_commit"],
    }
    (out / "result.json").write_text(json.dumps(summary, indent=1) + "\n")
    commit.update(
        seed=cfg.seed,
        wall_s=run["wall_s"],
        learn_s=learn_s,
        timesteps=steps,
        python_hash_seed=os.environ.get("PYTHONHASHSEED"),
        worker_hash_seed=worker_hash_seed(),
    )
    text = json.dumps(commit, indent=1) + "\n"
    (out / "provenance.json").write_text(text)
    (policy_dir / "provenance.json").write_text(text)


class _ProgressLog:
    """``logs/progress.csv``, one row appended (and flushed) per iteration."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        with path.open("w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=list(PROGRESS_COLUMNS)).writeheader()

    def write(self, row: Mapping[str, Any]) -> None:
        with self.path.open("a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=list(PROGRESS_COLUMNS)).writerow(row)


# ----------------------------------------------------------------------- CLI
def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv train ppo --engine rllib`` (prints a short summary)."""
    cfg = config_from_args(args)
    rl = settings_from_args(args)
    if args.out is None and not any(s.startswith("out=") for s in args.set):
        cfg = dataclasses.replace(cfg, out=f"runs/{cfg.scenario}-{cfg.kind}-rllib")
    if "PYTHONHASHSEED" not in os.environ:
        print(
            "note: PYTHONHASHSEED is not set: this run is not bit-reproducible "
            "(export PYTHONHASHSEED=0; see train.learn.rllib)",
            file=sys.stderr,
        )
    res = main(cfg, rl, command=command_line(args) or None)
    print(
        f"masenv train {cfg.kind} --engine rllib on {cfg.scenario}: {res.timesteps} "
        f"agent steps in {res.learn_s:.1f} s learn / {res.wall_s:.1f} s total "
        f"({res.timesteps / max(res.learn_s, 1e-9):.0f} agent steps/s end-to-end)"
    )
    print("\n".join(summary_lines(res)))
    return 0
