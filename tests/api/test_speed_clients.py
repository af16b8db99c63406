"""``masenv speed`` client cases (train/speed/clients.py): they run the real loops.

Smoke tests of the harness with a few steps each, never timings.
"""

from __future__ import annotations

import builtins
import warnings

import numpy as np
import pytest

from train.speed import clients as sc
from train.speed import registry as speed_registry

SETTINGS = speed_registry.BenchSettings(repeats=1, seconds=0.1, batch=4, memory_steps=0)


def test_cases_are_registered_as_default_cases() -> None:
    for key in ("torchrl_pz", "torchrl_batched", "pz_layer"):
        assert speed_registry.CASES[key].default


def test_python_layer_case_runs_the_real_env_without_physics() -> None:
    runner = sc._build_pz_layer(SETTINGS)
    env = runner.env
    runner.prepare()
    x_before = env.core.x.copy()
    runner.run(env.max_cycles + 3)  # crosses an episode end: reset inside the loop
    assert env._steps == 3
    assert np.array_equal(env.core.x, x_before)  # nothing was simulated
    obs, _rew, _term, _trunc, infos = env.step(runner.actions[0])
    assert all(np.array_equal(obs[a], env.core._obs[0, j]) for j, a in enumerate(obs))
    assert set(infos["follower_0"]) == set(env.step(runner.actions[1])[4]["follower_0"])


@pytest.mark.parametrize("key", ["torchrl_pz", "torchrl_batched"])
def test_torchrl_cases_step_their_envs(key: str) -> None:
    pytest.importorskip("torchrl")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runner = speed_registry.CASES[key].build(SETTINGS)
        runner.prepare()
        runner.run(5)
    assert runner.units_per_step == (SETTINGS.batch if key == "torchrl_batched" else 1)
    td = runner._td
    obs = td["follower", "observation"]
    assert obs.shape[-1] == 13
    assert (obs[..., -1] > 0).all()  # the time feature moved: 5 steps were taken


def test_torchrl_cases_report_not_installed(monkeypatch) -> None:
    real_import = builtins.__import__

    def no_torchrl(name, *args, **kwargs):
        if name.startswith("torchrl"):
            raise ImportError("No module named 'torchrl'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_torchrl)
    for key in ("torchrl_pz", "torchrl_batched"):
        with pytest.raises(speed_registry.CaseUnavailable, match="clients extra"):
            speed_registry.CASES[key].build(SETTINGS)
