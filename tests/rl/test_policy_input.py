"""Policy inputs independent of the agent count; bundles validated on load.

Regression: the learned observation ended in a follower-index one-hot and its
width followed the graph's maximum in-degree, so the ``default`` policy failed on
an 8-agent scenario after a 10 s warm-up with a broadcast error. Regression: bundles
with NaN/negative variances, wrong lengths, a truncated model or metadata without
``kind`` failed late (inside torch) or with AssertionError/KeyError.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import paper_types_scenario, short_scenario

from agents import LearnedPolicy, rollout_learned
from agents.policy_input import (
    DEFAULT_ENV_ENTRIES,
    PolicyInput,
    default_entries,
    entries_of,
)
from agents.residual import ResidualConfig, ResidualCore
from agents.sb3_build import build_ppo, make_vec_env
from masenv import scenarios
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import ObsLayout
from train.learn.config import PPOConfig, TrainConfig


def _ppo_kwargs(kind: str) -> dict:
    cfg = TrainConfig(kind=kind, ppo=PPOConfig(n_steps=16, batch_size=40, n_epochs=1))
    ppo = cfg.resolved().ppo
    return {f: getattr(ppo, f) for f in ppo.__dataclass_fields__}


def _policy(kind: str, scenario_name: str = "default", **res) -> LearnedPolicy:
    residual = (
        ResidualConfig(engage_time=0.2, **res) if kind == "ppo-residual" else None
    )
    scn = short_scenario(scenario_name, 1.0)
    venv, pin = make_vec_env(kind, scn, 1, residual)
    model = build_ppo(venv, kind, _ppo_kwargs("residual" if residual else "ppo"), 0)
    return LearnedPolicy.from_training(model, venv, kind, scenario_name, residual, pin)


def test_input_size_does_not_depend_on_agent_count_or_graph() -> None:
    sizes = set()
    for scn in (
        scenarios.get("default"),  # in-degree 2, 5 agents
        scenarios.get("homogeneous"),
        scenarios.get("large-20"),  # in-degree 3, 20 agents
        paper_types_scenario(8, fan_in=1),  # in-degree 1, 8 agents
    ):
        core = BatchedCore(scn, 1)
        pin = PolicyInput.for_source(DEFAULT_ENV_ENTRIES, entries_of(core), scn)
        binding = pin.bind(entries_of(core), scn)
        sizes.add(binding.size)
    assert sizes == {5 + 4 * 2 + 3}  # plain blocks, 4 padded slots of (a, y), kind


def test_binding_copies_named_blocks_and_pads_missing_neighbours() -> None:
    """Known answer on a hand-filled observation: in-degree 2 -> 4 slots."""
    lay = ObsLayout(max_in_degree=2, message_dim=0)
    scn = scenarios.get("default")
    names = ("y", "neighbours", "kind", "time")
    pin = PolicyInput.for_source(names, lay.entries(), scn, max_neighbours=4)
    obs = np.arange(lay.size, dtype=np.float32)[None, None]  # entry i holds i
    got = pin.bind(lay.entries(), scn).build(obs)[0, 0]
    nb = lay.neighbour(0)
    want = [lay.Y, nb, nb + 1, nb + 2, nb + 3, 0, 0, 0, 0]
    want += [lay.KIND, lay.KIND + 1, lay.KIND + 2, lay.TIME]
    assert got.tolist() == want
    assert pin.names()[:5] == [
        "y",
        "neighbours[0].0",
        "neighbours[0].1",
        "neighbours[1].0",
        "neighbours[1].1",
    ]
    with pytest.raises(ValueError, match="unknown block"):
        PolicyInput.for_source(("y", "agent_id"), lay.entries(), scn)


def test_residual_input_has_no_agent_index() -> None:
    rc = ResidualCore(short_scenario("default", 12.0), 1)
    names = default_entries("ppo-residual", rc)
    assert "agent_id" not in names
    assert "time" not in names
    assert names[: len(DEFAULT_ENV_ENTRIES)] == DEFAULT_ENV_ENTRIES
    small = ResidualCore(short_scenario("default", 12.0), 1)
    big = ResidualCore(
        paper_types_scenario(8, fan_in=3).replace(
            sim=short_scenario("default", 12.0).sim
        ),
        1,
    )
    a = PolicyInput.for_source(names, entries_of(small), small.scenario)
    b = PolicyInput.for_source(names, entries_of(big), big.scenario)
    assert a.size == b.size == 14 + 8 + 4 + 1  # env blocks, 5 extras, 4 dy slots


@pytest.mark.parametrize("kind", ["ppo", "ppo-residual"])
def test_a_trained_policy_runs_on_a_scenario_with_more_agents(kind: str) -> None:
    policy = _policy(kind)
    scn = paper_types_scenario(8, fan_in=2)
    horizon = 0.6
    if kind == "ppo-residual":
        policy.residual = ResidualConfig(engage_time=0.2)
    ro = rollout_learned(policy, scn, [0, 1], horizon=horizon)
    assert ro.y.shape == (2, round(horizon / 2e-3) + 1, 8)
    assert np.isfinite(ro.y).all()
    assert not ro.diverged.any()


@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (lambda: paper_types_scenario(7, fan_in=5), r"5 in-neighbours.*at most 4"),
        (lambda: scenarios.get("default"), r"follower_2 \(WMR\) is of kind 'wmr'"),
    ],
)
def test_a_policy_that_cannot_apply_fails_before_any_simulation(
    make, pattern, monkeypatch
) -> None:
    trained_on = "homogeneous" if "kind" in pattern else "default"
    policy = _policy("ppo", trained_on)
    scn = make()

    def no_stepper(*args, **kwargs):
        raise AssertionError("a stepper was built before the check")

    monkeypatch.setattr("agents.learned_rollout.make_stepper", no_stepper)
    with pytest.raises(ValueError, match=pattern):
        rollout_learned(policy, scn, [0], horizon=0.2)


def test_action_size_mismatch_is_named() -> None:
    policy = _policy("ppo")
    scn = short_scenario("comm-delay", 0.2).replace(
        comm=scenarios.get("comm-delay").comm.__class__(
            **{**_fields(scenarios.get("comm-delay").comm), "message_dim": 2}
        )
    )
    with pytest.raises(ValueError, match=r"needs 3 action entries.*outputs 1"):
        rollout_learned(policy, scn, [0], horizon=0.2)


def _fields(obj) -> dict:
    return {f: getattr(obj, f) for f in obj.__dataclass_fields__}


# -------------------------------------------------------------- bundle checks
@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    policy = _policy("ppo-residual")
    n = policy.policy_input.size
    rng = np.random.default_rng(0)
    policy.obs_mean = rng.normal(size=n)
    policy.obs_var = rng.uniform(0.5, 2.0, size=n)
    return policy.save(tmp_path_factory.mktemp("bundle") / "policy")


def _edit_meta(src, dst, edit) -> None:
    shutil.copytree(src, dst)
    meta = json.loads((dst / "policy.json").read_text())
    edit(meta)
    (dst / "policy.json").write_text(json.dumps(meta))


def _set_var(value):
    def edit(meta):
        meta["obs_norm"]["var"] = value(meta["obs_norm"]["var"])

    return edit


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (
            _set_var(lambda v: [float("nan"), *v[1:]]),
            r"obs_norm\.var'?: values must be finite",
        ),
        (
            _set_var(lambda v: [-1.0, *v[1:]]),
            r"obs_norm\.var'?: variances must be >= 0",
        ),
        (_set_var(lambda v: v[:-1]), r"obs_norm\.var'?: expected 27 values"),
        (lambda m: m.pop("kind"), r"missing field 'kind'"),
        (lambda m: m.update(kind="td3"), r"field 'kind' 'td3'"),
        (lambda m: m.update(format=1), r"field 'format' is 1"),
        (lambda m: m.pop("policy_input"), r"missing field 'policy_input'"),
        (
            lambda m: m["policy_input"].update(max_neighbours=-1),
            r"policy_input.*max_neighbours",
        ),
        (lambda m: m["obs_norm"].update(epsilon=0.0), r"epsilon.*> 0"),
        (lambda m: m["residual"].update(beta=-1.0), r"field 'residual'.*beta"),
    ],
)
def test_bad_bundle_metadata_is_a_named_error(bundle, tmp_path, edit, pattern) -> None:
    dst = tmp_path / "bad"
    _edit_meta(bundle, dst, edit)
    with pytest.raises(ValueError, match=pattern) as info:
        LearnedPolicy.load(dst)
    assert str(dst) in str(info.value)


def test_truncated_or_missing_files_are_named_errors(bundle, tmp_path) -> None:
    dst = tmp_path / "truncated"
    shutil.copytree(bundle, dst)
    model = dst / "model.zip"
    model.write_bytes(model.read_bytes()[: model.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"model\.zip: unreadable model"):
        LearnedPolicy.load(dst)
    model.unlink()
    with pytest.raises(ValueError, match=r"model\.zip: missing"):
        LearnedPolicy.load(dst)
    (dst / "policy.json").write_text('{"format": 2, "kind": ')
    with pytest.raises(ValueError, match=r"policy\.json: unreadable"):
        LearnedPolicy.load(dst)
    loaded = LearnedPolicy.load(bundle)  # the intact bundle still loads
    assert loaded.policy_input.size == 27
