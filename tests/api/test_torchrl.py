"""TorchRL: the PettingZoo env under ``PettingZooWrapper`` and the batched env.

Regression: ``PettingZooWrapper.rollout()`` failed on the landed env (per-agent
``x`` of different lengths, reset infos without ``TimeLimit.truncated``, a string
``reason``). These tests run the real client across episode ends and its own spec
checker, and check the batched ``ConsensusTorchRLEnv`` against ``BatchedCore`` and
the ParallelEnv bit for bit. They skip when torchrl (the ``clients`` extra) is
absent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import masenv  # noqa: E402
from masenv.clients.infos import END_DIVERGED, END_HORIZON, FULL_KEYS  # noqa: E402
from masenv.clients.torchrl_env import ConsensusTorchRLEnv, per_env_seeds  # noqa: E402
from masenv.simulator.core import BatchedCore  # noqa: E402

SHORT = 0.4  # s: a 20-step horizon at the default 20 ms env period
HORIZON_STEPS = 20


pytestmark = pytest.mark.usefixtures("torch_one_thread_quiet")


# ----------------------------------------------------------- PettingZooWrapper
@pytest.mark.parametrize("scenario", ["default", "homogeneous"])
def test_pettingzoo_wrapper_rollout_across_episode_ends(scenario: str) -> None:
    env = PettingZooWrapper(
        masenv.parallel_env(scenario, horizon=SHORT), return_state=True, use_mask=False
    )
    env.set_seed(0)
    steps = 2 * HORIZON_STEPS + 5
    td = env.rollout(steps, break_when_any_done=False)
    assert td.batch_size == (steps,)
    done = td["next", "done"].reshape(-1)
    assert done.nonzero().reshape(-1).tolist() == [19, 39]
    info = td["next", "follower", "info"]
    assert set(info.keys()) == set(FULL_KEYS)
    n_max = max(a.order for a in masenv.parallel_env(scenario).scenario.agents)
    assert info["x"].shape == (steps, 5, n_max)
    assert (info["end_reason"][19] == END_HORIZON).all()
    assert info["TimeLimit.truncated"][19].bool().all()
    assert not info["TimeLimit.truncated"][18].bool().any()
    assert td["next", "follower", "truncated"][19].all()
    assert not td["next", "follower", "terminated"].any()
    # the reset after the episode end starts a new episode (time feature 0)
    assert (td["follower", "observation"][20, :, -1] == 0).all()
    assert td["next", "state"].shape == (steps, env.state_space.shape[0])
    check_env_specs(env)


def test_pettingzoo_wrapper_infos_equal_the_env_infos() -> None:
    par = masenv.parallel_env(horizon=SHORT)
    env = PettingZooWrapper(par, return_state=True, use_mask=False)
    twin = masenv.parallel_env(horizon=SHORT)
    env.set_seed(3)
    _, infos = twin.reset(seed=3)
    td = env.rollout(5, break_when_any_done=False)
    actions = td["follower", "action"].numpy()
    for k in range(5):
        *_, infos = twin.step(dict(zip(twin.possible_agents, actions[k], strict=True)))
        got = td["next", "follower", "info"][k]
        for j, a in enumerate(twin.possible_agents):
            for key in FULL_KEYS:
                want = np.asarray(infos[a][key], dtype=np.float32)
                assert np.array_equal(got[key][j].numpy(), want), (k, a, key)
        assert np.array_equal(td["next", "state"][k].numpy(), twin.state())


def test_pettingzoo_wrapper_divergence_is_terminated() -> None:
    env = PettingZooWrapper(
        masenv.parallel_env(state_bound=3.0), return_state=True, use_mask=False
    )
    env.set_seed(0)
    td = env.rollout(200, policy=lambda td: _full_command(env, td))
    last = td[-1]["next"]
    assert last["done"].all()
    assert last["terminated"].all()
    assert not last["truncated"].any()
    assert (last["follower", "info", "end_reason"] == END_DIVERGED).all()
    reward_clip = masenv.parallel_env().scenario.reward.reward_clip
    assert (last["follower", "reward"] == -reward_clip).all()


def _full_command(env: Any, td: Any) -> Any:
    td.set(
        ("follower", "action"),
        torch.ones(env.full_action_spec["follower", "action"].shape),
    )
    return td


def test_pettingzoo_wrapper_aec_env() -> None:
    env = PettingZooWrapper(masenv.env(horizon=SHORT), return_state=True, use_mask=True)
    env.set_seed(0)
    n = 5
    steps = 2 * n * HORIZON_STEPS + 7  # every agent acts once per cycle
    td = env.rollout(steps, break_when_any_done=False)
    done = td["next", "done"].reshape(-1).nonzero().reshape(-1).tolist()
    assert len(done) >= 2  # two whole episodes
    end = done[0]
    for j in range(n):
        info = td["next", f"follower_{j}", "info"][end]
        assert info["end_reason"].item() == END_HORIZON
        assert info["x"].shape == (1, 3)
    check_env_specs(env)


# ------------------------------------------------------- ConsensusTorchRLEnv
def test_batched_env_specs_and_rollout_with_auto_reset() -> None:
    env = ConsensusTorchRLEnv(num_envs=3, horizon=SHORT)
    check_env_specs(env)
    env.set_seed(11)
    steps = 2 * HORIZON_STEPS + 3
    td = env.rollout(steps, break_when_any_done=False)
    assert td.batch_size == (3, steps)
    done = td["next", "done"][..., 0]
    assert done.any(dim=0).nonzero().reshape(-1).tolist() == [19, 39]
    assert done[:, [19, 39]].all()
    assert td["next", "truncated"][:, 19].all()
    assert td["next", "follower", "truncated"][:, 19].all()
    assert not td["next", "terminated"].any()
    assert (td["next", "follower", "info", "end_reason"][:, 19] == END_HORIZON).all()
    assert (td["follower", "observation"][:, 20, :, -1] == 0).all()  # reset: t = 0
    assert td["next", "state"].shape == (3, steps, env.state_layout.size)
    assert td["next", "follower", "reward"].shape == (3, steps, 5, 1)


def test_batched_env_equals_the_core_and_the_parallel_env() -> None:
    """Differential: same seeds and actions give the same trajectory, bit for bit."""
    b, steps = 3, 2 * HORIZON_STEPS + 4
    kw = {"horizon": SHORT, "noise_std": 1e-3, "x0_std": 0.05}
    env = ConsensusTorchRLEnv(num_envs=b, **kw)
    env.set_seed(5)
    seeds = env.env_seeds
    assert seeds == per_env_seeds(5, b)
    assert len(set(seeds)) == b
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.2, 1.2, (steps, b, 5, 1)).astype(np.float32)
    it = iter(actions)

    def policy(td: Any) -> Any:
        td.set(("follower", "action"), torch.as_tensor(next(it)))
        return td

    td = env.rollout(steps, policy=policy, break_when_any_done=False)
    scn = env.scenario
    core = BatchedCore(scn, b)
    obs = core.reset(seeds)
    assert np.array_equal(td["follower", "observation"][:, 0].numpy(), obs)
    singles = [masenv.parallel_env(scn) for _ in range(b)]
    for e, s in zip(singles, seeds, strict=True):
        e.reset(seed=s)
    agents = singles[0].possible_agents
    for k in range(steps):
        act = np.clip(actions[k].astype(np.float64), -1.0, 1.0)
        obs, rew, _ = core.step(act)
        got = td["next"][:, k]
        assert np.array_equal(got["follower", "observation"].numpy(), obs), k
        assert np.array_equal(
            got["follower", "reward"].numpy()[..., 0], rew.astype(np.float32)
        ), k
        clipped = (np.abs(actions[k]) > 1.0)[..., 0]
        assert np.array_equal(
            got["follower", "info", "action_clipped"].numpy()[..., 0], clipped
        )
        for e, env_single in enumerate(singles):
            out = env_single.step(dict(zip(agents, actions[k, e], strict=True)))
            for j, a in enumerate(agents):
                assert np.array_equal(out[0][a], obs[e, j])
            assert np.array_equal(got["state"][e].numpy(), env_single.state())
            if not env_single.agents:
                env_single.reset()
        if (k + 1) % HORIZON_STEPS == 0:
            core.reset()  # the TorchRL env reset every env: continue the streams


def test_batched_env_partial_reset_leaves_the_other_envs_alone() -> None:
    b = 4
    env = ConsensusTorchRLEnv(num_envs=b, state_bound=3.0)
    env.set_seed(2)
    seeds = env.env_seeds
    td = env.reset()
    core = BatchedCore(env.scenario, b)
    core.reset(seeds)
    act = np.zeros((b, 5, 1), np.float32)
    act[1] = 1.0  # env 1 diverges, the others do not
    diverged_at = None
    for k in range(150):
        td.set(("follower", "action"), torch.as_tensor(act))
        td_next = env.step(td)["next"]
        obs, _, _ = core.step(act.astype(np.float64))
        assert np.array_equal(
            td_next["follower", "observation"][[0, 2, 3]].numpy(), obs[[0, 2, 3]]
        )
        if td_next["done"].any():
            assert td_next["done"][:, 0].tolist() == [False, True, False, False]
            assert td_next["terminated"][1].item()
            assert (
                td_next["follower", "reward"][1] == -env.scenario.reward.reward_clip
            ).all()
            diverged_at = k
            break
        td = td_next
    assert diverged_at is not None
    before = env.core.x[[0, 2, 3]].copy()
    reset = env.reset(td_next.clone().set("_reset", td_next["done"].clone()))
    assert np.array_equal(env.core.x[[0, 2, 3]], before)  # untouched
    assert (reset["follower", "observation"][1, :, -1] == 0).all()  # env 1 restarted
    assert not reset["done"].any()
    # env 1 continued its own stream (not reseeded): the ParallelEnv twin agrees
    twin = masenv.parallel_env(env.scenario)
    twin.reset(seed=seeds[1])
    while twin.agents:
        twin.step(dict.fromkeys(twin.possible_agents, np.ones(1, np.float32)))
    obs_twin, _ = twin.reset()
    for j, a in enumerate(twin.possible_agents):
        assert np.array_equal(
            reset["follower", "observation"][1, j].numpy(), obs_twin[a]
        )


def test_batched_env_seeding_and_bad_actions() -> None:
    a, b = (
        ConsensusTorchRLEnv(num_envs=2, x0_std=0.05),
        ConsensusTorchRLEnv(num_envs=2, x0_std=0.05),
    )
    a.set_seed(9)
    b.set_seed(9)
    ta, tb = a.reset(), b.reset()
    assert torch.equal(ta["follower", "observation"], tb["follower", "observation"])
    assert not torch.equal(
        ta["follower", "observation"][0], ta["follower", "observation"][1]
    )
    x_before = a.core.x.copy()
    bad = torch.zeros(2, 5, 1)
    bad[1, 3, 0] = float("nan")
    ta.set(("follower", "action"), bad)
    with pytest.raises(ValueError, match=r"env 1, follower_3.*NaN"):
        a.step(ta)
    assert np.array_equal(a.core.x, x_before)
    with pytest.raises(ValueError, match="seed"):
        a.set_seed(-3)
    with pytest.raises(ValueError, match="num_envs"):
        ConsensusTorchRLEnv(num_envs=0)


def test_batched_env_under_a_torchrl_collector() -> None:
    """A TorchRL collector (random policy) resets the ended envs between batches."""
    from torchrl.collectors import Collector

    env = ConsensusTorchRLEnv(num_envs=4, horizon=SHORT)
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=4 * 30, total_frames=4 * 60)
    dones = []
    for batch in collector:
        assert batch.batch_size == (4, 30)
        assert batch["next", "follower", "reward"].shape == (4, 30, 5, 1)
        assert torch.isfinite(batch["next", "state"]).all()
        dones.append(int(batch["next", "done"].sum()))
    collector.shutdown()
    assert dones == [4, 8]  # steps 20 | 40 and 60 of every env end an episode


def _stepped(env: ConsensusTorchRLEnv, steps: int) -> Any:
    """Reset every env, then take ``steps`` zero-action steps; the last ``next``."""
    td = env.reset()
    for _ in range(steps):
        td.set(("follower", "action"), torch.zeros(env.num_envs, 5, 1))
        td = env.step(td)["next"]
    return td


def test_batched_env_partial_reset_keeps_the_other_envs_step_counters() -> None:
    """Only the masked env restarts its step count: the others truncate on time."""
    limit, before = 10, 3
    env = ConsensusTorchRLEnv(num_envs=3, max_steps=limit)
    td = _stepped(env, before)
    mask = torch.tensor([[False], [True], [False]])
    td = env.reset(td.clone().set("_reset", mask))
    ends = {}
    for k in range(before + 1, limit + before + 1):
        td.set(("follower", "action"), torch.zeros(3, 5, 1))
        td = env.step(td)["next"]
        for e in np.flatnonzero(td["truncated"][:, 0].numpy()):
            ends.setdefault(int(e), k)
    assert ends == {0: limit, 2: limit, 1: limit + before}


NOT_BOOL = "_reset: expected a torch.bool"


@pytest.mark.parametrize(
    ("mask", "exc", "pattern"),
    [
        (
            torch.tensor([[0.0], [0.5], [0.0]]),
            TypeError,
            "_reset: expected a torch.bool",
        ),
        (torch.tensor([0, 1, 0]), TypeError, "_reset: expected a torch.bool"),
        (torch.ones(3, 2, dtype=torch.bool), ValueError, "_reset: expected shape"),
        (torch.ones(3, 5, 1, dtype=torch.bool), ValueError, "_reset: expected shape"),
    ],
)
def test_batched_env_rejected_reset_mask_changes_nothing(
    mask: Any, exc: type, pattern: str
) -> None:
    env = ConsensusTorchRLEnv(num_envs=3, max_steps=10)
    td = _stepped(env, 3)
    x, steps = env.core.x.copy(), env._steps.copy()
    with pytest.raises(exc, match=pattern):
        env.reset(td.clone().set("_reset", mask))
    assert np.array_equal(env.core.x, x)
    assert steps.tolist() == [3, 3, 3]
    assert env._steps.tolist() == [3, 3, 3]


HALF_AND_FULL = (torch.float32, torch.bfloat16, torch.float16)


def test_batched_env_half_precision_actions_equal_float32_ones() -> None:
    envs = [ConsensusTorchRLEnv(num_envs=2, max_steps=10) for _ in range(3)]
    act = torch.tensor([0.5, -0.25, 1.0, 0.125, -1.0]).reshape(1, 5, 1).repeat(2, 1, 1)
    outs = []
    for env, dtype in zip(envs, HALF_AND_FULL, strict=True):
        env.set_seed(0)
        td = env.reset()
        td.set(("follower", "action"), act.to(dtype))
        outs.append(env.step(td)["next", "follower", "observation"])
    assert torch.equal(outs[0], outs[1])
    assert torch.equal(outs[0], outs[2])
    td.set(("follower", "action"), torch.zeros(2, 5, 1, dtype=torch.complex64))
    with pytest.raises(TypeError, match=r"follower\.action: expected real numbers"):
        envs[2].step(td)


def test_batched_env_unusable_device_is_named() -> None:
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"device: 'cuda' is not usable"):
            ConsensusTorchRLEnv(num_envs=2, device="cuda")
    with pytest.raises(ValueError, match=r"device: 'nonsense' is not usable"):
        ConsensusTorchRLEnv(num_envs=2, device="nonsense")
    with pytest.raises(TypeError, match="device: expected a string"):
        ConsensusTorchRLEnv(num_envs=2, device=3.5)


def test_make_env_is_the_batched_env_and_torchrl_env_an_attribute() -> None:
    """VMAS-style entry point; ``masenv.torchrl_env`` without importing it first."""
    env = masenv.make_env("default", num_envs=3, device="cpu", seed=4, max_steps=5)
    assert isinstance(env, ConsensusTorchRLEnv)
    assert env.batch_size == torch.Size([3])
    assert env.env_seeds == per_env_seeds(4, 3)
    td = env.reset()
    assert td["follower", "observation"].shape == (3, 5, env.core.obs.shape[-1])
    assert td["follower", "observation"].device == torch.device("cpu")
    assert masenv.torchrl_env.ConsensusTorchRLEnv is ConsensusTorchRLEnv
    with pytest.raises(ValueError, match="device: 'nonsense'"):
        masenv.make_env(num_envs=2, device="nonsense")
    with pytest.raises(AttributeError, match="no attribute 'torchrl_envs'"):
        masenv.torchrl_envs  # noqa: B018


def test_import_masenv_imports_no_torch_until_torchrl_env_is_used() -> None:
    import subprocess
    import sys

    code = (
        "import sys, masenv\n"
        "assert 'torch' not in sys.modules, 'import masenv imported torch'\n"
        "env = masenv.torchrl_env.ConsensusTorchRLEnv(num_envs=2)\n"
        "assert 'torch' in sys.modules\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "ok"
