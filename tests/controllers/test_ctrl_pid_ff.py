"""The consensus PID with feed-forward against a plain-numpy reference, and closed loop.

The reference re-derives every signal from the module's equations in float64
numpy (filtered received rates, v*, a*, the PID terms, the feed-forward) on a
non-symmetric 4-agent graph with time-varying observations, independent of the
kernel's packed layout.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import controllers
from controllers import ControlContext
from controllers.pid_ff import PidFf, PidFfParams
from masenv.simulator.config import ActuatorConfig, NominalAgent
from masenv.simulator.layout import ObsLayout
from tests.controllers.ctrl_helpers import closed_loop, design_rate

DT = 2e-3
U_MAX = 50.0
#: receives-from lists and weights a_jk, pinning b_j of a non-symmetric graph
RECEIVES = {0: [], 1: [0], 2: [1, 3], 3: [0, 2]}
WEIGHTS = {(1, 0): 1.0, (2, 1): 0.7, (2, 3): 1.3, (3, 0): 1.0, (3, 2): 2.0}
PINNED = {0: 1.0, 3: 0.5}
ORDERS = (2, 3, 2, 1)
GAINS = (1.5, 4.0, 0.8, 2.0)
RTOL, ATOL = 1e-9, 1e-9


def _context() -> ControlContext:
    act = ActuatorConfig(kind="none")
    nominal = tuple(
        NominalAgent(kind="ugv", order=n, gain=g, actuator=act)
        for n, g in zip(ORDERS, GAINS, strict=True)
    )
    return ControlContext(
        nominal=nominal,
        layout=ObsLayout(max_in_degree=2, message_dim=0),
        dt=DT,
        u_max=U_MAX,
        message_dim=0,
        message_scale=1.0,
    )


def _signals(t: float) -> tuple[np.ndarray, float, float]:
    """Outputs of the 4 agents, leader output and velocity at time t."""
    y = np.array([np.sin(1.3 * t), 0.4 * np.cos(0.7 * t), t * t, 0.2 - t])
    return y, math.sin(0.5 * t), 0.5 * math.cos(0.5 * t)


def _obs(layout: ObsLayout, y: np.ndarray, y_r: float, yd_r: float) -> np.ndarray:
    o = np.zeros((1, y.size, layout.size), dtype=np.float32)
    for j in range(y.size):
        o[0, j, layout.Y] = y[j]
        if j in PINNED:
            o[0, j, layout.LEADER_WEIGHT] = PINNED[j]
            o[0, j, layout.Y_REF] = y_r
            o[0, j, layout.YD_REF] = yd_r
        for s, k in enumerate(RECEIVES[j]):
            o[0, j, layout.neighbour(s)] = WEIGHTS[(j, k)]
            o[0, j, layout.neighbour(s) + 1] = y[k]
    return o


def _reference(prm: PidFfParams, obs_seq: list[np.ndarray], lay: ObsLayout) -> list:
    """u_d per tick (4,) from the module's equations, float64 numpy."""
    lam_f = 1.0 - math.exp(-DT / prm.t_f)
    lam_r = 1.0 - math.exp(-DT / prm.t_rate)
    n = len(ORDERS)
    integral, e_f = np.zeros(n), np.zeros(n)
    y_prev, rate = np.zeros((n, 2)), np.zeros((n, 2))
    v_prev, a_star = np.zeros(n), np.zeros(n)
    out = []
    for k, obs in enumerate(obs_seq):
        o = obs[0].astype(np.float64)
        u_d = np.zeros(n)
        for j in range(n):
            i = ORDERS[j] - 1
            b_pin, y_j = o[j, lay.LEADER_WEIGHT], o[j, lay.Y]
            num, den = b_pin * o[j, lay.YD_REF], b_pin
            xi = b_pin * (y_j - o[j, lay.Y_REF])
            for s in range(len(RECEIVES[j])):
                a, y_k = o[j, lay.neighbour(s)], o[j, lay.neighbour(s) + 1]
                if k > 0:
                    diff = (y_k - y_prev[j, s]) / DT
                    rate[j, s] += lam_r * (diff - rate[j, s])
                y_prev[j, s] = y_k
                num += a * rate[j, s]
                den += a
                xi += a * (y_j - y_k)
            v = num / den if den > 0 else 0.0
            if k > 0:
                a_star[j] += lam_r * ((v - v_prev[j]) / DT - a_star[j])
            v_prev[j] = v
            e = -xi
            if k == 0:
                e_f[j] = e
            pid = prm.kp[i] * e + prm.ki[i] * integral[j]
            pid += prm.kd[i] * (e - e_f[j]) / prm.t_f
            ff = (prm.kv[i] * v + prm.ka[i] * a_star[j]) / GAINS[j]
            u_d[j] = pid + ff
            integral[j] += DT * e
            e_f[j] += lam_f * (e - e_f[j])
        out.append(u_d)
    return out


def test_pid_ff_matches_the_numpy_reference() -> None:
    prm = PidFfParams(
        kv=(0.7, 1.1, 1.3, 0.0),
        ka=(0.2, 0.3, 0.05, 0.0),
        t_rate=0.03,
        backlash_compensation=False,
    )
    ctx = _context()
    ctrl = PidFf(ctx, prm)
    ctrl.reset(1)
    seq = [_obs(ctx.layout, *_signals(k * DT)) for k in range(300)]
    want = _reference(prm, seq, ctx.layout)
    for k, obs in enumerate(seq):
        ctrl.act(obs)
        got = ctrl.signal("u_d")[0]
        np.testing.assert_allclose(got, want[k], rtol=RTOL, atol=ATOL, err_msg=f"{k}")
    assert np.abs(ctrl.signal("a_star")[0]).max() > 0.0  # the a* path was exercised


def test_zero_feed_forward_is_the_consensus_pid() -> None:
    """kv = ka = 0 and the same gains: the same u_d as ``pid`` at every tick."""
    ctx = _context()
    zero = (0.0,) * 4
    ff = PidFf(ctx, PidFfParams(kv=zero, ka=zero, backlash_compensation=False))
    pid = controllers.make("pid", ctx, backlash_compensation=False)
    ff.reset(1)
    pid.reset(1)
    for k in range(100):
        obs = _obs(ctx.layout, *_signals(k * DT))
        ff.act(obs)
        pid.act(obs)
        np.testing.assert_allclose(
            ff.signal("u_d"), pid.signal("u_d"), rtol=1e-12, atol=1e-12
        )


@pytest.mark.parametrize("field", ["kv", "t_rate"])
def test_bad_parameters_are_named(field: str) -> None:
    bad = (1.0, -1.0, 1.0, 1.0) if field == "kv" else 0.0
    with pytest.raises(ValueError, match=f"PidFfParams.{field}"):
        PidFfParams(**{field: bad})


def test_pid_ff_closed_loop_is_bounded_and_tracks() -> None:
    """On ``default`` (2 ms), 20 s, 2 seeds: no divergence and every agent within
    0.2 m RMS of the leader over the last 5 s (the untuned PID row is ~0.1 m)."""
    scn = design_rate("default", horizon=20.0)
    tr = closed_loop(scn, "pid-ff", [0, 1], 20.0)
    assert tr.finite
    assert not tr.diverged.any()
    assert (tr.rms(15.0) < 0.2).all(), tr.rms(15.0)
