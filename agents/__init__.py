"""Policy adapters: scripted controllers, learned (SB3, RLlib) and residual policies.

Bottom to top: :mod:`agents.bundle` (the bundle format and the ``Policy``
protocol), :mod:`agents.registry` (one entry per learner kind), the steppers
(:mod:`agents.plant_rate`, :mod:`agents.residual`), the rollouts
(:mod:`agents.learned_rollout`), the engines' bundles (:mod:`agents.sb3_policy`,
:mod:`agents.rllib_policy`) and builders (:mod:`agents.sb3_build`, ...), and
:func:`agents.policies.load_policy` on top. :mod:`agents.scripted`,
:mod:`agents.residual` and the rollouts need numpy and numba only;
:mod:`agents.sb3_policy` needs the ``rl`` extra (torch, Stable-Baselines3). The
names below that live outside :mod:`agents.scripted` are imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from agents.scripted import ScriptedPolicy

if TYPE_CHECKING:
    from agents.learned_rollout import rollout_learned
    from agents.plant_rate import HoldCore
    from agents.residual import ResidualConfig, ResidualCore
    from agents.sb3_policy import LearnedPolicy

__all__ = [
    "HoldCore",
    "LearnedPolicy",
    "ResidualConfig",
    "ResidualCore",
    "ScriptedPolicy",
    "rollout_learned",
]

_LAZY = {
    "LearnedPolicy": "agents.sb3_policy",
    "rollout_learned": "agents.learned_rollout",
    "HoldCore": "agents.plant_rate",
    "ResidualConfig": "agents.residual",
    "ResidualCore": "agents.residual",
}


def __getattr__(name: str) -> Any:
    """Import the RL names lazily (torch is only loaded when they are used)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
