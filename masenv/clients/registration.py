"""Registration with PettingZoo's and Gymnasium's registries (idempotent)."""

from __future__ import annotations

import gymnasium
import pettingzoo

__all__ = ["GYM_ID", "PZ_ID", "register_envs"]

#: PettingZoo id of the ParallelEnv.
PZ_ID = "masenv/consensus-v1"
#: Gymnasium id of the centralised single-agent view (joint observation and action).
GYM_ID = "masenv/Consensus-v1"


def register_envs() -> None:
    """Register :data:`PZ_ID` and :data:`GYM_ID` unless already registered."""
    if PZ_ID not in pettingzoo.parallel_registry:
        pettingzoo.register(
            "parallel", PZ_ID, entry_point="masenv.clients.pettingzoo_env:parallel_env"
        )
    if PZ_ID not in pettingzoo.aec_registry:
        pettingzoo.register(
            "aec", PZ_ID, entry_point="masenv.clients.pettingzoo_env:env"
        )
    if GYM_ID not in gymnasium.registry:
        gymnasium.register(
            GYM_ID, entry_point="masenv.clients.gymnasium_env:CentralizedEnv"
        )
