"""The reward computed by hand for known states (RewardConfig, docs/model.md §6.3).

Three first-order followers with x' = b u (ideal actuators, no drift, no delays,
no noise) on a weighted graph, so every state after a step is known in closed form
and the reward of every agent can be written out term by term:

    r_j = -min(eps_j^2 + lambda_c sum_k a_jk (y_j - y_k)^2
               + lambda_u u_j^2 + lambda_du (u_j - u_j,prev)^2, reward_clip)

with eps_j = y_j - y_r(t), y_r = sin(0.5 t) (the default leader) and u in physical
units. All weights differ from each other and from 1, so scaling one term (e.g.
lambda_c x3) or dropping one (lambda_du) changes the numbers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import masenv
from masenv.scenarios.paper import identified
from masenv.simulator.config import (
    ActuatorConfig,
    AgentConfig,
    GraphConfig,
    RewardConfig,
    Scenario,
    SimConfig,
)
from masenv.simulator.core import BatchedCore

DT = 0.01
U_MAX = 4.0
GAIN = (1.5, 0.8, 2.0)
X0 = (0.3, -0.2, 0.5)
ADJ = ((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.5, 1.5, 0.0))
PIN = (1.0, 0.0, 0.0)
WEIGHTS = {"lambda_c": 0.7, "lambda_u": 0.3, "lambda_du": 0.11}
ACTIONS = np.array([[0.5, -0.25, 1.0], [-0.75, 0.5, 0.2], [0.1, 0.1, -1.0]])


def _scenario(reward_clip: float = 1e9) -> Scenario:
    agents = tuple(
        AgentConfig(
            name=f"a{j}",
            kind="ugv",
            order=1,
            gain=GAIN[j],
            drift=((),),
            delays=(0.0,),
            x0=(X0[j],),
            actuator=ActuatorConfig(kind="none"),
        )
        for j in range(3)
    )
    return Scenario(
        name="reward-known",
        agents=agents,
        nominal=tuple(identified(a) for a in agents),
        graph=GraphConfig(adjacency=ADJ, pinning=PIN),
        sim=SimConfig(dt=DT, substeps=1, horizon=1.0, u_max=U_MAX),
        reward=RewardConfig(**WEIGHTS, reward_clip=reward_clip),
    )


def _by_hand(clip: float = 1e9) -> list[np.ndarray]:
    """Rewards of every step, from x_{k+1} = x_k + dt b u_k (exact: RHS constant)."""
    x = np.array(X0)
    u_prev = np.zeros(3)
    out = []
    for k, a in enumerate(ACTIONS):
        u = a * U_MAX
        x = x + DT * np.array(GAIN) * u
        t = (k + 1) * DT
        y_r = math.sin(0.5 * t)
        r = np.empty(3)
        for j in range(3):
            eps = x[j] - y_r
            dis = sum(ADJ[j][k2] * (x[j] - x[k2]) ** 2 for k2 in range(3))
            cost = (
                eps**2
                + WEIGHTS["lambda_c"] * dis
                + WEIGHTS["lambda_u"] * u[j] ** 2
                + WEIGHTS["lambda_du"] * (u[j] - u_prev[j]) ** 2
            )
            r[j] = -min(cost, clip)
        out.append(r)
        u_prev = u
    return out


def test_core_reward_equals_the_formula_by_hand() -> None:
    core = BatchedCore(_scenario(), 2)
    core.reset([0, 1])
    for k, expected in enumerate(_by_hand()):
        _, rew, div = core.step(np.broadcast_to(ACTIONS[k][None, :, None], (2, 3, 1)))
        assert not div.any()
        np.testing.assert_allclose(rew[0], expected, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(rew[0], rew[1])


def test_parallel_env_reward_equals_the_formula_by_hand() -> None:
    env = masenv.parallel_env(_scenario())
    env.reset(seed=0)
    for k, expected in enumerate(_by_hand()):
        actions = {f"follower_{j}": np.array([ACTIONS[k][j]]) for j in range(3)}
        _, rew, _, _, _ = env.step(actions)
        got = np.array([rew[f"follower_{j}"] for j in range(3)])
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


def test_each_term_matters() -> None:
    """The hand formula is sensitive to every weight (a mutant cannot hide)."""
    core = BatchedCore(_scenario(), 1)
    core.reset([0])
    core.step(ACTIONS[0][None, :, None])
    _, rew2, _ = core.step(ACTIONS[1][None, :, None])
    exact = _by_hand()[1]
    np.testing.assert_allclose(rew2[0], exact, rtol=1e-12)
    for name, factor in (("lambda_c", 3.0), ("lambda_du", 0.0), ("lambda_u", 0.5)):
        old = WEIGHTS[name]
        WEIGHTS[name] = old * factor
        try:
            mutant = _by_hand()[1]
        finally:
            WEIGHTS[name] = old
        assert np.max(np.abs(mutant - exact)) > 1e-3, name


@pytest.mark.parametrize("clip", [0.5, 2.0])
def test_reward_clip(clip: float) -> None:
    core = BatchedCore(_scenario(reward_clip=clip), 1)
    core.reset([0])
    expected = _by_hand(clip)
    for k in range(len(ACTIONS)):
        _, rew, _ = core.step(ACTIONS[k][None, :, None])
        np.testing.assert_allclose(rew[0], expected[k], rtol=1e-12)
    assert any((e == -clip).any() for e in expected)  # the clip was exercised
