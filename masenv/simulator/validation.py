"""Input checks shared by every public entry point (core, PettingZoo, Gym, SB3 views).

One implementation of each rule, so that :class:`masenv.simulator.core.BatchedCore`, the
ParallelEnv and AEC views, the Gymnasium view and the SB3 ``VecEnv`` reject the same
bad input the same way: a :class:`TypeError` for a value of the wrong kind, a
:class:`ValueError` for a value of the right kind outside its range, both naming the
field (and the agent or env where one is at fault). The checks never modify their
input and run before any state changes, so a rejected call leaves the caller's
object untouched.

Actions are normalised commands in [-1, 1]: finite values outside the box are
clipped (and flagged), NaN/inf are refused, and only real numbers are commands
(booleans, complex numbers, strings, objects and masked arrays are refused, since
silently casting them would drop information).
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Callable, Mapping, Sequence
from collections.abc import Set as AbstractSet
from typing import Any

import numba
import numpy as np

from masenv.simulator.types import BoolArray, FloatArray

__all__ = [
    "MAX_SEED",
    "OptionError",
    "check_action_array",
    "check_action_dict",
    "check_agent_action",
    "check_bool",
    "check_int",
    "check_real",
    "check_seed",
    "check_seeds",
    "clip_actions",
    "format_range",
    "real_array",
]

#: Largest accepted seed: seeds are stored as int64 in results and trajectories.
MAX_SEED = 2**63 - 1
#: Python number types an action may be given as (bool is excluded: not a command).
_NUM = (float, int)


def real_array(value: Any, field: str) -> FloatArray:
    """``value`` as a float64 array if it holds real numbers only.

    Raises
    ------
    TypeError
        For None, booleans, complex numbers, strings, bytes, objects or masked
        arrays (the message names ``field``).
    """
    if value is None:
        raise TypeError(f"{field}: expected real numbers, got None")
    if isinstance(value, np.ma.MaskedArray):
        raise TypeError(f"{field}: masked arrays are not accepted")
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{field}: expected real numbers, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except OverflowError:  # e.g. a list mixing huge ints and floats
        arr = np.asarray(value, dtype=object)
    kind = arr.dtype.kind
    if kind == "O":
        # element by element: numpy would turn None into NaN and fail on huge ints
        for v in arr.flat:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
                raise TypeError(
                    f"{field}: expected real numbers, got an object array holding "
                    f"{type(v).__name__}"
                )
        try:
            return np.asarray(arr, dtype=np.float64)
        except OverflowError:
            raise ValueError(
                f"{field}: a number too large for float64 (finite values only)"
            ) from None
    if kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}
        raise TypeError(
            f"{field}: expected real numbers, got {what.get(kind, arr.dtype.name)}"
        )
    return arr.astype(np.float64, copy=False)


def check_action_array(
    value: Any,
    shape: tuple[int, ...],
    field: str = "actions",
    name_row: Callable[[int], str] | None = None,
) -> FloatArray:
    """Validate a batch of actions: real, exactly ``shape``, finite.

    Returns a float64 array (a copy only where a conversion was needed). The last
    axis is the action entry; the error for a non-finite value names the offending
    leading index (agent or env/agent), or ``name_row(flat leading index)`` if
    given (e.g. the agent id).
    """
    arr = real_array(value, field)
    if arr.shape != shape:
        raise ValueError(f"{field}: expected shape {shape}, got {arr.shape}")
    finite = np.isfinite(arr)
    if not finite.all():
        where = np.argwhere(~finite)[0][:-1]
        if name_row is not None:
            row = (
                int(np.ravel_multi_index(tuple(where), shape[:-1])) if where.size else 0
            )
            raise ValueError(f"{field} of {name_row(row)}: NaN or inf is not allowed")
        index = ", ".join(str(int(i)) for i in where)
        raise ValueError(f"{field}[{index}]: NaN or inf is not allowed")
    return arr


def check_agent_action(value: Any, agent: str, dim: int) -> FloatArray:
    """One agent's action: real, shape ``(dim,)`` (or a scalar if ``dim == 1``), finite.

    Returns a new float64 array of shape ``(dim,)``, not clipped (see
    :func:`clip_actions`).

    Raises
    ------
    TypeError, ValueError
        Naming ``agent`` (see :func:`real_array`, :func:`check_action_array`).
    """
    field = f"action of {agent}"
    arr = real_array(value, field)
    if arr.shape == () and dim == 1:
        arr = arr.reshape(1)
    if arr.shape != (dim,):
        raise ValueError(f"{field}: expected shape ({dim},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{field}: NaN or inf is not allowed")
    return np.array(arr, dtype=np.float64)


@numba.njit(cache=True)
def _box_state(arr: np.ndarray) -> int:  # pragma: no cover - compiled
    """0: every entry finite and in [-1, 1]; 1: finite, some outside; 2: non-finite."""
    state = 0
    for v in arr.flat:
        if not math.isfinite(v):
            return 2
        if v > 1.0 or v < -1.0:
            state = 1
    return state


def check_action_dict(
    actions: Any,
    agents: Sequence[str],
    dim: int,
    agent_set: AbstractSet[str] | None = None,
) -> tuple[FloatArray, list[bool]]:
    """Every live agent's action from a dict keyed by agent, validated and clipped.

    Exactly the keys ``agents`` (pass ``agent_set = set(agents)`` to save
    building it); each value as :func:`check_agent_action`. The common case (plain
    real arrays of the right shape, or Python numbers, all inside [-1, 1]) costs
    one conversion and one compiled scan; anything else goes through
    :func:`check_agent_action` agent by agent, so the error names the agent.

    Returns
    -------
    actions : ndarray, shape (len(agents), dim), float64
        Clipped actions in agent order (a new array).
    clipped : list of bool
        Per-agent clip flags.
    """
    if type(actions) is not dict and not isinstance(actions, Mapping):
        raise TypeError(
            f"actions must be a dict keyed by agent, got {type(actions).__name__}"
        )
    keys = actions.keys()
    if agent_set is None:
        agent_set = set(agents)
    if len(keys) != len(agents) or keys != agent_set:
        missing = [a for a in agents if a not in actions]
        extra = [a for a in actions if a not in agents]
        raise ValueError(f"actions: missing agents {missing}, unknown agents {extra}")
    values = [actions[a] for a in agents]
    n = len(agents)
    # fast path: plain real arrays or Python numbers only (np.array would silently
    # promote a bool or masked array), in the box (the scan also catches NaN/inf)
    plain = True
    for v in values:
        if not ((type(v) is np.ndarray and v.dtype.kind in "fiu") or type(v) in _NUM):
            plain = False
            break
    if plain:
        try:
            arr = np.array(values, dtype=np.float64)
        except (ValueError, OverflowError):  # ragged or a huge int: checked below
            arr = None
        if arr is not None:
            if arr.shape == (n,) and dim == 1:
                arr = arr.reshape(n, 1)
            if arr.shape == (n, dim) and _box_state(arr) == 0:
                return arr, [False] * n
    rows = np.empty((n, dim))
    for k, (a, v) in enumerate(zip(agents, values, strict=True)):
        rows[k] = check_agent_action(v, a, dim)
    out, flags = clip_actions(rows)
    return out, flags.tolist()


def clip_actions(arr: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Clip finite actions to [-1, 1]; flag the rows (last axis) that were clipped."""
    outside = np.abs(arr) > 1.0
    flags = np.asarray(outside.any(axis=-1))
    if flags.any():
        return np.clip(arr, -1.0, 1.0), flags
    return arr, flags


