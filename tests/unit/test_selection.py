"""Model selection rule and validation log shared by the SB3 and RLlib paths."""

from __future__ import annotations

import math
from pathlib import Path

from train.learn.selection import is_better, write_eval_csv


def _res(rms: float, tv_ratio: float = 1.0) -> dict[str, float]:
    return {"rms_mean": rms, "u_tv_ratio": tv_ratio}


def test_nan_best_is_replaced() -> None:
    """Regression: the SB3 callback kept a first all-diverged (NaN) validation as
    ``best`` forever, because ``x < nan`` is always False."""
    diverged, good = _res(math.nan), _res(0.5)
    assert is_better(diverged, None, "best", 1.5)
    assert is_better(good, diverged, "best", 1.5)
    assert not is_better(diverged, good, "best", 1.5)


def test_lower_rms_wins_ties_keep_earlier_and_tv_gate() -> None:
    good, better = _res(0.5), _res(0.4, tv_ratio=2.0)
    assert is_better(better, good, "best", 1.5)
    assert not is_better(good, good, "best", 1.5)
    assert not is_better(better, good, "best-tv", 1.5)
    assert is_better(better, good, "best-tv", 2.0)


def test_eval_csv_pads_diverged_rows(tmp_path: Path) -> None:
    history = [
        {"timesteps": 0, "rms_mean": 0.25, "u_tv_mean": 2.0, "diverged": 0,
         "rms": [0.2, 0.3], "u_tv": [1.0, 3.0]},
        {"timesteps": 10, "rms_mean": math.nan, "u_tv_mean": math.nan,
         "diverged": 2, "rms": [], "u_tv": []},
    ]  # fmt: skip
    path = tmp_path / "eval.csv"
    write_eval_csv(path, history, ["a", "b"])
    lines = path.read_text().splitlines()
    assert lines[0] == "timesteps,rms_mean,u_tv_mean,diverged,rms_a,rms_b,u_tv_a,u_tv_b"
    assert lines[1] == "0,0.25,2.0,0,0.2,0.3,1.0,3.0"
    assert lines[2] == "10,nan,nan,2,nan,nan,nan,nan"
