"""RLlib PPO policies: their observation pipeline and the bundle the benchmark runs.

Two pieces share one normalisation rule, so what the network saw in training is
what it sees in the benchmark:

* :class:`ModuleObsNormalizer`, an RLlib env-to-module connector used in training:
  one running mean/variance per RLModule (over every agent mapped to it, as SB3's
  ``VecNormalize`` keeps one over all parameter-sharing sub-envs), updated with each
  step's observations and applied before the module. RLlib's own ``MeanStdFilter``
  keeps one filter *per agent id*: that would make the agent-type one-hot of a
  shared policy constant per agent and normalise it away, and its statistics would
  not transfer to the benchmark's agents.
* :class:`RllibPolicy`, the deterministic policy of a training checkpoint for
  :func:`agents.learned_rollout.rollout_learned` (``masenv bench``): the RLModules,
  the agent-type -> module mapping and the frozen normalisation statistics. It acts
  from the agent's own observation only (fair comparison); the agent type it needs
  to pick a module is read from the observation's type one-hot.

A bundle is a directory holding ``policy.json`` (this module's metadata,
``"engine": "rllib"``) next to RLModule checkpoints; ``masenv train --engine rllib``
writes ``policy.json`` into every RLlib Algorithm checkpoint it saves, so one
directory both resumes training (``Algorithm.from_checkpoint``) and benches.

Normalisation (``normalize``), for statistics mean m, variance v of a module:

.. math::

    \\hat o = \\mathrm{clip}\\big((o - m) / \\sqrt{v + \\epsilon}, -c, c\\big)

exactly :meth:`agents.sb3_policy.LearnedPolicy.normalize` (``VecNormalize``).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core.rl_module.rl_module import RLModule
from stable_baselines3.common.running_mean_std import RunningMeanStd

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
from masenv.simulator.config import AGENT_KINDS, Scenario
from masenv.simulator.types import FloatArray

__all__ = [
    "BUNDLE_META",
    "ENGINE",
    "OBS_NORM_EPS",
    "ModuleObsNormalizer",
    "RllibPolicy",
    "bundle_metadata",
    "load_bundle",
    "module_paths",
    "normalize",
    "normalizer_stats",
    "write_metadata",
]

#: ``engine`` field of an RLlib bundle's ``policy.json``.
ENGINE = "rllib"
#: Epsilon of the normalisation (SB3 ``VecNormalize``'s).
OBS_NORM_EPS = 1e-8
#: Where an Algorithm checkpoint keeps the learner's RLModule ``mid``.
MODULE_DIR = "learner_group/learner/rl_module/{mid}"


def normalize(
    obs: np.ndarray, mean: np.ndarray, var: np.ndarray, clip: float, eps: float
) -> np.ndarray:
    """Normalised observations (float32), the ``VecNormalize`` formula."""
    out = np.clip((obs - mean) / np.sqrt(var + eps), -clip, clip)
    return np.asarray(out, dtype=np.float32)


def _stats_to_json(rms: RunningMeanStd) -> dict[str, Any]:
    return {
        "mean": np.asarray(rms.mean).tolist(),
        "var": np.asarray(rms.var).tolist(),
        "count": float(rms.count),
    }


def _stats_from_json(data: Mapping[str, Any], epsilon: float) -> RunningMeanStd:
    rms = RunningMeanStd(epsilon=epsilon, shape=np.shape(data["mean"]))
    rms.mean = np.asarray(data["mean"], dtype=np.float64)
    rms.var = np.asarray(data["var"], dtype=np.float64)
    rms.count = float(data["count"])
    return rms


class ModuleObsNormalizer(ConnectorV2):
    """Env-to-module connector: running observation statistics per RLModule.

    Parameters
    ----------
    clip : float
        Clip of normalised observations (``VecNormalize(clip_obs=...)``).
    update : bool
        Update the statistics with every observation (training); False freezes them.

    Notes
    -----
    Each call gathers the newest observation of every agent that just stepped,
    groups them by module id, updates that module's running statistics with the
    batch (Chan et al.'s parallel update, SB3's ``RunningMeanStd``), normalises and
    writes the result back into the episodes, so the learner trains on exactly
    what the module saw. With several env runners each runner also keeps the
    statistics of what it sampled since the last synchronisation (``delta``);
    :meth:`merge_states` adds every runner's delta to the common statistics once,
    and RLlib broadcasts the merged state back to all runners.
    """

    def __init__(
        self,
        input_observation_space: gym.Space[Any] | None = None,
        input_action_space: gym.Space[Any] | None = None,
        *,
        clip: float = 10.0,
        update: bool = True,
        **kwargs: Any,
    ) -> None:
        if not clip > 0:
            raise ValueError(f"ModuleObsNormalizer.clip: must be > 0, got {clip!r}")
        self.clip = float(clip)
        self.update = bool(update)
        self._stats: dict[str, RunningMeanStd] = {}
        self._delta: dict[str, RunningMeanStd] = {}
        self._boxes: dict[tuple[int, ...], gym.spaces.Box] = {}
        super().__init__(input_observation_space, input_action_space, **kwargs)

    def recompute_output_observation_space(
        self,
        input_observation_space: gym.Space[Any],
        input_action_space: gym.Space[Any],
    ) -> gym.Space[Any]:
        """Per-agent boxes become ``[-clip, clip]`` (the module's input range)."""

        def clipped(space: gym.Space[Any]) -> gym.Space[Any]:
            if isinstance(space, gym.spaces.Box):
                return gym.spaces.Box(-self.clip, self.clip, space.shape, np.float32)
            return space

        if isinstance(input_observation_space, gym.spaces.Dict):
            return gym.spaces.Dict(
                {k: clipped(s) for k, s in input_observation_space.spaces.items()}
            )
        return clipped(input_observation_space)

    def __call__(
        self,
        *,
        rl_module: Any,
        batch: dict[str, Any],
        episodes: list[Any],
        explore: bool | None = None,
        shared_data: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> Any:
        """Normalise the newest observation of every agent that just stepped."""
        groups: dict[str, list[Any]] = {}
        for sa_episode in self.single_agent_episode_iterator(episodes):
            groups.setdefault(sa_episode.module_id, []).append(sa_episode)
        for mid, eps in groups.items():
            obs = np.stack([e.get_observations(indices=-1) for e in eps])
            stats = self._module_stats(mid, obs.shape[1:])
            if self.update:
                stats.update(obs)
                self._delta[mid].update(obs)
            out = normalize(obs, stats.mean, stats.var, self.clip, OBS_NORM_EPS)
            box = self._box(out.shape[1:])
            for e, row in zip(eps, out, strict=True):
                e.set_observations(at_indices=-1, new_data=row)
                if e.observation_space is not box:  # normalised values leave the
                    e.observation_space = box  # env's box: the episode gets ours
        return batch

    def _box(self, shape: tuple[int, ...]) -> gym.spaces.Box:
        if self._boxes.get(shape) is None:
            self._boxes[shape] = gym.spaces.Box(
                -self.clip, self.clip, shape, np.float32
            )
        return self._boxes[shape]

    def _module_stats(self, mid: str, shape: tuple[int, ...]) -> RunningMeanStd:
        if mid not in self._stats:
            self._stats[mid] = RunningMeanStd(shape=shape)
        if mid not in self._delta:
            self._delta[mid] = RunningMeanStd(epsilon=0.0, shape=shape)
        return self._stats[mid]

    # -------------------------------------------------------------------- state
    def get_state(
        self,
        components: str | Collection[str] | None = None,
        *,
        not_components: str | Collection[str] | None = None,
        **kwargs: Any,
    ) -> dict[str, Any]:
        """Statistics per module and the not yet merged delta of this runner."""
        return {
            "clip": self.clip,
            "stats": {m: _stats_to_json(s) for m, s in self._stats.items()},
            "delta": {m: _stats_to_json(s) for m, s in self._delta.items()},
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Adopt common statistics (the delta starts again from nothing)."""
        self.clip = float(state.get("clip", self.clip))
        self._stats = {
            m: _stats_from_json(s, 1e-4) for m, s in state.get("stats", {}).items()
        }
        self._delta = {
            m: RunningMeanStd(epsilon=0.0, shape=s.mean.shape)
            for m, s in self._stats.items()
        }

    def merge_states(self, states: list[dict[str, Any]]) -> dict[str, Any]:
        """This connector's statistics plus every runner's delta, counted once."""
        merged = {
            m: _stats_from_json(_stats_to_json(s), 1e-4) for m, s in self._stats.items()
        }
        for state in states:
            for mid, data in state.get("delta", {}).items():
                if data["count"] <= 0:
                    continue
                delta = _stats_from_json(data, 0.0)
                if mid not in merged:
                    merged[mid] = RunningMeanStd(shape=delta.mean.shape)
                merged[mid].combine(delta)
        return {
            "clip": self.clip,
            "stats": {m: _stats_to_json(s) for m, s in merged.items()},
            "delta": {},
        }


# ---------------------------------------------------------------------- policy
def _fail(path: Path, name: str, problem: str) -> ValueError:
    return ValueError(f"{path / BUNDLE_META}: {name}: {problem}")


@dataclass(slots=True, kw_only=True)
class RllibPolicy:
    """The deterministic policy of an RLlib PPO checkpoint.

    Parameters
    ----------
    modules : dict of str to RLModule
        Torch RLModules by module id (``"shared"`` or the agent types).
    module_of_kind : dict of str to str
        Agent type -> module id (every type the policy can act for).
    scenario : str
        Name of the training scenario.
    policy_input : PolicyInput
        What the modules read (:mod:`agents.policy_input`): a fixed-size function of
        the observation blocks, independent of the agent count.
    action_dim : int
        Action entries per agent the modules output.
    obs_norm : dict or None
        Per module ``{"mean", "var"}`` (lists) of the frozen statistics; None if the
        policy was trained on raw observations.
    clip_obs : float
        Clip of normalised observations.
    kind : str
        Stepper kind (``"ppo"``: the env's own action, held over the RL period).
    train_config : dict
        The resolved training configuration (``period``: RL period in plant steps).
    info : dict
        Provenance (timesteps, wall time, versions, ...).
    """

    modules: dict[str, Any]
    module_of_kind: dict[str, str]
    scenario: str
    policy_input: PolicyInput
    action_dim: int = 1
    obs_norm: dict[str, dict[str, Any]] | None = None
    clip_obs: float = 10.0
    kind: str = "ppo"
    train_config: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    residual: None = None
    _norm: dict[str, tuple[np.ndarray, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False
    )

    def __post_init__(self) -> None:
        known = registry.kinds(ENGINE)  # the kinds whose registry entry has rllib
        if self.kind not in known:
            raise ValueError(f"RllibPolicy.kind: expected one of {known}")
        unknown = set(self.module_of_kind.values()) - set(self.modules)
        if unknown:
            raise ValueError(f"RllibPolicy.module_of_kind: no module {sorted(unknown)}")
        self._norm = {
            m: (np.asarray(s["mean"], np.float64), np.asarray(s["var"], np.float64))
            for m, s in (self.obs_norm or {}).items()
        }
        for mod in self.modules.values():
            mod.eval()

    @property
    def period(self) -> int | None:
        """RL period in plant steps recorded at training (None: scenario default)."""
        return recorded_period(self.train_config)

    @property
    def obs_dim(self) -> int:
        """Length of the policy input the modules take."""
        return self.policy_input.size

    @property
    def kind_slice(self) -> tuple[int, int]:
        """``(start, length)`` of the agent-type one-hot in the policy input."""
        return self.policy_input.offset("kind"), len(AGENT_KINDS)

    def check(self, scenario: Scenario) -> None:
        """Raise ``ValueError`` unless the policy can act on ``scenario``."""
        check_applicable(self.policy_input, scenario, self.kind, self.action_dim)
        for j, agent in enumerate(scenario.agents):
            if agent.kind not in self.module_of_kind:
                raise ValueError(
                    f"scenario {scenario.name!r}: follower_{j} is of agent type "
                    f"{agent.kind!r}; the policy has no module for it (it acts for "
                    f"{sorted(self.module_of_kind)})"
                )

    def bind(self, stepper: Any) -> InputBinding:
        """The policy input of ``stepper``'s observations (checked first)."""
        self.check(stepper.scenario)
        return self.policy_input.bind(entries_of(stepper), stepper.scenario)

    def module_rows(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Row indices of flat observations (M, D) per module, from the type one-hot."""
        start, n = self.kind_slice
        kinds = np.argmax(obs[:, start : start + n], axis=1)
        out: dict[str, list[int]] = {}
        for k in np.unique(kinds).tolist():
            name = AGENT_KINDS[k]
            if name not in self.module_of_kind:
                raise ValueError(
                    f"policy has no module for agent type {name!r} (it acts for "
                    f"{sorted(self.module_of_kind)})"
                )
            out.setdefault(self.module_of_kind[name], []).extend(
                np.flatnonzero(kinds == k).tolist()
            )
        return {m: np.asarray(sorted(rows), dtype=np.int64) for m, rows in out.items()}

    def act(self, obs: np.ndarray) -> FloatArray:
        """Deterministic actions (B, N, A) in [-1, 1] for observations (B, N, D)."""
        arr = np.asarray(obs)
        if arr.ndim != 3 or arr.shape[2] != self.obs_dim:
            raise ValueError(
                f"obs: expected shape (B, N, {self.obs_dim}), got {arr.shape}"
            )
        b, n, d = arr.shape
        flat = arr.reshape(b * n, d)
        out: np.ndarray | None = None
        for mid, rows in self.module_rows(flat).items():
            x = flat[rows]
            if mid in self._norm:
                mean, var = self._norm[mid]
                x = normalize(x, mean, var, self.clip_obs, OBS_NORM_EPS)
            mod = self.modules[mid]
            with torch.no_grad():
                res = mod.forward_inference(
                    {"obs": torch.as_tensor(x, dtype=torch.float32)}
                )
                dist = mod.get_inference_action_dist_cls().from_logits(
                    res["action_dist_inputs"]
                )
                act = dist.to_deterministic().sample().numpy()
            if out is None:
                out = np.zeros((b * n, act.shape[1]))
            out[rows] = act
        assert out is not None
        return np.clip(out, -1.0, 1.0).reshape(b, n, -1)

    # ---------------------------------------------------------------- save/load
    def metadata(self, module_paths: Mapping[str, str]) -> dict[str, Any]:
        """``policy.json`` contents with modules stored at ``module_paths``."""
        return bundle_metadata(
            module_paths=module_paths,
            module_of_kind=self.module_of_kind,
            scenario=self.scenario,
            policy_input=self.policy_input,
            action_dim=self.action_dim,
            obs_norm=self.obs_norm,
            clip_obs=self.clip_obs,
            kind=self.kind,
            train_config=self.train_config,
            info=self.info,
        )

    def save(self, path: str | Path) -> Path:
        """Write ``policy.json`` and one RLModule checkpoint per module."""
        root = Path(path)
        root.mkdir(parents=True, exist_ok=True)
        paths = {}
        for mid, mod in self.modules.items():
            rel = f"modules/{mid}"
            mod.save_to_path(str(root / rel))
            paths[mid] = rel
        write_metadata(root, self.metadata(paths))
        return root

    @classmethod
    def load(cls, path: str | Path) -> RllibPolicy:
        """Read a bundle (``policy.json`` with ``"engine": "rllib"``), on the CPU."""
        root, meta = read_metadata(path)
        if meta.get("format") != BUNDLE_VERSION:
            raise _fail(root, "format", f"unsupported {meta.get('format')!r}")
        if meta.get("engine") != ENGINE:
            raise _fail(
                root, "engine", f"expected {ENGINE!r}, got {meta.get('engine')!r}"
            )
        for key in ("kind", "scenario", "modules", "module_of_kind", "policy_input"):
            if key not in meta:
                raise _fail(root, key, "missing")
        try:
            pin = PolicyInput.from_dict(meta["policy_input"])
            pin.offset("kind")
        except (TypeError, ValueError) as exc:
            raise _fail(root, "policy_input", str(exc)) from None
        obs_dim = pin.size
        action_dim = meta.get("action_dim", 1)
        if isinstance(action_dim, bool) or not isinstance(action_dim, int):
            raise _fail(root, "action_dim", f"expected an int, got {action_dim!r}")
        if action_dim < 1:
            raise _fail(root, "action_dim", f"expected an int >= 1, got {action_dim}")
        mods = meta["modules"]
        if not isinstance(mods, dict) or not mods:
            raise _fail(root, "modules", "expected a non-empty object")
        norm = meta.get("obs_norm")
        if norm is not None:
            _check_norm(root, norm, set(mods), obs_dim)
        clip = meta.get("clip_obs", 10.0)
        if (
            not isinstance(clip, (int, float))
            or not clip > 0
            or not math.isfinite(clip)
        ):
            raise _fail(root, "clip_obs", f"expected a number > 0, got {clip!r}")
        modules = {}
        for mid, rel in mods.items():
            mod_path = root / str(rel)
            if not mod_path.is_dir():
                raise _fail(
                    root, f"modules.{mid}", f"no RLModule checkpoint at {mod_path}"
                )
            modules[mid] = RLModule.from_checkpoint(str(mod_path))
        return cls(
            modules=modules,
            module_of_kind=dict(meta["module_of_kind"]),
            scenario=str(meta["scenario"]),
            policy_input=pin,
            action_dim=action_dim,
            obs_norm=norm,
            clip_obs=float(clip),
            kind=str(meta["kind"]),
            train_config=dict(meta.get("train_config", {})),
            info=dict(meta.get("info", {})),
        )


def _check_norm(root: Path, norm: Any, modules: set[str], obs_dim: int) -> None:
    if not isinstance(norm, dict) or set(norm) != modules:
        raise _fail(
            root, "obs_norm", f"expected statistics for modules {sorted(modules)}"
        )
    for mid, stats in norm.items():
        for key in ("mean", "var"):
            vals = np.asarray(
                stats.get(key) if isinstance(stats, dict) else None, float
            )
            if vals.shape != (obs_dim,):
                raise _fail(
                    root, f"obs_norm.{mid}.{key}", f"expected {obs_dim} numbers"
                )
            if not np.isfinite(vals).all() or (key == "var" and (vals < 0).any()):
                raise _fail(
                    root, f"obs_norm.{mid}.{key}", "needs finite values (var >= 0)"
                )


def bundle_metadata(
    *,
    module_paths: Mapping[str, str],
    module_of_kind: Mapping[str, str],
    scenario: str,
    policy_input: PolicyInput,
    action_dim: int,
    obs_norm: Mapping[str, Any] | None,
    clip_obs: float,
    kind: str = "ppo",
    train_config: Mapping[str, Any] | None = None,
    info: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``policy.json`` of an RLlib bundle (fields: :meth:`RllibPolicy.load`)."""
    return {
        "format": BUNDLE_VERSION,
        "engine": ENGINE,
        "kind": kind,
        "scenario": scenario,
        "modules": dict(module_paths),
        "module_of_kind": dict(module_of_kind),
        "policy_input": policy_input.to_dict(),
        "action_dim": int(action_dim),
        "obs_norm": None if obs_norm is None else dict(obs_norm),
        "clip_obs": float(clip_obs),
        "train_config": dict(train_config or {}),
        "info": dict(info or {}),
    }


def normalizer_stats(
    state: Mapping[str, Any], modules: Sequence[str], obs_dim: int
) -> dict[str, dict[str, Any]]:
    """Per-module ``{"mean", "var", "count"}`` of a normaliser state.

    A module that has seen no observation yet gets the statistics the connector
    starts from (mean 0, variance 1), which is what it would apply.
    """
    stats = state.get("stats", {})
    fresh = _stats_to_json(RunningMeanStd(shape=(obs_dim,)))
    return {m: dict(stats[m]) if m in stats else dict(fresh) for m in modules}


def module_paths(module_ids: Sequence[str]) -> dict[str, str]:
    """Where an Algorithm checkpoint keeps each learner RLModule (relative paths)."""
    return {mid: MODULE_DIR.format(mid=mid) for mid in module_ids}


def load_bundle(path: str | Path) -> RllibPolicy:
    """Load the RLlib bundle at ``path`` (:meth:`RllibPolicy.load`)."""
    return RllibPolicy.load(path)
