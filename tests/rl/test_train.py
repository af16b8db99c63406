"""``masenv train``: end-to-end runs, artefacts, determinism, config overrides."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from agents import LearnedPolicy
from train.cli import main as cli_main
from train.common import outputs
from train.learn.config import (
    PPOConfig,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    parse_override,
    replace_dotted,
)
from train.learn.sb3 import main

#: A tiny run: 1.5 s episodes (residual engaged after 0.5 s), 2 copies, 32-step
#: rollouts of 10 sub-envs -> 320 timesteps per rollout, 7 rollouts.
TINY = [
    ("scenario", "backlash-mismatch"),
    ("timesteps", 2000),
    ("n_envs", 2),
    ("horizon", 1.5),
    ("eval_freq", 640),
    ("eval_horizon", 1.5),
    ("eval_seeds", (100, 101)),
    ("checkpoint_freq", 960),
    ("progress_bar", False),
    ("ppo.n_steps", 32),
    ("ppo.batch_size", 64),
    ("ppo.n_epochs", 2),
    ("residual.engage_time", 0.5),
    ("residual.beta", 2.0),
]


def tiny_config(tmp_path, name: str, kind: str = "residual") -> TrainConfig:
    return replace_dotted(
        TrainConfig(kind=kind), [*TINY, ("out", str(tmp_path / name))]
    )


@pytest.mark.slow
def test_train_end_to_end_writes_every_artefact(tmp_path) -> None:
    cfg = tiny_config(tmp_path, "run")
    res = main(cfg)
    out = tmp_path / "run"
    assert res.timesteps == 2240  # rounded up to whole rollouts
    written = json.loads((out / "config.json").read_text())
    assert written["ppo"]["log_std_init"] == -2.5  # resolved kind default
    assert written["ppo"]["critic_warmup_rollouts"] == 2
    assert config_from_dict(written) == cfg.resolved()
    rows = list(csv.DictReader((out / "logs" / "progress.csv").open()))
    evals = [r for r in rows if r.get("eval/rms_mean")]
    assert len(evals) >= 3
    assert {"eval/rms_follower_0", "eval/u_tv_mean"} <= set(rows[0])
    assert any(
        p.name.startswith("events.out.tfevents") for p in (out / "logs").iterdir()
    )
    assert {p.name for p in (out / "checkpoints").iterdir()} == {
        "step_960",
        "step_1920",
    }
    history = list(csv.DictReader((out / "eval.csv").open()))
    assert len(history) == len(res.history) >= 4
    assert history[0]["timesteps"] == "0"
    policy = LearnedPolicy.load(out / "policy")
    assert policy.kind == "ppo-residual"
    assert policy.info["git_commit"] is None or len(policy.info["git_commit"]) == 40
    assert policy.train_config["period"] == 10
    summary = json.loads((out / "result.json").read_text())
    assert summary["timesteps"] == 2240
    assert summary["best"]["rms_mean"] > 0
    # critic warm-up: the first two updates leave the actor at exactly zero
    frozen = [r["train/actor_frozen"] for r in rows if r.get("train/actor_frozen")]
    assert frozen[:2] == ["1", "1"]
    assert frozen[2] == "0"
    pytest.importorskip("matplotlib")
    png = tmp_path / "curve.png"
    assert cli_main(["train", "curve", "--runs", str(out), "--out", str(png)]) == 0
    assert png.stat().st_size > 1000
    # a bundle acts as its network on VecNormalize-normalised inputs, computed
    # here by hand (the final actor has moved off its zero-initialised head)
    last = LearnedPolicy.load(out / "last")
    size = last.policy_input.size
    obs = np.random.default_rng(0).normal(size=(2, 5, size)).astype(np.float32)
    flat = obs.reshape(10, size).astype(np.float64)
    norm = (flat - last.obs_mean) / np.sqrt(last.obs_var + last.epsilon)
    acts = last.act(obs).reshape(10, -1)
    assert np.abs(acts).max() > 1e-3
    assert np.array_equal(acts, _actor_mean(last, np.clip(norm, -10, 10)))
    assert not np.allclose(acts, _actor_mean(last, flat), atol=1e-3)
    # the checkpoint of step 960 is a snapshot (taken before that update): its
    # actor is still the zero head of the critic warm-up, the final one is not
    ckpt = LearnedPolicy.load(out / "checkpoints" / "step_960")
    assert np.array_equal(ckpt.act(obs), np.zeros((2, 5, 1)))
    assert not np.array_equal(ckpt.obs_mean, last.obs_mean)  # statistics moved on


def _actor_mean(policy: LearnedPolicy, x: np.ndarray) -> np.ndarray:
    """Deterministic action of the SB3 actor for already normalised inputs."""
    pol = policy.model.policy
    with torch.no_grad():
        t = torch.as_tensor(x.astype(np.float32))
        feat = pol.extract_features(t, pol.pi_features_extractor)
        mean = pol.action_net(pol.mlp_extractor.forward_actor(feat)).numpy()
    return np.clip(mean, -1.0, 1.0).astype(np.float64)


@pytest.mark.slow
def test_same_seed_same_model(tmp_path) -> None:
    a = main(tiny_config(tmp_path, "a"))
    b = main(tiny_config(tmp_path, "b"))
    pa = LearnedPolicy.load(a.out / "last").model.policy.state_dict()
    pb = LearnedPolicy.load(b.out / "last").model.policy.state_dict()
    assert pa.keys() == pb.keys()
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    assert [h["rms_mean"] for h in a.history] == [h["rms_mean"] for h in b.history]
    other = replace_dotted(tiny_config(tmp_path, "c"), [("seed", 1)])
    pc = LearnedPolicy.load(main(other).out / "last").model.policy.state_dict()
    assert not all(torch.equal(pa[k], pc[k]) for k in pa)


def test_cli_train_ppo_from_scratch(tmp_path, capsys) -> None:
    out = tmp_path / "cli"
    args = ["train", "ppo", "--engine", "sb3", "--scenario", "default"]
    args += ["--timesteps", "600"]
    args += ["--seed", "3", "--n-envs", "2", "--horizon", "0.6", "--out", str(out)]
    args += ["--no-progress", "--set", "ppo.n_steps=32", "--set", "ppo.batch_size=64"]
    args += ["--set", "eval_horizon=0.6", "--set", "eval_freq=0"]
    args += ["--set", "checkpoint_freq=0", "--set", "tensorboard=false"]
    assert cli_main(args) == 0
    text = capsys.readouterr().out
    assert "masenv train ppo on default" in text
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["kind"] == "ppo"
    assert cfg["seed"] == 3
    assert cfg["ppo"]["log_std_init"] == 0.0
    assert LearnedPolicy.load(out / "policy").kind == "ppo"
    # committed as one run directory: a manifest, no staging left next to it
    manifest = json.loads((out / outputs.MANIFEST).read_text())
    assert manifest["kind"] == "train"
    assert {"config.json", "eval.csv", "result.json"} <= set(manifest["files"])
    assert [p.name for p in tmp_path.iterdir()] == ["cli"]
    assert cli_main(["train", "ppo", "--engine", "sb3", "--set", "ppo.no_such=1"]) == 2
    assert "unknown config field" in capsys.readouterr().err


def _files(root) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()
    }


class Tripwire(AssertionError):
    """Raised if a run starts building its environments although it is refused."""


def test_a_refused_run_leaves_its_out_untouched(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    (out / "policy").mkdir(parents=True)
    (out / outputs.MANIFEST).write_text("{}")  # an earlier run's directory
    (out / "config.json").write_text('{"kind": "earlier"}')
    (out / "policy" / "policy.json").write_text("{}")
    before = _files(out)
    args = ["train", "ppo", "--engine", "sb3", "--out", str(out), "--no-progress"]
    assert cli_main([*args, "--set", "env.command_scale=100"]) == 2
    assert "command scales" in capsys.readouterr().err
    assert _files(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_a_foreign_out_is_refused_before_any_work(
    tmp_path, capsys, monkeypatch
) -> None:
    import train.learn.sb3 as sb3

    def tripwire(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise Tripwire

    monkeypatch.setattr(sb3, "make_vec_env", tripwire)
    mine = tmp_path / "mine"
    (mine / "logs").mkdir(parents=True)
    (mine / "config.json").write_text("my own")
    (mine / "logs" / "progress.csv").write_text("my own")
    before = _files(mine)
    argv = ["train", "ppo", "--engine", "sb3", "--out", str(mine), "--no-progress"]
    assert cli_main(argv) == 2
    assert "no masenv run wrote" in capsys.readouterr().err
    assert _files(mine) == before


def test_ars_refuses_a_foreign_out_before_any_work(
    tmp_path, capsys, monkeypatch
) -> None:
    import train.learn.ars as ars

    def tripwire(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise Tripwire

    monkeypatch.setattr(ars, "train", tripwire)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "result.json").write_text("my own")
    assert cli_main(["train", "ars", "--out", str(mine), "--no-progress"]) == 2
    assert "no masenv run wrote" in capsys.readouterr().err
    assert _files(mine) == {"result.json": b"my own"}


def test_overrides_are_typed_and_validated() -> None:
    assert parse_override("ppo.learning_rate=1e-4") == ("ppo.learning_rate", 1e-4)
    assert parse_override("progress_bar=false") == ("progress_bar", False)
    assert parse_override("residual.base=pid") == ("residual.base", "pid")
    cfg = replace_dotted(
        TrainConfig(),
        [
            parse_override("ppo.net_arch=[32, 32]"),
            parse_override("residual.beta=(1, 2, 3, 4, 5)"),
            parse_override("residual.beta_floor=1"),
            parse_override("eval_seeds=7,8"),
            parse_override("ppo.target_kl=null"),
        ],
    )
    assert cfg.ppo.net_arch == (32, 32)
    assert cfg.residual.beta == (1.0, 2.0, 3.0, 4.0, 5.0)
    assert isinstance(cfg.residual.beta_floor, float)
    assert cfg.eval_seeds == (7, 8)
    assert cfg.ppo.target_kl is None
    assert config_from_dict(config_to_dict(cfg)) == cfg
    with pytest.raises(TypeError, match="unknown config field"):
        replace_dotted(TrainConfig(), [("ppo.lr", 1.0)])
    with pytest.raises(ValueError, match="n_steps"):
        replace_dotted(TrainConfig(), [("ppo.n_steps", 1.5)])
    with pytest.raises(ValueError, match="gamma"):
        PPOConfig(gamma=1.5)
    with pytest.raises(ValueError, match="scenario"):
        TrainConfig(scenario="nope")


def test_runs_refuse_the_benchmark_test_seeds() -> None:
    from train.bench.settings import BenchConfig
    from train.learn.config import TEST_SEEDS

    assert BenchConfig().seeds == TEST_SEEDS  # the guard follows the bench default
    with pytest.raises(ValueError, match=r"TrainConfig\.eval_seeds: \[3\] are test"):
        TrainConfig(kind="ppo", eval_seeds=(100, 3))
    with pytest.raises(ValueError, match=r"TrainConfig\.seed_offset: training copies"):
        TrainConfig(kind="ppo", seed_offset=0, seed=2, n_envs=8)
    TrainConfig(kind="ppo", seed_offset=0, seed=5, n_envs=8)  # copies 5..12: fine


def test_learning_curves_use_a_log_scale_for_wide_ranges() -> None:
    from train.learn.sb3 import LOG_SCALE_RANGE, wide_range

    # regression: the check read the axis limits, whose margin is below 0 -> never log
    assert wide_range([[3000.0, 900.0], [150.0, 140.0]])
    assert not wide_range([[150.0, 140.0], [LOG_SCALE_RANGE * 7.0]])  # 20x of 7 = 140
    assert not wide_range([[0.0, 5000.0]])  # a zero: no log axis
    assert not wide_range([])


def test_provenance_is_taken_before_training(tmp_path, monkeypatch) -> None:
    """Regression (seen in long runs): a merge into the checkout during a long run was
    recorded as the model's commit and source hashes, because provenance was read
    after training. Now the start state is recorded and any change is listed."""
    import train.learn.sb3 as tt

    real = tt.provenance
    calls = []

    def moving_checkout(command=None):
        prov = real(command)
        if calls:  # the tree "moves" after the first call
            prov["git_commit"] = "f" * 40
            prov["sha256"] = {**prov["sha256"], "controllers/atcbaic.py": "0" * 64}
        calls.append(prov["git_commit"])
        return prov

    monkeypatch.setattr(tt, "provenance", moving_checkout)
    res = main(tiny_config(tmp_path, "prov"))
    prov = json.loads((res.out / "provenance.json").read_text())
    assert prov["git_commit"] == calls[0] != "f" * 40
    assert prov["sources_changed_during_run"] == ["controllers/atcbaic.py"]
    summary = json.loads((res.out / "result.json").read_text())
    assert summary["git_commit"] == calls[0]
