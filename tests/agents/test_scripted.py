"""ScriptedPolicy: the PettingZoo dict path equals the batched array path."""

from __future__ import annotations

import numpy as np
import pytest

import controllers
import masenv
from agents import ScriptedPolicy
from masenv.simulator.core import BatchedCore

HORIZON = 1.0  # s: 500 controller ticks at the 2 ms design rate


@pytest.mark.parametrize("name", ["pid", "atcbaic"])
@pytest.mark.parametrize("scenario", ["default", "comm-delay"])
def test_parallel_env_path_equals_batched_path(name: str, scenario: str) -> None:
    env = masenv.parallel_env(scenario, substeps=1, horizon=HORIZON)
    ctx = controllers.ControlContext.from_scenario(env.scenario)
    dict_policy = ScriptedPolicy(controllers.make(name, ctx))
    obs, _ = env.reset(seed=7)
    dict_policy.reset(seed=7)
    xs, obs_trace = [], []
    while env.agents:
        obs, _, _, _, _ = env.step(dict_policy.act_dict(obs))
        xs.append(env.core.x[0].copy())
        obs_trace.append(np.stack([obs[a] for a in env.possible_agents]))

    core = BatchedCore(env.scenario, 1)
    arr_policy = ScriptedPolicy(controllers.make(name, ctx))
    o = core.reset([7])
    arr_policy.reset(num_envs=1)
    for k in range(len(xs)):
        o, _, _ = core.step(arr_policy.act(o))
        assert np.array_equal(core.x[0], xs[k]), f"state differs at step {k}"
        assert np.array_equal(o[0], obs_trace[k]), f"observation differs at step {k}"


def test_batch_of_policies_equals_single_runs() -> None:
    scn = masenv.parallel_env("default", substeps=1, horizon=HORIZON).scenario
    scn = scn.replace(sim=scn.sim.__class__(**{**_fields(scn.sim), "x0_std": 0.05}))
    ctx = controllers.ControlContext.from_scenario(scn)
    seeds = [3, 4, 5]
    core = BatchedCore(scn, len(seeds))
    pol = ScriptedPolicy(controllers.make("atcbaic", ctx))
    o = core.reset(seeds)
    pol.reset(num_envs=len(seeds))
    for _ in range(200):
        o, _, _ = core.step(pol.act(o))
    for b, seed in enumerate(seeds):
        single = BatchedCore(scn, 1)
        p1 = ScriptedPolicy(controllers.make("atcbaic", ctx))
        o1 = single.reset([seed])
        p1.reset(num_envs=1)
        for _ in range(200):
            o1, _, _ = single.step(p1.act(o1))
        assert np.array_equal(single.x[0], core.x[b])


def test_act_before_reset_and_bad_shape() -> None:
    env = masenv.parallel_env("default", substeps=1)
    pol = ScriptedPolicy(
        controllers.make("pid", controllers.ControlContext.from_scenario(env.scenario))
    )
    with pytest.raises(RuntimeError, match="before reset"):
        pol.act(np.zeros((1, 5, env.layout.size)))
    pol.reset(num_envs=2)
    with pytest.raises(ValueError, match="obs: expected shape"):
        pol.act(np.zeros((1, 5, env.layout.size)))


def _fields(obj: object) -> dict[str, object]:
    import dataclasses

    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
