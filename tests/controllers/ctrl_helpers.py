"""Shared helpers of the controller tests: fast scenarios and a closed-loop runner."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

import controllers
from masenv import scenarios
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore


def design_rate(name: str, horizon: float = 40.0, **comm: Any) -> Scenario:
    """Scenario ``name`` with one 2 ms plant step per env step (controller rate)."""
    scn = scenarios.get(name)
    scn = scn.replace(sim=dataclasses.replace(scn.sim, substeps=1, horizon=horizon))
    if comm:
        scn = scn.replace(comm=dataclasses.replace(scn.comm, **comm))
    return scn


@dataclass
class Trace:
    """Closed-loop record: time (K,), outputs (K, B, N), reference (K, B), more."""

    t: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    actions: np.ndarray
    x_max: np.ndarray  # (B, N) max |x| over the run
    q_hat_min: np.ndarray  # (B, N) min of q_hat / q0 (nan for non-ATCBAIC)
    q_hat_max: np.ndarray
    finite: bool
    diverged: np.ndarray
    controller: Any

    def rms(self, t_from: float) -> np.ndarray:
        """RMS tracking error (B, N) over t >= t_from."""
        w = self.t >= t_from - 1e-9
        err = self.y[w] - self.y_ref[w][:, :, None]
        return np.sqrt(np.mean(err**2, axis=0))


def closed_loop(
    scn: Scenario, name: str, seeds: list[int], seconds: float, **options: Any
) -> Trace:
    """Run controller ``name`` on ``scn`` for ``seconds`` over a batch of seeds."""
    ctx = controllers.ControlContext.from_scenario(scn)
    ctrl = controllers.make(name, ctx, **options)
    core = BatchedCore(scn, num_envs=len(seeds))
    obs = core.reset(seeds=seeds)
    ctrl.reset(len(seeds))
    steps = round(seconds / ctx.dt)
    b, n = len(seeds), scn.size
    t = np.zeros(steps)
    y = np.zeros((steps, b, n))
    y_ref = np.zeros((steps, b))
    acts = np.zeros((steps, b, n, ctx.action_dim))
    x_max = np.zeros((b, n))
    q_lo = np.full((b, n), np.inf)
    q_hi = np.full((b, n), -np.inf)
    finite = True
    is_atcbaic = isinstance(ctrl, controllers.Atcbaic)
    for k in range(steps):
        a = ctrl.act(obs)
        finite &= bool(np.isfinite(a).all())
        acts[k] = a
        obs, _, diverged = core.step(a)
        t[k] = core.t[0]
        y[k] = core.x[:, :, 0]
        y_ref[k] = core.reference()[0]
        x_max = np.maximum(x_max, np.abs(core.x).max(axis=2))
        if is_atcbaic:
            ratio = ctrl.view("q_hat")[:, :, 0] / ctrl.q0
            q_lo = np.minimum(q_lo, ratio)
            q_hi = np.maximum(q_hi, ratio)
            finite &= bool(np.isfinite(ctrl.state).all())
    return Trace(t, y, y_ref, acts, x_max, q_lo, q_hi, finite, diverged, ctrl)
