"""masenv: heterogeneous multi-agent consensus with state delays and motor backlash.

Quick use::

    import masenv

    env = masenv.parallel_env("default")          # PettingZoo ParallelEnv
    obs, infos = env.reset(seed=0)

See :class:`masenv.env.ConsensusEnv` for the spec sheet.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

# first: numba's cache locators and compile notice before any kernel is decorated
import masenv.jitcache  # noqa: F401
from masenv import scenarios
from masenv.config import Scenario
from masenv.env import ConsensusEnv, env, parallel_env
from masenv.registration import register_envs

if TYPE_CHECKING:
    from masenv.vec_env import Sb3VecEnv

__all__ = [
    "ConsensusEnv",
    "Scenario",
    "__version__",
    "env",
    "parallel_env",
    "sb3_vec_env",
    "scenarios",
]

__version__ = "0.1.0"


def sb3_vec_env(
    scenario: str | Scenario = "default",
    num_envs: int = 8,
    seed: int | None = None,
    **overrides: Any,
) -> Sb3VecEnv:
    """Build the parameter-sharing SB3 ``VecEnv`` (:class:`masenv.vec_env.Sb3VecEnv`).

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
    from masenv.vec_env import make_sb3_vec_env

    return make_sb3_vec_env(scenario, num_envs, seed, **overrides)


register_envs()
