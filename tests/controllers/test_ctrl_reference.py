"""The numba kernel equals the plain-Python reference of T1.1-T1.17 tick by tick.

Observations are synthetic but consistent (neighbour slots carry the other agents'
outputs and estimate-like messages), float32 like the simulator's, with the first
messages all zero as after a reset. Orders 1-4, every actuator kind and every
kernel flag are covered; a non-symmetric graph catches axis mix-ups.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from atcbaic_reference import RefAgent

from controllers import Atcbaic, AtcbaicParams, ControlContext
from masenv.simulator.config import ActuatorConfig, NominalAgent
from masenv.simulator.layout import ObsLayout

DT = 2e-3
U_MAX = 50.0
SCALE = 5.0
# receives-from lists (ascending k) and pinning of a 4-agent non-symmetric graph
RECEIVES = {0: [], 1: [0], 2: [1, 3], 3: [0, 2]}
PINNED = {0: 1.0, 3: 0.5}
WEIGHTS = {(1, 0): 1.0, (2, 1): 0.7, (2, 3): 1.3, (3, 0): 1.0, (3, 2): 2.0}


def _context(
    orders: tuple[int, ...], kinds: tuple[str, ...], md: int
) -> ControlContext:
    nominal = []
    for j, (n, kind) in enumerate(zip(orders, kinds, strict=True)):
        act = ActuatorConfig(kind=kind, slope=0.85, gap_right=0.2, gap_left=-0.25)
        nominal.append(
            NominalAgent(kind="ugv", order=n, gain=1.0 + 0.7 * j, actuator=act)
        )
    layout = ObsLayout(max_in_degree=2, message_dim=md)
    return ControlContext(
        nominal=tuple(nominal),
        layout=layout,
        dt=DT,
        u_max=U_MAX,
        message_dim=md,
        message_scale=SCALE,
    )


def _outputs(t: float) -> np.ndarray:
    j = np.arange(4)
    return np.sin(0.5 * t + 0.05 * j) + 0.02 * j + 0.01 * np.sin(2.0 * t * (j + 1))


def _obs(layout: ObsLayout, t: float, first: bool) -> np.ndarray:
    y = _outputs(t)
    yd = (_outputs(t + 1e-4) - _outputs(t - 1e-4)) / 2e-4
    o = np.zeros((1, 4, layout.size), dtype=np.float32)
    for j in range(4):
        o[0, j, layout.Y] = y[j]
        if j in PINNED:
            o[0, j, layout.LEADER_WEIGHT] = PINNED[j]
            o[0, j, layout.Y_REF] = np.sin(0.5 * t)
            o[0, j, layout.YD_REF] = 0.5 * np.cos(0.5 * t)
        for s, k in enumerate(RECEIVES[j]):
            i0 = layout.neighbour(s)
            o[0, j, i0] = WEIGHTS[(j, k)]
            o[0, j, i0 + 1] = y[k]
            if layout.message_dim >= 1 and not first:
                o[0, j, i0 + 2] = (y[k] + 0.01 * np.sin(3 * t)) / SCALE
            if layout.message_dim >= 2 and not first:
                o[0, j, i0 + 3] = yd[k] / SCALE
        o[0, j, layout.KIND] = 1.0
    return o


CASES: dict[str, tuple[tuple[int, ...], tuple[str, ...], int, dict[str, Any]]] = {
    "paper-default": ((2, 3, 3, 2), ("backlash",) * 4, 0, {}),
    "orders-1-4": ((1, 4, 2, 3), ("none", "pi", "hysteresis", "backlash"), 0, {}),
    "broadcast": ((2, 3, 1, 4), ("backlash",) * 4, 2, {"neighbour": "broadcast"}),
    "nn-with-estimates": ((3, 2, 3, 2), ("backlash",) * 4, 1, {}),
    "nn-measured": (
        (3, 2, 3, 2),
        ("backlash",) * 4,
        2,
        {"consensus_signal": "measured"},
    ),
    "finite-cover-lags": (
        (2, 3, 4, 1),
        ("pi",) * 4,
        0,
        {"regressor_lags": (0.0, 0.1, 0.2)},
    ),
    "lk": (
        (2, 3, 3, 2),
        ("backlash",) * 4,
        0,
        {"regressor_lags": (), "lk_damping": True},
    ),
    "dsc": ((2, 3, 3, 4), ("backlash",) * 4, 0, {"compensation": False}),
    "nocomp-literal-q": (
        (2, 3, 3, 2),
        ("backlash",) * 4,
        0,
        {"backlash_compensation": False, "q_hat_safeguards": False},
    ),
    "measured-init": (
        (2, 3, 1, 2),
        ("backlash",) * 4,
        0,
        {"observer_init": "measured"},
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_kernel_matches_reference(case: str) -> None:
    orders, kinds, md, options = CASES[case]
    ctx = _context(orders, kinds, md)
    params = AtcbaicParams(**options)
    ctrl = Atcbaic(ctx, params)
    ctrl.reset(1)
    refs = [RefAgent(nom, params, DT, U_MAX, SCALE, ctx.layout) for nom in ctx.nominal]
    for k in range(400):
        obs = _obs(ctx.layout, k * DT, first=k == 0)
        got = ctrl.act(obs)
        want = np.array([r.tick(obs[0, j]) for j, r in enumerate(refs)])
        np.testing.assert_allclose(
            got[0], want, rtol=1e-7, atol=1e-10, err_msg=f"tick {k}"
        )
        for j, r in enumerate(refs):
            n = r.n
            np.testing.assert_allclose(
                ctrl.view("x_hat")[0, j, :n], r.x_hat, rtol=1e-7, atol=1e-10
            )
            assert ctrl.view("q_hat")[0, j, 0] == pytest.approx(r.q_hat, rel=1e-9)
    # the loop really exercised the adaptive parts
    assert np.abs(ctrl.view("theta_hat")).max() > 0
    assert np.isfinite(ctrl.state).all()


def test_batch_and_single_env_agree() -> None:
    """Env b of a batch computes exactly what a single-env controller computes."""
    orders, kinds, md, _ = CASES["paper-default"]
    ctx = _context(orders, kinds, md)
    batch, single = Atcbaic(ctx), Atcbaic(ctx)
    batch.reset(3)
    single.reset(1)
    for k in range(200):
        obs1 = _obs(ctx.layout, k * DT, first=k == 0)
        obs3 = np.concatenate([obs1 * 0.5, obs1, obs1 * 2.0])
        np.testing.assert_array_equal(batch.act(obs3)[1], single.act(obs1)[0])


def test_reset_envs_restarts_one_env() -> None:
    orders, kinds, md, _ = CASES["paper-default"]
    ctx = _context(orders, kinds, md)
    ctrl, fresh = Atcbaic(ctx), Atcbaic(ctx)
    ctrl.reset(2)
    for k in range(50):
        ctrl.act(np.concatenate([_obs(ctx.layout, k * DT, k == 0)] * 2))
    ctrl.reset_envs([1])
    fresh.reset(1)
    for k in range(50):
        obs = _obs(ctx.layout, k * DT, k == 0)
        a = ctrl.act(np.concatenate([obs, obs]))
        np.testing.assert_array_equal(a[1], fresh.act(obs)[0])
