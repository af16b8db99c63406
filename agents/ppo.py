"""PPO policies with parameter sharing: building, bundling (save/load) and rollouts.

Two kinds of learned policy share this module:

* ``"ppo"``: PPO from scratch on the environment's own action (command fraction of
  ``u_max`` plus message), trained on the batched core through an SB3 ``VecEnv``
  (one SB3 sub-env per agent, one network for all agents);
* ``"ppo-residual"``: PPO on the residual action of
  :class:`agents.residual.ResidualCore` (base controller inside the step), started
  exactly at the base controller: zero mean head (``action_net`` weight and bias
  zero) and a low initial log-std.

:class:`LearnedPolicy` bundles everything a trained policy needs to act (the SB3
model, the observation-normalisation statistics, the policy input
(:class:`agents.policy_input.PolicyInput`: named observation blocks, neighbour
slots padded to a bound, agent type rather than index, so one policy runs on any
scenario built from the agent types it was trained on), the scenario name, the
kind, the residual configuration and the training configuration) in one directory,
validated on load, and
:func:`rollout_learned` runs it like the benchmark runs scripted controllers
(:class:`agents.rollout.Rollout`, common random numbers, plant-rate samples).

No training loop lives here (see :mod:`train.learn.sb3`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.actuator_inverse import InverseStepper
from agents.mappo import CentralCriticPolicy, CriticStateStepper
from agents.policy_input import (
    DEFAULT_MAX_NEIGHBOURS,
    FeatureStepper,
    InputBinding,
    PolicyInput,
    check_applicable,
    default_entries,
    entries_of,
)
from agents.residual import HoldCore, ResidualConfig, ResidualCore
from agents.rollout import BENCH_X0_STD, Rollout
from masenv import scenarios
from masenv.clients.learner_view import LearnerOptions, LearnerStepper
from masenv.clients.sb3_vec_env import Sb3VecEnv
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import reference
from masenv.simulator.types import FloatArray

if TYPE_CHECKING:
    from agents.policies import Policy

__all__ = [
    "BUNDLE_FILES",
    "KINDS",
    "LearnedPolicy",
    "build_ppo",
    "critic_only",
    "default_entries",
    "eval_scenario",
    "make_stepper",
    "make_vec_env",
    "rollout_learned",
    "zero_mean_head",
]

#: Policy kinds (the ``kind`` field of a bundle; also the benchmark row names).
KINDS: tuple[str, ...] = ("ppo", "ppo-residual", "sac", "mappo")
#: Kinds that act with the env's own action (command and message) from scratch.
SCRATCH_KINDS: tuple[str, ...] = ("ppo", "sac", "mappo")
#: SB3 algorithm of each kind's ``model.zip``.
MODEL_CLASSES: dict[str, type[BaseAlgorithm]] = {
    "ppo": PPO,
    "ppo-residual": PPO,
    "sac": SAC,
    "mappo": PPO,
}
#: Files of a bundle directory.
BUNDLE_FILES = {
    "model": "model.zip",
    "meta": "policy.json",
    "vecnormalize": "vecnormalize.pkl",
}
#: Bundle format version (bump when the layout changes). 2: policy inputs of
#: :mod:`agents.policy_input` (no follower-index one-hot, padded neighbour slots).
BUNDLE_VERSION = 2
#: Activation functions by name (the config stores names, not classes).
ACTIVATIONS: dict[str, type[torch.nn.Module]] = {
    "tanh": torch.nn.Tanh,
    "relu": torch.nn.ReLU,
}


# ------------------------------------------------------------------------ envs
def make_stepper(
    kind: str,
    scenario: Scenario,
    num_envs: int,
    residual: ResidualConfig | None = None,
) -> HoldCore | ResidualCore:
    """The plant-rate stepper a policy of ``kind`` acts on.

    Parameters
    ----------
    kind : str
        ``"ppo"`` (env action held over ``scenario.sim.substeps`` plant steps) or
        ``"ppo-residual"`` (base controller inside the step).
    scenario : Scenario
        Scenario; its ``substeps`` is the RL period of a ``"ppo"`` policy.
    num_envs : int
        B.
    residual : ResidualConfig, optional
        Residual settings (``"ppo-residual"`` only; default ``ResidualConfig()``).
    """
    if kind in SCRATCH_KINDS:
        return HoldCore(scenario, num_envs)
    if kind == "ppo-residual":
        return ResidualCore(scenario, num_envs, residual)
    raise ValueError(f"unknown policy kind {kind!r}; expected one of {KINDS}")


def make_vec_env(
    kind: str,
    scenario: Scenario,
    num_envs: int,
    residual: ResidualConfig | None = None,
    entries: Sequence[str] | None = None,
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS,
    options: LearnerOptions | None = None,
    critic_state: bool = False,
) -> tuple[Sb3VecEnv, PolicyInput]:
    """Parameter-sharing SB3 VecEnv for training a policy of ``kind``.

    ``"ppo"`` trains on the batched core at the scenario's ``substeps`` (one
    compiled call per step, the env's own reward); ``"ppo-residual"`` on a
    :class:`~agents.residual.ResidualCore`. The VecEnv's observations are the
    policy inputs (:class:`~agents.policy_input.FeatureStepper`). The env is not
    seeded here: ``PPO(seed=...)`` seeds copy b with ``seed + b``.

    Parameters
    ----------
    entries : sequence of str, optional
        Policy input blocks (default :func:`default_entries`).
    max_neighbours : int
        Neighbour slots of the policy input.
    options : LearnerOptions, optional
        Command scaling, observation features and reward terms of the learner's
        view (:class:`masenv.clients.learner_view.LearnerStepper`; scratch kinds only).
    critic_state : bool
        Append the global state to every observation for a centralised critic
        (:class:`agents.mappo.CriticStateStepper`, kind ``"mappo"``); the policy
        input stays the first ``policy_input.size`` entries.

    Returns
    -------
    venv : Sb3VecEnv
    policy_input : PolicyInput
        What the trained policy reads (goes into its bundle).
    """
    stepper: BatchedCore | ResidualCore | LearnerStepper
    if kind in SCRATCH_KINDS:
        stepper = learner_view(BatchedCore(scenario, num_envs), options)
    elif kind == "ppo-residual":
        stepper = ResidualCore(scenario, num_envs, residual)
    else:
        raise ValueError(f"unknown policy kind {kind!r}; expected one of {KINDS}")
    names = default_entries(kind, stepper) if entries is None else tuple(entries)
    source = entries_of(stepper)
    pin = PolicyInput.for_source(names, source, scenario, max_neighbours)
    binding = pin.bind(source, scenario)
    inputs: Any = FeatureStepper(stepper, binding)
    if critic_state:
        inputs = CriticStateStepper(inputs)
    return Sb3VecEnv(core=inputs), pin


def learner_view(stepper: Any, options: LearnerOptions | None) -> Any:
    """``stepper`` seen through ``options`` (itself if they are the raw env); with
    ``options.actuator_inverse`` the core is first wrapped by the identified
    actuator inverse (:class:`agents.actuator_inverse.InverseStepper`)."""
    if options is None or options.is_identity:
        return stepper
    if options.actuator_inverse:
        stepper = InverseStepper(stepper)
    return LearnerStepper(stepper, options)


# ------------------------------------------------------------------------- PPO
def zero_mean_head(model: PPO) -> None:
    """Zero the weight and bias of the policy's mean head (deterministic output 0)."""
    head = model.policy.action_net
    assert isinstance(head, torch.nn.Linear)
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()


