"""Versioned module of the environment (PettingZoo convention, like ``multiwalker_v9``).

``pettingzoo.test.max_cycles_test(masenv.consensus_v1)`` and other tools that expect
a module exposing ``env``, ``parallel_env`` and ``raw_env`` use this one.
"""

from __future__ import annotations

from masenv.clients.pettingzoo_env import ConsensusEnv, env, parallel_env, raw_env

__all__ = ["ConsensusEnv", "env", "parallel_env", "raw_env"]
