"""Scenario registry: ``get(name)`` returns a fresh, validated :class:`Scenario`."""

from __future__ import annotations

from collections.abc import Callable

from masenv.config import Scenario
from masenv.scenarios import paper, variants

__all__ = ["get", "names", "register"]

#: Seeds of the random large-scale scenarios (fixed so the configs are reproducible).
LARGE_SEEDS = {20: 2020, 100: 2100}

_REGISTRY: dict[str, Callable[[], Scenario]] = {
    "default": paper.default,
    "no-delay": variants.no_delay,
    "no-backlash": variants.no_backlash,
    "nominal": variants.nominal,
    "pi-actuator": variants.pi_actuator,
    "comm-delay": variants.comm_delay,
    "homogeneous": variants.homogeneous,
    "backlash-mismatch": variants.backlash_mismatch,
    "large-20": lambda: variants.large(20, LARGE_SEEDS[20]),
    "large-100": lambda: variants.large(100, LARGE_SEEDS[100]),
}


def names() -> list[str]:
    """Names of all registered scenarios."""
    return list(_REGISTRY)


def get(name: str) -> Scenario:
    """Build the scenario registered as ``name``.

    Raises
    ------
    ValueError
        If ``name`` is not registered (the message lists the known names).
    """
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown scenario {name!r}; known: {', '.join(_REGISTRY)}"
        ) from None
    return factory()


def register(name: str, factory: Callable[[], Scenario]) -> None:
    """Register a scenario factory under ``name`` (overwriting is an error)."""
    if name in _REGISTRY:
        raise ValueError(f"scenario {name!r} is already registered")
    _REGISTRY[name] = factory
