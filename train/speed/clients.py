"""MARL-client throughput cases of ``masenv speed``.

Importing this module registers, with :func:`train.speed.registry.register_case`:

* ``torchrl_pz``: TorchRL's ``PettingZooWrapper`` over the ParallelEnv (one env,
  the stacked infos and the global state included), stepped with
  ``step_and_maybe_reset`` as a TorchRL collector does;
* ``torchrl_batched``: :class:`masenv.clients.torchrl_env.ConsensusTorchRLEnv` with B
envs
  (``--batch``), one compiled call per step, the same loop; env-steps/s =
  batch steps/s * B;
* ``pz_layer``: the ParallelEnv's own Python layer over a core that does no
  physics (:class:`NullCore`: same arrays, nothing simulated), i.e. the real
  cost of the API layer of case (1), next to the synthetic floor of case (4).

Actions are presampled tensors (256 sets; 16 for the batched case); episodes end
at the scenario horizon and are reset inside the timed loop. The two TorchRL
cases report "not installed" without the ``clients`` extra.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

# the default cases register first, so the table's order never depends on which
# case module a process imported first
import train.speed.loops  # noqa: F401
from masenv.clients.pettingzoo_env import ConsensusEnv
from masenv.simulator.core import BatchedCore
from train.speed.registry import (
    CASES,
    PRESAMPLE,
    PRESAMPLE_BATCHED,
    BenchSettings,
    Case,
    CaseUnavailable,
    Runner,
    register_case,
)

__all__ = ["NullCore", "TorchRLLoop"]


def _torch() -> Any:
    try:
        import torch
        import torchrl  # noqa: F401
    except ImportError as exc:
        raise CaseUnavailable(
            f"torchrl is not installed ({exc}); install the clients extra"
        ) from exc
    torch.set_num_threads(1)
    return torch


class TorchRLLoop:
    """``step_and_maybe_reset`` with presampled actions (a collector's inner loop)."""

    def __init__(
        self, env: Any, actions: Sequence[Any], units: int, sim_dt: float
    ) -> None:
        self.env = env
        self.actions = list(actions)
        self.units_per_step = units
        self.sim_dt = sim_dt
        self._td: Any = None

    def prepare(self) -> None:
        self._td = self.env.reset()

    def run(self, n: int) -> None:
        env, pre = self.env, self.actions
        mask = len(pre) - 1
        key = next(iter(env.action_keys))
        td = self._td
        for i in range(n):
            td.set(key, pre[i & mask])
            _, td = env.step_and_maybe_reset(td)
        self._td = td


def _presampled(
    torch: Any, spec: Any, count: int, seed: int
) -> list[Any]:  # uniform in the action box
    gen = torch.Generator().manual_seed(seed)
    low, high = spec.space.low, spec.space.high
    return [
        low + (high - low) * torch.rand(spec.shape, generator=gen) for _ in range(count)
    ]


def _build_torchrl_pz(settings: BenchSettings) -> Runner:
    torch = _torch()
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from masenv import scenarios

    scn = scenarios.get(settings.scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(ConsensusEnv(scn), return_state=True, use_mask=False)
    env.set_seed(settings.seed)
    key = next(iter(env.action_keys))
    actions = _presampled(torch, env.full_action_spec[key], PRESAMPLE, settings.seed)
    return TorchRLLoop(env, actions, 1, scn.sim.env_dt)


def _build_torchrl_batched(settings: BenchSettings) -> Runner:
    torch = _torch()
    from masenv.clients.torchrl_env import ConsensusTorchRLEnv

    env = ConsensusTorchRLEnv(settings.scenario, num_envs=settings.batch)
    env.set_seed(settings.seed)
    key = next(iter(env.action_keys))
    actions = _presampled(
        torch, env.full_action_spec[key], PRESAMPLE_BATCHED, settings.seed
    )
    return TorchRLLoop(env, actions, settings.batch, env.scenario.sim.env_dt)


class NullCore:
    """A ``BatchedCore`` stand-in whose step simulates nothing.

    ``step``/``step_unchecked`` return fresh copies of fixed observations and
    rewards (as the real core returns fresh copies); the state arrays the env
    reads (``x``, ``u``, ``w``, ``t``, ``diverged``, ``reference``, ``reset``)
    are the wrapped core's, as plain attributes (no ``__getattr__`` fallback,
    whose exception path would cost more than the layer being measured).
    """

    def __init__(self, core: BatchedCore) -> None:
        self._core = core
        self._obs = core.obs.copy()
        self._rew = np.zeros((core.num_envs, core.n_agents))
        self._div = np.zeros(core.num_envs, dtype=bool)
        self.num_envs = core.num_envs
        self.n_agents = core.n_agents
        self.action_dim = core.action_dim
        self.scenario = core.scenario
        self.layout = core.layout
        self.x = core.x
        self.obs = core.obs
        self.reset = core.reset
        self.reference = core.reference
        self.env_signals = core.env_signals

    @property
    def u(self) -> Any:
        """Commands (the wrapped core's)."""
        return self._core.u

    @property
    def w(self) -> Any:
        """Actuator outputs (the wrapped core's)."""
        return self._core.w

    @property
    def t(self) -> Any:
        """Simulated time (the wrapped core's)."""
        return self._core.t

    @property
    def diverged(self) -> Any:
        """Diverged envs (the wrapped core's)."""
        return self._core.diverged

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, Any, Any]:
        """Fresh copies of the fixed outputs."""
        return self._obs.copy(), self._rew.copy(), self._div.copy()

    step_unchecked = step


def _build_pz_layer(settings: BenchSettings) -> Runner:
    from masenv import scenarios
    from train.speed.loops import ParallelLoop  # case (1)'s loop, over the null core

    env = ConsensusEnv(scenarios.get(settings.scenario))
    null = NullCore(env.core)
    env.core = null  # type: ignore[assignment]
    env._core_step = null.step
    return ParallelLoop(env, env.scenario.sim.env_dt, settings.seed)


if "torchrl_pz" not in CASES:
    register_case(
        Case(
            key="torchrl_pz",
            label="(7) TorchRL PettingZooWrapper over the ParallelEnv",
            build=_build_torchrl_pz,
        )
    )
    register_case(
        Case(
            key="torchrl_batched",
            label="(8) TorchRL batched env (ConsensusTorchRLEnv), 1 thread",
            build=_build_torchrl_batched,
        )
    )
    register_case(
        Case(
            key="pz_layer",
            label="(4b) ParallelEnv Python layer over a no-physics core",
            build=_build_pz_layer,
        )
    )