def _actor_parameters(model: PPO) -> list[torch.nn.Parameter]:
    pol = model.policy
    params = list(pol.mlp_extractor.policy_net.parameters())
    params += list(pol.action_net.parameters())
    params.append(pol.log_std)
    if not pol.share_features_extractor:
        params += list(pol.pi_features_extractor.parameters())
    return params


def critic_only(model: PPO, frozen: bool) -> None:
    """Freeze (``frozen=True``) or release the actor: critic warm-up.

    With the actor frozen a PPO update only fits the value function, so the critic
    learns the base controller's value before the residual moves (residual policy
    learning, staged training). Parameters with ``requires_grad=False`` get no
    gradient and Adam leaves them unchanged.
    """
    for p in _actor_parameters(model):
        p.requires_grad_(not frozen)


def build_ppo(
    venv: VecEnv,
    kind: str,
    ppo: Mapping[str, Any],
    seed: int,
    tensorboard_log: str | None = None,
    actor_dim: int | None = None,
) -> PPO:
    """An SB3 PPO for ``venv`` from the hyper-parameters of ``ppo``.

    Parameters
    ----------
    venv : VecEnv
        Training env (possibly wrapped in ``VecNormalize``).
    kind : str
        Policy kind; ``"ppo-residual"`` zeroes the mean head.
    ppo : mapping
        Fields of :class:`train.learn.config.PPOConfig` (resolved: ``log_std_init``
        set).
    seed : int
        ``PPO(seed=...)``: torch, the action space and the env copies.
    tensorboard_log : str, optional
        TensorBoard directory.
    actor_dim : int, optional
        Kind ``"mappo"``: the policy-input part P of the observation (the actor's
        whole input; the rest is the critic's state, :mod:`agents.mappo`).
    """
    net = list(ppo["net_arch"])
    policy_kwargs: dict[str, Any] = {
        "net_arch": {"pi": net, "vf": list(ppo.get("vf_arch") or net)},
        "activation_fn": ACTIVATIONS[ppo["activation"]],
        "ortho_init": ppo["ortho_init"],
        "log_std_init": ppo["log_std_init"],
    }
    policy: Any = "MlpPolicy"
    if kind == "mappo":
        if actor_dim is None:
            raise ValueError("build_ppo: kind 'mappo' needs actor_dim")
        policy = CentralCriticPolicy
        policy_kwargs["actor_dim"] = actor_dim
    model = PPO(
        policy,
        venv,
        learning_rate=ppo["learning_rate"],
        n_steps=ppo["n_steps"],
        batch_size=ppo["batch_size"],
        n_epochs=ppo["n_epochs"],
        gamma=ppo["gamma"],
        gae_lambda=ppo["gae_lambda"],
        clip_range=ppo["clip_range"],
        ent_coef=ppo["ent_coef"],
        vf_coef=ppo["vf_coef"],
        max_grad_norm=ppo["max_grad_norm"],
        target_kl=ppo["target_kl"],
        policy_kwargs=policy_kwargs,
        tensorboard_log=tensorboard_log,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    if kind == "ppo-residual":
        zero_mean_head(model)
    return model


# ---------------------------------------------------------------------- bundle
@dataclass(slots=True, kw_only=True)
class LearnedPolicy:
    """A trained PPO policy with everything it needs to act.

    Parameters
    ----------
    model : BaseAlgorithm
        The SB3 model (PPO or SAC; only its actor is used to act).
    kind : str
        ``"ppo"`` or ``"ppo-residual"``.
    scenario : str
        Name of the training scenario.
    policy_input : PolicyInput
        Which observation blocks the network reads (its input size is
        ``policy_input.size``).
    obs_mean, obs_var : ndarray, shape (policy_input.size,) or None
        Observation-normalisation statistics (``VecNormalize``); ``None`` if the
        policy was trained without normalisation.
    clip_obs : float
        Clipping of normalised observations.
    epsilon : float
        ``VecNormalize`` epsilon.
    residual : ResidualConfig or None
        Residual settings (``"ppo-residual"`` only).
    options : LearnerOptions
        The learner's view of the env it was trained on (command scaling,
        observation features; :mod:`masenv.clients.learner_view`), rebuilt to act.
    train_config : dict
        The resolved training configuration (JSON data).
    info : dict
        Free provenance data (timesteps, wall time, versions, ...).
    """

    model: BaseAlgorithm
    kind: str
    scenario: str
    policy_input: PolicyInput
    obs_mean: FloatArray | None = None
    obs_var: FloatArray | None = None
    clip_obs: float = 10.0
    epsilon: float = 1e-8
    residual: ResidualConfig | None = None
    options: LearnerOptions = field(default_factory=LearnerOptions)
    train_config: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        o = "LearnedPolicy"
        if not isinstance(self.options, LearnerOptions):
            raise TypeError(f"{o}.options: expected LearnerOptions")
        if self.kind not in KINDS:
            raise ValueError(f"{o}.kind: expected one of {KINDS}, got {self.kind!r}")
        if not isinstance(self.policy_input, PolicyInput):
            raise TypeError(f"{o}.policy_input: expected a PolicyInput")
        if self.kind == "ppo-residual" and self.residual is None:
            self.residual = ResidualConfig()
        size = self.policy_input.size
        shape = getattr(self.model.observation_space, "shape", None)
        critic = self.kind == "mappo"  # the critic's input: policy input + state
        if (
            shape is None
            or len(shape) != 1
            or (shape[0] < size if critic else shape[0] != size)
        ):
            raise ValueError(
                f"{o}.model: network input {shape}, policy input has ({size},)"
            )
        if (self.obs_mean is None) != (self.obs_var is None):
            raise ValueError(f"{o}.obs_mean/obs_var: give both or neither")
        if self.obs_mean is not None and self.obs_var is not None:
            self.obs_mean, self.obs_var = _check_norm(
                self.obs_mean, self.obs_var, size, o
            )
        for name in ("clip_obs", "epsilon"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError(f"{o}.{name}: expected a number, got {v!r}")
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{o}.{name}: must be finite and > 0, got {v}")

    # ------------------------------------------------------------------ acting
    @classmethod
    def from_training(
        cls,
        model: BaseAlgorithm,
        venv: VecEnv,
        kind: str,
        scenario: str,
        residual: ResidualConfig | None,
        policy_input: PolicyInput,
        train_config: Mapping[str, Any] | None = None,
        info: Mapping[str, Any] | None = None,
        options: LearnerOptions | None = None,
    ) -> LearnedPolicy:
        """Snapshot of a model and its (possibly ``VecNormalize``) training env."""
        mean = var = None
        clip, eps = 10.0, 1e-8
        if isinstance(venv, VecNormalize) and venv.norm_obs:
            rms = venv.obs_rms
            if not isinstance(rms, RunningMeanStd):
                raise TypeError("dict observations are not supported")
            size = policy_input.size  # a centralised critic's state part: not kept
            mean = np.array(rms.mean[:size], dtype=np.float64)
            var = np.array(rms.var[:size], dtype=np.float64)
            clip, eps = float(venv.clip_obs), float(venv.epsilon)
        return cls(
            model=model,
            kind=kind,
            scenario=scenario,
            policy_input=policy_input,
            obs_mean=mean,
            obs_var=var,
            clip_obs=clip,
            epsilon=eps,
            residual=residual,
            options=options or LearnerOptions(),
            train_config=dict(train_config or {}),
            info=dict(info or {}),
        )

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Normalised flat observations, exactly as ``VecNormalize`` computes them."""
        if self.obs_mean is None or self.obs_var is None:
            return np.asarray(obs, dtype=np.float32)
        out = np.clip(
            (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon),
            -self.clip_obs,
            self.clip_obs,
        )
        return out.astype(np.float32)

    @property
    def action_dim(self) -> int:
        """Action entries per agent the network outputs."""
        shape = getattr(self.model.action_space, "shape", None) or (1,)
        return int(shape[0])

    def check(self, scenario: Scenario) -> None:
        """Raise ``ValueError`` unless the policy can act on ``scenario``
        (:func:`agents.policy_input.check_applicable`)."""
        check_applicable(self.policy_input, scenario, self.kind, self.action_dim)

    def bind(self, stepper: Any) -> InputBinding:
        """The policy input of ``stepper``'s observations (checked first)."""
        self.check(stepper.scenario)
        return self.policy_input.bind(entries_of(stepper), stepper.scenario)

    def act(self, obs: np.ndarray) -> FloatArray:
        """Deterministic actions (B, N, A) for policy inputs (B, N, P).

        Parameters
        ----------
        obs : ndarray, shape (B, N, policy_input.size)
            Policy inputs (``self.bind(stepper).build(stepper_observations)``).

        Returns
        -------
        ndarray, shape (B, N, A), float64
            Actions in [-1, 1].
        """
        arr = np.asarray(obs)
        size = self.policy_input.size
        if arr.ndim != 3 or arr.shape[2] != size:
            raise ValueError(f"obs: expected shape (B, N, {size}), got {arr.shape}")
        b, n, d = arr.shape
        flat = self.normalize(arr.reshape(b * n, d))
        shape = getattr(self.model.observation_space, "shape", None) or (d,)
        if shape[0] > d:  # a centralised critic's state part: the actor never reads it
            flat = np.concatenate(
                [flat, np.zeros((b * n, shape[0] - d), dtype=np.float32)], axis=1
            )
        actions, _ = self.model.policy.predict(flat, deterministic=True)
        return np.asarray(actions, dtype=np.float64).reshape(b, n, -1)

    @property
    def period(self) -> int | None:
        """RL period in plant steps recorded at training (None: scenario default)."""
        value = self.train_config.get("period")
        return None if value is None else int(value)

    # ---------------------------------------------------------------- save/load
    def save(self, path: str | Path, vecnormalize: VecNormalize | None = None) -> Path:
        """Write the bundle directory ``path`` (created if needed).

        Files: ``model.zip`` (SB3, with optimizer state), ``policy.json`` (kind,
        scenario, residual and training configs, normalisation statistics) and,
        if given, ``vecnormalize.pkl`` (SB3's ``VecNormalize`` to resume training).
        """
        out = Path(path)
        out.mkdir(parents=True, exist_ok=True)
        self.model.save(out / BUNDLE_FILES["model"])
        meta = {
            "format": BUNDLE_VERSION,
            "kind": self.kind,
            "scenario": self.scenario,
            "policy_input": self.policy_input.to_dict(),
            "obs_norm": None
            if self.obs_mean is None or self.obs_var is None
            else {
                "mean": self.obs_mean.tolist(),
                "var": self.obs_var.tolist(),
                "clip_obs": self.clip_obs,
                "epsilon": self.epsilon,
            },
            "residual": None if self.residual is None else self.residual.to_dict(),
            "learner_options": self.options.to_dict(),
            "train_config": self.train_config,
            "info": self.info,
        }
        (out / BUNDLE_FILES["meta"]).write_text(json.dumps(meta, indent=1) + "\n")
        if vecnormalize is not None:
            vecnormalize.save(str(out / BUNDLE_FILES["vecnormalize"]))
        return out

    @classmethod
    def load(cls, path: str | Path) -> LearnedPolicy:
        """Read and validate a bundle written by :meth:`save` (CPU, no env attached).

        Raises
        ------
        ValueError
            Naming the file and the field: not a bundle, unreadable or truncated
            files, another format version, a missing or invalid field (kind,
            scenario, policy input, normalisation statistics that are not finite,
            have negative variances or the wrong length), a network that does not
            match its policy input.
        """
        root = Path(path)
        if root.is_file():
            root = root.parent
        meta_path = root / BUNDLE_FILES["meta"]
        model_path = root / BUNDLE_FILES["model"]
        if not meta_path.exists():
            raise ValueError(f"{root}: not a policy bundle (no {BUNDLE_FILES['meta']})")
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(
                f"{meta_path}: unreadable policy metadata ({exc})"
            ) from None
        if not isinstance(meta, dict):
            raise ValueError(f"{meta_path}: expected a JSON object")

        def need(key: str, kinds: type | tuple[type, ...]) -> Any:
            if key not in meta:
                raise ValueError(f"{meta_path}: missing field {key!r}")
            if not isinstance(meta[key], kinds):
                raise ValueError(f"{meta_path}: field {key!r} has the wrong type")
            return meta[key]

        if meta.get("format") != BUNDLE_VERSION:
            raise ValueError(
                f"{meta_path}: field 'format' is {meta.get('format')!r}, this version "
                f"reads {BUNDLE_VERSION} (retrain with masenv train)"
            )
        kind = need("kind", str)
        if kind not in KINDS:
            raise ValueError(f"{meta_path}: field 'kind' {kind!r} not in {KINDS}")
        scenario = need("scenario", str)
        try:
            pin = PolicyInput.from_dict(need("policy_input", dict))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{meta_path}: field 'policy_input': {exc}") from None
        norm = meta.get("obs_norm")
        mean = var = None
        clip, eps = 10.0, 1e-8
        if norm is not None:
            if not isinstance(norm, dict) or set(norm) != {
                "mean",
                "var",
                "clip_obs",
                "epsilon",
            }:
                raise ValueError(
                    f"{meta_path}: field 'obs_norm' needs mean, var, clip_obs, epsilon"
                )
            try:
                mean, var = _check_norm(norm["mean"], norm["var"], pin.size, "obs_norm")
                clip = _positive_number(norm["clip_obs"], "obs_norm.clip_obs")
                eps = _positive_number(norm["epsilon"], "obs_norm.epsilon")
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{meta_path}: field {exc}") from None
        residual = None
        if meta.get("residual") is not None:
            try:
                residual = ResidualConfig.from_dict(need("residual", dict))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{meta_path}: field 'residual': {exc}") from None
        try:  # absent in bundles of the raw env view (the default options)
            options = LearnerOptions.from_dict(meta.get("learner_options") or {})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{meta_path}: field 'learner_options': {exc}") from None
        for key in ("train_config", "info"):
            if key in meta and not isinstance(meta[key], dict):
                raise ValueError(f"{meta_path}: field {key!r} must be an object")
        if not model_path.exists():
            raise ValueError(f"{model_path}: missing (the bundle's network)")
        try:
            model = MODEL_CLASSES[kind].load(model_path, device="cpu")
        except Exception as exc:  # zip, pickle and torch errors of a damaged file
            raise ValueError(
                f"{model_path}: unreadable model ({type(exc).__name__}: {exc})"
            ) from None
        try:
            return cls(
                model=model,
                kind=kind,
                scenario=scenario,
                policy_input=pin,
                obs_mean=mean,
                obs_var=var,
                clip_obs=clip,
                epsilon=eps,
                residual=residual,
                options=options,
                train_config=meta.get("train_config", {}),
                info=meta.get("info", {}),
            )
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{root}: {exc}") from None


def _positive_number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{field!r}: expected a number, got {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{field!r}: must be finite and > 0, got {value}")
    return float(value)


def _check_norm(
    mean: Any, var: Any, size: int, field: str
) -> tuple[FloatArray, FloatArray]:
    """Normalisation statistics: real, length ``size``, finite, variances >= 0."""
    out = []
    for name, value in (("mean", mean), ("var", var)):
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"'{field}.{name}': expected numbers") from None
        if arr.shape != (size,):
            raise ValueError(
                f"'{field}.{name}': expected {size} values, got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            raise ValueError(f"'{field}.{name}': values must be finite")
        out.append(arr)
    if (out[1] < 0).any():
        raise ValueError(f"'{field}.var': variances must be >= 0")
    return out[0], out[1]


# --------------------------------------------------------------------- rollout
def eval_scenario(
    name: str | Scenario,
    horizon: float,
    x0_std: float,
    period: int | None = None,
) -> Scenario:
    """The benchmark's scenario (``horizon``, per-seed ``x0_std``) at the RL period.

    Like :func:`train.bench.scoring.bench_scenario` but keeping ``substeps`` (or
    setting it to ``period``) instead of 1: learned policies act at the RL rate,
    the steppers integrate at the plant rate.
    """
    scn = scenarios.resolve(name)
    sim = dataclasses.replace(
        scn.sim,
        horizon=horizon,
        x0_std=x0_std,
        substeps=scn.sim.substeps if period is None else period,
    )
    return scn.replace(sim=sim)


def rollout_learned(
    policy: Policy,
    scenario_name: str | Scenario,
    seeds: Sequence[int],
    horizon: float,
    x0_std: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> Rollout:
    """Run a learned policy on all ``seeds`` at once; plant-rate samples.

    Env b is seeded with ``seeds[b]`` (common random numbers with
    :func:`agents.rollout.rollout`: same initial states, disturbances, noise).
    The policy acts every RL period; y, u and w are sampled at every 2 ms plant
    step, as the benchmark samples its scripted controllers, so every metric
    (including the total variation of u, which a residual changes within the
    period) is comparable with the benchmark's rows.

    Parameters
    ----------
    policy : Policy
        The policy (:class:`LearnedPolicy`, or any :class:`agents.policies.Policy`).
    scenario_name : str or Scenario
        Evaluation scenario (need not be the training one: any scenario built from
        the agent types the policy was trained on, with at most its
        ``max_neighbours`` in-neighbours per agent; otherwise ``ValueError`` before
        anything is simulated).
    seeds : sequence of int
        One env per seed.
    horizon : float
        Episode length (s).
    x0_std : float, optional
        Initial-state jitter; default :data:`agents.rollout.BENCH_X0_STD`.
    progress : callable, optional
        Called with the number of RL steps done since the last call.

    Returns
    -------
    agents.rollout.Rollout
        ``t`` at the plant rate (T = horizon / dt + 1 samples).
    """
    std = BENCH_X0_STD if x0_std is None else x0_std
    scn = eval_scenario(scenario_name, horizon, std, policy.period)
    policy.check(scn)  # before building anything: kinds, in-degree, action size
    stepper = learner_view(
        make_stepper(policy.kind, scn, len(seeds), policy.residual),
        getattr(policy, "options", None),
    )
    binding = policy.bind(stepper)
    n_steps = stepper.max_steps
    rec = stepper.start_recording(n_steps)
    start = time.perf_counter()
    obs = stepper.reset(list(seeds))
    chunk = max(1, n_steps // 100)
    for k in range(1, n_steps + 1):
        obs, _, _ = stepper.step(policy.act(binding.build(obs)))
        if progress is not None and k % chunk == 0:
            progress(chunk)
    wall = time.perf_counter() - start
    count = rec.count
    t = np.arange(count) * scn.sim.dt
    return Rollout(
        t=t,
        y=rec.y[:, :count].copy(),
        y_ref=reference(scn.leader, t)[0],
        u=rec.u[:, :count].copy(),
        w=rec.w[:, :count].copy(),
        diverged=stepper.diverged.copy(),
        wall=wall,
    )
