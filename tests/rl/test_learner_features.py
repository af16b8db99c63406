"""The second group of learner-view features: xi integral, own acceleration, v*,
a*, previous command, each against an independent numpy reference computed from
the raw observations (what the agent receives), with and without noise."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import short_scenario

from masenv.clients.learner_view import FEATURES, LearnerOptions, LearnerStepper
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import ObsLayout

NEW = ("xi_int", "y_acc", "v_star", "a_star", "u_d_prev")
OPTS = LearnerOptions(
    command_scale=2.0, features=NEW, acc_tau=0.15, xi_int_clip=0.05, rate_tau=0.04
)


def _lowpass_diff(v: np.ndarray, h: float, tau: float) -> np.ndarray:
    """First-order low-pass of the backward difference of v along axis 0, from 0."""
    a = math.exp(-h / tau)
    out = np.zeros_like(v)
    for t in range(1, len(v)):
        out[t] = a * out[t - 1] + (1 - a) * (v[t] - v[t - 1]) / h
    return out


def _reference(raw: np.ndarray, acts: np.ndarray, layout: ObsLayout, h: float):
    """Plain numpy features of raw observations (T, B, N, D) and commands (T-1,...)."""
    y = raw[..., 0].astype(float)
    pin = raw[..., 2].astype(float)
    xi = pin * (y - raw[..., 3])
    num = pin * raw[..., 4]
    den = pin.copy()
    for s in range(layout.max_in_degree):
        i = layout.neighbour(s)
        a = raw[..., i].astype(float)
        yk = raw[..., i + 1].astype(float)
        xi = xi + a * (y - yk)
        num = num + a * _lowpass_diff(yk, h, OPTS.rate_tau)
        den = den + a
    integ = np.zeros_like(xi)
    for t in range(1, len(xi)):
        integ[t] = np.clip(
            integ[t - 1] + h * xi[t], -OPTS.xi_int_clip, OPTS.xi_int_clip
        )
    v_star = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    y_acc = _lowpass_diff(_lowpass_diff(y, h, OPTS.rate_tau), h, OPTS.acc_tau)
    a_star = _lowpass_diff(v_star, h, OPTS.acc_tau)
    u_prev = np.concatenate([np.zeros_like(acts[:1]), acts], axis=0)
    return {
        "xi_int": integ,
        "y_acc": y_acc,
        "v_star": v_star,
        "a_star": a_star,
        "u_d_prev": u_prev,
    }


def _run(scn, steps: int, seed: int = 0):
    view = LearnerStepper(BatchedCore(scn, 3), OPTS)
    raw = BatchedCore(scn, 3)
    rng = np.random.default_rng(seed)
    outs, raws, acts = [view.reset([5, 6, 7])], [raw.reset([5, 6, 7])], []
    for _ in range(steps):
        a = rng.uniform(-1, 1, (3, scn.size, 1))
        outs.append(view.step(a)[0])
        raws.append(raw.step(a * 2.0 / scn.sim.u_max)[0].copy())
        acts.append(a[..., 0] * 2.0)
    return view, np.array(outs), np.array(raws), np.array(acts)


@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_new_features_match_a_numpy_reference(noise: float) -> None:
    scn = short_scenario("default", 2.0, x0_std=0.1)
    scn = scn.replace(sim=dataclasses.replace(scn.sim, noise_std=noise))
    view, outs, raws, acts = _run(scn, 60)
    layout = ObsLayout.for_scenario(scn)
    np.testing.assert_array_equal(outs[..., : layout.size], raws)
    want = _reference(raws, acts, layout, scn.sim.env_dt)
    ent = {e.name: e for e in view.entries()}
    assert [e.name for e in view.entries()][-len(NEW) :] == list(NEW)
    for name in NEW:
        got = outs[..., ent[name].start]
        scale = max(1.0, float(np.abs(want[name]).max()))
        np.testing.assert_allclose(got, want[name], atol=1e-4 * scale, err_msg=name)
    # the integrator hit its clip on some agent: the clip is exercised
    assert np.isclose(np.abs(want["xi_int"]).max(), OPTS.xi_int_clip)


def test_v_star_is_the_leader_velocity_for_a_pinned_agent_without_neighbours() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.0)
    view = LearnerStepper(BatchedCore(scn, 1), LearnerOptions(features=("v_star",)))
    view.reset([0])
    obs, _, _ = view.step(np.zeros((1, scn.size, 1)))
    k = ObsLayout.for_scenario(scn).size
    # follower 0 is pinned (b = 1) and has no in-neighbour: v* = dy_r/dt received
    assert obs[0, 0, k] == pytest.approx(float(obs[0, 0, 4]), abs=1e-7)


def test_filtered_acceleration_stays_usable_under_noise() -> None:
    """At noise_std 1e-3 m the filtered accelerations stay within 5 % of the noise
    of a raw second difference (sqrt(6) sigma / h^2, about 6 m/s^2) of their
    noise-free values."""
    scn = short_scenario("default", 4.0, x0_std=0.0)
    noisy = scn.replace(sim=dataclasses.replace(scn.sim, noise_std=1e-3))
    opts = LearnerOptions(features=("y_acc", "a_star"))
    res = []
    for s in (scn, noisy):
        view = LearnerStepper(BatchedCore(s, 2), opts)
        view.reset([1, 2])
        res.append(
            np.array([view.step(np.zeros((2, s.size, 1)))[0] for _ in range(150)])
        )
    k = ObsLayout.for_scenario(scn).size
    err = np.abs(res[1][50:, ..., k : k + 2] - res[0][50:, ..., k : k + 2])
    raw_second_diff = math.sqrt(6.0) * 1e-3 / scn.sim.env_dt**2
    assert np.sqrt(np.mean(err**2)) < 0.05 * raw_second_diff
    assert err.max() > 0  # the noise reached the features


def test_new_options_are_validated_by_name() -> None:
    with pytest.raises(ValueError, match="acc_tau"):
        LearnerOptions(acc_tau=0.0)
    with pytest.raises(ValueError, match="xi_int_clip"):
        LearnerOptions(xi_int_clip=-1.0)
    with pytest.raises(ValueError, match="inverse_dead_band"):
        LearnerOptions(inverse_dead_band=0.0)


def test_old_feature_order_and_bundle_defaults_are_unchanged() -> None:
    assert FEATURES[:5] == ("xi", "xi_rate", "y_rate", "nb_rate", "xi_hist")
    old = LearnerOptions.from_dict({"features": ["xi", "y_rate"], "rate_tau": 0.05})
    assert old.inverse_dead_band == 1e-4
    assert LearnerOptions.from_dict(old.to_dict()) == old


def test_every_new_learner_inverse_uses_atcbaic_dead_band() -> None:
    """``masenv train`` (SB3 and the torch engine) and ARS run the identified
    inverse with ATCBAIC's band; only bundles without the field keep 1e-4."""
    from controllers.atcbaic.params import AtcbaicParams
    from controllers.inverse import SHARED_EPS_INV
    from train.learn.ars import ArsConfig
    from train.learn.batched_ppo import DEFAULT_OPTIONS
    from train.learn.config import TrainConfig, replace_dotted

    band = AtcbaicParams().eps_inv
    assert band == SHARED_EPS_INV
    cfg = TrainConfig(kind="ppo")
    cfg = replace_dotted(cfg, [("env.actuator_inverse", True)])
    assert cfg.options.actuator_inverse
    assert cfg.options.inverse_dead_band == band
    assert DEFAULT_OPTIONS.actuator_inverse
    assert DEFAULT_OPTIONS.inverse_dead_band == band
    assert ArsConfig().learner_options().inverse_dead_band == band
