r"""A shared Gaussian MLP actor: trained with torch, bundled as numpy, benched as a row.

:class:`GaussianActor` is the actor the batched trainer
(:mod:`train.learn.batched_ppo`) optimises: one network for every agent (parameter
sharing), its input the policy input of :class:`agents.policy_input.PolicyInput`
(which carries the agent-kind one-hot, so one network conditions on the agent
type), normalised by frozen per-entry statistics held as buffers:

.. math::

    \hat o = \mathrm{clip}\big(g((o - m) / s), -c, c\big), \qquad
    \mu = W_L\,\phi(\cdots\phi(W_1 \hat o + b_1)\cdots) + b_L, \qquad
    a \sim \mathcal N(\mu, \mathrm{diag}(e^{2\sigma})),

with ``phi`` the hidden activation and ``sigma`` a state-independent log-std. The
deterministic action is ``clip(mu, -1, 1)``. ``g`` is the identity, or on the
entries flagged in ``obs_symlog`` the signed logarithm
``g(z) = sign(z) log(1 + |z|)``: linear for ``|z| << 1``, logarithmic beyond, so
one input resolves an error of one scale unit (e.g. a millimetre) and still tells
a metre from ten without saturating the first layer.

:class:`TorchPolicy` is the same actor as plain arrays: it acts with numpy (no torch
thread pool, no autograd: the bench runs many small batches) and implements the
:class:`agents.policies.Policy` interface, so
:func:`agents.learned_rollout.rollout_learned`
and ``masenv bench`` run it like the SB3 bundles. A bundle is a directory with
``policy.json`` (``"engine": "torch"``) and ``actor.npz`` (weights, no pickle).
Its ``kind`` is the bench row it fills: ``"ppo"`` (trained with a critic of the
agent's own input, IPPO) or ``"mappo"`` (a centralised critic); the critic is not
part of the bundle (it is a training device only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.bundle import recorded_period
from agents.policy_input import (
    InputBinding,
    PolicyInput,
    check_applicable,
    entries_of,
)
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator.config import Scenario
from masenv.simulator.types import FloatArray

__all__ = [
    "ACTIVATIONS",
    "ACTOR_FILE",
    "ENGINE",
    "TORCH_KINDS",
    "GaussianActor",
    "TorchPolicy",
    "load_bundle",
    "mlp",
    "orthogonal_init",
]

#: ``engine`` field of the bundle's ``policy.json``.
ENGINE = "torch"
#: Bundle format version (bump when the layout changes).
BUNDLE_VERSION = 1
#: Metadata file of every bundle (as :data:`agents.policies.BUNDLE_META`).
BUNDLE_META = "policy.json"
#: Weights file of a bundle (``numpy.savez``; loaded with ``allow_pickle=False``).
ACTOR_FILE = "actor.npz"
#: Bench rows a bundle of this engine may fill.
TORCH_KINDS: tuple[str, ...] = ("ppo", "mappo")
#: Hidden activations by name.
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu")
#: Default clip of normalised inputs.
DEFAULT_CLIP_OBS = 10.0
#: Initial gain of the actor's output layer (mean actions start near 0).
HEAD_GAIN = 0.01


def _activation_np(name: str, x: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return np.tanh(x)
    return np.maximum(x, 0.0)


class GaussianActor(torch.nn.Module):
    """Shared Gaussian MLP actor with frozen input normalisation (module docstring).

    Parameters
    ----------
    n_in : int
        Policy-input size P.
    hidden : sequence of int
        Hidden layer widths.
    n_out : int
        Action entries per agent.
    activation : str
        ``"tanh"`` or ``"relu"``.
    log_std_init : float
        Initial log-std of every action entry.
    clip_obs : float
        Clip of normalised inputs.
    """

    obs_loc: torch.Tensor
    obs_scale: torch.Tensor
    obs_symlog: torch.Tensor

    def __init__(
        self,
        n_in: int,
        hidden: Sequence[int],
        n_out: int,
        activation: str = "tanh",
        log_std_init: float = 0.0,
        clip_obs: float = DEFAULT_CLIP_OBS,
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(
                f"GaussianActor.activation: one of {ACTIVATIONS}, got {activation!r}"
            )
        self.activation = activation
        self.clip_obs = float(clip_obs)
        self.body = mlp(n_in, hidden, activation)
        width = hidden[-1] if hidden else n_in
        self.mean = torch.nn.Linear(width, n_out)
        self.log_std = torch.nn.Parameter(torch.full((n_out,), float(log_std_init)))
        self.register_buffer("obs_loc", torch.zeros(n_in))
        self.register_buffer("obs_scale", torch.ones(n_in))
        self.register_buffer("obs_symlog", torch.zeros(n_in, dtype=torch.bool))
        orthogonal_init(self.body, self.mean, HEAD_GAIN)

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalised, clipped inputs."""
        z = (obs - self.obs_loc) / self.obs_scale
        z = torch.where(self.obs_symlog, torch.sign(z) * torch.log1p(z.abs()), z)
        return torch.clamp(z, -self.clip_obs, self.clip_obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean action (unclipped) of raw policy inputs."""
        return self.mean(self.body(self.normalise(obs)))

    def set_input_scales(
        self, loc: np.ndarray, scale: np.ndarray, symlog: np.ndarray | None = None
    ) -> None:
        """Freeze the normalisation statistics (loc, scale > 0) and, if given,
        the signed-log mask."""
        with torch.no_grad():
            self.obs_loc.copy_(torch.as_tensor(loc, dtype=torch.float32))
            self.obs_scale.copy_(torch.as_tensor(scale, dtype=torch.float32))
            if symlog is not None:
                self.obs_symlog.copy_(torch.as_tensor(symlog, dtype=torch.bool))

    def layers_np(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(W, b)`` of every linear layer, input first (float64 copies)."""
        mods = [m for m in self.body if isinstance(m, torch.nn.Linear)]
        mods.append(self.mean)
        return [
            (
                m.weight.detach().double().numpy().copy(),
                m.bias.detach().double().numpy().copy(),
            )
            for m in mods
        ]


def orthogonal_init(
    body: torch.nn.Sequential, head: torch.nn.Linear, head_gain: float
) -> None:
    """Orthogonal weights, zero biases: gain sqrt(2) in the hidden layers (tanh or
    relu keep the signal's scale), ``head_gain`` in the output layer (an actor head
    of 0.01 starts with mean actions near 0, i.e. no command)."""
    for m in body:
        if isinstance(m, torch.nn.Linear):
            torch.nn.init.orthogonal_(m.weight, math.sqrt(2.0))
            torch.nn.init.zeros_(m.bias)
    torch.nn.init.orthogonal_(head.weight, head_gain)
    torch.nn.init.zeros_(head.bias)


def mlp(n_in: int, hidden: Sequence[int], activation: str) -> torch.nn.Sequential:
    """Linear layers of widths ``hidden``, each followed by the activation."""
    act = torch.nn.Tanh if activation == "tanh" else torch.nn.ReLU
    layers: list[torch.nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [torch.nn.Linear(width, h), act()]
        width = h
    return torch.nn.Sequential(*layers)


def _read_metadata(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The bundle directory of ``path`` and its ``policy.json`` (an object).

    Read here rather than through :mod:`agents.policies`, which imports this
    module to load a bundle: the two files would import each other.
    """
    import json

    root = Path(path)
    if root.is_file():
        root = root.parent
    meta_path = root / BUNDLE_META
    if not meta_path.exists():
        raise ValueError(f"{root}: not a policy bundle (no {BUNDLE_META})")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta_path}: unreadable ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_path}: expected a JSON object")
    return root, meta


def _fail(root: Path, name: str, problem: str) -> ValueError:
    return ValueError(f"{root / BUNDLE_META}: {name}: {problem}")


@dataclass(slots=True, kw_only=True)
class TorchPolicy:
    """The deterministic actor of a batched-PPO run, as numpy arrays.

    Parameters
    ----------
    layers : sequence of (W, b)
        Linear layers, input first: ``W`` (out, in), ``b`` (out,).
    activation : str
        Hidden activation (``"tanh"`` or ``"relu"``).
    obs_loc, obs_scale : ndarray, shape (P,)
        Frozen input normalisation (``obs_scale > 0``).
    obs_symlog : ndarray of bool, shape (P,), optional
        Entries read through the signed logarithm after the scale (module
        docstring); None: none.
    clip_obs : float
        Clip of normalised inputs.
    kind : str
        Bench row: ``"ppo"`` or ``"mappo"``.
    scenario : str
        Training scenario name.
    policy_input : PolicyInput
        What the network reads (``P = policy_input.size``).
    options : LearnerOptions
        The learner view it was trained through (rebuilt to act).
    train_config : dict
        Resolved training configuration (``period``: RL period in plant steps).
    info : dict
        Provenance (budget, wall time, command, ...).
    """

    layers: list[tuple[np.ndarray, np.ndarray]]
    activation: str
    obs_loc: np.ndarray
    obs_scale: np.ndarray
    obs_symlog: np.ndarray | None = None
    clip_obs: float = DEFAULT_CLIP_OBS
    kind: str = "ppo"
    scenario: str = "default"
    policy_input: PolicyInput
    options: LearnerOptions = field(default_factory=LearnerOptions)
    train_config: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    residual: None = None

    def __post_init__(self) -> None:
        o = "TorchPolicy"
        if self.kind not in TORCH_KINDS:
            raise ValueError(f"{o}.kind: one of {TORCH_KINDS}, got {self.kind!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"{o}.activation: one of {ACTIVATIONS}")
        if not isinstance(self.policy_input, PolicyInput):
            raise TypeError(f"{o}.policy_input: expected a PolicyInput")
        if not isinstance(self.options, LearnerOptions):
            raise TypeError(f"{o}.options: expected LearnerOptions")
        if not self.layers:
            raise ValueError(f"{o}.layers: needs at least one layer")
        width = self.policy_input.size
        layers = []
        for k, (w, b) in enumerate(self.layers):
            w = np.asarray(w, dtype=np.float64)
            b = np.asarray(b, dtype=np.float64)
            if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
                raise ValueError(
                    f"{o}.layers[{k}]: W {w.shape} / b {b.shape} do not chain from "
                    f"{width} inputs"
                )
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ValueError(f"{o}.layers[{k}]: weights must be finite")
            layers.append((w, b))
            width = w.shape[0]
        self.layers = layers
        p = self.policy_input.size
        loc = np.asarray(self.obs_loc, dtype=np.float64)
        scale = np.asarray(self.obs_scale, dtype=np.float64)
        if loc.shape != (p,) or scale.shape != (p,):
            raise ValueError(f"{o}.obs_loc/obs_scale: expected shape ({p},)")
        if not (np.isfinite(loc).all() and np.isfinite(scale).all()):
            raise ValueError(f"{o}.obs_loc/obs_scale: must be finite")
        if (scale <= 0).any():
            raise ValueError(f"{o}.obs_scale: must be > 0")
        self.obs_loc, self.obs_scale = loc, scale
        flags = np.zeros(p, dtype=bool) if self.obs_symlog is None else self.obs_symlog
        flags = np.asarray(flags)
        if flags.shape != (p,) or flags.dtype != np.bool_:
            raise ValueError(f"{o}.obs_symlog: expected booleans of shape ({p},)")
        self.obs_symlog = flags
        recorded_period(self.train_config)  # a bad period is refused at load
        c = self.clip_obs
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not c > 0:
            raise ValueError(f"{o}.clip_obs: a number > 0, got {c!r}")
        if not math.isfinite(c):
            raise ValueError(f"{o}.clip_obs: must be finite")

    @classmethod
    def from_actor(cls, actor: Any, **kwargs: Any) -> TorchPolicy:
        """Snapshot of a :func:`GaussianActor` (its weights and input scales)."""
        return cls(
            layers=actor.layers_np(),
            activation=actor.activation,
            obs_loc=actor.obs_loc.detach().double().numpy().copy(),
            obs_scale=actor.obs_scale.detach().double().numpy().copy(),
            obs_symlog=actor.obs_symlog.detach().numpy().copy(),
            clip_obs=actor.clip_obs,
            **kwargs,
        )

    # ------------------------------------------------------------------ acting
    @property
    def action_dim(self) -> int:
        """Action entries per agent."""
        return int(self.layers[-1][0].shape[0])

    @property
    def period(self) -> int | None:
        """RL period in plant steps recorded at training (None: scenario default)."""
        return recorded_period(self.train_config)

    def check(self, scenario: Scenario) -> None:
        """Raise ``ValueError`` unless the policy can act on ``scenario``."""
        check_applicable(self.policy_input, scenario, self.kind, self.action_dim)

    def bind(self, stepper: Any) -> InputBinding:
        """The policy input of ``stepper``'s observations (checked first)."""
        self.check(stepper.scenario)
        return self.policy_input.bind(entries_of(stepper), stepper.scenario)

    def mean(self, obs: np.ndarray) -> np.ndarray:
        """Unclipped mean actions (M, A) of flat policy inputs (M, P)."""
        z = (obs - self.obs_loc) / self.obs_scale
        flags = np.asarray(self.obs_symlog, dtype=bool)
        z = np.where(flags, np.sign(z) * np.log1p(np.abs(z)), z)
        z = np.clip(z, -self.clip_obs, self.clip_obs)
        for w, b in self.layers[:-1]:
            z = _activation_np(self.activation, z @ w.T + b)
        w, b = self.layers[-1]
        return np.asarray(z @ w.T + b)

    def act(self, obs: np.ndarray) -> FloatArray:
        """Deterministic actions (B, N, A) in [-1, 1] for policy inputs (B, N, P)."""
        arr = np.asarray(obs, dtype=np.float64)
        size = self.policy_input.size
        if arr.ndim != 3 or arr.shape[2] != size:
            raise ValueError(f"obs: expected shape (B, N, {size}), got {arr.shape}")
        b, n, _ = arr.shape
        out = self.mean(arr.reshape(b * n, size))
        return np.clip(out, -1.0, 1.0).reshape(b, n, -1)

    # ---------------------------------------------------------------- save/load
    def metadata(self) -> dict[str, Any]:
        """The ``policy.json`` contents."""
        return {
            "format": BUNDLE_VERSION,
            "engine": ENGINE,
            "kind": self.kind,
            "scenario": self.scenario,
            "activation": self.activation,
            "n_layers": len(self.layers),
            "clip_obs": self.clip_obs,
            "policy_input": self.policy_input.to_dict(),
            "learner_options": self.options.to_dict(),
            "train_config": self.train_config,
            "info": self.info,
        }

    def save(self, path: str | Path) -> Path:
        """Write ``policy.json`` and ``actor.npz`` into directory ``path``."""
        import json

        root = Path(path)
        root.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {
            "obs_loc": self.obs_loc,
            "obs_scale": self.obs_scale,
        }
        if self.obs_symlog is not None and self.obs_symlog.any():
            arrays["obs_symlog"] = self.obs_symlog
        for k, (w, b) in enumerate(self.layers):
            arrays[f"w{k}"] = w
            arrays[f"b{k}"] = b
        np.savez(root / ACTOR_FILE, **arrays)  # type: ignore[arg-type]
        meta = root / BUNDLE_META
        tmp = meta.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.metadata(), indent=1) + "\n")
        tmp.replace(meta)
        return root

    @classmethod
    def load(cls, path: str | Path) -> TorchPolicy:
        """Read and validate a bundle written by :meth:`save`.

        Raises
        ------
        ValueError
            Naming the field: another engine or format, a missing field or weights
            file, weights that do not chain from the policy input, non-finite
            numbers.
        """
        root, meta = _read_metadata(path)
        if meta.get("engine") != ENGINE:
            raise _fail(
                root, "engine", f"expected {ENGINE!r}, got {meta.get('engine')!r}"
            )
        if meta.get("format") != BUNDLE_VERSION:
            raise _fail(root, "format", f"unsupported {meta.get('format')!r}")
        for key in ("kind", "scenario", "activation", "n_layers", "policy_input"):
            if key not in meta:
                raise _fail(root, key, "missing")
        try:
            pin = PolicyInput.from_dict(meta["policy_input"])
        except (TypeError, ValueError) as exc:
            raise _fail(root, "policy_input", str(exc)) from None
        try:
            options = LearnerOptions.from_dict(meta.get("learner_options") or {})
        except (TypeError, ValueError) as exc:
            raise _fail(root, "learner_options", str(exc)) from None
        n_layers = meta["n_layers"]
        if isinstance(n_layers, bool) or not isinstance(n_layers, int) or n_layers < 1:
            raise _fail(root, "n_layers", f"an int >= 1, got {n_layers!r}")
        for key in ("train_config", "info"):
            if not isinstance(meta.get(key, {}), dict):
                raise _fail(root, key, "must be an object")
        npz = root / ACTOR_FILE
        if not npz.is_file():
            raise _fail(root, ACTOR_FILE, f"missing ({npz})")
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {k: np.array(data[k]) for k in data.files}
        except (OSError, ValueError) as exc:
            raise _fail(root, ACTOR_FILE, f"unreadable ({exc})") from None
        need = ["obs_loc", "obs_scale"]
        need += [f"{p}{k}" for k in range(n_layers) for p in ("w", "b")]
        missing = [k for k in need if k not in arrays]
        if missing:
            raise _fail(root, ACTOR_FILE, f"missing arrays {missing}")
        try:
            return cls(
                layers=[(arrays[f"w{k}"], arrays[f"b{k}"]) for k in range(n_layers)],
                activation=str(meta["activation"]),
                obs_loc=arrays["obs_loc"],
                obs_scale=arrays["obs_scale"],
                obs_symlog=arrays.get("obs_symlog"),
                clip_obs=meta.get("clip_obs", DEFAULT_CLIP_OBS),
                kind=str(meta["kind"]),
                scenario=str(meta["scenario"]),
                policy_input=pin,
                options=options,
                train_config=dict(meta.get("train_config", {})),
                info=dict(meta.get("info", {})),
            )
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{root}: {exc}") from None


def load_bundle(path: str | Path) -> TorchPolicy:
    """The registry's loader entry point: :meth:`TorchPolicy.load`."""
    return TorchPolicy.load(path)
