"""The identified actuator inverse of the learner view.

Differential test against the scalar backlash inverse of the controllers
(:func:`controllers.inverse.backlash_inverse_step`) driven by hand, per env and
agent, with resets restarting only the reset envs; the learner view refuses the
option on a stepper that would not apply it; the PD law that the PID baseline
runs, acting through the view, tracks as the PID does (closed-loop bound).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import short_scenario

from agents.actuator_inverse import InverseStepper
from agents.learned_rollout import learner_view
from controllers.inverse import EPS_INV, backlash_inverse_step
from masenv.clients.learner_view import LearnerOptions, LearnerStepper
from masenv.simulator.actuators import backlash_step
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import reference


class _Recorder:
    """A stand-in core that records the actions it receives."""

    def __init__(self, core: BatchedCore) -> None:
        self.core = core
        self.seen: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(self.core, name)

    def step(self, actions):
        self.seen.append(np.array(actions))
        return self.core.step(actions)


def test_commands_equal_the_scalar_backlash_inverse_per_agent() -> None:
    scn = short_scenario("default", 2.0)
    rec = _Recorder(BatchedCore(scn, 2))
    inv = InverseStepper(rec)
    inv.reset([0, 1])
    rng = np.random.default_rng(5)
    u_max = scn.sim.u_max
    ud = np.cumsum(rng.normal(0.0, 0.3, (12, 2, scn.size)), axis=0)
    w_hat = np.zeros((2, scn.size))
    u_prev = np.zeros((2, scn.size))
    for k in range(ud.shape[0]):
        if k == 6:  # reset env 1 only: its compensator restarts, env 0 keeps its own
            inv.reset([3], envs=[1])
            w_hat[1], u_prev[1] = 0.0, 0.0
        act = np.zeros((2, scn.size, rec.core.action_dim))
        act[..., 0] = ud[k] / u_max
        inv.step(act)
        for b in range(2):
            for j, nom in enumerate(scn.nominal):
                a = nom.actuator
                u, _ = backlash_inverse_step(
                    ud[k, b, j],
                    w_hat[b, j],
                    u_prev[b, j],
                    a.slope,
                    a.gap_right,
                    a.gap_left,
                    EPS_INV,
                )
                u = min(max(u, -u_max), u_max)
                w_hat[b, j] = backlash_step(
                    w_hat[b, j], u, a.slope, a.gap_right, a.gap_left
                )
                u_prev[b, j] = u
        np.testing.assert_allclose(rec.seen[-1][..., 0] * u_max, u_prev, atol=1e-12)
    # the inverse adds the identified gap: commands differ from u_d where it moves
    assert np.abs(rec.seen[-1][..., 0] * u_max - ud[-1]).max() > 0.1


def test_learner_view_refuses_the_inverse_on_a_plain_core() -> None:
    scn = short_scenario("default", 1.0)
    with pytest.raises(ValueError, match="actuator_inverse"):
        LearnerStepper(BatchedCore(scn, 1), LearnerOptions(actuator_inverse=True))
    with pytest.raises(ValueError, match=r"LearnerOptions\.actuator_inverse"):
        LearnerOptions(actuator_inverse=1)


def test_pid_law_through_the_view_tracks_like_the_pid_baseline() -> None:
    # Kp e + Kd de/dt of docs/model.md §9.4 on the view's xi and xi_rate features:
    # with the inverse the closed loop tracks to ~0.1 m, without it about twice worse
    scn = short_scenario("default", 20.0, x0_std=0.05)
    kp = np.array([8.0, 8.0, 4.0, 4.0, 4.0])
    kd = np.array([4.0, 4.0, 3.0, 3.0, 3.0])
    rms = {}
    for inverse in (True, False):
        opts = LearnerOptions(
            command_scale=2.0, features=("xi", "xi_rate"), actuator_inverse=inverse
        )
        view = learner_view(BatchedCore(scn, 2), opts)
        obs = view.reset([100, 101])
        ent = {e.name: e.start for e in view.entries()}
        err = []
        for _ in range(view.max_steps):
            u = -(kp * obs[..., ent["xi"]] + kd * obs[..., ent["xi_rate"]])
            act = np.zeros((2, scn.size, view.action_dim))
            act[..., 0] = np.clip(u / 2.0, -1.0, 1.0)
            obs, _, div = view.step(act)
            assert not np.any(div)
            y_r, _, _ = reference(scn.leader, view.stepper.t)
            err.append(view.stepper.x[:, :, 0] - y_r[:, None])
        e = np.array(err[len(err) // 2 :])
        rms[inverse] = np.sqrt((e**2).mean(axis=(0, 1)))
    assert np.all(rms[True] < 0.2)
    assert np.all(rms[True] < 0.8 * rms[False])
