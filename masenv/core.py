"""Public alias of :mod:`masenv.simulator.core` (``masenv.core.BatchedCore``)."""

from __future__ import annotations

from masenv.simulator.core import *  # noqa: F403
from masenv.simulator.core import __all__ as __all__
