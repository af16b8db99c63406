"""masenv: heterogeneous multi-agent consensus with state delays and motor backlash.

Quick use::

    import masenv

    env = masenv.parallel_env("default")          # PettingZoo ParallelEnv
    obs, infos = env.reset(seed=0)

See :class:`masenv.clients.pettingzoo_env.ConsensusEnv` for the spec sheet.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# first: numba's cache locators and compile notice before any kernel is decorated
import masenv.simulator.jitcache  # noqa: F401
from masenv import scenarios
from masenv.clients.pettingzoo_env import ConsensusEnv, env, parallel_env
from masenv.clients.registration import register_envs
from masenv.simulator.config import Scenario

if TYPE_CHECKING:
    from types import ModuleType

    from masenv.clients.sb3_vec_env import Sb3VecEnv
    from masenv.clients.torchrl_env import ConsensusTorchRLEnv

__all__ = [
    "ConsensusEnv",
    "Scenario",
    "__version__",
    "env",
    "make_env",
    "parallel_env",
    "sb3_vec_env",
    "scenarios",
    "torchrl_env",
]

#: Submodules reachable as attributes of ``masenv`` but imported only on first use
#: (they import optional heavy clients: torch and torchrl).
_LAZY_MODULES = ("torchrl_env",)

__version__ = "0.1.0"


def sb3_vec_env(
    scenario: str | Scenario = "default",
    num_envs: int = 8,
    seed: int | None = None,
    **overrides: Any,
) -> Sb3VecEnv:
    """Build the parameter-sharing SB3 ``VecEnv`` (``Sb3VecEnv``).

    Stable-Baselines3 (the ``rl`` extra) is imported only when this is called.

    Parameters
    ----------
    scenario : str or Scenario, default "default"
        Scenario name or object.
    num_envs : int, default 8
        Number of simulated copies B; SB3 sees ``B * N`` sub-envs (one per agent).
    seed : int, optional
        Copy b is seeded with ``seed + b`` at the first reset.
    **overrides
        ``max_episode_steps`` or fields of the scenario's sections.

    Returns
    -------
    Sb3VecEnv
        Works with ``PPO("MlpPolicy", venv, seed=...)``.
    """
    from masenv.clients.sb3_vec_env import make_sb3_vec_env

    return make_sb3_vec_env(scenario, num_envs, seed, **overrides)


register_envs()


def make_env(
    scenario: str | Scenario = "default",
    num_envs: int = 32,
    device: Any = "cpu",
    seed: int | None = None,
    **kwargs: Any,
) -> ConsensusTorchRLEnv:
    """Build the batched TorchRL env (``ConsensusTorchRLEnv``, the ``clients`` extra).

    The entry point VMAS users know (``vmas.make_env(scenario, num_envs, device)``):
    ``num_envs`` copies stepped in one compiled call, tensors of shape
    ``(num_envs, N, ...)`` on ``device``. torch and torchrl (the ``clients``
    extra) are imported only when this is called.

    Parameters
    ----------
    scenario : str or Scenario, default "default"
        Scenario name or object.
    num_envs : int, default 32
        Batch size B.
    device : str or torch.device, default "cpu"
        Device of the returned tensors (the simulation runs on the CPU); refused by
        name if torch cannot use it here.
    seed : int, optional
        If given, ``env.set_seed(seed)`` (env b gets ``env.env_seeds[b]``).
    **kwargs
        ``max_steps``, ``group``, ``info_level``, ``threads`` or fields of the
        scenario's sections (see
        :class:`~masenv.clients.torchrl_env.ConsensusTorchRLEnv`).

    Returns
    -------
    ConsensusTorchRLEnv
        A TorchRL ``EnvBase`` with ``batch_size = [num_envs]``.
    """
    from masenv.clients.torchrl_env import ConsensusTorchRLEnv

    out = ConsensusTorchRLEnv(scenario, num_envs=num_envs, device=device, **kwargs)
    if seed is not None:
        out.set_seed(seed)
    return out


def __getattr__(name: str) -> ModuleType:
    """``masenv.clients.torchrl_env`` and the like, imported on first access."""
    if name in _LAZY_MODULES:
        return importlib.import_module(f"masenv.{name}")
    raise AttributeError(f"module 'masenv' has no attribute {name!r}")
