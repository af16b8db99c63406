"""The shared input checks of :mod:`masenv.simulator.validation`."""

from __future__ import annotations

import numpy as np
import pytest

from masenv.simulator import validation as V


@pytest.mark.parametrize(
    ("value", "pattern"),
    [
        (None, "None"),
        ("abc", "str"),
        (b"ab", "bytes"),
        (np.array([1 + 2j]), "complex"),
        (np.array([True]), "booleans"),
        (np.array(["a"]), "strings"),
        (np.ma.masked_array([1.0], mask=[True]), "masked"),
        (np.array([object()], dtype=object), "object"),
    ],
)
def test_real_array_refuses_non_real_values(value, pattern) -> None:
    with pytest.raises(TypeError, match=rf"act: .*{pattern}"):
        V.real_array(value, "act")


def test_real_array_converts_ints_floats_and_numeric_objects() -> None:
    assert V.real_array([1, 2], "a").dtype == np.float64
    assert V.real_array(np.float32(0.5), "a") == 0.5
    out = V.real_array(np.array([1, 2.5], dtype=object), "a")
    assert out.dtype == np.float64
    assert out.tolist() == [1.0, 2.5]


def test_check_action_array_shape_and_finiteness_name_the_place() -> None:
    good = np.arange(6, dtype=np.int32).reshape(2, 3, 1) / 10
    out = V.check_action_array(good.tolist(), (2, 3, 1))
    assert out.dtype == np.float64
    assert np.array_equal(out, good)
    with pytest.raises(ValueError, match=r"actions: expected shape \(4, 3, 1\)"):
        V.check_action_array(good, (4, 3, 1))
    bad = good.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 2\]: NaN or inf"):
        V.check_action_array(bad, (2, 3, 1))
    assert np.isnan(bad[1, 2, 0])  # the input is never modified


def test_clip_actions_clips_and_flags_rows_only_where_needed() -> None:
    arr = np.array([[0.5, 2.0], [-0.2, 0.1], [-3.0, 0.0]])
    out, flags = V.clip_actions(arr)
    assert flags.tolist() == [True, False, True]
    assert out.tolist() == [[0.5, 1.0], [-0.2, 0.1], [-1.0, 0.0]]
    assert arr[0, 1] == 2.0
    inside = np.zeros((2, 1))
    same, none = V.clip_actions(inside)
    assert same is inside
    assert not none.any()


@pytest.mark.parametrize("value", [True, 1.0, "3", None, np.float64(2.0)])
def test_check_int_refuses_non_integers(value) -> None:
    with pytest.raises(TypeError, match="n: expected an int"):
        V.check_int(value, "n")


def test_check_int_accepts_numpy_integers_and_0d_arrays_and_checks_range() -> None:
    assert V.check_int(np.int32(3), "n") == 3
    assert V.check_int(np.array(3), "n") == 3
    with pytest.raises(ValueError, match=r"n: must be in \[1, 10\], got 0"):
        V.check_int(0, "n", 1, 10)


def test_check_seed_range() -> None:
    assert V.check_seed(None) is None
    assert V.check_seed(np.uint64(7)) == 7
    assert V.check_seed(V.MAX_SEED) == V.MAX_SEED
    with pytest.raises(ValueError, match="seed"):
        V.check_seed(-1)
    with pytest.raises(ValueError, match="seed"):
        V.check_seed(2**64)


def test_check_seeds_checks_every_entry_first() -> None:
    assert V.check_seeds([7, None, np.int64(2)]) == [7, None, 2]
    assert V.check_seeds(np.array([3, 4])) == [3, 4]
    with pytest.raises(ValueError, match=r"seeds\[1\]"):
        V.check_seeds([7, -1])
    with pytest.raises(TypeError, match="seeds"):
        V.check_seeds(5)
