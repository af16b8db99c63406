"""Policy adapters: scripted controllers, PPO and residual policies.

:mod:`agents.scripted` and :mod:`agents.residual` need numpy and numba only;
:mod:`agents.ppo` needs the ``rl`` extra (torch, Stable-Baselines3). The names
below that live in the latter two are imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from agents.scripted import ScriptedPolicy

if TYPE_CHECKING:
    from agents.ppo import LearnedPolicy, rollout_learned
    from agents.residual import HoldCore, ResidualConfig, ResidualCore

__all__ = [
    "HoldCore",
    "LearnedPolicy",
    "ResidualConfig",
    "ResidualCore",
    "ScriptedPolicy",
    "rollout_learned",
]

_LAZY = {
    "LearnedPolicy": "agents.ppo",
    "rollout_learned": "agents.ppo",
    "HoldCore": "agents.residual",
    "ResidualConfig": "agents.residual",
    "ResidualCore": "agents.residual",
}


def __getattr__(name: str) -> Any:
    """Import the RL names lazily (torch is only loaded when they are used)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
