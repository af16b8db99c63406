"""Scenario registry and resolver.

``get(name)`` returns a fresh, validated :class:`Scenario` registered under a name;
``resolve(name_or_path)`` also accepts a scenario JSON file (as written by
:func:`masenv.simulator.config.scenario_to_json`, or by hand) and is what every command
line
entry point uses, so a file works wherever a name does; ``random_scenario`` builds
a scenario of K followers from the paper's agent types on a random leader-rooted
graph (:func:`masenv.simulator.random_graphs.random_graph`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from masenv.scenarios import backlash, paper, variants
from masenv.scenarios.variants import random_scenario
from masenv.simulator.config import Scenario, scenario_from_json

__all__ = ["get", "names", "random_scenario", "register", "resolve"]

#: Seeds of the random large-scale scenarios (fixed so the configs are reproducible).
LARGE_SEEDS = {20: 2020, 100: 2100}
#: Largest scenario file read by :func:`resolve` (a 1024-agent scenario is ~3 MB).
MAX_FILE_BYTES = 64 * 2**20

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
    "backlash-wide-drift": backlash.wide_drift,
    "backlash-asym": backlash.asym,
    "backlash-unknown": backlash.unknown,
    "backlash-pi-mismatch": backlash.pi_mismatch,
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
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown scenario {name!r}; known: {', '.join(_REGISTRY)}"
        ) from None
    return factory()


def resolve(scenario: str | os.PathLike[str] | Scenario) -> Scenario:
    """A scenario from a registered name, a JSON file, or a scenario itself.

    A registered name wins over a file of the same name in the working directory;
    anything else is read as a path to a scenario JSON file.

    Parameters
    ----------
    scenario : str, path-like or Scenario
        Registered name (see :func:`names`), path of a ``.json`` file, or a
        :class:`Scenario` (returned as it is).

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ValueError
        If ``scenario`` is neither a registered name nor a readable scenario file
        (the message lists the known names), or the file is not valid JSON, too
        large, or does not validate (the message names the path of the bad field).
    TypeError
        If the file's fields have the wrong types (the message names the path), or
        ``scenario`` is of another type.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str) and scenario in _REGISTRY:
        return _REGISTRY[scenario]()
    if not isinstance(scenario, (str, os.PathLike)):
        raise TypeError(
            "scenario: expected a name, a JSON file path or a Scenario, got "
            f"{type(scenario).__name__}"
        )
    path = Path(scenario)
    if not path.is_file():
        raise ValueError(
            f"unknown scenario {str(scenario)!r}: not a registered name "
            f"({', '.join(_REGISTRY)}) and no such file"
        )
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ValueError(
            f"scenario file {path}: {size} bytes > {MAX_FILE_BYTES} (not a scenario)"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"scenario file {path}: cannot read it ({exc})") from None
    try:
        return scenario_from_json(text)
    except ValueError as exc:
        raise ValueError(f"scenario file {path}: {exc}") from None
    except TypeError as exc:
        raise TypeError(f"scenario file {path}: {exc}") from None


def register(name: str, factory: Callable[[], Scenario]) -> None:
    """Register a scenario factory under ``name`` (overwriting is an error)."""
    if name in _REGISTRY:
        raise ValueError(f"scenario {name!r} is already registered")
    _REGISTRY[name] = factory
