"""Rollouts of learned policies at the plant rate, as the benchmark runs controllers.

:func:`rollout_learned` runs any :class:`agents.bundle.Policy` (an SB3, RLlib or
other bundle) on a batch of seeds: the stepper its kind acts on
(:func:`make_stepper`: the env's own action held over the RL period, or a residual
on a base controller inside the step; :mod:`agents.registry` says which), seen
through the learner view it was trained with (:func:`learner_view`), samples y, u
and w at every plant step (:class:`agents.rollout.Rollout`, common random numbers
with :func:`agents.rollout.rollout`). Needs numpy and numba only: the policy's
engine is imported by whoever loaded it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from agents import registry
from agents.actuator_inverse import InverseStepper
from agents.bundle import Policy
from agents.plant_rate import HoldCore
from agents.residual import ResidualConfig, ResidualCore
from agents.rollout import BENCH_X0_STD, Rollout
from masenv import scenarios
from masenv.clients.learner_view import LearnerOptions, LearnerStepper
from masenv.simulator.config import Scenario
from masenv.simulator.leader import reference

__all__ = ["eval_scenario", "learner_view", "make_stepper", "rollout_learned"]


def make_stepper(
    kind: str,
    scenario: Scenario,
    num_envs: int,
    residual: ResidualConfig | None = None,
) -> HoldCore | ResidualCore:
    """The plant-rate stepper a policy of ``kind`` acts on.

    Parameters
    ----------
    kind : str
        A registered kind (:mod:`agents.registry`): one acting with the env's own
        action gets it held over ``scenario.sim.substeps`` plant steps
        (:class:`~agents.plant_rate.HoldCore`), a residual kind the base
        controller inside the step (:class:`~agents.residual.ResidualCore`).
    scenario : Scenario
        Scenario; its ``substeps`` is the RL period of an own-action policy.
    num_envs : int
        B.
    residual : ResidualConfig, optional
        Residual settings (residual kinds only; default ``ResidualConfig()``).

    Raises
    ------
    ValueError
        For a kind the registry does not know.
    """
    if registry.get(kind).is_residual:
        return ResidualCore(scenario, num_envs, residual)
    return HoldCore(scenario, num_envs)


def learner_view(stepper: Any, options: LearnerOptions | None) -> Any:
    """``stepper`` seen through ``options`` (itself if they are the raw env); with
    ``options.actuator_inverse`` the core is first wrapped by the identified
    actuator inverse (:class:`agents.actuator_inverse.InverseStepper`)."""
    if options is None or options.is_identity:
        return stepper
    if options.actuator_inverse:
        stepper = InverseStepper(stepper, float(options.inverse_dead_band))
    return LearnerStepper(stepper, options)


def eval_scenario(
    name: str | Scenario,
    horizon: float,
    x0_std: float,
    period: int | None = None,
) -> Scenario:
    """The benchmark's scenario (``horizon``, per-seed ``x0_std``) at the RL period.

    Like :func:`train.bench.scoring.bench_scenario` but keeping ``substeps`` (or
    setting it to ``period``) instead of 1: learned policies act at the RL rate,
    the steppers integrate at the plant rate.
    """
    scn = scenarios.resolve(name)
    sim = dataclasses.replace(
        scn.sim,
        horizon=horizon,
        x0_std=x0_std,
        substeps=scn.sim.substeps if period is None else period,
    )
    return scn.replace(sim=sim)


def rollout_learned(
    policy: Policy,
    scenario_name: str | Scenario,
    seeds: Sequence[int],
    horizon: float,
    x0_std: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> Rollout:
    """Run a learned policy on all ``seeds`` at once; plant-rate samples.

    Env b is seeded with ``seeds[b]`` (common random numbers with
    :func:`agents.rollout.rollout`: same initial states, disturbances, noise).
    The policy acts every RL period; y, u and w are sampled at every 2 ms plant
    step, as the benchmark samples its scripted controllers, so every metric
    (including the total variation of u, which a residual changes within the
    period) is comparable with the benchmark's rows.

    Parameters
    ----------
    policy : Policy
        Any loaded bundle (:func:`agents.policies.load_policy`).
    scenario_name : str or Scenario
        Evaluation scenario (need not be the training one: any scenario built from
        the agent types the policy was trained on, with at most its
        ``max_neighbours`` in-neighbours per agent; otherwise ``ValueError`` before
        anything is simulated).
    seeds : sequence of int
        One env per seed.
    horizon : float
        Episode length (s).
    x0_std : float, optional
        Initial-state jitter; default :data:`agents.rollout.BENCH_X0_STD`.
    progress : callable, optional
        Called with the number of RL steps done since the last call.

    Returns
    -------
    agents.rollout.Rollout
        ``t`` at the plant rate (T = horizon / dt + 1 samples).
    """
    std = BENCH_X0_STD if x0_std is None else x0_std
    scn = eval_scenario(scenario_name, horizon, std, policy.period)
    policy.check(scn)  # before building anything: kinds, in-degree, action size
    stepper = learner_view(
        make_stepper(policy.kind, scn, len(seeds), policy.residual),
        getattr(policy, "options", None),
    )
    binding = policy.bind(stepper)
    n_steps = stepper.max_steps
    rec = stepper.start_recording(n_steps)
    start = time.perf_counter()
    obs = stepper.reset(list(seeds))
    chunk = max(1, n_steps // 100)
    for k in range(1, n_steps + 1):
        obs, _, _ = stepper.step(policy.act(binding.build(obs)))
        if progress is not None and k % chunk == 0:
            progress(chunk)
    wall = time.perf_counter() - start
    count = rec.count
    t = np.arange(count) * scn.sim.dt
    return Rollout(
        t=t,
        y=rec.y[:, :count].copy(),
        y_ref=reference(scn.leader, t)[0],
        u=rec.u[:, :count].copy(),
        w=rec.w[:, :count].copy(),
        diverged=stepper.diverged.copy(),
        wall=wall,
    )
