"""The one ``--set KEY=VALUE`` grammar of ``masenv bench``, ``sweep`` and ``train``.

A value is read the same way by every command (:func:`parse_value`):

* JSON literals: numbers (``0.02``, ``-1e-4``), ``true`` / ``false``, ``null``,
  ``"text"``, arrays ``[1, 2]`` and objects ``{"backlash_compensation": false}``;
* tuples ``(8, 8, 4, 2)`` (a bare ``8,8,4,2`` is the same tuple) and single-quoted
  strings ``'measured'``;
* anything else is the text itself: ``measured``, ``pid``, ``best-tv``.

Sets (``{1, 2}``), object keys that are lists or objects, integers beyond the
float range and the value lists of a sweep (below) are errors naming the key.

Booleans are spelled one way, ``true`` / ``false`` (and none is ``null``): the
Python spellings ``True``, ``False`` and ``None`` are refused with an error that
names the key, anywhere in a value, rather than read as the text ``"True"`` by one
command and as a boolean by another. An empty value and unbalanced brackets or
quotes are errors too. Every error is an
:class:`~masenv.simulator.validation.OptionError` of option ``--set`` whose
message starts with ``--set KEY``.

``masenv sweep`` reads a comma list of such values per key (:func:`parse_values`;
commas inside brackets or quotes do not split), plus ``linspace(lo, hi, n)``,
``geomspace(lo, hi, n)`` and ``range([start,] stop[, step])``.
"""

from __future__ import annotations

import ast
import itertools
import math
import re
import sys
from typing import Any

import numpy as np

from masenv.simulator.validation import OptionError, check_int

__all__ = [
    "FALSE",
    "MAX_AXIS_VALUES",
    "NULL",
    "OPTION",
    "RANGE_DIGITS",
    "TRUE",
    "controller_field",
    "format_value",
    "parse_value",
    "parse_values",
    "split_assignment",
]

#: The command-line option every error names.
OPTION = "--set"
#: The spellings of true, false and none.
TRUE, FALSE, NULL = "true", "false", "null"
_NAMES = {TRUE: True, FALSE: False, NULL: None}
#: Python spellings refused with a hint (name -> the accepted spelling).
_REFUSED = {"True": TRUE, "False": FALSE, "None": NULL}
#: Most values of one ``--set`` axis of a sweep.
MAX_AXIS_VALUES = 1_000
#: Significant digits kept of ``linspace`` / ``geomspace`` values (drops the
#: binary noise: ``linspace(0.01, 0.05, 5)`` gives 0.03, not 0.030000000000000002).
RANGE_DIGITS = 12

_RANGE = re.compile(r"(linspace|geomspace|range)\s*\((.*)\)", re.DOTALL)
_PARSE_ERRORS = (SyntaxError, ValueError, MemoryError, RecursionError)


def _error(where: str, message: str) -> OptionError:
    return OptionError(f"{where}: {message}", OPTION)


def split_assignment(item: str, form: str = "KEY=VALUE") -> tuple[str, str]:
    """``"ppo.gamma=0.97"`` -> ``("ppo.gamma", "0.97")`` (key stripped).

    Raises
    ------
    OptionError
        Without ``=`` or with an empty key (the message shows ``form``).
    """
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise _error(OPTION, f"expected {form}, got {item!r}")
    return key, text


def controller_field(
    key: str, item: str, form: str = "NAME.FIELD=VALUE"
) -> tuple[str, str]:
    """Split a bench / sweep key ``NAME.FIELD`` at its last dot.

    Raises
    ------
    OptionError
        If the name or the field is missing (the message shows ``form``).
    """
    name, dot, fld = key.rpartition(".")
    if not dot or not name or not fld:
        raise _error(OPTION, f"expected {form}, got {item!r}")
    return name, fld


def _check_balanced(text: str, where: str) -> list[int]:
    """Positions of the top-level commas; raises on unbalanced brackets/quotes."""
    commas: list[int] = []
    depth, quote = 0, ""
    for k, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
            if depth < 0:
                raise _error(where, f"unbalanced {ch!r} in {text!r}")
        elif ch == "," and depth == 0:
            commas.append(k)
    if depth or quote:
        raise _error(where, f"unbalanced brackets or quotes in {text!r}")
    return commas


