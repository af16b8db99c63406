"""The algebra of the batched PPO trainer: advantages, the clipped loss, log-densities.

Pure functions of torch tensors (:mod:`train.learn.batched_ppo` applies them).
"""

from __future__ import annotations

import math

import torch

__all__ = ["gae", "gaussian_logp", "ppo_loss", "rows"]


def gae(
    reward: torch.Tensor,
    value: torch.Tensor,
    next_value: torch.Tensor,
    done: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and value targets, time axis first.

    Parameters
    ----------
    reward, value, next_value : Tensor, shape (T, M)
        r_t, V(s_t) and V(s_{t+1}) (the true next observation, also at an episode
        end).
    done, terminated : Tensor, shape (T, M), bool
        The episode ended after step t (any reason); it ended by termination
        (no bootstrap).
    gamma, lam : float
        Discount and GAE lambda.

    Returns
    -------
    advantage, target : Tensor, shape (T, M)
        ``A_t`` and ``A_t + V(s_t)``.
    """
    keep = 1.0 - terminated.to(reward.dtype)
    cont = 1.0 - done.to(reward.dtype)
    delta = reward + gamma * keep * next_value - value
    adv = torch.zeros_like(reward)
    last = torch.zeros_like(reward[0])
    for t in range(reward.shape[0] - 1, -1, -1):
        last = delta[t] + gamma * lam * cont[t] * last
        adv[t] = last
    return adv, adv + value


def ppo_loss(
    logp: torch.Tensor,
    old_logp: torch.Tensor,
    advantage: torch.Tensor,
    weight: torch.Tensor,
    clip_range: float,
) -> torch.Tensor:
    """Clipped surrogate loss ``-mean_w min(rho A, clip(rho, 1 +- eps) A)``.

    ``weight`` (0 or 1 per sample) masks samples out of the mean.
    """
    ratio = torch.exp(logp - old_logp)
    surr = torch.minimum(
        ratio * advantage,
        torch.clamp(ratio, 1.0 - clip_range, 1.0 + clip_range) * advantage,
    )
    return -(surr * weight).sum() / weight.sum().clamp_min(1.0)


def rows(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x[idx]`` along the first axis (``index_select``: a plain row copy, about
    3x faster than advanced indexing on CPU)."""
    return torch.index_select(x, 0, idx)


def gaussian_logp(
    act: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
) -> torch.Tensor:
    """Log-density of ``act`` under N(mean, exp(log_std)^2), summed over the last
    axis."""
    z = (act - mean) / torch.exp(log_std)
    return (-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
