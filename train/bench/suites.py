"""Benchmark suites: named lists of held-out conditions, each a scenario transform.

A :class:`Condition` turns the ``default`` scenario (the one every shipped policy
was trained on and every design constant was chosen for) into one held-out
scenario; a suite is a tuple of conditions. ``masenv bench --suite heldout`` runs
every row on every condition of :data:`HELDOUT` with the bench's own planning,
execution and scoring (:mod:`train.bench.suite_run`), without retraining anything.

The ``heldout`` conditions:

* leaders: a three-component multi-sine, ``sin 0.25 t``, ``sin 1.0 t``, a ramp
  and a train of smooth steps (the default leader is ``sin 0.5 t``);
* measurement noise on every output (``sim.noise_std`` = :data:`NOISE_STD`);
* the registered scenarios ``comm-delay`` (random link delays),
  ``backlash-mismatch`` (worn gears: wider, drifting gaps) and ``large-20``
  (20 random followers on a random graph);
* ``random-8``: 8 random followers of the paper's types on a random graph with
  two pinned followers and one directed cycle through a pinned one
  (:data:`RANDOM8_SEED`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

from masenv import scenarios
from masenv.simulator.config import LeaderConfig, Scenario

__all__ = [
    "HELDOUT",
    "NOISE_STD",
    "RANDOM8_SEED",
    "SUITES",
    "Condition",
    "get_suite",
    "suite_names",
]

#: Standard deviation of the measurement noise of the ``noise`` condition (m).
NOISE_STD = 1e-3
#: Seed of the ``random-8`` scenario: the first seed from 0 whose draw of
#: ``random_scenario(8, seed, pinned=2, cycles=1)`` has its cycle through a pinned
#: follower and holds all three agent kinds (tests/cli/test_suite.py checks both).
RANDOM8_SEED = 3
#: Pinned followers, cycles and in-degree bound of the ``random-8`` graph.
RANDOM8_PINNED = 2
RANDOM8_CYCLES = 1
RANDOM8_MAX_IN_DEGREE = 2
#: Multi-sine leader: amplitudes (m), angular frequencies (rad/s), phases (rad).
MULTISINE = ((0.6, 0.3, 0.2), (0.3, 0.8, 1.5), (0.0, 0.5, 1.0))
#: Step train: height (m), half period (s) and edge (rise) time (s).
STEPS_HEIGHT = 1.0
STEPS_HALF_PERIOD = 5.0
STEPS_RISE = 2.0
#: Ramp slope (m/s) and blend time (s).
RAMP_SLOPE = 0.1
RAMP_RISE = 2.0


@dataclass(frozen=True, slots=True)
class Condition:
    """One held-out condition: a named transform of the ``default`` scenario.

    Parameters
    ----------
    name : str
        Column name in the suite's table (letters, digits, ``-``, ``.``, ``_``).
    description : str
        One line for the table's legend.
    transform : callable
        ``Scenario -> Scenario``: applied to ``scenarios.get("default")``.
    """

    name: str
    description: str
    transform: Callable[[Scenario], Scenario]

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "-._" for c in self.name):
            raise ValueError(
                f"Condition.name: letters, digits, '-', '.', '_' only: {self.name!r}"
            )
        if not self.description.strip():
            raise ValueError(f"Condition.description: empty for {self.name!r}")
        if not callable(self.transform):
            raise TypeError(f"Condition.transform: not callable for {self.name!r}")

    def scenario(self) -> Scenario:
        """The held-out scenario, named ``heldout-<name>``."""
        scn = self.transform(scenarios.get("default"))
        return scn.replace(name=f"heldout-{self.name}")


def _leader(**fields: object) -> Callable[[Scenario], Scenario]:
    """A transform that replaces the leader by ``LeaderConfig(**fields)``."""
    leader = LeaderConfig(**fields)  # type: ignore[arg-type]

    def transform(scn: Scenario) -> Scenario:
        return scn.replace(leader=leader)

    return transform


def _noise(scn: Scenario) -> Scenario:
    return scn.replace(sim=dataclasses.replace(scn.sim, noise_std=NOISE_STD))


def _registered(name: str) -> Callable[[Scenario], Scenario]:
    """A transform that ignores its input and returns registered scenario ``name``."""

    def transform(scn: Scenario) -> Scenario:
        del scn
        return scenarios.get(name)

    return transform


def _random8(scn: Scenario) -> Scenario:
    del scn
    return scenarios.random_scenario(
        8,
        RANDOM8_SEED,
        pinned=RANDOM8_PINNED,
        cycles=RANDOM8_CYCLES,
        max_in_degree=RANDOM8_MAX_IN_DEGREE,
    )


#: The held-out conditions, in table order.
HELDOUT: tuple[Condition, ...] = (
    Condition(
        "multisine",
        "leader 0.6 sin 0.3t + 0.3 sin(0.8t + 0.5) + 0.2 sin(1.5t + 1)",
        _leader(
            kind="multisine",
            amplitudes=MULTISINE[0],
            freqs=MULTISINE[1],
            phases=MULTISINE[2],
        ),
    ),
    Condition("sin0.25", "leader sin 0.25t", _leader(kind="sine", freqs=(0.25,))),
    Condition("sin1.0", "leader sin 1.0t", _leader(kind="sine", freqs=(1.0,))),
    Condition(
        "ramp",
        f"leader ramp {RAMP_SLOPE:g} m/s from t = 1 s (blend {RAMP_RISE:g} s)",
        _leader(kind="ramp", slope=RAMP_SLOPE, rise_time=RAMP_RISE),
    ),
    Condition(
        "steps",
        f"leader smooth steps of {STEPS_HEIGHT:g} m up and down every "
        f"{STEPS_HALF_PERIOD:g} s (edges {STEPS_RISE:g} s)",
        _leader(
            kind="steps",
            amplitudes=(STEPS_HEIGHT,),
            freqs=(math.pi / STEPS_HALF_PERIOD,),
            rise_time=STEPS_RISE,
        ),
    ),
    Condition(
        "noise", f"measurement noise std {NOISE_STD * 1e3:g} mm on every output", _noise
    ),
    Condition(
        "comm-delay", "random link delays U[20, 150] ms", _registered("comm-delay")
    ),
    Condition(
        "backlash-mismatch",
        "true gaps 1.6x the identified ones, drifting; slope 0.9x",
        _registered("backlash-mismatch"),
    ),
    Condition("large-20", "20 random followers, random graph", _registered("large-20")),
    Condition(
        "random-8",
        f"8 random followers, {RANDOM8_PINNED} pinned, a cycle through a pinned one",
        _random8,
    ),
)

#: Every suite by name.
SUITES: dict[str, tuple[Condition, ...]] = {"heldout": HELDOUT}


def suite_names() -> tuple[str, ...]:
    """Names of :data:`SUITES`."""
    return tuple(SUITES)


def get_suite(name: str) -> tuple[Condition, ...]:
    """The conditions of suite ``name``.

    Raises
    ------
    ValueError
        ``--suite: ...`` naming the unknown suite and the known ones.
    """
    if name not in SUITES:
        raise ValueError(f"--suite: unknown suite {name!r}; known: {', '.join(SUITES)}")
    return SUITES[name]