class _NotLiteral(Exception):
    """The text is not a literal of the grammar: it stands for itself."""


def _literal(node: ast.AST, where: str) -> Any:
    """The value of a literal node; refused Python spellings raise OptionError."""
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or value is None:
            spelled = repr(value)
            raise _error(
                where,
                f"write {_REFUSED[spelled]}, not {spelled} (booleans are true / "
                "false, none is null)",
            )
        if isinstance(value, int) and abs(value) > sys.float_info.max:
            raise _error(where, f"{value} is beyond the float range")
        if isinstance(value, (int, float, str)):
            return value
        raise _NotLiteral
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        number = node.operand.value if isinstance(node.operand, ast.Constant) else None
        if isinstance(number, (int, float)) and not isinstance(number, bool):
            number = _literal(node.operand, where)  # the range check
            return -number if isinstance(node.op, ast.USub) else +number
        raise _NotLiteral
    if isinstance(node, ast.Tuple):
        return tuple(_literal(e, where) for e in node.elts)
    if isinstance(node, ast.List):
        return [_literal(e, where) for e in node.elts]
    if isinstance(node, ast.Dict):
        out = {}
        for k, v in zip(node.keys, node.values, strict=True):
            if k is None:  # a ``**mapping`` entry
                raise _NotLiteral
            key = _literal(k, where)
            try:
                hash(key)
            except TypeError:
                raise _error(
                    where,
                    f"an object key must be a number, a string or a tuple of them, "
                    f"not {format_value(key)}",
                ) from None
            out[key] = _literal(v, where)
        return out
    if isinstance(node, ast.Set):
        raise _error(
            where,
            "{...} without KEY: VALUE pairs is a set, not a value: write a list "
            "[...], a tuple (...) or an object {KEY: VALUE}",
        )
    raise _NotLiteral


def parse_value(text: str, key: str = "") -> Any:
    """One ``--set`` value (module docstring: the grammar).

    Parameters
    ----------
    text : str
        The text after ``=``.
    key : str, optional
        The key, named by every error.

    Raises
    ------
    OptionError
        For an empty value, unbalanced brackets or quotes, a Python spelling
        of true, false or none, a set ``{1, 2}``, an object key that is a list
        or an object, an integer beyond the float range, or a value list
        ``linspace(...)`` / ``geomspace(...)`` / ``range(...)`` (which only
        :func:`parse_values` reads) (option ``--set``, message ``--set KEY: ...``).
    """
    where = f"{OPTION} {key}" if key else OPTION
    raw = text.strip()
    if not raw:
        raise _error(where, "empty value")
    _check_balanced(raw, where)
    if _RANGE.fullmatch(raw):
        raise _error(
            where,
            f"{raw} lists values, which only masenv sweep reads; give one value",
        )
    try:
        tree = ast.parse(raw, mode="eval")
    except _PARSE_ERRORS:
        return raw
    try:
        return _literal(tree.body, where)
    except _NotLiteral:
        return raw
    except RecursionError:
        return raw


def format_value(value: Any) -> str:
    """The ``--set`` text of a value: :func:`parse_value` of it gives it back.

    Raises
    ------
    TypeError
        For a value the grammar cannot spell (a set, an object).
    """
    if isinstance(value, bool) or value is None:
        return {True: TRUE, False: FALSE, None: NULL}[value]
    if isinstance(value, (int, float, str)):
        return repr(value)
    if isinstance(value, tuple):
        inner = ", ".join(format_value(v) for v in value)
        return f"({inner},)" if len(value) == 1 else f"({inner})"
    if isinstance(value, list):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        items = (f"{format_value(k)}: {format_value(v)}" for k, v in value.items())
        return "{" + ", ".join(items) + "}"
    raise TypeError(f"--set cannot spell a {type(value).__name__}: {value!r}")


