"""Golden benchmark metrics: regressions in any controller or the plant show here.

Regenerate only on purpose, after checking that a change of the numbers is intended:
``masenv bench --write-golden``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from train.bench import golden as bench_golden
from train.bench import settings as bench_settings

# Same code on the same kind of machine reproduces the trajectories bit for bit; the
# tolerance only absorbs libm differences between CPUs (sin/exp last-bit rounding
# amplified over 5000 adaptive-control ticks).
RTOL = 1e-6
ATOL = 1e-9


@pytest.fixture(scope="module")
def golden() -> dict:
    if not bench_golden.GOLDEN_PATH.exists():
        pytest.fail(
            f"{bench_golden.GOLDEN_PATH} is missing: run masenv bench --write-golden"
        )
    return json.loads(bench_golden.GOLDEN_PATH.read_text())


@pytest.fixture(scope="module")
def fresh() -> dict:
    return bench_golden.golden_document()


def test_golden_settings_match(golden: dict, fresh: dict) -> None:
    assert fresh["settings"] == golden["settings"]
    assert set(fresh["controllers"]) == set(golden["controllers"])


@pytest.mark.parametrize("name", bench_settings.DEFAULT_CONTROLLERS)
def test_golden_metrics(golden: dict, fresh: dict, name: str) -> None:
    for agent, mets in golden["controllers"][name].items():
        for metric, values in mets.items():
            got = fresh["controllers"][name][agent][metric]
            np.testing.assert_allclose(
                got, values, rtol=RTOL, atol=ATOL, err_msg=f"{name}/{agent}/{metric}"
            )
