"""Shared fixtures of the RL tests: one torch thread, short scenarios."""

from __future__ import annotations

import dataclasses

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")


@pytest.fixture(autouse=True)
def _one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def short_scenario(name: str, horizon: float, x0_std: float = 0.05, substeps: int = 10):
    """``name`` with a short horizon, seed jitter and the RL period."""
    from masenv import scenarios

    scn = scenarios.get(name)
    sim = dataclasses.replace(
        scn.sim, horizon=horizon, x0_std=x0_std, substeps=substeps
    )
    return scn.replace(sim=sim)


def paper_types_scenario(n: int, fan_in: int = 1):
    """``n`` followers built from the paper's five agent types (cycling), a chain.

    Follower j receives from the ``fan_in`` followers before it (fewer near the
    root), follower 0 is pinned to the leader; the rest of the scenario (sim,
    reward, leader) is ``default``'s. Not a registered scenario: a user's own.
    """
    from masenv import scenarios
    from masenv.scenarios.paper import identified
    from masenv.simulator.config import GraphConfig, Scenario

    base = scenarios.get("default")
    agents = tuple(
        dataclasses.replace(base.agents[j % 5], name=f"{base.agents[j % 5].name}-{j}")
        for j in range(n)
    )
    adj = [[0.0] * n for _ in range(n)]
    for j in range(1, n):
        for k in range(max(0, j - fan_in), j):
            adj[j][k] = 1.0
    graph = GraphConfig(
        adjacency=tuple(map(tuple, adj)), pinning=(1.0,) + (0.0,) * (n - 1)
    )
    return Scenario(
        name=f"paper-types-{n}",
        agents=agents,
        nominal=tuple(identified(a) for a in agents),
        graph=graph,
        leader=base.leader,
        sim=base.sim,
        reward=base.reward,
    )
