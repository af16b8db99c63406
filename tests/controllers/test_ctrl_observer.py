"""The NN observer's error converges on a known linear plant (method-spec 4.3).

Chain of n integrators with the exactly known input gain b, an ideal actuator and
adaptation switched off: the observer error then obeys
``e' = (A - k c^T) e`` with all poles at ``-omega_o``, so it must decay like
``t^(n-1) exp(-omega_o t)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import Atcbaic, AtcbaicParams, ControlContext
from masenv.config import ActuatorConfig, NominalAgent
from masenv.obs import ObsLayout

DT = 2e-3


def _zoh(n: int, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of x_i' = x_{i+1}, x_n' = b u (nilpotent A)."""
    A = np.diag(np.ones(n - 1), 1)
    phi = np.zeros((n, n))
    gamma = np.zeros(n)
    Ak = np.eye(n)
    e_n = np.zeros(n)
    e_n[-1] = b
    for k in range(n + 1):
        phi += Ak * DT**k / math.factorial(k)
        gamma += Ak @ e_n * DT ** (k + 1) / math.factorial(k + 1)
        Ak = Ak @ A
    return phi, gamma


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_observer_error_converges(n: int) -> None:
    b = 3.0
    layout = ObsLayout(max_in_degree=0, message_dim=0)
    ctx = ControlContext(
        nominal=(NominalAgent(kind="ugv", order=n, gain=b, actuator=ActuatorConfig(kind="none")),),
        layout=layout,
        dt=DT,
        u_max=1e9,  # never saturate: the observer's input model b u = u_rho holds
        message_dim=0,
        message_scale=5.0,
    )
    params = AtcbaicParams(lr=0.0, lr_L=0.0, lr_rho=0.0, observer_init="measured")
    ctrl = Atcbaic(ctx, params)
    ctrl.reset(1)
    phi, gamma = _zoh(n, b)
    x = np.zeros(n)
    x[0] = 0.5
    if n > 1:
        x[1] = 0.3  # unknown initial velocity: x_hat_2(0) = 0
    steps = int(2.5 / DT)
    err = np.zeros((steps, n))
    obs = np.zeros((1, 1, layout.size))
    for k in range(steps):
        t = k * DT
        obs[0, 0, layout.Y] = x[0]
        obs[0, 0, layout.LEADER_WEIGHT] = 1.0
        obs[0, 0, layout.Y_REF] = math.sin(t)
        obs[0, 0, layout.YD_REF] = math.cos(t)
        u = ctrl.act(obs)[0, 0, 0] * ctx.u_max
        x = phi @ x + gamma * u
        err[k] = x - ctrl.view("x_hat")[0, 0, :n]  # both at t + dt
    e = np.abs(err).max(axis=1)
    t = DT * np.arange(1, steps + 1)
    w = 10.0
    early = e[t < 0.3].max()
    assert early > 1e-3  # there was an error to remove
    # decays at least like the (s + 10)^n envelope, up to Euler/ZOH mismatch
    late = e[t > 2.0].max()
    envelope = (1 + w * 2.0) ** (n - 1) * math.exp(-w * 2.0)
    assert late < 50 * envelope * max(early, 1.0)
    assert late < 1e-3 * early
    assert e[-1] < 1e-5
