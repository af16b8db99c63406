"""Public alias of :mod:`masenv.clients.torchrl_env` (needs the ``clients`` extra)."""

from __future__ import annotations

from masenv.clients.torchrl_env import *  # noqa: F403
from masenv.clients.torchrl_env import __all__ as __all__
