"""Numbers, flags and option errors of the config-field validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from masenv.simulator import validation as V


@pytest.mark.parametrize(
    "value", [1, 2.5, np.float32(0.25), np.float64(-3.0), np.int64(7), np.array(1.5)]
)
def test_check_real_accepts_python_and_numpy_numbers(value: object) -> None:
    out = V.check_real(value, "F.x")
    assert type(out) is float
    assert out == float(np.asarray(value))


@pytest.mark.parametrize(
    ("value", "pattern"),
    [
        (True, "expected a number, got bool"),
        (np.bool_(False), "expected a number, got bool"),
        ("1.0", "expected a number, got str"),
        (None, "expected a number, got NoneType"),
        ([1.0], "expected a number, got list"),
        (1 + 2j, "expected a number, got complex"),
        (np.array([1.0]), "expected a number, got ndarray"),
    ],
)
def test_check_real_refuses_non_numbers(value: object, pattern: str) -> None:
    with pytest.raises(TypeError, match=f"^F\\.x: {pattern}"):
        V.check_real(value, "F.x")


def test_check_real_ranges_and_messages() -> None:
    assert V.check_real(0.0, "F.x", 0.0, 1.0) == 0.0
    with pytest.raises(ValueError, match=r"^F\.x: must be in \(0, 1\] s, got 0\.0$"):
        V.check_real(0.0, "F.x", 0.0, 1.0, lo_open=True, unit="s")
    with pytest.raises(ValueError, match=r"must be in \[0, 1\), got 1\.0"):
        V.check_real(1.0, "F.x", 0.0, 1.0, hi_open=True)
    with pytest.raises(ValueError, match=r"must be in \(-inf, 5\]"):
        V.check_real(6, "F.x", None, 5.0)
    for bad in (math.nan, math.inf, -math.inf, 1e309):
        with pytest.raises(ValueError, match="must be finite"):
            V.check_real(bad, "F.x")
    with pytest.raises(ValueError, match=r"^F\.x: must be finite, got an int of 1329"):
        V.check_real(10**400, "F.x")  # float() would raise OverflowError


def test_check_bool() -> None:
    assert V.check_bool(np.bool_(True), "F.flag") is True
    for bad in ("", 0, 1, None, "true"):
        with pytest.raises(TypeError, match=r"^F\.flag: expected true or false"):
            V.check_bool(bad, "F.flag")


def test_option_error_line_names_the_option_once() -> None:
    assert V.OptionError("bad value", "--seeds").line() == "--seeds: bad value"
    assert V.OptionError("--seeds: bad", "--seeds").line() == "--seeds: bad"
    assert isinstance(V.OptionError("x", "--out"), ValueError)
