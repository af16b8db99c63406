"""Leader reference: exact derivatives, smooth step/ramp profiles, kernel agreement."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from masenv.simulator import leader
from masenv.simulator.config import LEADER_KINDS, LeaderConfig
from masenv.simulator.leader import (
    leader_eval,
    leader_params,
    reference,
    reference_freqs,
)

T0 = 1.5
RISE = 2.0
HEIGHT = 0.8
SLOPE = 0.3
OFFSET = 0.25
#: Half period of the step train (s): one edge every HALF seconds.
HALF = 2.5

CONFIGS = {
    "sine": LeaderConfig(
        kind="sine", amplitudes=(1.2, 5.0), freqs=(0.7, 9.0), phases=(0.4, 1.0)
    ),
    "multisine": LeaderConfig(
        kind="multisine",
        amplitudes=(1.0, 0.5, 0.2),
        freqs=(0.5, 1.1, 1.5),
        phases=(0.0, 0.3, -1.0),
        offset=OFFSET,
    ),
    "step": LeaderConfig(
        kind="step",
        amplitudes=(HEIGHT,),
        freqs=(0.0,),
        phases=(0.0,),
        offset=OFFSET,
        t0=T0,
        rise_time=RISE,
    ),
    "ramp": LeaderConfig(
        kind="ramp", offset=OFFSET, t0=T0, rise_time=RISE, slope=SLOPE
    ),
    "steps": LeaderConfig(
        kind="steps",
        amplitudes=(HEIGHT,),
        freqs=(math.pi / HALF,),
        phases=(0.0,),
        offset=OFFSET,
        t0=T0,
        rise_time=RISE,
    ),
}
#: Edges of the step train on TIMES: starts at T0 + k HALF, ends RISE later.
STEPS_JUNCTIONS = tuple(T0 + k * HALF + d for k in range(3) for d in (0.0, RISE))
# Grid covering before, during and after the blend (and both junctions).
TIMES = np.linspace(0.0, 8.0, 401)
FD_STEP = 1e-5
FD_TOL = 1e-7
#: Bound on the jump of y''' at the junctions: 60 HEIGHT / RISE^3 = 6 for the
#: step; the ramp's y''' = SLOPE s''(tau) / RISE^2 is continuous there.
JUNCTION_TOL = 10.0


def _eval(cfg: LeaderConfig, t: float) -> tuple[float, float, float]:
    return leader_eval(*leader_params(cfg), t)


def test_configs_cover_every_kind() -> None:
    assert set(CONFIGS) == set(LEADER_KINDS)


def test_default_sine_exact() -> None:
    cfg = LeaderConfig()
    y, yd, ydd = reference(cfg, TIMES)
    # numba's sin/cos call the C library, as does math.sin: compare bit for bit.
    assert y.tolist() == [math.sin(0.5 * t) for t in TIMES]
    assert yd.tolist() == [0.5 * math.cos(0.5 * t) for t in TIMES]
    assert ydd.tolist() == [-0.25 * math.sin(0.5 * t) for t in TIMES]
    np.testing.assert_allclose(y, np.sin(0.5 * TIMES), rtol=0, atol=1e-15)


def test_sine_uses_first_component_only() -> None:
    cfg = CONFIGS["sine"]
    y, yd, ydd = reference(cfg, TIMES)
    arg = 0.7 * TIMES + 0.4
    np.testing.assert_allclose(y, 1.2 * np.sin(arg), atol=1e-14)
    np.testing.assert_allclose(yd, 1.2 * 0.7 * np.cos(arg), atol=1e-14)
    np.testing.assert_allclose(ydd, -1.2 * 0.49 * np.sin(arg), atol=1e-14)


def test_multisine_sum() -> None:
    cfg = CONFIGS["multisine"]
    y, _, _ = reference(cfg, TIMES)
    expected = OFFSET + sum(
        a * np.sin(w * TIMES + p)
        for a, w, p in zip(cfg.amplitudes, cfg.freqs, cfg.phases, strict=True)
    )
    np.testing.assert_allclose(y, expected, atol=1e-14)


@pytest.mark.parametrize("kind", LEADER_KINDS)
def test_derivatives_match_finite_differences(kind: str) -> None:
    cfg = CONFIGS[kind]
    y, yd, ydd = reference(cfg, TIMES)
    y_p, yd_p, _ = reference(cfg, TIMES + FD_STEP)
    y_m, yd_m, _ = reference(cfg, TIMES - FD_STEP)
    np.testing.assert_allclose((y_p - y_m) / (2 * FD_STEP), yd, rtol=0, atol=FD_TOL)
    # The third derivative of a step/ramp jumps at t0 and t0 + rise, where the
    # central difference of yd is only first-order accurate: error <= h |jump| / 2.
    near = np.zeros_like(TIMES, dtype=bool)
    junctions = {"step": (T0, T0 + RISE), "ramp": (T0, T0 + RISE)}
    junctions["steps"] = STEPS_JUNCTIONS
    for junction in junctions.get(kind, ()):
        near |= np.abs(TIMES - junction) < 2 * FD_STEP
    tol = np.where(near, JUNCTION_TOL * FD_STEP, FD_TOL)
    fd = (yd_p - yd_m) / (2 * FD_STEP)
    assert np.all(np.abs(fd - ydd) <= tol)
    assert np.all(np.isfinite(y))


def _closed_form(cfg: LeaderConfig, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """y_r, y_r', y_r'' written out from the LeaderConfig docstring (numpy only)."""
    if cfg.kind in ("sine", "multisine"):
        m = 1 if cfg.kind == "sine" else len(cfg.amplitudes)
        a = np.array(cfg.amplitudes[:m])[:, None]
        w = np.array(cfg.freqs[:m])[:, None]
        arg = w * t[None, :] + np.array(cfg.phases[:m])[:, None]
        return (
            cfg.offset + (a * np.sin(arg)).sum(0),
            (a * w * np.cos(arg)).sum(0),
            -(a * w * w * np.sin(arg)).sum(0),
        )
    if cfg.kind == "steps":
        return _steps_closed_form(cfg, t)
    raw = (t - cfg.t0) / cfg.rise_time
    tau = np.clip(raw, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    rise = cfg.rise_time
    if cfg.kind == "step":
        h = cfg.amplitudes[0]
        return cfg.offset + h * s, h * ds / rise, h * dds / rise**2
    integral = 2.5 * tau**4 - 3 * tau**5 + tau**6 + np.maximum(raw - 1.0, 0.0)
    m = cfg.slope
    return cfg.offset + m * rise * integral, m * s, m * ds / rise


def _steps_closed_form(cfg: LeaderConfig, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """The step train as a sum of alternating smooth steps (numpy only)."""
    half = math.pi / cfg.freqs[0]
    h, rise = cfg.amplitudes[0], cfg.rise_time
    y = np.full_like(t, cfg.offset)
    yd = np.zeros_like(t)
    ydd = np.zeros_like(t)
    for k in range(int(np.ceil((t.max() - cfg.t0) / half)) + 1):
        tau = np.clip((t - cfg.t0 - k * half) / rise, 0.0, 1.0)
        sign = 1.0 if k % 2 == 0 else -1.0
        y += sign * h * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        yd += sign * h * 30 * tau**2 * (1 - tau) ** 2 / rise
        ydd += sign * h * 60 * tau * (1 - tau) * (1 - 2 * tau) / rise**2
    return y, yd, ydd


@pytest.mark.parametrize("kind", LEADER_KINDS)
def test_kernel_matches_closed_form(kind: str) -> None:
    """The compiled kernel against the formulas written independently above."""
    cfg = CONFIGS[kind]
    want = _closed_form(cfg, TIMES)
    for i, t in enumerate(TIMES):
        got = _eval(cfg, float(t))
        for g, w in zip(got, want, strict=True):
            assert g == pytest.approx(float(w[i]), rel=1e-12, abs=1e-13)


def test_reference_keeps_shape() -> None:
    grid = TIMES[:12].reshape(3, 4)
    for out in reference(CONFIGS["step"], grid):
        assert out.shape == (3, 4)
    assert reference(CONFIGS["step"], 0.0)[0].shape == ()


def test_smooth_step_profile() -> None:
    cfg = dataclasses.replace(CONFIGS["step"], offset=0.0)
    before = np.linspace(0.0, T0, 50)
    after = np.linspace(T0 + RISE, T0 + RISE + 10.0, 50)
    y, yd, ydd = reference(cfg, before)
    assert np.all(y == 0.0)
    assert np.all(yd == 0.0)
    assert np.all(ydd == 0.0)
    y, yd, ydd = reference(cfg, after)
    assert np.all(y == HEIGHT)
    assert np.all(yd == 0.0)
    assert np.all(ydd == 0.0)
    mid = reference(cfg, np.array([T0 + RISE / 2]))
    assert mid[0][0] == pytest.approx(HEIGHT / 2, abs=1e-15)
    during = np.linspace(T0, T0 + RISE, 101)
    assert np.all(np.diff(reference(cfg, during)[0]) >= 0)  # monotone rise


@pytest.mark.parametrize("kind", ["step", "ramp"])
@pytest.mark.parametrize("junction", [T0, T0 + RISE])
def test_c2_at_junctions(kind: str, junction: float) -> None:
    cfg = CONFIGS[kind]
    for delta in (1e-4, 1e-6, 1e-8):
        lo = np.array(_eval(cfg, junction - delta))
        hi = np.array(_eval(cfg, junction + delta))
        # y, yd, ydd all continuous: the jump shrinks linearly with delta.
        assert np.all(np.abs(hi - lo) <= 100.0 * delta)


def test_ramp_slope() -> None:
    cfg = CONFIGS["ramp"]
    after = np.linspace(T0 + RISE, T0 + RISE + 20.0, 200)
    y, yd, ydd = reference(cfg, after)
    assert np.all(yd == SLOPE)
    assert np.all(ydd == 0.0)
    # straight line after the blend: y(t0 + rise) = offset + slope * rise / 2
    np.testing.assert_allclose(
        y, OFFSET + SLOPE * (RISE / 2 + (after - T0 - RISE)), atol=1e-14
    )
    during = np.linspace(T0, T0 + RISE, 101)
    tau = (during - T0) / RISE
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    _, yd, _ = reference(cfg, during)
    np.testing.assert_allclose(yd, SLOPE * s, atol=1e-15)
    before = np.linspace(0.0, T0, 20)
    y, yd, ydd = reference(cfg, before)
    assert np.all(y == OFFSET)
    assert np.all(yd == 0.0)
    assert np.all(ydd == 0.0)


def test_leader_params_kind_codes() -> None:
    for kind in LEADER_KINDS:
        p = leader_params(CONFIGS[kind])
        assert p.kind == LEADER_KINDS.index(kind)
        assert p.amps.dtype == np.float64
        code = getattr(leader, f"KIND_{kind.upper()}")
        assert code == p.kind


def test_reference_freqs() -> None:
    assert reference_freqs(LeaderConfig()) == (0.5,)
    assert reference_freqs(CONFIGS["sine"]) == (0.7,)
    assert reference_freqs(CONFIGS["multisine"]) == (0.5, 1.1, 1.5)
    assert reference_freqs(CONFIGS["step"]) is None
    assert reference_freqs(CONFIGS["ramp"]) is None
    flat = LeaderConfig(
        kind="multisine", amplitudes=(0.0, 1.0), freqs=(1.0, 0.0), phases=(0.0, 0.0)
    )
    assert reference_freqs(flat) is None


@pytest.mark.parametrize("junction", STEPS_JUNCTIONS)
def test_steps_c2_at_edges(junction: float) -> None:
    cfg = CONFIGS["steps"]
    for delta in (1e-4, 1e-6, 1e-8):
        lo = np.array(_eval(cfg, junction - delta))
        hi = np.array(_eval(cfg, junction + delta))
        assert np.all(np.abs(hi - lo) <= 100.0 * delta)


def test_steps_rest_levels() -> None:
    """Between edges the train rests at offset + height (after a rise) or offset."""
    cfg = CONFIGS["steps"]
    high = np.linspace(T0 + RISE, T0 + HALF, 20)  # after edge 0, before edge 1
    low = np.linspace(T0 + HALF + RISE, T0 + 2 * HALF, 20)
    before = np.linspace(0.0, T0, 20)
    for grid, level in ((high, OFFSET + HEIGHT), (low, OFFSET), (before, OFFSET)):
        y, yd, ydd = reference(cfg, grid)
        np.testing.assert_allclose(y, level, rtol=0, atol=1e-15)
        assert np.all(yd == 0.0)
        assert np.all(ydd == 0.0)


@pytest.mark.parametrize(
    ("changes", "field"),
    [({"freqs": (0.0,)}, "freqs"), ({"rise_time": 3.0}, "rise_time")],
)
def test_steps_config_refused(changes: dict[str, object], field: str) -> None:
    """No frequency, or an edge longer than the half period: refused by name."""
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(CONFIGS["steps"], **changes)
