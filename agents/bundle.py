"""The bundle format every learned policy shares: the bottom of the learner stack.

A *bundle* is a directory that holds everything a trained policy needs to act: a
metadata file :data:`BUNDLE_META` (``policy.json``, a JSON object) next to the
engine's own files (an SB3 ``model.zip``, RLlib module checkpoints, ...). Fields every
engine writes:

=========  ==================================================================
field      meaning
=========  ==================================================================
``format`` :data:`BUNDLE_VERSION` (bump when the layout changes)
``engine`` the library that trained it (absent: :data:`DEFAULT_ENGINE`)
``kind``   the learner kind (:mod:`agents.registry`), also the bench row
=========  ==================================================================

Every loaded bundle acts through :class:`Policy`, which is all
:func:`agents.learned_rollout.rollout_learned` (and so ``masenv bench``) uses. This
module needs the standard library and numpy only.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agents.policy_input import InputBinding
from masenv.simulator.config import Scenario
from masenv.simulator.types import FloatArray

__all__ = [
    "BUNDLE_META",
    "BUNDLE_VERSION",
    "DEFAULT_ENGINE",
    "Policy",
    "bundle_dir",
    "read_metadata",
    "recorded_period",
    "write_metadata",
]

#: Metadata file of every bundle.
BUNDLE_META = "policy.json"
#: Bundle format version (bump when the layout changes). 2: policy inputs of
#: :mod:`agents.policy_input` (no follower-index one-hot, padded neighbour slots).
BUNDLE_VERSION = 2
#: Engine of a bundle whose metadata names none (the first engine, SB3).
DEFAULT_ENGINE = "sb3"


def recorded_period(train_config: Mapping[str, Any]) -> int | None:
    """The RL period (plant steps) a bundle's ``train_config`` records, checked.

    ``None`` when it records none (the scenario's ``substeps`` then apply). An
    integer >= 1 (an integral float such as ``10.0`` too, as JSON may store it);
    anything else is a ``ValueError`` naming ``train_config.period``.
    """
    value = train_config.get("period")
    if value is None:
        return None
    integral = isinstance(value, int) or (
        isinstance(value, float) and np.isfinite(value) and value.is_integer()
    )
    if isinstance(value, bool) or not integral or value < 1:
        raise ValueError(
            f"{BUNDLE_META}: train_config.period: an int >= 1 (plant steps per RL "
            f"step), got {value!r}"
        )
    return int(value)


class Policy(Protocol):
    """What the benchmark needs of a learned policy."""

    kind: str
    scenario: str

    @property
    def residual(self) -> Any:
        """Residual settings (a residual kind) or None."""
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


def bundle_dir(path: str | Path) -> Path:
    """The bundle directory of ``path`` (a directory, or a file inside one)."""
    root = Path(path)
    return root.parent if root.is_file() else root


def read_metadata(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The bundle directory of ``path`` (a directory or a file in it) and its
    ``policy.json``.

    Raises
    ------
    ValueError
        If there is no ``policy.json``, it cannot be read or it is not a JSON
        object (the message names the file).
    """
    root = bundle_dir(path)
    meta_path = root / BUNDLE_META
    if not meta_path.exists():
        raise ValueError(f"{root}: not a policy bundle (no {BUNDLE_META})")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{meta_path}: unreadable policy metadata, not JSON ({exc})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{meta_path}: unreadable policy metadata ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_path}: expected a JSON object")
    return root, meta


def write_metadata(root: str | Path, meta: Mapping[str, Any]) -> Path:
    """Write ``policy.json`` into ``root`` atomically (temporary file, then rename).

    The text is ``json.dumps(meta, indent=1)`` and a newline, for every engine.
    """
    path = Path(root) / BUNDLE_META
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(meta, indent=1) + "\n")
    tmp.replace(path)
    return path
