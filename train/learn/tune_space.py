r"""Tunable design constants of the scripted rows, in log space around their defaults.

A :class:`TunedSpace` maps a vector :math:`z \in R^d` to controller options:
constant i takes the value :math:`p_i = p_i^{spec}\,e^{\mathrm{clip}(z_i,\,l_i,\,h_i)}`,
so :math:`z = 0` is the specification (or default) controller and the bounds
:math:`[l_i, h_i]` are log factors. A per-order gain (``kp`` of order 3, written
``kp[3]``) is one constant; only the orders present in the scenario and the
nonzero defaults are tuned (a zero gain stays zero in log space).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import controllers

__all__ = ["ROWS", "SPACES", "TunedSpace", "space_for"]

#: Tuned row of each tuning target (the controllers registry name it runs as).
ROWS: dict[str, str] = {
    "atcbaic": "atcbaic-tuned",
    "pid-ff": "pid-ff",
    "inverse": "atcbaic-ars-inverse",  # per-agent inverse: train.learn.tune_inverse
}

_WIDE = math.log(10.0)  # a decade either way: rates, leakages, PID gains
_GAIN = math.log(4.0)  # backstepping gain
_FILTER = math.log(2.5)  # bandwidths and time constants
_HALF = math.log(0.5)

#: Per target: (field, lower log factor, upper log factor). ATCBAIC's command
#: filter may only get faster (``iota`` <= its 0.02 s limit, >= 5 controller
#: periods); the observer bandwidth keeps dt * omega_o <= 0.05 at 2 ms.
SPACES: dict[str, tuple[tuple[str, float, float], ...]] = {
    "atcbaic": (
        ("c", -_GAIN, _GAIN),
        ("observer_bandwidth", -_FILTER, _FILTER),
        ("iota", _HALF, 0.0),
        ("lr", -_WIDE, _WIDE),
        ("sigma", -_WIDE, _WIDE),
        ("lr_L", -_WIDE, _WIDE),
        ("sigma_L", -_WIDE, _WIDE),
        ("lr_rho", -_WIDE, _WIDE),
        ("sigma_rho", -_WIDE, _WIDE),
        ("rbf_width", _HALF, -_HALF),
    ),
    "pid-ff": (
        ("kp", -_WIDE, _WIDE),
        ("ki", -_WIDE, _WIDE),
        ("kd", -_WIDE, _WIDE),
        ("kv", -_WIDE, _WIDE),
        ("ka", -_WIDE, _WIDE),
        ("t_f", -_FILTER, _FILTER),
        ("t_rate", -_FILTER, _FILTER),
    ),
}


@dataclass(frozen=True, slots=True)
class TunedSpace:
    """Constants of one row: names, default values, log bounds (all length d).

    ``entries[i]`` is (field, index): index ``None`` for a scalar field, else the
    position in a per-order tuple.
    """

    controller: str
    entries: tuple[tuple[str, int | None], ...]
    spec: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def dim(self) -> int:
        """Number of tuned constants d."""
        return len(self.entries)

    @property
    def names(self) -> tuple[str, ...]:
        """``field`` or ``field[order]`` of every constant."""
        return tuple(f if i is None else f"{f}[{i + 1}]" for f, i in self.entries)

    def clip(self, z: np.ndarray) -> np.ndarray:
        """``z`` inside the bounds."""
        return np.clip(z, self.lower, self.upper)

    def values(self, z: np.ndarray) -> np.ndarray:
        """Constant values of ``z`` (d,)."""
        return self.spec * np.exp(self.clip(np.asarray(z, dtype=np.float64)))

    def options(self, z: np.ndarray) -> dict[str, Any]:
        """Controller options (``controllers.make`` keywords) of ``z``."""
        base = controllers.defaults(self.controller)
        out: dict[str, Any] = {}
        for (fld, idx), v in zip(self.entries, self.values(z), strict=True):
            if idx is None:
                out[fld] = float(v)
            else:
                cur = list(out.get(fld, getattr(base, fld)))
                cur[idx] = float(v)
                out[fld] = tuple(cur)
        return out

    def table(self, z: np.ndarray) -> dict[str, float]:
        """``{name: value}`` of ``z`` (JSON data)."""
        return {n: float(v) for n, v in zip(self.names, self.values(z), strict=True)}


def space_for(target: str, orders: Sequence[int]) -> TunedSpace:
    """The tuned constants of ``target`` for a scenario whose agents have ``orders``.

    Raises
    ------
    ValueError
        For a ``target`` outside :data:`SPACES`.
    """
    if target not in SPACES:
        raise ValueError(f"target: one of {sorted(SPACES)}, got {target!r}")
    name = ROWS[target]
    base = controllers.defaults(name)
    present = sorted({int(n) - 1 for n in orders})
    entries: list[tuple[str, int | None]] = []
    spec, lower, upper = [], [], []
    for fld, lo, hi in SPACES[target]:
        value = getattr(base, fld)
        idxs: list[int | None] = (
            [i for i in present if value[i] > 0] if isinstance(value, tuple) else [None]
        )
        for i in idxs:
            entries.append((fld, i))
            spec.append(float(value if i is None else value[i]))
            lower.append(lo)
            upper.append(hi)
    return TunedSpace(
        controller=name,
        entries=tuple(entries),
        spec=np.array(spec),
        lower=np.array(lower),
        upper=np.array(upper),
    )


def options_from_table(controller: str, table: Mapping[str, float]) -> dict[str, Any]:
    """Controller options from a ``{name: value}`` table (:meth:`TunedSpace.table`).

    ``field[i]`` is entry i (from 1) of a per-order tuple field, or of a per-agent
    field whose default is ``()`` (then the table must hold entries 1..N).

    Raises
    ------
    ValueError
        For a name that is not a field (or ``field[order]``) of the controller,
        or a per-agent field whose entries are not numbered 1..N.
    """
    base = controllers.defaults(controller)
    fields = {f.name for f in dataclasses.fields(base)}
    out: dict[str, Any] = {}
    per_agent: dict[str, dict[int, float]] = {}
    for name, value in table.items():
        fld, _, rest = str(name).partition("[")
        if fld not in fields:
            raise ValueError(f"{controller}: no tunable field {name!r}")
        if not rest:
            out[fld] = float(value)
            continue
        try:
            index = int(rest.rstrip("]"))
        except ValueError:
            raise ValueError(f"{controller}: no entry {name!r}") from None
        if getattr(base, fld) == ():
            per_agent.setdefault(fld, {})[index] = float(value)
            continue
        cur = list(out.get(fld, getattr(base, fld)))
        if not 1 <= index <= len(cur):
            raise ValueError(f"{controller}: no order {index} in {name!r}")
        cur[index - 1] = float(value)
        out[fld] = tuple(cur)
    for fld, entries in per_agent.items():
        if sorted(entries) != list(range(1, len(entries) + 1)):
            raise ValueError(
                f"{controller}: {fld} entries numbered {sorted(entries)}, need 1..N"
            )
        out[fld] = tuple(entries[i] for i in sorted(entries))
    return out
