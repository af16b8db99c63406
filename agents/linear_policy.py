r"""A linear policy per agent kind (numpy only): acting, bundling, loading.

The policy of the ``ars`` bench row (trained by :mod:`train.learn.ars`). Agent j of kind
k reads the policy input :math:`x_j` (:class:`agents.policy_input.PolicyInput`,
named learner-view blocks, :mod:`masenv.clients.learner_view`) and acts

.. math::

    a_j = \operatorname{clip}\bigl(W_k\,[\,(x_j - \mu_k) / \sigma_k;\; 1\,],
          -1, 1\bigr),

one weight row per action entry and kind, the last column a bias. The kind is
read from the input's ``kind`` one-hot block (required; it is not multiplied by
a weight: a per-kind weight on a constant is the bias), so one policy serves any
scenario built from the kinds it was trained on. :math:`\mu_k, \sigma_k` are the
state-normalisation statistics of the trainer (0 and 1 without normalisation).

A bundle is a directory with ``policy.json`` (``"engine": "linear"``, read by
:func:`agents.policies.load_policy`): weights, statistics, the policy input, the
learner options (with their actuator-inverse dead band) and the training
provenance. No network library is needed to act.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.policy_input import InputBinding, PolicyInput, check_applicable, entries_of
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator.config import AGENT_KINDS, Scenario
from masenv.simulator.types import FloatArray

__all__ = [
    "ENGINE",
    "KIND",
    "KIND_BLOCK",
    "LINEAR_FORMAT",
    "LinearPolicy",
    "linear_actions",
    "load_bundle",
    "std_from_moments",
    "zero_policy_norm",
]

#: Bundle kind and bench row.
KIND = "ars"
#: The ``engine`` field of a linear bundle's ``policy.json``.
ENGINE = "linear"
#: Bundle format version of :meth:`LinearPolicy.save`.
LINEAR_FORMAT = 1
#: Input block that selects the weights (agent-type one-hot).
KIND_BLOCK = "kind"
#: Floor of a normalisation standard deviation (a constant input is not scaled up).
MIN_STD = 1e-8
#: Metadata file of the bundle.
META_FILE = "policy.json"


def _array(value: Any, shape: tuple[int, ...], name: str) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"LinearPolicy.{name}: expected numbers") from None
    if arr.shape != shape:
        raise ValueError(
            f"LinearPolicy.{name}: expected shape {shape}, got {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"LinearPolicy.{name}: values must be finite")
    return arr


@dataclass(slots=True, kw_only=True)
class LinearPolicy:
    """A trained linear policy per agent kind.

    Parameters
    ----------
    scenario : str
        Name of the training scenario.
    policy_input : PolicyInput
        Blocks read (must contain ``kind``); P = its size.
    weights : ndarray, shape (K, A, F + 1)
        Per kind (``policy_input.kinds`` order) and action entry: the weights of
        the F = P - len(AGENT_KINDS) feature entries, then the bias.
    obs_mean, obs_std : ndarray, shape (K, F)
        Normalisation per kind (std >= MIN_STD).
    options : LearnerOptions
        The learner view the policy acts through.
    period : int
        RL period in plant steps.
    train_config, info : dict
        Training configuration and provenance (JSON data).
    kind : str
        Always :data:`KIND`.
    """

    scenario: str
    policy_input: PolicyInput
    weights: FloatArray
    obs_mean: FloatArray
    obs_std: FloatArray
    options: LearnerOptions
    period: int
    train_config: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    kind: str = KIND

    def __post_init__(self) -> None:
        o = "LinearPolicy"
        if self.kind != KIND:
            raise ValueError(f"{o}.kind: must be {KIND!r}, got {self.kind!r}")
        if not isinstance(self.policy_input, PolicyInput):
            raise TypeError(f"{o}.policy_input: expected a PolicyInput")
        if not isinstance(self.options, LearnerOptions):
            raise TypeError(f"{o}.options: expected LearnerOptions")
        if KIND_BLOCK not in self.policy_input.entries:
            raise ValueError(f"{o}.policy_input: needs the {KIND_BLOCK!r} block")
        if isinstance(self.period, bool) or not isinstance(self.period, int):
            raise TypeError(f"{o}.period: expected an int, got {self.period!r}")
        if self.period < 1:
            raise ValueError(f"{o}.period: must be >= 1, got {self.period}")
        k = len(self.policy_input.kinds)
        f = self.n_features
        w = np.asarray(self.weights)
        if w.ndim != 3 or w.shape[0] != k or w.shape[2] != f + 1 or w.shape[1] < 1:
            raise ValueError(
                f"{o}.weights: expected shape ({k}, A, {f + 1}), got {w.shape}"
            )
        object.__setattr__(self, "weights", _array(w, w.shape, "weights"))
        object.__setattr__(self, "obs_mean", _array(self.obs_mean, (k, f), "obs_mean"))
        std = _array(self.obs_std, (k, f), "obs_std")
        if (std < MIN_STD).any():
            raise ValueError(f"{o}.obs_std: values must be >= {MIN_STD:g}")
        object.__setattr__(self, "obs_std", std)

    # ------------------------------------------------------------ structure
    @property
    def feature_index(self) -> np.ndarray:
        """Input entries multiplied by weights (all but the kind one-hot)."""
        start = self.policy_input.offset(KIND_BLOCK)
        skip = set(range(start, start + len(AGENT_KINDS)))
        return np.array(
            [i for i in range(self.policy_input.size) if i not in skip], dtype=np.int64
        )

    @property
    def n_features(self) -> int:
        """F: the policy-input entries the weights read."""
        return self.policy_input.size - len(AGENT_KINDS)

    @property
    def residual(self) -> None:
        """No base controller (the Policy protocol's residual settings)."""
        return None

    @property
    def action_dim(self) -> int:
        """Action entries per agent."""
        return int(self.weights.shape[1])

    def check(self, scenario: Scenario) -> None:
        """Raise ``ValueError`` unless the policy can act on ``scenario``."""
        check_applicable(self.policy_input, scenario, self.kind, self.action_dim)

    def bind(self, stepper: Any) -> InputBinding:
        """The policy input of ``stepper``'s observations (checked first)."""
        self.check(stepper.scenario)
        return self.policy_input.bind(entries_of(stepper), stepper.scenario)

    def kind_index(self, inputs: np.ndarray) -> np.ndarray:
        """Row of ``weights`` of every agent (..., ) from its kind one-hot."""
        start = self.policy_input.offset(KIND_BLOCK)
        onehot = np.asarray(inputs)[..., start : start + len(AGENT_KINDS)]
        global_kind = np.argmax(onehot, axis=-1)
        row = np.full(len(AGENT_KINDS), -1, dtype=np.int64)
        for r, name in enumerate(self.policy_input.kinds):
            row[AGENT_KINDS.index(name)] = r
        out = row[global_kind]
        if (out < 0).any():
            raise ValueError(
                "LinearPolicy: an agent kind the policy was not trained on"
            )
        return out

    # ------------------------------------------------------------ acting
    def act(self, obs: np.ndarray) -> FloatArray:
        """Deterministic actions (B, N, A) in [-1, 1] for policy inputs (B, N, P)."""
        arr = np.asarray(obs, dtype=np.float64)
        p = self.policy_input.size
        if arr.ndim != 3 or arr.shape[2] != p:
            raise ValueError(f"obs: expected shape (B, N, {p}), got {arr.shape}")
        rows = self.kind_index(arr)
        return linear_actions(
            arr[..., self.feature_index],
            self.weights[rows],
            self.obs_mean[rows],
            self.obs_std[rows],
        )

    # ------------------------------------------------------------ bundle
    def to_dict(self) -> dict[str, Any]:
        """The bundle's ``policy.json`` (JSON data)."""
        return {
            "engine": ENGINE,
            "format": LINEAR_FORMAT,
            "kind": self.kind,
            "scenario": self.scenario,
            "policy_input": self.policy_input.to_dict(),
            "weights": self.weights.tolist(),
            "obs_mean": self.obs_mean.tolist(),
            "obs_std": self.obs_std.tolist(),
            "learner_options": self.options.to_dict(),
            "period": self.period,
            "train_config": self.train_config,
            "info": self.info,
        }

    def save(self, path: str | Path) -> Path:
        """Write the bundle directory ``path`` (created if needed)."""
        out = Path(path)
        out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"
        (out / META_FILE).write_text(text)
        return out

    @classmethod
    def from_dict(cls, meta: Mapping[str, Any]) -> LinearPolicy:
        """Inverse of :meth:`to_dict`; a missing or invalid field raises
        ``ValueError`` naming it."""
        need = (
            "engine",
            "format",
            "kind",
            "scenario",
            "policy_input",
            "weights",
            "obs_mean",
            "obs_std",
            "learner_options",
            "period",
        )
        missing = [k for k in need if k not in meta]
        if missing:
            raise ValueError(f"linear policy bundle: missing field(s) {missing}")
        if meta["engine"] != ENGINE or meta["format"] != LINEAR_FORMAT:
            raise ValueError(
                f"linear policy bundle: engine/format {meta['engine']!r}/"
                f"{meta['format']!r}, this version reads {ENGINE!r}/{LINEAR_FORMAT}"
            )
        for key in ("train_config", "info"):
            if not isinstance(meta.get(key, {}), dict):
                raise ValueError(
                    f"linear policy bundle: field {key!r} must be an object"
                )
        return cls(
            kind=meta["kind"],
            scenario=str(meta["scenario"]),
            policy_input=PolicyInput.from_dict(meta["policy_input"]),
            weights=np.asarray(meta["weights"], dtype=np.float64),
            obs_mean=np.asarray(meta["obs_mean"], dtype=np.float64),
            obs_std=np.asarray(meta["obs_std"], dtype=np.float64),
            options=LearnerOptions.from_dict(meta["learner_options"]),
            period=meta["period"],
            train_config=dict(meta.get("train_config", {})),
            info=dict(meta.get("info", {})),
        )

    @classmethod
    def load(cls, path: str | Path) -> LinearPolicy:
        """Read and validate a bundle written by :meth:`save`.

        Raises
        ------
        ValueError
            Naming the file: unreadable JSON, a missing or invalid field.
        """
        root = Path(path)
        if root.is_file():
            root = root.parent
        meta_path = root / META_FILE
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(
                f"{meta_path}: unreadable policy metadata ({exc})"
            ) from None
        if not isinstance(meta, dict):
            raise ValueError(f"{meta_path}: expected a JSON object")
        try:
            return cls.from_dict(meta)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{meta_path}: {exc}") from None


def linear_actions(
    features: np.ndarray, weights: np.ndarray, mean: np.ndarray, std: np.ndarray
) -> FloatArray:
    """``clip(W [(x - mu) / sigma; 1], -1, 1)`` for per-agent parameters.

    Parameters
    ----------
    features : ndarray, shape (..., F)
    weights : ndarray, shape (..., A, F + 1)
    mean, std : ndarray, shape (..., F)

    Returns
    -------
    ndarray, shape (..., A)
    """
    z = (features - mean) / std
    out = np.einsum("...af,...f->...a", weights[..., :-1], z) + weights[..., -1]
    return np.clip(out, -1.0, 1.0)


def zero_policy_norm(n_kinds: int, n_features: int) -> tuple[FloatArray, FloatArray]:
    """Identity normalisation (mean 0, std 1) for ``n_kinds`` kinds."""
    return np.zeros((n_kinds, n_features)), np.ones((n_kinds, n_features))


def std_from_moments(
    count: np.ndarray, total: np.ndarray, sq: np.ndarray
) -> FloatArray:
    """Standard deviation from running sums (count (K,), sums (K, F)), floored."""
    c = np.maximum(count, 1.0)[:, None]
    mean = total / c
    std = np.sqrt(np.maximum(sq / c - mean**2, 0.0))
    return np.where(std > MIN_STD, std, 1.0)  # a constant input is left unscaled


def load_bundle(path: str | Path) -> LinearPolicy:
    """The registry's loader entry point: :meth:`LinearPolicy.load`."""
    return LinearPolicy.load(path)
