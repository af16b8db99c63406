"""``masenv train --engine rllib`` end to end on a tiny budget, and its bench row.

One local Ray instance serves the module; the runs sample in the driver
(``num_env_runners=0``, bit-reproducible) except the one test of a remote env
runner.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib")  # the ray extra; skip this module without it
pytest.importorskip("torch")
import ray
import torch

from agents.policies import load_policy
from agents.rllib_policy import RllibPolicy
from train.bench import cli as bench_cli
from train.bench import pipeline
from train.bench import settings as bench_settings
from train.learn.config import TrainConfig, replace_dotted
from train.learn.rllib import check_supported, main
from train.learn.rllib_config import (
    RllibSettings,
    add_arguments,
    engine_of,
    settings_from_args,
)

#: Two PPO updates of 500 agent steps (2 copies x 5 agents x 50 steps) on 2 s
#: episodes; validation on one seed over 1 s.
TINY = {
    "kind": "ppo",
    "timesteps": 1000,
    "n_envs": 2,
    "horizon": 2.0,
    "ppo.n_steps": 50,
    "ppo.batch_size": 250,
    "ppo.n_epochs": 2,
    "ppo.net_arch": (16, 16),
    "eval_seeds": (100,),
    "eval_horizon": 1.0,
    "eval_freq": 500,
    "checkpoint_freq": 1000,
    "progress_bar": False,
    "tensorboard": False,
}


@pytest.fixture(scope="module")
def local_ray():
    """Ray as ``masenv train`` starts it (workers get a fixed PYTHONHASHSEED)."""
    from train.learn.rllib import init_ray

    started = init_ray(None)
    yield
    if started:
        ray.shutdown()


def _train(out: Path, rl: RllibSettings | None = None, **extra: object):
    cfg = replace_dotted(TrainConfig(), {**TINY, "out": str(out), **extra})
    return main(cfg, rl or RllibSettings(num_env_runners=0), command="pytest")


def _flags(settings: dict[str, object]) -> list[str]:
    out = []
    for key, value in settings.items():
        if isinstance(value, tuple):
            text = repr(value)
        elif isinstance(value, bool) or value is None:
            text = json.dumps(value)  # the --set spelling: true, false, null
        else:
            text = str(value)
        out += ["--set", f"{key}={text}"]
    return out


@pytest.fixture(scope="module")
def tiny_run(local_ray, tmp_path_factory):
    """The tiny run, started from the command line (parser, engine dispatch)."""
    from train.cli import main as masenv_main

    out = tmp_path_factory.mktemp("rllib") / "run"
    rest = {k: v for k, v in TINY.items() if k != "kind"}
    argv = ["train", "ppo", "--engine", "rllib", "--num-env-runners", "0"]
    assert masenv_main([*argv, "--out", str(out), *_flags(rest)]) == 0
    summary = json.loads((out / "result.json").read_text())
    return argparse.Namespace(
        out=out, timesteps=summary["timesteps"], policy_path=out / "policy"
    )


def _weights(path: Path) -> dict[str, torch.Tensor]:
    pol = load_policy(path)
    assert isinstance(pol, RllibPolicy)
    return {
        f"{m}.{k}": v.detach().clone()
        for m, mod in pol.modules.items()
        for k, v in mod.state_dict().items()
    }


def test_training_writes_every_artefact(tiny_run) -> None:
    out = tiny_run.out
    assert tiny_run.timesteps == 1000
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["engine"] == "rllib"
    assert cfg["rllib"]["train_batch_agent_steps"] == 500
    assert cfg["rllib"]["module_of_kind"] == dict.fromkeys(
        ("ugv", "wmr", "quad"), "shared"
    )
    rows = list(csv.DictReader((out / "logs" / "progress.csv").open()))
    assert [int(r["agent_steps"]) for r in rows] == [500, 1000]
    assert [int(r["env_steps"]) for r in rows] == [100, 200]  # copies x steps
    assert all(float(r["sample_s"]) > 0 and float(r["learn_s"]) > 0 for r in rows)
    evals = list(csv.DictReader((out / "eval.csv").open()))
    assert [int(r["timesteps"]) for r in evals] == [0, 500, 1000]
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["command"].startswith("masenv ")
    assert prov["seed"] == 0
    assert prov["wall_s"] > 0
    assert "git_commit" in prov
    for d in ("policy", "best", "last", "checkpoints/step_1000"):
        assert (out / d / "rllib_checkpoint.json").exists(), d
        assert json.loads((out / d / "policy.json").read_text())["engine"] == "rllib"
    meta = json.loads((out / "policy" / "policy.json").read_text())
    assert meta["info"]["selected"] == "best"
    chosen = meta["info"]["selected_timesteps"]
    assert chosen in (0, 500, 1000)
    assert meta["info"]["validation"]["rms_mean"] == min(
        float(r["rms_mean"]) for r in evals
    )
    last = json.loads((out / "last" / "policy.json").read_text())
    # every observation sampled (1000 agent steps plus the resets) was counted
    assert last["obs_norm"]["shared"]["count"] > 1000
    assert not (out / ".eval").exists()


@pytest.mark.slow
def test_checkpoint_benches_as_the_ppo_row(tiny_run) -> None:
    path = str(tiny_run.out / "policy")
    assert bench_cli.policy_args([path]) == {"ppo": path}
    cfg = bench_settings.BenchConfig(
        controllers=("atcbaic", "ppo"),
        policies={"ppo": path},
        seeds=(0, 1),
        horizon=2.0,
        progress=False,
        figures=False,
    )
    doc, rolls = pipeline.run(cfg)
    assert rolls["ppo"].y.shape == (1, 1001, 5)  # first seed, plant-rate samples
    assert np.isfinite(rolls["ppo"].y).all()
    rms = doc["controllers"]["ppo"]["agents"]["follower_0"]["rms"]["per_seed"]
    assert all(np.isfinite(rms))
    # a deterministic policy on common random numbers: the row repeats exactly
    again, _ = pipeline.run(cfg)
    assert again["controllers"]["ppo"]["agents"] == doc["controllers"]["ppo"]["agents"]


def test_the_checkpoint_resumes_training(tiny_run) -> None:
    from ray.rllib.algorithms.algorithm import Algorithm

    algo = Algorithm.from_checkpoint(str(tiny_run.out / "last"))
    try:
        res = algo.train()
        steps = sum(res["env_runners"]["num_module_steps_sampled_lifetime"].values())
        assert steps == 1500  # continues the counters of the 1000-step run
    finally:
        algo.stop()


@pytest.mark.slow
def test_local_sampling_is_deterministic(tiny_run, tmp_path: Path) -> None:
    again = _train(tmp_path / "again", eval_freq=0)
    a, b = _weights(tiny_run.out / "last"), _weights(again.out / "last")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    meta = [
        json.loads((r / "last" / "policy.json").read_text())
        for r in (tiny_run.out, again.out)
    ]
    assert meta[0]["obs_norm"] == meta[1]["obs_norm"]
    other = _train(tmp_path / "other", eval_freq=0, seed=1)
    c = _weights(other.out / "last")
    assert any(not torch.equal(a[k], c[k]) for k in a)


@pytest.mark.slow
def test_per_type_policies_build_one_module_per_agent_type(local_ray, tmp_path) -> None:
    res = _train(
        tmp_path / "per-type",
        RllibSettings(num_env_runners=0, policies="per-type"),
        timesteps=500,
        eval_freq=0,
    )
    pol = load_policy(res.policy_path)
    assert isinstance(pol, RllibPolicy)
    assert sorted(pol.modules) == ["quad", "ugv", "wmr"]
    assert pol.module_of_kind == {"ugv": "ugv", "wmr": "wmr", "quad": "quad"}
    assert pol.obs_norm is not None
    assert set(pol.obs_norm) == {"quad", "ugv", "wmr"}
    # per module, the observations of its agents: 2 UGVs, 1 WMR, 2 quads per copy
    last = load_policy(res.out / "last")
    assert isinstance(last, RllibPolicy)
    assert last.obs_norm is not None
    counts = {m: s["count"] for m, s in last.obs_norm.items()}
    assert counts["ugv"] == pytest.approx(2 * counts["wmr"], rel=0.05)
    ro = pipeline.run(
        bench_settings.BenchConfig(
            controllers=("ppo",),
            policies={"ppo": str(res.policy_path)},
            seeds=(0,),
            horizon=1.0,
            progress=False,
            figures=False,
        )
    )[1]["ppo"]
    assert np.isfinite(ro.y).all()


@pytest.mark.slow
def test_a_remote_env_runner_samples_merges_and_repeats(local_ray, tmp_path) -> None:
    runs = [
        _train(
            tmp_path / name,
            RllibSettings(num_env_runners=1),
            timesteps=1000,
            eval_freq=0,
        )
        for name in ("remote", "again")
    ]
    meta = json.loads((runs[0].out / "last" / "policy.json").read_text())
    assert runs[0].timesteps == 1000
    # the driver's connector holds the statistics the runner gathered
    assert meta["obs_norm"]["shared"]["count"] >= 1000
    # with PYTHONHASHSEED fixed for the workers, remote sampling repeats exactly
    a, b = (_weights(r.out / "last") for r in runs)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_pettingzoo_env_glue_trains(local_ray, tmp_path) -> None:
    res = _train(
        tmp_path / "pz",
        RllibSettings(num_env_runners=0, env="pettingzoo", envs_per_runner=2),
        timesteps=500,
        eval_freq=0,
        **{"ppo.normalize_reward": False},
    )
    rows = list(csv.DictReader((res.out / "logs" / "progress.csv").open()))
    assert int(rows[-1]["agent_steps"]) == 500
    assert int(rows[-1]["env_steps"]) == 100


def test_unsupported_settings_are_refused_before_any_work(tmp_path: Path) -> None:
    base = replace_dotted(TrainConfig(), {**TINY, "out": str(tmp_path / "x")})
    rl = RllibSettings(num_env_runners=0)
    for key, value in (
        ("kind", "residual"),
        ("ppo.target_kl", 0.02),
        ("ppo.vf_arch", (32,)),
        ("ppo.critic_warmup_rollouts", 2),
    ):
        cfg = replace_dotted(base, {key: value}).resolved()
        with pytest.raises(ValueError, match="rllib"):
            check_supported(cfg, rl)
    with pytest.raises(ValueError, match="normalize_reward"):
        check_supported(base.resolved(), RllibSettings(env="pettingzoo"))
    with pytest.raises(ValueError, match="rllib"):
        main(replace_dotted(base, {"kind": "residual"}), rl)
    # regression: the SB3 learner-view preset was resolved into RLlib runs and
    # silently not applied; user-set learner options are refused by name
    from masenv.clients.learner_view import LearnerOptions
    from train.learn.rllib import raw_env_config

    assert raw_env_config(base).resolved().env == LearnerOptions()
    with pytest.raises(ValueError, match=r"TrainConfig\.env"):
        main(replace_dotted(base, {"env.xi_weight": 1.0}), rl)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"num_env_runners": -1}, "num_env_runners"),
        ({"env": "gym"}, "env"),
        ({"copies": 0}, "copies"),
        ({"env": "pettingzoo", "copies": 4}, "copies"),
        ({"policies": "per-agent"}, "policies"),
        ({"address": ""}, "address"),
        ({"vf_clip_param": -1.0}, "vf_clip_param"),
        ({"envs_per_runner": 0}, "envs_per_runner"),
    ],
)
def test_settings_are_validated(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=f"RllibSettings.{field}"):
        RllibSettings(**kwargs)  # type: ignore[arg-type]


def test_cli_flags_map_to_settings() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        [
            "--engine",
            "rllib",
            "--num-env-runners",
            "2",
            "--policies",
            "per-type",
            "--address",
            "auto",
            "--copies-per-runner",
            "16",
            "--envs-per-runner",
            "2",
        ]
    )
    assert args.engine == "rllib"
    assert settings_from_args(args) == RllibSettings(
        num_env_runners=2,
        policies="per-type",
        address="auto",
        copies=16,
        envs_per_runner=2,
    )
    assert settings_from_args(parser.parse_args([])) == RllibSettings()
    assert engine_of(parser.parse_args([])) == "sb3"
    with pytest.raises(ValueError, match="--num-env-runners need --engine rllib"):
        engine_of(parser.parse_args(["--num-env-runners", "2"]))


def test_speed_harness_measures_both_engines(local_ray) -> None:
    from train.speed.rllib import RllibCase, Sb3Case, run_rounds, table

    cfg = replace_dotted(
        TrainConfig(), {**TINY, "ppo.normalize_reward": False}
    ).resolved()
    cases = {
        "sb3": Sb3Case(cfg),
        "rllib": RllibCase(cfg, RllibSettings(num_env_runners=0)),
    }
    try:
        results = run_rounds(cases, rounds=1)
    finally:
        for case in cases.values():
            case.close()
    sb3, rl = results["sb3"][0], results["rllib"][0]
    assert sb3["agent_steps"] == 500  # one rollout: 50 steps x 2 copies x 5 agents
    assert 500 <= rl["agent_steps"] < 600  # RLlib may overshoot to a whole step
    assert rl["env_steps"] == rl["agent_steps"] / 5
    for key in ("env_step_s", "inference_s", "env_to_module_s", "module_to_env_s"):
        # RLlib's per-call timers are smoothed means, the sampling time a total:
        # under load a part can read above the whole, so no wall-clock relation
        # between them is asserted (it once failed at a load average of 16).
        assert 0 < rl[key] < math.inf, key
    assert 0 < rl["sample_s"] < math.inf
    text = table(results)
    assert text.count("\n") == 3
    assert "| sb3 |" in text


def test_policies_start_like_sb3_on_every_runner(local_ray) -> None:
    from train.learn.rllib import (
        PI_GAIN,
        build_algo_config,
        init_all_heads,
        training_scenario,
    )

    cfg = replace_dotted(TrainConfig(), {**TINY, "ppo.log_std_init": -1.5}).resolved()
    scn = training_scenario(cfg)
    algo = build_algo_config(cfg, RllibSettings(num_env_runners=1), scn).build_algo()
    try:
        init_all_heads(algo, -1.5, ortho=True)
        learner = algo.learner_group.get_state()["learner"]["rl_module"]["shared"]
        remote = algo.env_runner_group.foreach_env_runner(
            lambda w: w.module["shared"].get_state(), local_env_runner=False
        )[0]
        actor = [k for k in remote if k.startswith(("encoder.actor_encoder.", "pi."))]
        assert len(actor) == 8  # 2 hidden layers, the mean layer, the log-std
        for key in actor:  # the runner acts with the learner's actor from the start
            np.testing.assert_array_equal(remote[key], learner[key])
        np.testing.assert_array_equal(learner["pi.log_std"], [-1.5])
        mean_layer = learner["pi.net.mlp.0.weight"]
        # orthogonal rows of norm PI_GAIN: the first policy commands almost 0
        np.testing.assert_allclose(
            np.linalg.norm(mean_layer, axis=1), PI_GAIN, rtol=1e-5
        )
    finally:
        algo.stop()


def test_model_selection_prefers_finite_results() -> None:
    from train.learn.selection import is_better

    diverged = {"rms_mean": float("nan"), "u_tv_ratio": float("nan")}
    good = {"rms_mean": 2.0, "u_tv_ratio": 1.2}
    better = {"rms_mean": 1.0, "u_tv_ratio": 1.8}
    assert is_better(diverged, None, "best", 1.5)
    assert is_better(good, diverged, "best", 1.5)  # a NaN best is beaten
    assert not is_better(diverged, good, "best", 1.5)
    assert is_better(better, good, "best", 1.5)
    assert not is_better(better, good, "best-tv", 1.5)  # TV(u) grew too much
    assert not is_better(good, good, "best", 1.5)  # ties keep the earlier
