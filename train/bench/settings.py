"""Settings of a benchmark run: :class:`BenchConfig`, the seed grammar, the limits.

Everything here is checked when it is built, before any simulation: seeds,
controller names listed twice, horizon, window, ``x0_std`` and chunk size. An
invalid setting is a :class:`BenchError` naming the command-line option at fault.
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from agents.rollout import BENCH_X0_STD
from masenv.simulator.config import MAX_TIME, Scenario
from masenv.simulator.validation import MAX_SEED, OptionError, check_int, check_real

__all__ = [
    "DEFAULT_CHUNK",
    "DEFAULT_CONTROLLERS",
    "MAX_SEEDS",
    "BenchConfig",
    "BenchError",
    "parse_seeds",
]

#: Controllers compared by default: the five scripted ones.
DEFAULT_CONTROLLERS = ("atcbaic", "atcbaic-nocomp", "lk", "dsc", "pid")
#: Seeds per task (one batch of the core). 16 seeds of 40 s record 38 MB.
DEFAULT_CHUNK = 16
#: Most seeds of one benchmark run (the document keeps every per-seed value).
MAX_SEEDS = 1_000_000


#: An invalid benchmark setting (``option`` names the CLI option at fault).
BenchError = OptionError


# ------------------------------------------------------------------------ config
@dataclass(frozen=True, slots=True, kw_only=True)
class BenchConfig:
    """Settings of one benchmark run.

    ``scenario`` is a registered name, a scenario JSON file or a
    :class:`~masenv.simulator.config.Scenario`; ``seeds`` are distinct ints in
    ``[0, 2**63 - 1]``; ``controllers`` are distinct names of the ``controllers``
    registry or of :data:`LEARNED`; ``controller_options`` map a benchmarked
    scripted controller to fields of its parameter dataclass; ``policies`` map a
    learned row to a policy bundle (default: the shipped one for a registered
    scenario); ``tuned`` map a tuned scripted row to its ``tuned.json`` (whose
    values are already in ``controller_options``); ``chunk_size`` seeds run as
    one batch (one task).
    """

    scenario: str | Scenario = "default"
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    horizon: float = 40.0
    window: tuple[float, float] | None = None
    out: str = "results"
    x0_std: float = BENCH_X0_STD
    progress: bool = True
    figures: bool = True
    controller_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    policies: dict[str, str] = field(default_factory=dict)
    tuned: dict[str, str] = field(default_factory=dict)
    command: str = ""
    chunk_size: int = DEFAULT_CHUNK
    decompose: bool = False

    def __post_init__(self) -> None:
        o = "BenchConfig"
        names = tuple(self.controllers)
        object.__setattr__(self, "controllers", names)
        if not names:
            raise BenchError(f"{o}.controllers: need at least one", "--controllers")
        if len(set(names)) != len(names):
            raise BenchError(
                f"{o}.controllers: listed twice: {_dups(names)}", "--controllers"
            )
        seeds = tuple(self.seeds)
        if not 1 <= len(seeds) <= MAX_SEEDS:
            raise BenchError(f"{o}.seeds: need 1..{MAX_SEEDS} seeds", "--seeds")
        try:
            checked = tuple(
                check_int(s, f"{o}.seeds[{k}]", 0, MAX_SEED)
                for k, s in enumerate(seeds)
            )
        except (TypeError, ValueError) as exc:
            raise BenchError(str(exc), "--seeds") from None
        if len(set(checked)) != len(checked):
            raise BenchError(f"{o}.seeds: listed twice: {_dups(checked)}", "--seeds")
        object.__setattr__(self, "seeds", checked)
        horizon = _checked(
            check_real,
            "--horizon",
            self.horizon,
            f"{o}.horizon",
            0.0,
            MAX_TIME,
            lo_open=True,
            unit="s",
        )
        x0_std = _checked(check_real, "--x0-std", self.x0_std, f"{o}.x0_std", 0.0)
        chunk = _checked(
            check_int, "--chunk-size", self.chunk_size, f"{o}.chunk_size", 1, MAX_SEEDS
        )
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "x0_std", x0_std)
        object.__setattr__(self, "chunk_size", chunk)
        if self.window is not None:
            object.__setattr__(self, "window", _check_window(self.window, horizon))


def _dups(values: Sequence[Any]) -> list[Any]:
    """The first few values that occur more than once, sorted."""
    return sorted(v for v, n in collections.Counter(values).items() if n > 1)[:5]


def _checked(check: Callable[..., Any], option: str, *args: Any, **kw: Any) -> Any:
    """``check(*args, **kw)`` with its errors as :class:`BenchError` of ``option``."""
    try:
        return check(*args, **kw)
    except (TypeError, ValueError) as exc:
        raise BenchError(str(exc), option) from None


def _check_window(window: Any, horizon: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in window)
    except (TypeError, ValueError):
        raise BenchError(
            f"BenchConfig.window: expected (t_start, t_end), got {window!r}", "--window"
        ) from None
    if not (0.0 <= lo < hi <= horizon):
        raise BenchError(
            f"BenchConfig.window: need 0 <= t_start < t_end <= horizon {horizon:g}, "
            f"got {window!r}",
            "--window",
        )
    return (lo, hi)


# --------------------------------------------------------------------------- CLI
def parse_seeds(text: str, option: str = "--seeds") -> tuple[int, ...]:
    """Seeds from ``5`` (the seed 5), ``100-104`` (100..104) or ``1,3,7``.

    A single integer is always that one seed (``--num-seeds K`` means 0..K-1).
    Every seed is an int in ``[0, 2**63 - 1]``; duplicates are an error.
    """
    raw = text.strip()
    try:
        if "," in raw:
            seeds = [int(s) for s in raw.split(",") if s.strip()]
        elif "-" in raw[1:]:
            lo_s, hi_s = raw.split("-", 1)
            lo, hi = int(lo_s), int(hi_s)
            if hi < lo:
                raise BenchError(f"{option}: empty range {raw!r}", option)
            if hi - lo + 1 > MAX_SEEDS:
                raise BenchError(f"{option}: more than {MAX_SEEDS} seeds", option)
            seeds = list(range(lo, hi + 1))
        else:
            seeds = [int(raw)]
    except ValueError as exc:
        if isinstance(exc, BenchError):
            raise
        raise BenchError(
            f"{option}: expected a seed, a list a,b,c or a range a-b, got {text!r}",
            option,
        ) from None
    if not seeds:
        raise BenchError(f"{option}: no seeds in {text!r}", option)
    bad = [s for s in seeds if not 0 <= s <= MAX_SEED]
    if bad:
        raise BenchError(
            f"{option}: seeds must be in [0, {MAX_SEED}], got {bad[0]}", option
        )
    if len(set(seeds)) != len(seeds):
        raise BenchError(f"{option}: seeds listed twice: {_dups(seeds)}", option)
    return tuple(seeds)