# ------------------------------------------------------------ sweep value lists
def _range_args(kind: str, text: str, where: str) -> tuple[Any, ...]:
    try:
        args = ast.literal_eval(f"({text},)") if text.strip() else ()
    except _PARSE_ERRORS:
        args = None
    if not isinstance(args, tuple) or not all(
        isinstance(a, (int, float)) and not isinstance(a, bool) for a in args
    ):
        raise _error(where, f"{kind}(...) takes numbers only, got {kind}({text})")
    return args


def _count(value: Any, where: str) -> int:
    try:
        return int(
            check_int(value, f"{where}: the number of values", 1, MAX_AXIS_VALUES)
        )
    except (TypeError, ValueError) as exc:
        raise OptionError(str(exc), OPTION) from None


def _expand(kind: str, text: str, where: str) -> list[Any]:
    """The values of ``linspace(lo, hi, n)``, ``geomspace(lo, hi, n)`` or
    ``range([start,] stop[, step])``."""
    args = _range_args(kind, text, where)
    if kind == "range":
        if not 1 <= len(args) <= 3 or not all(isinstance(a, int) for a in args):
            raise _error(where, f"range takes 1 to 3 integers, got range({text})")
        if len(args) == 3 and args[2] == 0:
            raise _error(where, "range step must not be 0")
        values = range(*args)
        try:
            many = f"{len(values)}"
        except OverflowError:  # more values than a C integer counts
            many = f"more than {MAX_AXIS_VALUES}"
        if not values or not many.isdigit() or int(many) > MAX_AXIS_VALUES:
            raise _error(
                where, f"range({text}) has {many} values; need 1..{MAX_AXIS_VALUES}"
            )
        return list(values)
    if len(args) != 3:
        raise _error(where, f"{kind} takes (lo, hi, n), got {kind}({text})")
    lo, hi, n = args
    try:
        finite = math.isfinite(lo) and math.isfinite(hi)
    except OverflowError:  # an integer beyond the largest float
        finite = False
    if not finite:
        raise _error(where, f"{kind} bounds must be finite")
    num = _count(n, where)
    if kind == "geomspace" and (lo == 0 or hi == 0 or (lo > 0) != (hi > 0)):
        raise _error(
            where,
            f"geomspace bounds must be non-zero and of one sign, got {lo!r}, {hi!r}",
        )
    grid = np.linspace(lo, hi, num) if kind == "linspace" else np.geomspace(lo, hi, num)
    return [float(f"{v:.{RANGE_DIGITS}g}") for v in grid.tolist()]


def _value_key(value: Any) -> tuple[str, Any]:
    """Equal keys for values that configure a controller alike (1 and 1.0)."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, (int, float)):
        return ("number", float(value))
    return (type(value).__name__, repr(value))


def parse_values(text: str, where: str = OPTION) -> tuple[Any, ...]:
    """The values of one sweep axis: a comma list of :func:`parse_value` values
    and ranges.

    Parameters
    ----------
    text : str
        The text after ``=``.
    where : str, optional
        Prefix of every error message (``--set NAME.FIELD``).

    Raises
    ------
    OptionError
        For an empty list or value, unbalanced brackets, a bad range, more than
        :data:`MAX_AXIS_VALUES` values, a value listed twice, or a refused
        spelling (option ``--set``).
    """
    key = where[len(OPTION) :].strip() if where.startswith(OPTION) else where
    commas = _check_balanced(text, where)
    bounds = [-1, *commas, len(text)]
    values: list[Any] = []
    for a, b in itertools.pairwise(bounds):
        item = text[a + 1 : b].strip()
        if not item:
            raise _error(where, f"empty value in {text!r}")
        match = _RANGE.fullmatch(item)
        if match:
            values.extend(_expand(match.group(1), match.group(2), where))
        else:
            values.append(parse_value(item, key))
        if len(values) > MAX_AXIS_VALUES:
            raise _error(where, f"more than {MAX_AXIS_VALUES} values")
    keys = [_value_key(v) for v in values]
    if len(set(keys)) != len(keys):
        dup = next(v for v, k in zip(values, keys, strict=True) if keys.count(k) > 1)
        raise _error(where, f"value {dup!r} listed twice")
    return tuple(values)
