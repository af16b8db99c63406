"""The learner view: command scaling, local features, reward terms.

Known answers against an independent numpy reference of the features computed
from the env's own observations, and the fairness rules: features are functions of
the observation alone; privileged blocks never reach an actor.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import short_scenario

from masenv.clients.learner_view import (
    FEATURES,
    LearnerOptions,
    LearnerStepper,
    command_scales,
)
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import ObsLayout
from masenv.simulator.leader import reference

ALL = LearnerOptions(command_scale=2.0, features=FEATURES, xi_history=3)


def _reference_features(obs_seq, layout, h, tau, m):
    """Plain numpy features of a sequence of raw observations (T, B, N, D)."""
    alpha = math.exp(-h / tau)
    y = obs_seq[..., 0].astype(float)
    pin = obs_seq[..., 2].astype(float)
    yr = obs_seq[..., 3].astype(float)
    xi = pin * (y - yr)
    nb_y = []
    for s in range(layout.max_in_degree):
        i = layout.neighbour(s)
        a = obs_seq[..., i].astype(float)
        yk = obs_seq[..., i + 1].astype(float)
        xi = xi + a * (y - yk)
        nb_y.append((a, yk))

    def rate(v):
        out = np.zeros_like(v)
        for t in range(1, len(v)):
            out[t] = alpha * out[t - 1] + (1 - alpha) * (v[t] - v[t - 1]) / h
        return out

    nb_rate = np.stack([np.where(a > 0, rate(yk), 0.0) for a, yk in nb_y], axis=-1)
    hist = np.stack(
        [xi[np.maximum(np.arange(len(xi)) - k, 0)] for k in range(1, m + 1)], axis=-1
    )
    return xi, rate(xi), rate(y), nb_rate, hist


def test_features_match_a_numpy_reference_of_the_observation() -> None:
    scn = short_scenario("default", 2.0, x0_std=0.1)
    view = LearnerStepper(BatchedCore(scn, 3), ALL)
    raw = BatchedCore(scn, 3)
    rng = np.random.default_rng(0)
    outs = [view.reset([5, 6, 7])]
    raws = [raw.reset([5, 6, 7])]
    for _ in range(40):
        a = rng.uniform(-1, 1, (3, scn.size, 1))
        outs.append(view.step(a)[0])
        raws.append(raw.step(a * 2.0 / scn.sim.u_max)[0].copy())
    outs_a, raws_a = np.array(outs), np.array(raws)
    layout = ObsLayout.for_scenario(scn)
    np.testing.assert_array_equal(outs_a[..., : layout.size], raws_a)  # raw part
    xi, xi_rate, y_rate, nb_rate, hist = _reference_features(
        raws_a, layout, scn.sim.env_dt, ALL.rate_tau, ALL.xi_history
    )
    ent = {e.name: e for e in view.entries()}
    for name, want in (("xi", xi), ("xi_rate", xi_rate), ("y_rate", y_rate)):
        np.testing.assert_allclose(
            outs_a[..., ent[name].start], want, rtol=1e-5, atol=1e-5, err_msg=name
        )
    e = ent["nb_rate"]
    np.testing.assert_allclose(outs_a[..., e.start : e.stop], nb_rate, atol=1e-4)
    e = ent["xi_hist"]
    np.testing.assert_allclose(outs_a[..., e.start : e.stop], hist, atol=1e-5)


def test_xi_is_the_consensus_error_of_the_true_outputs_without_noise() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.2)  # comm model none: no delay
    view = LearnerStepper(BatchedCore(scn, 2), LearnerOptions(features=("xi",)))
    view.reset([1, 2])
    obs, _, _ = view.step(np.zeros((2, scn.size, 1)))
    y = view.x[:, :, 0]
    y_r, _, _ = reference(scn.leader, view.t)
    adj = np.asarray(scn.graph.adjacency, dtype=float)
    pin = np.asarray(scn.graph.pinning, dtype=float)
    want = (adj * (y[:, :, None] - y[:, None, :])).sum(-1) + pin * (y - y_r[:, None])
    k = ObsLayout.for_scenario(scn).size
    np.testing.assert_allclose(obs[:, :, k], want, atol=1e-5)


def test_command_scale_maps_a_full_action_to_the_scale() -> None:
    scn = short_scenario("default", 1.0)
    opts = LearnerOptions(command_scale=2.0, command_scale_by_kind=(("quad", 0.5),))
    np.testing.assert_array_equal(command_scales(opts, scn), [2, 2, 2, 0.5, 0.5])
    view = LearnerStepper(BatchedCore(scn, 1), opts)
    view.reset([0])
    view.step(np.ones((1, scn.size, 1)))
    np.testing.assert_allclose(view.u[0], [2, 2, 2, 0.5, 0.5])
    with pytest.raises(ValueError, match="exceed u_max"):
        command_scales(LearnerOptions(command_scale=60.0), scn)


def test_actions_are_clipped_to_the_box_before_the_command_scale() -> None:
    """An action of 10 at scale 2 commands u = 2 (flagged), never u = 20."""
    scn = short_scenario("default", 1.0)
    view = LearnerStepper(BatchedCore(scn, 2), LearnerOptions(command_scale=2.0))
    view.reset([0, 1])
    acts = np.zeros((2, scn.size, 1))
    acts[0, 1, 0], acts[1, 3, 0] = 10.0, -3.0
    given = acts.copy()
    view.step(acts)
    np.testing.assert_array_equal(acts, given)  # the caller's array is untouched
    want_u = np.zeros((2, scn.size))
    want_u[0, 1], want_u[1, 3] = 2.0, -2.0
    np.testing.assert_allclose(view.u, want_u)
    assert view.last_clipped.tolist() == [
        [j == 1 for j in range(scn.size)],
        [j == 3 for j in range(scn.size)],
    ]
    view.step(np.zeros_like(acts))
    assert not view.last_clipped.any()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("features", None),
        ("features", "xi"),
        ("features", 3),
        ("command_scale_by_kind", None),
        ("command_scale_by_kind", (3,)),
        ("command_scale_by_kind", "quad"),
    ],
)
def test_options_of_the_wrong_type_raise_type_errors_naming_the_field(
    field, value
) -> None:
    with pytest.raises(TypeError, match=f"LearnerOptions.{field}: expected"):
        LearnerOptions(**{field: value})


def test_identity_options_are_the_raw_env() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.1)
    assert LearnerOptions().is_identity
    view = LearnerStepper(BatchedCore(scn, 2), LearnerOptions())
    raw = BatchedCore(scn, 2)
    np.testing.assert_array_equal(view.reset([3, 4]), raw.reset([3, 4]))
    a = np.full((2, scn.size, 1), 0.01)
    o1, r1, _ = view.step(a)
    o2, r2, _ = raw.step(a)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)


def test_partial_reset_restarts_only_those_envs() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.1)
    view = LearnerStepper(BatchedCore(scn, 2), ALL)
    view.reset([3, 4])
    for _ in range(5):
        before, _, _ = view.step(np.full((2, scn.size, 1), 0.3))
    after = view.reset(envs=[1])
    np.testing.assert_array_equal(after[0], before[0])  # env 0 untouched
    ent = {e.name: e for e in view.entries()}
    layout = ObsLayout.for_scenario(scn)
    xi, *_ = _reference_features(
        after[None, :, :, : layout.size], layout, 0.02, 0.05, 3
    )
    np.testing.assert_allclose(after[1, :, ent["xi"].start], xi[0, 1], atol=1e-6)
    for name in ("xi_rate", "y_rate", "nb_rate"):  # a new episode: rates restart
        e = ent[name]
        assert np.all(after[1, :, e.start : e.stop] == 0.0), name
    e = ent["xi_hist"]  # every past xi is the first one
    np.testing.assert_allclose(
        after[1, :, e.start : e.stop], np.repeat(xi[0, 1][:, None], 3, 1), atol=1e-6
    )


def test_reward_terms_scale_and_absolute_error() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.1)
    opts = LearnerOptions(reward_scale=2.0, abs_error_weight=0.5)
    view = LearnerStepper(BatchedCore(scn, 1), opts)
    raw = BatchedCore(scn, 1)
    view.reset([0])
    raw.reset([0])
    a = np.zeros((1, scn.size, 1))
    _, r1, _ = view.step(a)
    _, r0, _ = raw.step(a)
    y_r, _, _ = reference(scn.leader, raw.t)
    want = 2.0 * r0 - 0.5 * np.abs(raw.x[:, :, 0] - y_r[:, None])
    np.testing.assert_allclose(r1, want)


def test_xi_reward_term_is_the_squared_local_consensus_error() -> None:
    scn = short_scenario("default", 1.0, x0_std=0.3)
    view = LearnerStepper(BatchedCore(scn, 2), LearnerOptions(xi_weight=0.7))
    raw = BatchedCore(scn, 2)
    view.reset([3, 4])
    raw.reset([3, 4])
    a = np.full((2, scn.size, 1), 0.25)
    for _ in range(3):
        _, r1, _ = view.step(a)
        _, r0, _ = raw.step(a)
    y_r, _, _ = reference(scn.leader, raw.t)
    adj = np.asarray(scn.graph.adjacency, dtype=float)
    pin = np.asarray(scn.graph.pinning, dtype=float)
    want = np.array(r0, dtype=float)
    for b in range(2):
        y = raw.x[b, :, 0]
        for j in range(scn.size):
            xi = pin[j] * (y[j] - y_r[b])
            xi += sum(adj[j, k] * (y[j] - y[k]) for k in range(scn.size))
            want[b, j] -= 0.7 * xi**2
    assert np.abs(want - np.asarray(r0)).max() > 0  # the term is not zero here
    np.testing.assert_allclose(r1, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("command_scale", 0.0),
        ("command_scale", math.nan),
        ("command_scale_by_kind", (("boat", 1.0),)),
        ("command_scale_by_kind", (("quad", 1.0), ("quad", 2.0))),
        ("features", ("state",)),
        ("features", ("xi", "xi")),
        ("rate_tau", 0.0),
        ("xi_history", 0),
        ("xi_history", True),
        ("reward_scale", -1.0),
        ("abs_error_weight", math.inf),
        ("xi_weight", -0.1),
    ],
)
def test_options_reject_bad_values_naming_the_field(field, value) -> None:
    with pytest.raises(ValueError, match=f"LearnerOptions.{field}"):
        LearnerOptions(**{field: value})


def test_options_round_trip_through_json() -> None:
    opts = LearnerOptions(
        command_scale=1.5, command_scale_by_kind=(("wmr", 1.0),), features=FEATURES
    )
    assert LearnerOptions.from_dict(opts.to_dict()) == opts
    with pytest.raises(ValueError, match="unknown field"):
        LearnerOptions.from_dict({"bogus": 1})
