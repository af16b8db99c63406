"""The RLlib policy pipeline: normaliser connector, bundles, load_policy dispatch."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("ray.rllib")  # the ray extra; skip this module without it
pytest.importorskip("torch")
import torch
from ray.rllib.env.single_agent_episode import SingleAgentEpisode

from agents.policies import bundle_engine, load_policy
from agents.policy_input import entries_of
from agents.rllib_policy import (
    OBS_NORM_EPS,
    ModuleObsNormalizer,
    RllibPolicy,
    normalize,
)
from agents.sb3_policy import LearnedPolicy
from train.bench import bundles

DIM = 4
SPACE = gym.spaces.Box(-100.0, 100.0, (DIM,), np.float32)


def _episodes(obs: np.ndarray, module: str = "shared") -> list[SingleAgentEpisode]:
    return [
        SingleAgentEpisode(
            observations=[row],
            observation_space=SPACE,
            agent_id=f"a{k}",
            module_id=module,
            len_lookback_buffer=0,
        )
        for k, row in enumerate(obs.astype(np.float32))
    ]


def _run(conn: ModuleObsNormalizer, obs: np.ndarray, module: str = "shared"):
    eps = _episodes(obs, module)
    conn(rl_module=None, batch={}, episodes=eps)
    return np.stack([e.get_observations(indices=-1) for e in eps])


def test_connector_normalises_with_the_vecnormalize_rule() -> None:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    rng = np.random.default_rng(0)
    conn = ModuleObsNormalizer(clip=5.0)
    ref = RunningMeanStd(shape=(DIM,))
    for _ in range(4):
        obs = rng.normal(3.0, 2.0, (6, DIM)).astype(np.float32)
        out = _run(conn, obs)
        ref.update(obs)
        expected = np.clip((obs - ref.mean) / np.sqrt(ref.var + OBS_NORM_EPS), -5, 5)
        np.testing.assert_allclose(out, expected, rtol=1e-6, atol=1e-6)
    frozen = ModuleObsNormalizer(clip=5.0, update=False)
    frozen.set_state(conn.get_state())
    obs = rng.normal(0.0, 1.0, (3, DIM)).astype(np.float32)
    stats = conn.get_state()["stats"]["shared"]
    np.testing.assert_array_equal(
        _run(frozen, obs),
        normalize(obs, np.array(stats["mean"]), np.array(stats["var"]), 5.0, 1e-8),
    )
    assert frozen.get_state()["stats"] == conn.get_state()["stats"]  # not updated


def test_merge_counts_every_runner_sample_once() -> None:
    rng = np.random.default_rng(1)
    local = ModuleObsNormalizer()
    runners = [ModuleObsNormalizer() for _ in range(2)]
    seen = []
    for _ in range(3):  # three sync rounds
        for r in runners:
            obs = rng.normal(-1.0, 3.0, (5, DIM)).astype(np.float32)
            _run(r, obs)
            seen.append(obs)
        merged = local.merge_states([r.get_state() for r in runners])
        for c in (local, *runners):
            c.set_state(merged)
    data = np.concatenate(seen).astype(np.float64)
    stats = local.get_state()["stats"]["shared"]
    assert stats["count"] == pytest.approx(len(data) + 1e-4)
    np.testing.assert_allclose(stats["mean"], data.mean(axis=0), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(stats["var"], data.var(axis=0), rtol=1e-3, atol=1e-4)


def test_modules_keep_separate_statistics() -> None:
    conn = ModuleObsNormalizer()
    _run(conn, np.full((3, DIM), 5.0), "ugv")
    _run(conn, np.full((3, DIM), -5.0), "quad")
    stats = conn.get_state()["stats"]
    assert stats["ugv"]["mean"][0] > 4.9
    assert stats["quad"]["mean"][0] < -4.9
    with pytest.raises(ValueError, match="clip"):
        ModuleObsNormalizer(clip=0.0)


# ----------------------------------------------------------------- load_policy
def test_load_policy_dispatches_sb3_bundles() -> None:
    path = bundles.policy_path("default", "ppo-residual")
    assert bundle_engine(path) == "sb3"
    pol = load_policy(path)
    assert isinstance(pol, LearnedPolicy)
    assert pol.kind == "ppo-residual"
    shipped = bundles.policy_path("default", "ppo")  # the batched trainer's bundle
    assert bundle_engine(shipped) == "torch"
    assert load_policy(shipped).kind == "ppo"


def test_load_policy_refuses_what_is_not_a_bundle(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a policy bundle"):
        load_policy(tmp_path)
    (tmp_path / "policy.json").write_text("{oops")
    with pytest.raises(ValueError, match="not JSON"):
        load_policy(tmp_path)
    (tmp_path / "policy.json").write_text(json.dumps({"engine": "jax"}))
    with pytest.raises(ValueError, match="engine: unknown 'jax'"):
        load_policy(tmp_path)


def _tiny_bundle(tmp_path: Path) -> Path:
    """A two-module RllibPolicy with random weights, saved as a bundle."""
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import (
        DefaultPPOTorchRLModule,
    )
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from agents.policy_input import DEFAULT_ENV_ENTRIES, PolicyInput
    from masenv import scenarios
    from masenv.simulator.layout import ObsLayout

    scn = scenarios.get("default")
    pin = PolicyInput.for_source(
        DEFAULT_ENV_ENTRIES, ObsLayout.for_scenario(scn).entries(), scn
    )
    size = pin.size
    space = gym.spaces.Box(-10.0, 10.0, (size,), np.float32)
    act = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    torch.manual_seed(0)
    modules = {
        m: DefaultPPOTorchRLModule(
            observation_space=space,
            action_space=act,
            model_config=DefaultModelConfig(fcnet_hiddens=[8], vf_share_layers=False),
            inference_only=False,
        )
        for m in ("ground", "quad")
    }
    rng = np.random.default_rng(2)
    norm = {
        m: {
            "mean": rng.normal(size=size).tolist(),
            "var": rng.uniform(0.5, 2, size).tolist(),
            "count": 10.0,
        }
        for m in modules
    }
    pol = RllibPolicy(
        modules=modules,
        module_of_kind={"ugv": "ground", "wmr": "ground", "quad": "quad"},
        scenario="default",
        policy_input=pin,
        obs_norm=norm,
        train_config={"period": 10},
    )
    return pol.save(tmp_path / "bundle")


def test_bundle_round_trip_and_per_module_actions(tmp_path: Path) -> None:
    from masenv import scenarios
    from masenv.simulator.core import BatchedCore

    path = _tiny_bundle(tmp_path)
    pol = load_policy(path)
    assert isinstance(pol, RllibPolicy)
    assert pol.period == 10
    core = BatchedCore(scenarios.get("default"), 2)
    obs = pol.bind(core).build(core.reset([0, 1]))
    assert obs.shape == (2, 5, pol.policy_input.size)
    actions = pol.act(obs)
    assert actions.shape == (2, 5, 1)
    assert np.all(np.abs(actions) <= 1.0)
    # each agent's action is its own module's Gaussian mean on its normalised obs
    rows = pol.module_rows(obs.reshape(10, -1))
    kinds = [a.kind for a in core.scenario.agents] * 2
    assert sorted(rows) == ["ground", "quad"]
    assert [k == "quad" for k in kinds] == [i in rows["quad"] for i in range(10)]
    for mid, idx in rows.items():
        stats = pol.obs_norm[mid]
        x = normalize(
            obs.reshape(10, -1)[idx],
            np.array(stats["mean"]),
            np.array(stats["var"]),
            10.0,
            1e-8,
        )
        with torch.no_grad():
            out = pol.modules[mid].forward_inference({"obs": torch.from_numpy(x)})
        mean = out["action_dist_inputs"][:, :1].numpy()
        np.testing.assert_allclose(
            actions.reshape(10, 1)[idx], np.clip(mean, -1, 1), rtol=1e-6
        )
    with pytest.raises(ValueError, match=rf"\(B, N, {pol.obs_dim}\)"):
        pol.act(obs[:, :, :5])


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("engine", "sb3x", "engine: unknown"),
        ("format", 99, "format"),
        ("policy_input", {"entries": ["y"]}, "policy_input"),
        ("action_dim", 0, "action_dim"),
        ("modules", {}, "modules"),
        ("clip_obs", -1.0, "clip_obs"),
    ],
)
def test_bad_bundle_fields_are_named(
    tmp_path: Path, field: str, value: object, message: str
) -> None:
    path = _tiny_bundle(tmp_path)
    meta = json.loads((path / "policy.json").read_text())
    meta[field] = value
    (path / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=message):
        load_policy(path)


def test_bad_statistics_and_missing_modules_are_named(tmp_path: Path) -> None:
    path = _tiny_bundle(tmp_path)
    meta = json.loads((path / "policy.json").read_text())
    meta["obs_norm"]["quad"]["var"][0] = -1.0
    (path / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"obs_norm\.quad\.var"):
        load_policy(path)
    meta["obs_norm"]["quad"]["var"][0] = 1.0
    meta["modules"]["quad"] = "nowhere"
    (path / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"modules\.quad"):
        load_policy(path)


def test_a_policy_refuses_agent_types_it_has_no_module_for(tmp_path: Path) -> None:
    from masenv import scenarios
    from masenv.simulator.core import BatchedCore

    path = _tiny_bundle(tmp_path)
    meta = json.loads((path / "policy.json").read_text())
    del meta["module_of_kind"]["wmr"]
    (path / "policy.json").write_text(json.dumps(meta))
    pol = load_policy(path)
    core = BatchedCore(scenarios.get("default"), 1)
    with pytest.raises(ValueError, match="agent type 'wmr'"):
        pol.bind(core)  # before any simulation
    obs = pol.policy_input.bind(entries_of(core), core.scenario).build(core.reset([0]))
    with pytest.raises(ValueError, match="agent type 'wmr'"):
        pol.act(obs)
