"""Policy adapters: scripted controllers, PPO and residual policies."""

from __future__ import annotations

from agents.scripted import ScriptedPolicy

__all__ = ["ScriptedPolicy"]
