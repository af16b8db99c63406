"""BenchMARL: the consensus task class, and MAPPO and IPPO end to end on it.

Regression: BenchMARL could not run on the package (no task class; under the old
torchrl pin its import failed). These tests build the task's envs and specs the way
BenchMARL's ``Experiment`` does, then train MAPPO and IPPO for a few iterations
through BenchMARL itself, reload the checkpoint, export it as a bundle and bench
it as a row (also through ``masenv train ... --engine benchmarl``). They skip when
BenchMARL (the ``benchmarl`` extra) is absent.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("benchmarl")
from benchmarl.experiment import Experiment  # noqa: E402
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type  # noqa: E402

from agents import benchmarl_policy as bp  # noqa: E402
from agents.benchmarl_policy import export_bundle  # noqa: E402
from agents.policies import load_policy  # noqa: E402
from masenv import scenarios  # noqa: E402
from masenv.clients import benchmarl_task as bt  # noqa: E402
from masenv.clients.torchrl_env import ConsensusTorchRLEnv  # noqa: E402
from train.bench.tuning_info import bundle_tuning  # noqa: E402

GROUP = "follower"
N_AGENTS = 5  # the default scenario
STEPS = 20  # a short episode keeps BenchMARL's evaluation rollouts cheap
FRAMES = 400  # frames per iteration: 20 envs x 20 steps
ITERS = 2


pytestmark = pytest.mark.usefixtures("torch_one_thread_quiet")


def _task(**config: Any) -> bt.ConsensusTaskClass:
    return bt.ConsensusTask.DEFAULT.get_task({"max_steps": STEPS, **config})


# -------------------------------------------------------------- configuration
def test_the_enum_lists_every_built_in_scenario() -> None:
    assert {bt.scenario_of(m.name) for m in bt.ConsensusTask} == set(scenarios.names())
    task = bt.ConsensusTask.NO_DELAY.get_task()
    assert task.config["scenario"] == "no-delay"
    assert task.config == {**bt.TASK_DEFAULTS, "scenario": "no-delay"}
    assert bt.ConsensusTask.env_name() == bt.ENV_NAME


@pytest.mark.parametrize(
    ("config", "error", "field"),
    [
        ({"horizon": 1.0}, ValueError, "horizon"),
        ({"scenario": "nope"}, ValueError, "scenario"),
        ({"scenario": 3}, TypeError, "scenario"),
        ({"max_steps": 0}, ValueError, "max_steps"),
        ({"max_steps": 2.5}, TypeError, "max_steps"),
        ({"info_level": "all"}, ValueError, "info_level"),
        ({"reward_scale": 0.0}, ValueError, "reward_scale"),
        ({"reward_scale": float("nan")}, ValueError, "reward_scale"),
        ({"overrides": [("dt", 0.01)]}, TypeError, "overrides"),
        ({"overrides": {"horizon": -1.0}}, ValueError, "horizon"),
        ({"overrides": {"no_such_field": 1}}, TypeError, "no_such_field"),
    ],
)
def test_bad_task_configs_name_the_key(
    config: dict[str, Any], error: type[Exception], field: str
) -> None:
    with pytest.raises(error, match=field):
        bt.ConsensusTask.DEFAULT.get_task(config)


def test_bad_experiment_arguments_fail_before_building() -> None:
    with pytest.raises(ValueError, match="algorithm"):
        bt.make_experiment("qmix")
    with pytest.raises(ValueError, match="max_n_framez"):
        bt.make_experiment("ippo", max_n_framez=10)
    with pytest.raises(TypeError, match="hidden"):
        bt.make_experiment("ippo", hidden=[64])
    with pytest.raises(ValueError, match="hidden"):
        bt.make_experiment("ippo", hidden=(0,))
    with pytest.raises(TypeError, match="task"):
        bt.make_experiment("ippo", task=bt.ConsensusTask.DEFAULT)
    with pytest.raises(ValueError, match="scale_mapingg"):
        bt.make_experiment("ippo", algorithm_fields={"scale_mapingg": "x"})


def test_the_task_refuses_discrete_actions() -> None:
    task = _task()
    assert task.supports_continuous_actions()
    assert not task.supports_discrete_actions()
    with pytest.raises(ValueError, match="continuous_actions"):
        task.get_env_fun(2, continuous_actions=False, seed=0, device="cpu")


# ---------------------------------------------------------------- env + specs
def test_env_fun_builds_the_seeded_batched_env() -> None:
    task = _task(overrides={"horizon": 1.0})
    env = task.get_env_fun(3, continuous_actions=True, seed=7, device="cpu")()
    assert isinstance(env, ConsensusTorchRLEnv)
    assert env.batch_size == (3,)
    assert task.max_steps(env) == STEPS
    assert env.scenario.sim.horizon == 1.0
    twin = ConsensusTorchRLEnv("default", num_envs=3, horizon=1.0)
    twin.set_seed(7)
    np.testing.assert_array_equal(
        env.reset()[GROUP, "observation"].numpy(),
        twin.reset()[GROUP, "observation"].numpy(),
    )


def test_specs_split_observations_infos_state_and_actions() -> None:
    task = _task(info_level="full")
    env = task.get_env_fun(4, continuous_actions=True, seed=0, device="cpu")()
    assert task.group_map(env) == {GROUP: [f"follower_{j}" for j in range(N_AGENTS)]}
    obs = task.observation_spec(env)
    assert set(obs.keys(True, True)) == {(GROUP, "observation")}
    dim = env.observation_spec[GROUP, "observation"].shape[-1]
    assert obs[GROUP, "observation"].shape == (N_AGENTS, dim)  # no batch dim
    state = task.state_spec(env)
    assert set(state.keys()) == {"state"}
    assert state["state"].shape == (env.state_layout.size,)
    info = task.info_spec(env)
    assert {k[1] for k in info.keys(True, True)} == {"info"}
    assert info[GROUP, "info", "x"].shape[0] == N_AGENTS
    act = task.action_spec(env)
    assert act[GROUP, "action"].shape == (N_AGENTS, env.core.action_dim)
    assert task.action_mask_spec(env) is None
    assert not task.has_render(env)
    # the env itself is unchanged by the spec views
    assert (GROUP, "info") in env.observation_spec.keys(True)


def test_info_spec_is_none_without_infos() -> None:
    task = _task(info_level="none")
    env = task.get_env_fun(2, continuous_actions=True, seed=0, device="cpu")()
    assert task.info_spec(env) is None
    assert set(task.observation_spec(env).keys(True, True)) == {(GROUP, "observation")}


def test_reward_scale_scales_the_reward_benchmarl_sees() -> None:
    scale = 1e-3
    raw, scaled = _task(), _task(reward_scale=scale)
    assert raw.get_env_transforms(raw.get_env_fun(2, True, 0, "cpu")()) == []
    env = scaled.get_env_fun(2, True, 0, "cpu")()
    env = TransformedEnv(env, scaled.get_env_transforms(env)[0])
    base = raw.get_env_fun(2, True, 0, "cpu")()
    td, td0 = env.reset(), base.reset()
    action = torch.full((2, N_AGENTS, 1), 0.3)
    td[GROUP, "action"] = action
    td0[GROUP, "action"] = action.clone()
    got = env.step(td)["next", GROUP, "reward"]
    want = base.step(td0)["next", GROUP, "reward"]
    assert not torch.equal(want, torch.zeros_like(want))
    torch.testing.assert_close(got, want * scale)


# ------------------------------------------------------------- end to end
def _flat_params(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1).clone() for p in module.parameters()])


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_benchmarl_trains_and_reloads(algorithm: str, tmp_path: Path) -> None:
    exp = bt.make_experiment(
        algorithm,
        _task(),
        seed=0,
        hidden=(32, 32),
        max_n_frames=ITERS * FRAMES,
        on_policy_collected_frames_per_batch=FRAMES,
        on_policy_n_envs_per_worker=FRAMES // STEPS,
        on_policy_n_minibatch_iters=2,
        on_policy_minibatch_size=100,
        evaluation_interval=FRAMES,
        evaluation_episodes=2,
        save_folder=str(tmp_path),
        checkpoint_at_end=True,
    )
    critic = exp.algorithm.get_critic(GROUP)
    # MAPPO's critic is centralised on the global state, IPPO's reads observations
    want_key = "state" if algorithm == "mappo" else (GROUP, "observation")
    assert want_key in critic.in_keys
    policy = exp.policy
    before = _flat_params(policy)
    exp.run()
    after = _flat_params(policy)
    assert exp.total_frames == ITERS * FRAMES
    assert exp.n_iters_performed == ITERS
    assert not torch.equal(before, after)  # the optimiser moved the policy
    assert torch.isfinite(after).all()
    # BenchMARL pickled the task next to the checkpoint; reloading restores both
    with open(exp.folder_name / "config.pkl", "rb") as f:
        task = pickle.load(f)
    assert isinstance(task, bt.ConsensusTaskClass)
    assert task.config == _task().config
    (ckpt,) = (exp.folder_name / "checkpoints").glob("*.pt")
    again = Experiment.reload_from_file(str(ckpt))
    torch.testing.assert_close(_flat_params(again.policy), after)
    # BenchMARL's evaluation return is the env's: the trained policy's
    # deterministic episode, re-run here, sums to the logged return
    (log,) = exp.folder_name.glob("*.json")
    runs = json.loads(log.read_text())[bt.ENV_NAME]["default"][algorithm]["seed_0"]
    logged = runs[f"step_{ITERS}"]["return"]
    assert len(logged) == 2
    env = _task().get_env_fun(1, True, 0, "cpu")()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(STEPS, policy=exp.policy)
    assert td.batch_size == (1, STEPS)
    assert td["next", "done"][0, -1].all()  # one whole episode
    mine = td["next", GROUP, "reward"].sum(1).mean().item()
    assert logged == pytest.approx([mine, mine], rel=1e-5)
    # the checkpoint as a bundle: the same deterministic actions, then a bench row
    bundle = export_bundle(ckpt, tmp_path / "bundle")
    policy = load_policy(bundle)
    kind = bp.KINDS[algorithm]
    assert isinstance(policy, bp.BenchmarlPolicy)
    assert (policy.kind, policy.scenario) == (kind, "default")
    np.testing.assert_allclose(
        policy.act(td[GROUP, "observation"][0].numpy()),
        td[GROUP, "action"][0].numpy(),
        rtol=1e-5,
        atol=1e-6,
    )
    tuning = bundle_tuning(bundle)
    assert tuning["budget_agent_steps"] == ITERS * FRAMES * N_AGENTS
    assert tuning["budget_env_s"] == pytest.approx(ITERS * FRAMES * 0.02)
    _bench_row(kind, bundle, tmp_path / "bench")


def _bench_row(kind: str, bundle: Path, out: Path) -> None:
    from train.bench import execute, planning, settings

    cfg = settings.BenchConfig(
        controllers=(kind,),
        policies={kind: str(bundle)},
        seeds=(0,),
        horizon=0.2,
        figures=False,
        progress=False,
        out=str(out),
    )
    (task,) = planning.plan(cfg)
    res = execute.run_task(task)
    assert res.controller == kind
    assert np.isfinite(res.metrics["rms"]).all()


def test_masenv_train_engine_benchmarl_writes_a_bundle_bench_loads(
    tmp_path: Path,
) -> None:
    from train.cli import main

    out = tmp_path / "run"
    argv = [
        "train",
        "ppo",
        "--engine",
        "benchmarl",
        "--timesteps",
        str(FRAMES * N_AGENTS),
    ]
    argv += ["--out", str(out), "--set", f"task.max_steps={STEPS}"]
    for key, value in (
        ("on_policy_collected_frames_per_batch", FRAMES),
        ("on_policy_n_envs_per_worker", FRAMES // STEPS),
        ("on_policy_n_minibatch_iters", 1),
        ("on_policy_minibatch_size", 100),
        ("evaluation", "false"),
        ("algorithm.scale_mapping", "biased_softplus_0.2"),
        ("hidden", "(16,)"),
    ):
        argv += ["--set", f"{key}={value}"]
    assert main(argv) == 0
    meta = json.loads((out / "best" / "policy.json").read_text())
    assert (meta["engine"], meta["kind"], meta["algorithm"]) == (
        "benchmarl",
        "ppo",
        "ippo",
    )
    assert meta["frames"] == FRAMES
    assert meta["task_config"]["max_steps"] == STEPS
    assert meta["tuning"]["cpu_s"] > 0
    with open(out / "best" / bp.CONFIG_FILE, "rb") as f:  # BenchMARL's layout
        _, task_config, algorithm_config, model_config = (
            pickle.load(f) for _ in range(4)
        )
    assert task_config["max_steps"] == STEPS
    assert algorithm_config.scale_mapping == "biased_softplus_0.2"
    assert list(model_config.num_cells) == [16]
    policy = load_policy(out / "best")
    with pytest.raises(ValueError, match="agents"):
        policy.check(scenarios.get("large-20"))
