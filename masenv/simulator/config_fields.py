"""Shared vocabulary and field checks of the configuration dataclasses.

The kinds (drift terms, actuators, leaders, communication models, agent types), the
allowed ranges with the reason for each bound, and the checks every dataclass of
:mod:`masenv.simulator.config` runs in ``__post_init__`` (each raises naming the
field). The ranges are summarised in the :mod:`masenv.simulator.config` docstring.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from masenv.simulator.validation import (
    check_bool,
    check_int,
    check_real,
    format_range,
)

#: Elementary functions g(x) a drift term may apply to a state (code = index).
TERM_KINDS: tuple[str, ...] = (
    "const",
    "linear",
    "sin",
    "cos",
    "tanh",
    "xabsx",
    "square",
)
#: Actuator nonlinearities between the command u_j and the actuator output w(u_j).
ACTUATOR_KINDS: tuple[str, ...] = ("none", "backlash", "pi", "hysteresis")
#: Leader reference families.
LEADER_KINDS: tuple[str, ...] = ("sine", "multisine", "step", "ramp", "steps")
#: Communication (packet delivery) models, docs/model.md §5.2.
COMM_MODELS: tuple[str, ...] = ("none", "uniform", "jitter", "markov")
#: Agent types used for the one-hot feature in observations (default scenario, 2.2).
AGENT_KINDS: tuple[str, ...] = ("ugv", "wmr", "quad")

MAX_ORDER = 4
MAX_PI_OPERATORS = 16


# ------------------------------------------------------------------------ ranges
class Range(NamedTuple):
    """An allowed interval of a numeric field (``None``: unbounded side)."""

    lo: float | None
    hi: float | None
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""

    def __str__(self) -> str:
        return format_range(self.lo, self.hi, self.lo_open, self.hi_open, self.unit)


#: Largest state-like magnitude (states, outputs, offsets, amplitudes, u_max, bounds).
#: The reward and every controller square such values (errors, consensus terms,
#: u^2): at 1e6 a square is 1e12, far inside float64 even after weighting and
#: summing over 1024 agents; observations are float32 (7 digits), which still
#: resolves 0.1 at 1e6. The paper's states are O(1) m, m/s, rad.
MAX_MAGNITUDE = 1e6
#: Largest dimensionless weight (graph and reward weights, actuator slopes, PI
#: weights, hysteresis rates): observations carry graph weights as float32 entries
#: and the reward multiplies squared output differences (up to (2e6)^2) by them:
#: 4e15 at most per edge, far from the float64 overflow (1.8e308).
MAX_WEIGHT = 1e3
#: Largest angular frequency (rad/s) of a leader, disturbance or gap drift: 1.6 kHz,
#: far above the agents' dynamics (fastest pole 6.7 rad/s); it keeps A w^2 of the
#: leader's second derivative at most 1e14. A scenario also requires every
#: frequency to lie below the Nyquist frequency pi / dt of its plant step.
MAX_FREQ = 1e4
#: Longest time (s): horizons, start times, hold and rise times. One day of simulated
#: time is 4.3e7 plant steps at the paper's 2 ms; longer runs are several episodes.
MAX_TIME = 86_400.0
#: Longest state or link delay (s): 25 times the paper's largest delay (0.4 s).
MAX_DELAY = 10.0
#: Plant step range (s). Lower end 10 us, 200 times finer than the paper's 2 ms
#: (finer steps only lengthen the delay rings, see MAX_HISTORY_SLOTS). Upper end
#: 0.1 s: RK4 must resolve the fastest pole of the paper's agents (1/T_theta =
#: 6.7 1/s): dt |lambda| = 0.67, well inside RK4's stability limit 2.79.
DT_RANGE = (1e-5, 0.1)
#: Longest delay ring in plant steps (delay / dt): 65536 slots, e.g. a 0.65 s delay
#: window at the finest dt, 131 s at the paper's 2 ms. Rings are allocated per env.
MAX_HISTORY_SLOTS = 2**16
#: Most float64 entries of one env's delay ring or packet buffers (slots x agents x
#: states): 2^22 entries = 32 MiB per env. The default scenario needs 3795.
MAX_BUFFER_ENTRIES = 2**22
#: Most followers in a scenario (the graph is stored as an N x N table).
MAX_AGENTS = 1024
#: Most plant steps per env step.
MAX_SUBSTEPS = 10_000
#: Most message entries per action.
MAX_MESSAGE_DIM = 8
#: Most sinusoids in a leader, most components of one noise band, most Markov levels.
MAX_LEADER_COMPONENTS = 64
MAX_NOISE_COMPONENTS = 256
MAX_MARKOV_LEVELS = 16
#: Largest phase magnitude (rad); beyond it float64 angles lose their digits.
MAX_PHASE = 1e3
#: Largest reward clip: costs beyond 1e12 only arise from diverging states, and
#: RL buffers store rewards as float32.
MAX_REWARD_CLIP = 1e12
#: Largest ramp slope (output units per second): the reference then stays below
#: 1e3 * MAX_TIME ~ 1e8 over any horizon, finite in float32 observations.
MAX_SLOPE = 1e3

MAGNITUDE = Range(-MAX_MAGNITUDE, MAX_MAGNITUDE)
POSITIVE_MAGNITUDE = Range(0.0, MAX_MAGNITUDE, lo_open=True)
NONNEG_MAGNITUDE = Range(0.0, MAX_MAGNITUDE)
WEIGHT = Range(0.0, MAX_WEIGHT)
POSITIVE_WEIGHT = Range(0.0, MAX_WEIGHT, lo_open=True)
SIGNED_WEIGHT = Range(-MAX_WEIGHT, MAX_WEIGHT)
FREQ = Range(0.0, MAX_FREQ, unit="rad/s")
POSITIVE_FREQ = Range(0.0, MAX_FREQ, lo_open=True, unit="rad/s")
PHASE = Range(-MAX_PHASE, MAX_PHASE, unit="rad")
DELAY = Range(0.0, MAX_DELAY, unit="s")
POSITIVE_DELAY = Range(0.0, MAX_DELAY, lo_open=True, unit="s")
TIME = Range(0.0, MAX_TIME, unit="s")
POSITIVE_TIME = Range(0.0, MAX_TIME, lo_open=True, unit="s")
FRACTION = Range(0.0, 1.0, hi_open=True)
PROBABILITY = Range(0.0, 1.0)


# ----------------------------------------------------------------------- helpers
def _fail(owner: str, name: str, problem: str) -> ValueError:
    return ValueError(f"{owner}.{name}: {problem}")


def _real(owner: str, name: str, value: Any, rng: Range) -> float:
    return check_real(
        value,
        f"{owner}.{name}",
        rng.lo,
        rng.hi,
        lo_open=rng.lo_open,
        hi_open=rng.hi_open,
        unit=rng.unit,
    )


def _set_real(obj: Any, owner: str, name: str, rng: Range) -> float:
    """Check field ``name`` of ``obj`` against ``rng`` and store it as a float."""
    value = _real(owner, name, getattr(obj, name), rng)
    object.__setattr__(obj, name, value)
    return value


def _set_int(obj: Any, owner: str, name: str, lo: int, hi: int) -> int:
    value = check_int(getattr(obj, name), f"{owner}.{name}", lo, hi)
    object.__setattr__(obj, name, value)
    return value


def _set_bool(obj: Any, owner: str, name: str) -> bool:
    value = check_bool(getattr(obj, name), f"{owner}.{name}")
    object.__setattr__(obj, name, value)
    return value


def _check_str(owner: str, name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise TypeError(
            f"{owner}.{name}: expected a string, got {type(value).__name__}"
        )
    return value


def _choice(owner: str, name: str, value: Any, options: tuple[str, ...]) -> None:
    _check_str(owner, name, value)
    if value not in options:
        raise _fail(owner, name, f"unknown value {value!r}; expected one of {options}")


def _sequence(owner: str, name: str, value: Any, what: str) -> list[Any]:
    """``value`` as a list if it is a sequence (never a string or a mapping)."""
    if isinstance(value, np.ndarray):
        if value.ndim == 0:
            raise TypeError(f"{owner}.{name}: expected a sequence of {what}")
        return list(value)
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise TypeError(
            f"{owner}.{name}: expected a sequence of {what}, got {type(value).__name__}"
        )
    return list(value)


def _real_tuple(
    owner: str,
    name: str,
    value: Any,
    rng: Range,
    min_len: int = 0,
    max_len: int | None = None,
) -> tuple[float, ...]:
    items = _sequence(owner, name, value, "numbers")
    if len(items) < min_len or (max_len is not None and len(items) > max_len):
        bound = f"{min_len}..{max_len}" if max_len is not None else f">= {min_len}"
        raise _fail(owner, name, f"needs {bound} values, got {len(items)}")
    if all(type(v) is float for v in items) and _inside(items, rng):
        return tuple(items)  # fast path (large graphs): plain floats, all in range
    return tuple(_real(owner, f"{name}[{k}]", v, rng) for k, v in enumerate(items))


def _inside(items: list[float], rng: Range) -> bool:
    """Whether every float of ``items`` is finite and inside ``rng`` (vectorised)."""
    arr = np.asarray(items, dtype=np.float64)
    ok = np.isfinite(arr)
    if rng.lo is not None:
        ok &= arr > rng.lo if rng.lo_open else arr >= rng.lo
    if rng.hi is not None:
        ok &= arr < rng.hi if rng.hi_open else arr <= rng.hi
    return bool(ok.all())


def _set_real_tuple(
    obj: Any,
    owner: str,
    name: str,
    rng: Range,
    min_len: int = 0,
    max_len: int | None = None,
) -> tuple[float, ...]:
    value = _real_tuple(owner, name, getattr(obj, name), rng, min_len, max_len)
    object.__setattr__(obj, name, value)
    return value


def _instances(owner: str, name: str, value: Any, cls: type) -> tuple[Any, ...]:
    items = tuple(_sequence(owner, name, value, cls.__name__))
    for k, item in enumerate(items):
        if not isinstance(item, cls):
            raise TypeError(
                f"{owner}.{name}[{k}]: expected {cls.__name__}, "
                f"got {type(item).__name__}"
            )
    return items


def _instance(owner: str, name: str, value: Any, cls: type) -> None:
    if not isinstance(value, cls):
        raise TypeError(
            f"{owner}.{name}: expected {cls.__name__}, got {type(value).__name__}"
        )
