"""One loader for every learned policy: ``load_policy(path)``.

A bundle's ``policy.json`` says which engine trained it: ``"engine": "rllib"``
(:class:`agents.rllib_policy.RllibPolicy`, needs the ``ray`` extra),
``"torch"`` (:class:`agents.torch_policy.TorchPolicy`, the batched trainer's
actor) or no engine field / ``"sb3"`` (:class:`agents.ppo.LearnedPolicy`, the
``rl`` extra). All act
through the same :class:`Policy` interface, which is all
:func:`agents.ppo.rollout_learned` (and so ``masenv bench``) uses. The engines'
modules are imported only when a bundle of theirs is loaded.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agents.policy_input import InputBinding
from masenv.simulator.config import Scenario
from masenv.simulator.types import FloatArray

__all__ = [
    "BUNDLE_META",
    "ENGINES",
    "Policy",
    "bundle_engine",
    "load_policy",
    "read_metadata",
]

#: Engines a bundle may name, and the module that loads each.
ENGINES: dict[str, str] = {
    "sb3": "agents.ppo",
    "rllib": "agents.rllib_policy",
    "torch": "agents.torch_policy",
}
#: Metadata file of every bundle.
BUNDLE_META = "policy.json"


class Policy(Protocol):
    """What the benchmark needs of a learned policy."""

    kind: str
    scenario: str

    @property
    def residual(self) -> Any:
        """Residual settings (``"ppo-residual"``) or None."""
        ...

    @property
    def period(self) -> int | None:
        """RL period in plant steps (None: the scenario's ``substeps``)."""
        ...

    def check(self, scenario: Scenario) -> None:
        """Raise ``ValueError`` unless the policy can act on ``scenario``."""
        ...

    def bind(self, stepper: Any) -> InputBinding:
        """The policy input of ``stepper``'s observations (checked first)."""
        ...

    def act(self, obs: np.ndarray) -> FloatArray:
        """Deterministic actions (B, N, A) for policy inputs (B, N, P)."""
        ...


def read_metadata(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The bundle directory of ``path`` (a directory or a file in it) and its
    ``policy.json``.

    Raises
    ------
    ValueError
        If there is no ``policy.json`` or it is not a JSON object.
    """
    root = Path(path)
    if root.is_file():
        root = root.parent
    meta_path = root / BUNDLE_META
    if not meta_path.exists():
        raise ValueError(f"{root}: not a policy bundle (no {BUNDLE_META})")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta_path}: not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_path}: expected a JSON object")
    return root, meta


def bundle_engine(path: str | Path) -> str:
    """The engine named by the bundle at ``path`` (``"sb3"`` when none is named).

    Raises
    ------
    ValueError
        If ``path`` is not a bundle (:func:`read_metadata`) or names an unknown
        engine.
    """
    root, meta = read_metadata(path)
    meta_path = root / BUNDLE_META
    engine = meta.get("engine", "sb3")
    if engine not in ENGINES:
        raise ValueError(
            f"{meta_path}: engine: unknown {engine!r}; known: {', '.join(ENGINES)}"
        )
    return str(engine)


def load_policy(path: str | Path) -> Policy:
    """Load the learned policy at ``path`` with the engine its metadata names.

    Parameters
    ----------
    path : str or Path
        A bundle directory (or a file inside it).

    Returns
    -------
    Policy
        :class:`agents.ppo.LearnedPolicy` or :class:`agents.rllib_policy.RllibPolicy`.
    """
    engine = bundle_engine(path)
    if engine == "rllib":
        from agents.rllib_policy import RllibPolicy

        return RllibPolicy.load(path)
    if engine == "torch":
        from agents.torch_policy import TorchPolicy

        return TorchPolicy.load(path)
    from agents.ppo import LearnedPolicy

    return LearnedPolicy.load(path)
