"""SB3 policy bundles: :class:`LearnedPolicy` and its ``load_bundle``.

Every kind of :mod:`agents.registry` whose ``sb3`` loader is this module (PPO from
scratch, PPO residual, SAC, MAPPO-style PPO) acts through :class:`LearnedPolicy`:
the SB3 model (its class is the kind's ``algorithm``), the observation-normalisation
statistics, the policy input (:class:`agents.policy_input.PolicyInput`: named
observation blocks, neighbour slots padded to a bound, agent type rather than
index, so one policy runs on any scenario built from the agent types it was trained
on), the scenario name, the kind, the residual configuration and the training
configuration, in one directory (:mod:`agents.bundle`), validated on load.
:func:`agents.learned_rollout.rollout_learned` runs it like the benchmark runs
scripted controllers. Models are built by :mod:`agents.sb3_build`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import stable_baselines3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents import registry
from agents.bundle import (
    BUNDLE_META,
    BUNDLE_VERSION,
    read_metadata,
    recorded_period,
    write_metadata,
)
from agents.policy_input import (
    InputBinding,
    PolicyInput,
    check_applicable,
    entries_of,
)
from agents.residual import ResidualConfig
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator.config import Scenario
from masenv.simulator.types import FloatArray

__all__ = [
    "BUNDLE_FILES",
    "ENGINE",
    "LearnedPolicy",
    "load_bundle",
    "model_class",
]

#: ``engine`` of the bundles this module writes and reads.
ENGINE = "sb3"
#: Files of a bundle directory.
BUNDLE_FILES = {
    "model": "model.zip",
    "meta": BUNDLE_META,
    "vecnormalize": "vecnormalize.pkl",
}


def model_class(kind: str) -> type[BaseAlgorithm]:
    """The SB3 algorithm of a ``kind``'s ``model.zip`` (its registry ``algorithm``).

    Raises
    ------
    ValueError
        For a kind the registry does not know or that SB3 does not write.
    """
    learner = registry.get(kind)
    learner.loader(ENGINE)
    cls = getattr(stable_baselines3, learner.algorithm, None)
    if not (isinstance(cls, type) and issubclass(cls, BaseAlgorithm)):
        raise ValueError(
            f"kind {kind!r}: algorithm {learner.algorithm!r} is not an SB3 algorithm"
        )
    return cls


@dataclass(slots=True, kw_only=True)
class LearnedPolicy:
    """A trained SB3 policy with everything it needs to act.

    Parameters
    ----------
    model : BaseAlgorithm
        The SB3 model (PPO or SAC; only its actor is used to act).
    kind : str
        A kind :mod:`agents.registry` loads with this module (``"ppo"``,
        ``"ppo-residual"``, ``"sac"``, ``"mappo"``).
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
        Residual settings (residual kinds only).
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
        known = registry.kinds(ENGINE)
        if self.kind not in known:
            raise ValueError(f"{o}.kind: expected one of {known}, got {self.kind!r}")
        if not isinstance(self.policy_input, PolicyInput):
            raise TypeError(f"{o}.policy_input: expected a PolicyInput")
        learner = registry.get(self.kind)
        if learner.is_residual and self.residual is None:
            self.residual = ResidualConfig()
        size = self.policy_input.size
        shape = getattr(self.model.observation_space, "shape", None)
        critic = learner.central_critic  # the critic's input: policy input + state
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
        return recorded_period(self.train_config)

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
        write_metadata(out, meta)
        if vecnormalize is not None:
            vecnormalize.save(str(out / BUNDLE_FILES["vecnormalize"]))
        return out

    @classmethod
    def load(cls, path: str | Path) -> LearnedPolicy:  # noqa: C901 (one check per field)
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
        root, meta = read_metadata(path)
        meta_path = root / BUNDLE_FILES["meta"]
        model_path = root / BUNDLE_FILES["model"]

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
        known = registry.kinds(ENGINE)
        if kind not in known:
            raise ValueError(f"{meta_path}: field 'kind' {kind!r} not in {known}")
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
        recorded_period(meta.get("train_config", {}))  # named error, before the zip
        if not model_path.exists():
            raise ValueError(f"{model_path}: missing (the bundle's network)")
        try:
            model = model_class(kind).load(model_path, device="cpu")
        except Exception as exc:  # zip, pickle and torch errors of a damaged file
            raise ValueError(
                f"{model_path}: unreadable model ({type(exc).__name__}: {exc})"
            ) from None
        bad = [n for n, p in model.policy.named_parameters() if not p.isfinite().all()]
        if bad:
            raise ValueError(f"{model_path}: non-finite weights in {bad[:3]}")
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


def load_bundle(path: str | Path) -> LearnedPolicy:
    """Load the SB3 bundle at ``path`` (:meth:`LearnedPolicy.load`)."""
    return LearnedPolicy.load(path)
