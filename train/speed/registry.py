"""What ``masenv speed`` measures: settings, the case and target registries.

A case is a builder of a :class:`Runner` (``run(n)`` does n timed steps); a target
is a pass/miss criterion read from the result. Modules add theirs with
:func:`register_case` / :func:`register_target` at import (the default cases in
:mod:`train.speed.loops`, the PPO cases in :mod:`train.speed.ppo_cases`, the
closed-loop and client cases in :mod:`train.speed.cases` and
:mod:`train.speed.clients`); the table follows the order of registration.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = [
    "CASES",
    "KIB",
    "MEMORY_FLAT_BYTES",
    "PRESAMPLE",
    "PRESAMPLE_BATCHED",
    "TARGETS",
    "BenchSettings",
    "Case",
    "CaseUnavailable",
    "Runner",
    "Target",
    "register_case",
    "register_target",
]

#: Presampled action sets per case (a power of two, indexed with ``i & mask``).
PRESAMPLE = 256
#: Presampled action sets of the batched case (each is B x N x (1 + md) floats).
PRESAMPLE_BATCHED = 16
#: Iterations of the calibration loop per measurement (best of).
CALIBRATION_LOOPS = 10
#: Shortest probe used to estimate a case's rate (s) and its share of ``seconds``.
PROBE_MIN_S = 0.02
PROBE_SHARE = 0.1
#: Factor by which a probe aims past ``probe`` so that the loop ends quickly.
PROBE_OVERSHOOT = 1.2
#: Memory is "flat" if the 10x run's tracemalloc peak exceeds the 1x peak by less.
MEMORY_FLAT_BYTES = 64 * 1024
KIB = 1024


class CaseUnavailable(RuntimeError):
    """Raised by a case builder when the case cannot run here (reason as message)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class BenchSettings:
    """Settings of one benchmark run.

    Parameters
    ----------
    repeats : int
        Interleaved rounds; every case is timed once per round.
    seconds : float
        Target duration of one timed repeat of one case (s).
    batch : int
        Batch size B of the batched-core case.
    scenario : str
        Scenario name (the targets refer to ``default``).
    seed : int
        Seed of the envs and of the presampled actions.
    memory_steps : int
        Episode length L of the memory check (0 disables it).
    cases : tuple of str or None
        Keys of :data:`CASES` to run; ``None`` runs every default case.
    """

    repeats: int = 5
    seconds: float = 2.0
    batch: int = 1024
    scenario: str = "default"
    seed: int = 0
    memory_steps: int = 1000
    cases: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be an int >= 1, got {self.repeats!r}")
        if not self.seconds > 0:
            raise ValueError(f"seconds must be > 0, got {self.seconds!r}")
        if not isinstance(self.batch, int) or self.batch < 1:
            raise ValueError(f"batch must be an int >= 1, got {self.batch!r}")
        if not isinstance(self.memory_steps, int) or self.memory_steps < 0:
            raise ValueError(
                f"memory_steps must be an int >= 0, got {self.memory_steps}"
            )


class Runner(Protocol):
    """A prepared benchmark case.

    ``run(n)`` does ``n`` steps, each worth ``units_per_step`` env-steps and
    ``sim_dt`` simulated seconds per env-step (0 if the case simulates nothing of
    ours). ``prepare()`` runs untimed before every timed repeat.
    """

    units_per_step: int
    sim_dt: float

    def prepare(self) -> None:
        """Untimed set-up before a repeat (e.g. a reset)."""
        ...

    def run(self, n: int) -> None:
        """Do ``n`` steps (timed)."""
        ...


@dataclass(frozen=True, slots=True, kw_only=True)
class Case:
    """A registered benchmark case.

    Parameters
    ----------
    key : str
        Identifier (JSON key, ``--cases`` value).
    label : str
        Row label of the table.
    build : callable
        ``build(settings) -> Runner``; raises :class:`CaseUnavailable` to skip.
    default : bool
        Whether the case runs when ``settings.cases`` is ``None``.
    """

    key: str
    label: str
    build: Callable[[BenchSettings], Runner]
    default: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class Target:
    """A pass/miss criterion evaluated on the result dict.

    Parameters
    ----------
    key : str
        Identifier.
    label : str
        Row label of the targets table.
    threshold : float
        Required minimum of ``value(result)``.
    unit : str
        Unit shown next to values (``env-steps/s``, ``x``).
    value : callable
        ``value(result) -> float or None`` (``None``: not measured, e.g. skipped).
    """

    key: str
    label: str
    threshold: float
    unit: str
    value: Callable[[Mapping[str, Any]], float | None]


#: Registered cases in table order.
CASES: dict[str, Case] = {}
#: Registered targets in table order.
TARGETS: dict[str, Target] = {}


def register_case(case: Case) -> Case:
    """Add a case to :data:`CASES` (its key must be new)."""
    if case.key in CASES:
        raise ValueError(f"benchmark case {case.key!r} is already registered")
    CASES[case.key] = case
    return case


def register_target(target: Target) -> Target:
    """Add a target to :data:`TARGETS` (its key must be new)."""
    if target.key in TARGETS:
        raise ValueError(f"benchmark target {target.key!r} is already registered")
    TARGETS[target.key] = target
    return target