def check_int(
    value: Any, field: str, lo: int | None = None, hi: int | None = None
) -> int:
    """``value`` as a Python int (ints and numpy integers; never bool or float).

    Raises ``TypeError`` for other kinds and ``ValueError`` outside ``[lo, hi]``.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        if (
            isinstance(value, np.ndarray)
            and value.ndim == 0
            and value.dtype.kind in "iu"
        ):
            value = value.item()
        else:
            raise TypeError(f"{field}: expected an int, got {type(value).__name__}")
    out = operator.index(value)
    if (lo is not None and out < lo) or (hi is not None and out > hi):
        lo_s = "-inf" if lo is None else str(lo)
        hi_s = "inf" if hi is None else str(hi)
        raise ValueError(f"{field}: must be in [{lo_s}, {hi_s}], got {out}")
    return out


def check_seed(seed: Any, field: str = "seed") -> int | None:
    """A seed: None (continue the stream) or an int in ``[0, MAX_SEED]``."""
    if seed is None:
        return None
    return check_int(seed, field, 0, MAX_SEED)


def check_seeds(seeds: Sequence[Any], field: str = "seeds") -> list[int | None]:
    """Every entry of ``seeds`` checked with :func:`check_seed` (all before any use)."""
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Sequence):
        if isinstance(seeds, np.ndarray) and seeds.ndim == 1:
            seeds = list(seeds)
        else:
            raise TypeError(f"{field}: expected a sequence of seeds")
    return [check_seed(s, f"{field}[{k}]") for k, s in enumerate(seeds)]


def check_real(
    value: Any,
    field: str,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a finite Python float inside a range.

    Python ints and floats, numpy integer and floating scalars and 0-d numeric
    arrays are numbers; booleans, strings, None and everything else are not.

    Parameters
    ----------
    value : Any
        The value to check.
    field : str
        Name used in the error messages (e.g. ``"SimConfig.dt"``).
    lo, hi : float, optional
        Range bounds (``None``: unbounded on that side).
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    unit : str
        Unit appended to the range in messages.

    Raises
    ------
    TypeError
        If ``value`` is not a real number.
    ValueError
        If it is NaN, infinite or outside the range (the message gives the range).
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, numbers.Real)
        or isinstance(value, np.timedelta64)
    ):
        raise TypeError(f"{field}: expected a number, got {type(value).__name__}")
    try:
        out = float(value)
    except OverflowError:  # an int beyond the float range
        bits = operator.index(value).bit_length() if isinstance(value, int) else 0
        raise ValueError(
            f"{field}: must be finite, got an int of {bits} bits"
        ) from None
    if not math.isfinite(out):
        raise ValueError(f"{field}: must be finite, got {out!r}")
    below = lo is not None and (out <= lo if lo_open else out < lo)
    above = hi is not None and (out >= hi if hi_open else out > hi)
    if below or above:
        raise ValueError(
            f"{field}: must be in {format_range(lo, hi, lo_open, hi_open, unit)}, "
            f"got {out!r}"
        )
    return out


def format_range(
    lo: float | None,
    hi: float | None,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> str:
    """Interval notation of a range, e.g. ``(0, 1e+06] s``."""
    left = "(-inf" if lo is None else ("(" if lo_open else "[") + f"{lo:g}"
    right = "inf)" if hi is None else f"{hi:g}" + (")" if hi_open else "]")
    return f"{left}, {right}" + (f" {unit}" if unit else "")


def check_bool(value: Any, field: str) -> bool:
    """``value`` as a Python bool (``True``/``False`` or a numpy bool only)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{field}: expected true or false, got {type(value).__name__}")
    return bool(value)


class OptionError(ValueError):
    """An invalid input of a command; ``option`` names the command-line option.

    The console script prints it as one line, ``masenv <command>: error: <option>:
    <message>`` (the option is not repeated if the message starts with it), and
    exits with code 2.
    """

    def __init__(self, message: str, option: str) -> None:
        super().__init__(message)
        self.option = option

    def line(self) -> str:
        """The message with the option in front."""
        msg = str(self)
        return msg if msg.startswith(self.option) else f"{self.option}: {msg}"
