"""TorchRL glue: a batched ``EnvBase`` over :class:`~masenv.simulator.core.BatchedCore`.

:class:`ConsensusTorchRLEnv` steps B copies of a scenario in one compiled call per
step, the way VMAS serves TorchRL (``torchrl.envs.libs.vmas.VmasEnv``), so TorchRL
collectors and BenchMARL algorithms get the batched core's speed instead of one
PettingZoo env at a time. This is the only module of ``masenv`` that imports
torchrl (the ``clients`` extra); ``import masenv`` does not.

Keys (``batch_size = [B]``, one agent group, ``group="follower"`` by default, the
group name TorchRL's ``PettingZooWrapper`` gives the same env, so both wrappers
produce the same keys):

==================================  ==============  =================================
key                                 shape           content
==================================  ==============  =================================
``(group, "observation")``          (B, N, D)       per-agent observation, float32
                                                    (:class:`masenv.simulator.layout.ObsLayout`)
``(group, "action")``               (B, N, A)       normalised action in [-1, 1]
``(group, "reward")``               (B, N, 1)       per-agent reward (``-reward_clip``
                                                    on the step an env diverges)
``(group, "done"/"terminated"/      (B, N, 1)       per agent (all agents of an env
"truncated")``                                      end together)
``"done"/"terminated"/"truncated"`` (B, 1)          per env
``"state"``                         (B, S)          global state for centralised
                                                    critics, float32
                                                    (:class:`masenv.simulator.layout.StateLayout`)
``(group, "info", key)``            (B, N, ...)     the per-agent infos of
                                                    :mod:`masenv.clients.infos` (``x``
                                                    is
                                                    (B, N, n_max)), ``info_level``
==================================  ==============  =================================

Episode ends follow :mod:`masenv.clients.infos`: the step limit *truncates*
(``truncated``), a divergence *terminates* (``terminated``); TorchRL's value
estimators bootstrap on truncation only. Envs that end are reset by TorchRL
(``_reset`` mask, e.g. in ``rollout`` or a collector); a partial reset resets only
the masked envs and leaves the others untouched.

Seeding: :meth:`~torchrl.envs.EnvBase.set_seed` maps one seed to B per-env seeds
with ``numpy.random.SeedSequence(seed).generate_state(B)`` (distinct, well mixed,
deterministic; :attr:`env_seeds`), used by the next reset of each env; later
resets continue each env's random stream. Env b is then bit-identical to a
:class:`~masenv.clients.pettingzoo_env.ConsensusEnv` reset with ``seed=env_seeds[b]``
under the same
actions (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from masenv import scenarios
from masenv.clients.infos import (
    END_DIVERGED,
    END_HORIZON,
    END_RUNNING,
    check_info_level,
    divergence_reward,
)
from masenv.simulator import validation as V
from masenv.simulator.config import Scenario, apply_overrides
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import StateLayout

__all__ = ["DEFAULT_GROUP", "ConsensusTorchRLEnv", "check_device", "per_env_seeds"]

#: Group name of the agents (TorchRL's ``PettingZooWrapper`` default for
#: ``follower_0 ... follower_{N-1}``).
DEFAULT_GROUP = "follower"


def per_env_seeds(seed: int, num_envs: int) -> list[int]:
    """B distinct seeds in ``[0, 2**63)`` derived from one (``SeedSequence``)."""
    state = np.random.SeedSequence(seed).generate_state(num_envs, dtype=np.uint64)
    return [int(s >> np.uint64(1)) for s in state]


def check_device(device: Any) -> torch.device:
    """``device`` as a :class:`torch.device` this machine can hold tensors on.

    Raises
    ------
    TypeError
        If ``device`` is not a string or a :class:`torch.device`.
    ValueError
        Naming ``device`` if torch does not know it or cannot use it here (e.g.
        ``"cuda"`` on a CPU-only machine or build).
    """
    if not isinstance(device, (str, torch.device)):
        raise TypeError(
            f"device: expected a string or torch.device, got {type(device).__name__}"
        )
    try:
        dev = torch.device(device)
        torch.empty(0, device=dev)
    except (RuntimeError, AssertionError, ValueError) as err:
        raise ValueError(
            f"device: {str(device)!r} is not usable on this machine ({err})"
        ) from None
    return dev


def _action_to_numpy(action: Any, field: str) -> np.ndarray:
    """A real action tensor as a numpy array (half precisions widened exactly)."""
    if not isinstance(action, torch.Tensor):
        raise TypeError(
            f"{field}: expected a torch.Tensor, got {type(action).__name__}"
        )
    if action.dtype in (torch.bfloat16, torch.float16):
        # numpy has no bfloat16; float32 holds every half-precision value exactly
        action = action.to(torch.float32)
    elif action.is_complex() or action.dtype == torch.bool:
        raise TypeError(f"{field}: expected real numbers, got {action.dtype}")
    return action.detach().cpu().numpy()


class ConsensusTorchRLEnv(EnvBase):
    """B copies of a scenario as one batched TorchRL environment.

    Parameters
    ----------
    scenario : str or Scenario, default "default"
        Scenario name or object.
    num_envs : int, default 64
        Batch size B.
    max_steps : int, optional
        Steps until truncation (default: the scenario horizon).
    group : str, default :data:`DEFAULT_GROUP`
        Name of the agent group in the tensordicts.
    info_level : str, default "full"
        ``"full"``, ``"episode"`` or ``"none"`` (see :mod:`masenv.clients.infos`).
    threads : int, default 1
        Numba threads of the core (results bit-identical for any value).
    device : str or torch.device, default "cpu"
        Device of the returned tensors (the simulation runs on the CPU); checked
        first (see :func:`check_device`). Actions may be any real dtype: half
        precisions (``bfloat16``, ``float16``) are widened exactly to float32.
    **overrides
        Fields of the scenario's ``sim``/``reward``/``comm``/``leader`` sections.

    Attributes
    ----------
    core : BatchedCore
        The simulator.
    env_seeds : list of int or None
        Per-env seeds of the last :meth:`set_seed`.
    """

    def __init__(
        self,
        scenario: str | Scenario = "default",
        num_envs: int = 64,
        max_steps: int | None = None,
        group: str = DEFAULT_GROUP,
        info_level: str = "full",
        threads: int = 1,
        device: str | torch.device = "cpu",
        **overrides: Any,
    ) -> None:
        num_envs = V.check_int(num_envs, "num_envs", lo=1)
        if max_steps is not None:
            max_steps = V.check_int(max_steps, "max_steps", lo=1)
        if not isinstance(group, str) or not group:
            raise ValueError(f"group: expected a non-empty string, got {group!r}")
        self.info_level = check_info_level(info_level)
        scn = scenarios.get(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(scn, Scenario):
            raise TypeError(
                f"scenario must be a name or a Scenario, got {type(scn).__name__}"
            )
        device = check_device(device)
        scn = apply_overrides(scn, overrides)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.scenario = scn
        self.group = group
        self.num_envs = num_envs
        self.core = BatchedCore(scn, num_envs, threads=threads)
        self._core_step = getattr(self.core, "step_unchecked", self.core.step)
        self.n_agents = self.core.n_agents
        self.possible_agents = [f"follower_{j}" for j in range(self.n_agents)]
        self.group_map = {group: list(self.possible_agents)}
        self.max_steps = scn.sim.max_steps if max_steps is None else max_steps
        self.state_layout = StateLayout.for_scenario(scn)
        self._state_bounds = self.state_layout.bounds(scn)
        self._penalty = divergence_reward(scn)
        self._orders = np.array([a.order for a in scn.agents], dtype=np.int64)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._end = np.full(num_envs, END_RUNNING, dtype=np.int64)
        self._pending: list[int | None] = [None] * num_envs
        self.env_seeds: list[int] | None = None
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n = self.num_envs, self.n_agents
        dev = self.device
        lo, hi = self.core.observation_bounds()
        obs_dim = lo.shape[0]
        act_dim = self.core.action_dim
        n_max = self.core.x.shape[2]
        group_obs: dict[str, Any] = {
            "observation": Bounded(
                low=torch.as_tensor(np.broadcast_to(lo, (b, n, obs_dim)).copy()),
                high=torch.as_tensor(np.broadcast_to(hi, (b, n, obs_dim)).copy()),
                shape=(b, n, obs_dim),
                dtype=torch.float32,
                device=dev,
            )
        }
        info = self._info_specs(b, n, n_max)
        if info:
            group_obs["info"] = Composite(info, shape=(b, n), device=dev)
        s_lo, s_hi = self._state_bounds
        size = self.state_layout.size
        self.observation_spec = Composite(
            {
                self.group: Composite(group_obs, shape=(b, n), device=dev),
                "state": Bounded(
                    low=torch.as_tensor(np.broadcast_to(s_lo, (b, size)).copy()),
                    high=torch.as_tensor(np.broadcast_to(s_hi, (b, size)).copy()),
                    shape=(b, size),
                    dtype=torch.float32,
                    device=dev,
                ),
            },
            shape=(b,),
            device=dev,
        )
        self.action_spec = Composite(
            {
                self.group: Composite(
                    {
                        "action": Bounded(
                            low=-1.0,
                            high=1.0,
                            shape=(b, n, act_dim),
                            dtype=torch.float32,
                            device=dev,
                        )
                    },
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            {
                self.group: Composite(
                    {"reward": Unbounded(shape=(b, n, 1), device=dev)},
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )

        def flags(shape: tuple[int, ...]) -> dict[str, Any]:
            return {
                k: Categorical(2, shape=shape, dtype=torch.bool, device=dev)
                for k in ("done", "terminated", "truncated")
            }

        self.done_spec = Composite(
            {
                **flags((b, 1)),
                self.group: Composite(flags((b, n, 1)), shape=(b, n), device=dev),
            },
            shape=(b,),
            device=dev,
        )

    def _info_specs(self, b: int, n: int, n_max: int) -> dict[str, Any]:
        dev = self.device
        if self.info_level == "none":
            return {}

        def flag() -> Categorical:
            return Categorical(2, shape=(b, n, 1), dtype=torch.bool, device=dev)

        out: dict[str, Any] = {}
        if self.info_level == "full":
            for key in ("y", "y_ref", "tracking_error", "u", "w"):
                out[key] = Unbounded(shape=(b, n, 1), dtype=torch.float32, device=dev)
            out["x"] = Unbounded(shape=(b, n, n_max), dtype=torch.float32, device=dev)
            out["order"] = Unbounded(shape=(b, n, 1), dtype=torch.int64, device=dev)
        out["action_clipped"] = flag()
        out["TimeLimit.truncated"] = flag()
        out["end_reason"] = Unbounded(shape=(b, n, 1), dtype=torch.int64, device=dev)
        return out

    # ---------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        """Per-env seeds for the next reset of each env (see the module notes)."""
        if seed is None:
            self.env_seeds = None
            self._pending = [None] * self.num_envs
            return
        seed = V.check_int(seed, "seed", 0, V.MAX_SEED)
        self.env_seeds = per_env_seeds(seed, self.num_envs)
        self._pending = list(self.env_seeds)

    # ------------------------------------------------------------ reset/step
    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray:
        """The envs a reset concerns, validated before anything changes.

        A ``_reset`` entry must be a boolean tensor with one flag per env (shape
        ``(B,)`` or ``(B, 1)``); a group-level ``(group, "_reset")`` one flag per
        agent (``(B, N)`` or ``(B, N, 1)``), an env being reset if any of its agents
        is. Anything else (a float or integer mask, another shape) is refused.
        """
        b, n = self.num_envs, self.n_agents
        if tensordict is None:
            return np.ones(b, dtype=bool)
        key: Any = "_reset"
        mask = tensordict.get(key, None)
        shapes: tuple[tuple[int, ...], ...] = ((b,), (b, 1))
        if mask is None:
            key = (self.group, "_reset")
            mask = tensordict.get(key, None)
            shapes = ((b, n), (b, n, 1))
            if mask is None:
                return np.ones(b, dtype=bool)
        field = key if isinstance(key, str) else ".".join(key)
        if not isinstance(mask, torch.Tensor) or mask.dtype != torch.bool:
            what = mask.dtype if isinstance(mask, torch.Tensor) else type(mask)
            raise TypeError(f"{field}: expected a torch.bool tensor, got {what}")
        if tuple(mask.shape) not in shapes:
            raise ValueError(
                f"{field}: expected shape {' or '.join(map(str, shapes))}, "
                f"got {tuple(mask.shape)}"
            )
        return mask.reshape(b, -1).any(dim=-1).cpu().numpy()

    def _reset(
        self, tensordict: TensorDictBase | None = None, **kwargs: Any
    ) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        envs = np.flatnonzero(mask).tolist()
        if envs:
            seeds = [self._pending[e] for e in envs]
            obs = self.core.reset(seeds, envs)
            for e in envs:
                self._pending[e] = None
        else:
            obs = self.core.obs.copy()
        previous = self._end.copy()
        self._steps[mask] = 0
        self._end[mask] = END_RUNNING
        # reset infos repeat how the previous episode ended (masenv.clients.infos)
        code = np.where(mask, previous, self._end)
        zeros = np.zeros((self.num_envs, self.n_agents), dtype=bool)
        done = np.zeros(self.num_envs, dtype=bool)
        return self._output(obs, None, done, done, zeros, code)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        b, n, a = self.num_envs, self.n_agents, self.core.action_dim
        action = tensordict.get((self.group, "action"))
        arr = V.check_action_array(
            _action_to_numpy(action, f"{self.group}.action"),
            (b, n, a),
            f"{self.group}.action",
            self._row_name,
        )
        arr, clipped = V.clip_actions(arr)
        obs, rew, diverged = self._core_step(np.ascontiguousarray(arr))
        self._steps += 1
        horizon = (self._steps >= self.max_steps) & ~diverged
        code = np.where(diverged, END_DIVERGED, np.where(horizon, END_HORIZON, 0))
        self._end = code
        if diverged.any():
            rew[diverged] = self._penalty
        return self._output(obs, rew, diverged, horizon, clipped, code)

    def _row_name(self, row: int) -> str:
        n = self.n_agents
        return f"env {row // n}, {self.possible_agents[row % n]}"

    def _output(
        self,
        obs: np.ndarray,
        rew: np.ndarray | None,
        terminated: np.ndarray,
        truncated: np.ndarray,
        clipped: np.ndarray,
        code: np.ndarray,
    ) -> TensorDictBase:
        b, n = self.num_envs, self.n_agents
        dev = self.device
        term = torch.as_tensor(terminated.reshape(b, 1), device=dev)
        trunc = torch.as_tensor(truncated.reshape(b, 1), device=dev)
        done = term | trunc
        group: dict[str, Any] = {
            "observation": torch.as_tensor(obs, device=dev),
            "done": done.unsqueeze(1).expand(b, n, 1).clone(),
            "terminated": term.unsqueeze(1).expand(b, n, 1).clone(),
            "truncated": trunc.unsqueeze(1).expand(b, n, 1).clone(),
        }
        if rew is not None:
            group["reward"] = torch.as_tensor(
                rew.astype(np.float32).reshape(b, n, 1), device=dev
            )
        core = self.core
        y_r, yd_r, _ = core.reference()
        info = self._info(clipped, code, y_r)
        if info is not None:
            group["info"] = TensorDict(info, batch_size=(b, n), device=dev)
        state = self.state_layout.build(
            core.x, core.w, core.u, y_r, yd_r, core.t, self._state_bounds
        )
        return TensorDict(
            {
                self.group: TensorDict(group, batch_size=(b, n), device=dev),
                "state": torch.as_tensor(state, device=dev),
                "done": done,
                "terminated": term,
                "truncated": trunc,
            },
            batch_size=(b,),
            device=dev,
        )

    def _info(
        self, clipped: np.ndarray, code: np.ndarray, y_ref: np.ndarray
    ) -> dict[str, Any] | None:
        if self.info_level == "none":
            return None
        b, n = self.num_envs, self.n_agents
        dev = self.device

        def col(values: np.ndarray, dtype: Any) -> torch.Tensor:
            arr = np.array(np.broadcast_to(values, (b, n)), dtype=dtype)  # a copy
            return torch.as_tensor(arr.reshape(b, n, 1), device=dev)

        out: dict[str, Any] = {
            "action_clipped": col(clipped, np.bool_),
            "TimeLimit.truncated": col((code == END_HORIZON)[:, None], np.bool_),
            "end_reason": col(code[:, None], np.int64),
        }
        if self.info_level == "full":
            core = self.core
            y = core.x[:, :, 0]
            y_r = y_ref[:, None]
            out["y"] = col(y, np.float32)
            out["y_ref"] = col(y_r, np.float32)
            out["tracking_error"] = col(y - y_r, np.float32)
            out["u"] = col(core.u, np.float32)
            out["w"] = col(core.w, np.float32)
            out["x"] = torch.as_tensor(core.x.astype(np.float32), device=dev)
            out["order"] = col(self._orders[None, :], np.int64)
        return out

    # ------------------------------------------------------------------ extras
    @property
    def end_reasons(self) -> Sequence[int]:
        """End-reason code of every env's current episode (``masenv.clients.infos``)."""
        return self._end.tolist()
