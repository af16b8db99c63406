"""Closed-loop behaviour of ATCBAIC and the baselines on the simulator core.

Short tests run a few simulated seconds over a batch of 3 seeds; the full-horizon
versions run the 40 s episode (about a second each). The controllers run at their
design rate (``sim.substeps = 1``: one 2 ms plant step per controller tick).
"""

from __future__ import annotations

import numpy as np
import pytest
from ctrl_helpers import Trace, closed_loop, design_rate

import controllers
from masenv.simulator.core import BatchedCore

SEEDS = [0, 1, 2]
BOUNDED_SCENARIOS = ["default", "no-delay", "pi-actuator", "comm-delay"]
#: Generous state bound for "bounded" (outputs track a 1 m sine).
STATE_BOUND = 50.0


def _assert_healthy(tr: Trace) -> None:
    assert tr.finite, "non-finite action or controller state"
    assert not tr.diverged.any()
    assert np.all(np.abs(tr.actions) <= 1.0)
    assert tr.x_max.max() < STATE_BOUND
    if np.isfinite(tr.q_hat_min).all():  # ATCBAIC family: q_hat in [q0/3, 3 q0]
        assert tr.q_hat_min.min() >= 1.0 / 3.0 - 1e-12
        assert tr.q_hat_max.max() <= 3.0 + 1e-12


@pytest.mark.parametrize("scenario", BOUNDED_SCENARIOS)
def test_atcbaic_bounded_fast(scenario: str) -> None:
    tr = closed_loop(design_rate(scenario, horizon=3.0), "atcbaic", SEEDS, 3.0)
    _assert_healthy(tr)


@pytest.mark.parametrize("scenario", BOUNDED_SCENARIOS)
def test_atcbaic_bounded_full_horizon(scenario: str) -> None:
    scn = design_rate(scenario)
    tr = closed_loop(scn, "atcbaic", SEEDS, scn.sim.horizon)
    _assert_healthy(tr)
    assert tr.rms(scn.sim.horizon / 2).max() < 0.15  # comm-delay: ~0.1 m at worst


def test_atcbaic_default_steady_rms_below_3cm() -> None:
    """Requirement: RMS of every agent over the second half of 40 s below 3 cm."""
    scn = design_rate("default")
    tr = closed_loop(scn, "atcbaic", [0], scn.sim.horizon)
    _assert_healthy(tr)
    rms = tr.rms(scn.sim.horizon / 2)[0]
    assert np.all(rms < 0.03), rms
    # and near the docs/model.md §12 prototype (2.5, 11.7, 21.5, 16.7, 16.0 mm)
    assert rms[0] < 0.006
    assert np.all(rms[1:] < 0.03)


@pytest.mark.parametrize("name", controllers.names())
def test_every_controller_runs(name: str) -> None:
    tr = closed_loop(design_rate("default", horizon=2.0), name, SEEDS, 2.0)
    assert tr.finite
    assert np.all(np.abs(tr.actions) <= 1.0)
    assert tr.actions.shape == (1000, 3, 5, 1)


@pytest.mark.parametrize("name", ["pid", "lk", "atcbaic-nocomp"])
def test_baselines_bounded_on_pi_actuator(name: str) -> None:
    tr = closed_loop(design_rate("pi-actuator", horizon=2.0), name, SEEDS, 2.0)
    _assert_healthy(tr)


def test_broadcast_mode_closed_loop() -> None:
    scn = design_rate("default", horizon=3.0, message_dim=2)
    tr = closed_loop(scn, "atcbaic", SEEDS, 3.0, neighbour="broadcast")
    _assert_healthy(tr)
    # the messages carry y_hat and its rate: y_hat / scale tracks y / scale
    msg = tr.actions[-1, :, :, 1] * scn.comm.message_scale
    np.testing.assert_allclose(msg, tr.y[-1], atol=0.05)


def test_broadcast_beats_nn_on_default() -> None:
    """docs/model.md §12: exact neighbour velocities track better than the grid NN."""
    scn = design_rate("default", message_dim=2)
    nn = closed_loop(scn, "atcbaic", [0], scn.sim.horizon)
    bc = closed_loop(scn, "atcbaic", [0], scn.sim.horizon, neighbour="broadcast")
    half = scn.sim.horizon / 2
    assert bc.rms(half)[0, 1:].mean() < 0.6 * nn.rms(half)[0, 1:].mean()


def test_compensation_beats_no_compensation_on_default() -> None:
    scn = design_rate("default")
    seeds = [0]
    half = scn.sim.horizon / 2
    comp = closed_loop(scn, "atcbaic", seeds, scn.sim.horizon).rms(half)
    nocomp = closed_loop(scn, "atcbaic-nocomp", seeds, scn.sim.horizon).rms(half)
    assert np.all(comp < nocomp)


def test_pid_is_much_worse_than_atcbaic() -> None:
    scn = design_rate("default")
    half = scn.sim.horizon / 2
    atc = closed_loop(scn, "atcbaic", [0], scn.sim.horizon).rms(half)
    pid = closed_loop(scn, "pid", [0], scn.sim.horizon).rms(half)
    assert np.all(atc < 0.5 * pid)


def test_atcbaic_q_hat_moves_with_its_adaptation_drive_in_closed_loop() -> None:
    """(T1.16) in the loop: q_hat rises where -eta_n u_rho > 0 and falls where < 0.

    Counted on the ticks where q_hat is off its projection bounds and the drive
    dominates the leakage to q0 tenfold; a flipped law moves it the other way.
    """
    scn = design_rate("default", horizon=3.0)
    ctx = controllers.ControlContext.from_scenario(scn)
    ctrl = controllers.make("atcbaic", ctx)
    params = ctrl.params
    core = BatchedCore(scn, num_envs=len(SEEDS))
    obs = core.reset(seeds=SEEDS)
    ctrl.reset(len(SEEDS))
    last = np.array([nom.order - 1 for nom in ctx.nominal])
    q0 = ctrl.q0
    lo, hi = params.q_hat_lower * q0, params.q_hat_upper * q0
    agree = disagree = 0
    for _ in range(round(3.0 / ctx.dt)):
        q_before = ctrl.view("q_hat")[:, :, 0].copy()
        a = ctrl.act(obs)
        q_after = ctrl.view("q_hat")[:, :, 0]
        eta_n = np.take_along_axis(ctrl.view("eta"), last[None, :, None], 2)[..., 0]
        drive = -eta_n * ctrl.signal("u_rho")
        leak = params.sigma_rho * (q_before - q0)
        inside = (q_before > lo) & (q_before < hi) & (q_after > lo) & (q_after < hi)
        clear = inside & (np.abs(drive) > 10.0 * np.abs(leak))
        moved = np.sign(q_after - q_before)
        agree += int(np.sum(clear & (moved == np.sign(drive))))
        disagree += int(np.sum(clear & (moved == -np.sign(drive))))
        obs, _, _ = core.step(a)
    assert agree > 1000  # the loop really adapts q_hat
    assert disagree == 0
