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
