"""Divergence (docs/model.md §6.4): flagged, frozen, everything stays finite."""

from __future__ import annotations

import numpy as np
import pytest

from masenv.simulator.core import BatchedCore
from tests.physics.conftest import fn, lin, make_agent, make_scenario, run_core

STEPS = 40


def _unstable(kind: str, bound: float):
    """x1' = b w + 50 x1 (exponential) or + 50 x1^2 (finite-time blow-up), x0 = 0.

    A stable second follower shares the env; it must not be flagged on its own.
    """
    term = lin(50.0, 1) if kind == "linear" else fn("square", 50.0, 1)
    bad = make_agent([[term]], x0=(0.0,), name="unstable")
    good = make_agent([[lin(-1.0, 1)], [lin(-1.0, 2)]], x0=(0.1, 0.0), name="stable")
    return make_scenario(
        [bad, good], dt=2e-3, substeps=10, horizon=10.0, state_bound=bound
    )


@pytest.mark.parametrize(
    ("kind", "bound"),
    [
        ("linear", 10.0),  # caught by |x| > state_bound after ~0.05 s
        ("square", 1e6),  # finite-time blow-up at the largest allowed state_bound
    ],
)
def test_unstable_agent_diverges_with_finite_outputs(kind: str, bound: float) -> None:
    """Env 0 is pushed (diverges); env 1 gets u = 0 and stays at the equilibrium 0."""
    scn = _unstable(kind, bound)
    acts = np.zeros((STEPS, 2, scn.size, 1))
    acts[:, 0, 0, 0] = 0.5
    core = BatchedCore(scn, 2)
    trace = run_core(scn, acts, seeds=[0, 1], core=core)
    assert core.diverged.tolist() == [True, False]
    first = int(np.argmax(trace.diverged[:, 0]))
    assert trace.diverged[first:, 0].all()
    assert not trace.diverged[:first, 0].any()
    for name in ("x", "obs", "rew", "w", "y_meas"):
        assert np.all(np.isfinite(getattr(trace, name))), name
    assert np.all(np.abs(trace.x) <= bound)
    # frozen after divergence: state, time and observations no longer change
    assert np.array_equal(
        trace.x[first + 1 :, 0],
        np.broadcast_to(trace.x[first + 1, 0], trace.x[first + 1 :, 0].shape),
    )
    assert np.all(trace.t[first + 1 :, 0] == trace.t[first + 1, 0])
    assert np.array_equal(
        trace.obs[first + 1 :, 0],
        np.broadcast_to(trace.obs[first + 1, 0], trace.obs[first + 1 :, 0].shape),
    )
    # the undisturbed env is untouched: its unstable agent sits exactly at 0
    assert np.all(trace.x[:, 1, 0, 0] == 0.0)
    assert trace.t[-1, 1] == pytest.approx(STEPS * scn.sim.env_dt)
