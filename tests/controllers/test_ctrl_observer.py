"""The NN observer's error converges on a known linear plant (docs/model.md §8.6).

Chain of n integrators with the exactly known input gain b, an ideal actuator and
adaptation switched off, discretised like the controller (forward Euler at the
controller period). The observer models the channel as b w = u_rho, which is exact
here (q_hat = q0 = 1/b, no saturation), so the error e = x - x_hat obeys exactly

    e(k+1) = (I + dt (A - k c^T)) e(k),

whose eigenvalues are all 1 - dt omega_o: the error decays to zero whatever the
control does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import Atcbaic, AtcbaicParams, ControlContext
from masenv.simulator.config import ActuatorConfig, NominalAgent
from masenv.simulator.layout import ObsLayout

DT = 2e-3


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_observer_error_converges(n: int) -> None:
    b = 3.0
    layout = ObsLayout(max_in_degree=0, message_dim=0)
    nominal = NominalAgent(
        kind="ugv", order=n, gain=b, actuator=ActuatorConfig(kind="none")
    )
    ctx = ControlContext(
        nominal=(nominal,),
        layout=layout,
        dt=DT,
        u_max=1e12,  # never saturate: b u = u_rho holds exactly
        message_dim=0,
        message_scale=5.0,
    )
    params = AtcbaicParams(lr=0.0, lr_L=0.0, lr_rho=0.0, observer_init="zero")
    ctrl = Atcbaic(ctx, params)
    ctrl.reset(1)
    A = np.diag(np.ones(n - 1), 1)
    k_gain = np.array(params.observer_gains(n))
    c_out = np.eye(n)[0]
    M = np.eye(n) + DT * (A - np.outer(k_gain, c_out))
    x = np.zeros(n)
    x[0] = 0.5  # x_hat(0) = 0: initial error in y
    if n > 1:
        x[1] = 0.3  # and in the unmeasured velocity
    e_pred = x.copy()
    steps = int(2.5 / DT)
    err = np.zeros((steps, n))
    pred = np.zeros((steps, n))
    obs = np.zeros((1, 1, layout.size))
    for k in range(steps):
        t = k * DT
        obs[0, 0, layout.Y] = x[0]
        obs[0, 0, layout.LEADER_WEIGHT] = 1.0
        obs[0, 0, layout.Y_REF] = math.sin(t)
        obs[0, 0, layout.YD_REF] = math.cos(t)
        u = ctrl.act(obs)[0, 0, 0] * ctx.u_max
        x = x + DT * (A @ x + np.eye(n)[-1] * b * u)  # forward Euler plant
        err[k] = x - ctrl.view("x_hat")[0, 0, :n]
        e_pred = M @ e_pred
        pred[k] = e_pred
    scale = np.abs(pred).max(axis=0)
    np.testing.assert_allclose(err, pred, atol=1e-7 * scale.max())
    # and the recursion converges: spectral radius 1 - dt omega_o
    assert np.abs(err[-1]).max() < 1e-4 * np.abs(err[:50]).max()
