r"""One step of Augmented Random Search over a flat parameter vector.

The update of Mania, Guy and Recht (2018), shared by the learned linear policies
(:mod:`train.learn.ars`) and the tuned scripted controllers
(:mod:`train.learn.tune`): with parameters :math:`\theta \in R^d`, directions
:math:`\delta_i \sim N(0, I)` (i = 1..D) and a batched cost :math:`\overline c`,

.. math::

    r^\pm_i = -\overline{c}(\theta \pm \nu\,\delta_i), \qquad
    \theta \leftarrow \theta + \frac{\alpha}{b\,\sigma_R}
        \sum_{i \in \text{top } b} (r^+_i - r^-_i)\,\delta_i,

the top b ranked by :math:`\max(r^+_i, r^-_i)` (stable order), :math:`\sigma_R`
the standard deviation of those 2b rewards; no step when :math:`\sigma_R = 0`.
The cost function sees all 2D perturbed vectors at once, so the caller may run
them as one batch of the core or one batch each.

:func:`blockwise_ars_step` is the same update made block by block: the
entries of :math:`\theta` are split into K blocks, one draw of directions
perturbs all of them, the cost returns one value per block (e.g. per agent of the
episodes), and block k is updated with its own rewards and ranking and its part
of the directions, as if it were its own ARS run sharing the episodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "SearchStep",
    "ars_step",
    "blockwise_ars_step",
    "check_config_int",
    "check_config_real",
]

#: Signs of the two perturbations of a direction: theta + nu delta, theta - nu delta.
_SIGNS = np.array([1.0, -1.0])


@dataclass(frozen=True, slots=True)
class SearchStep:
    """What one update did.

    ``theta`` the new parameters (d,), ``rewards`` (D, 2) the rewards
    :math:`(r^+_i, r^-_i)` of every direction, ``used`` the indices of the top b.
    """

    theta: np.ndarray
    rewards: np.ndarray
    used: np.ndarray


def ars_step(
    theta: np.ndarray,
    rng: np.random.Generator,
    cost: Callable[[np.ndarray], np.ndarray],
    directions: int,
    top: int,
    noise: float,
    step: float,
) -> SearchStep:
    """One ARS update of ``theta`` (d,).

    Parameters
    ----------
    theta : ndarray, shape (d,)
        Current parameters.
    rng : numpy.random.Generator
        Source of the directions (one ``standard_normal((D, d))`` draw).
    cost : callable
        ``cost(params)`` with ``params`` of shape (D, 2, d) (direction i, sign
        +/-) returns the mean cost of every perturbed vector, shape (D, 2).
    directions, top : int
        D and b (1 <= b <= D).
    noise, step : float
        :math:`\\nu` and :math:`\\alpha`.
    """
    dim = theta.shape[0]
    delta = rng.standard_normal((directions, dim))
    pert = theta + noise * _SIGNS[None, :, None] * delta[:, None, :]  # (D, 2, d)
    r = -np.asarray(cost(pert), dtype=np.float64).reshape(directions, 2)
    theta, order = _update(theta, delta, r, top, step)
    return SearchStep(theta=theta, rewards=r, used=order)


def _update(
    theta: np.ndarray, delta: np.ndarray, r: np.ndarray, top: int, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """The ARS update of ``theta`` from directions ``delta`` (D, d) and rewards
    ``r`` (D, 2); returns the new ``theta`` and the indices of the top b."""
    order = np.argsort(-r.max(axis=1), kind="stable")[:top]
    used = r[order]
    sigma = float(used.std())
    if sigma > 0:
        grad = ((used[:, 0] - used[:, 1])[:, None] * delta[order]).sum(axis=0)
        theta = theta + step / (top * sigma) * grad
    return theta, order


def blockwise_ars_step(
    theta: np.ndarray,
    rng: np.random.Generator,
    cost: Callable[[np.ndarray], np.ndarray],
    directions: int,
    top: int,
    noise: float,
    step: float,
    blocks: np.ndarray,
) -> SearchStep:
    """One ARS update of ``theta`` (d,) made block by block.

    Parameters as :func:`ars_step`, except: ``cost(params)`` returns the cost of
    every block, shape (D, 2, K), and ``blocks`` (d,) holds the block 0..K-1 of
    every entry. ``rewards`` of the result is their mean over blocks (D, 2),
    ``used`` the top b of the last block.
    """
    dim = theta.shape[0]
    delta = rng.standard_normal((directions, dim))
    pert = theta + noise * _SIGNS[None, :, None] * delta[:, None, :]  # (D, 2, d)
    r = -np.asarray(cost(pert), dtype=np.float64).reshape(directions, 2, -1)
    new = np.array(theta, dtype=np.float64)
    order = np.arange(0)
    for k in range(r.shape[2]):
        mask = blocks == k
        new[mask], order = _update(theta[mask], delta[:, mask], r[:, :, k], top, step)
    return SearchStep(theta=new, rewards=r.mean(axis=2), used=order)


def check_config_int(
    owner: str, name: str, value: Any, low: int, high: int | None = None
) -> None:
    """``ValueError`` naming ``owner.name`` unless ``value`` is an int in
    ``[low, high]`` (bools refused): the search configs' integer fields."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{owner}.{name}: an int >= {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{owner}.{name}: an int <= {high}, got {value!r}")


def check_config_real(
    owner: str, name: str, value: Any, low: float, high: float
) -> None:
    """``ValueError`` naming ``owner.name`` unless ``value`` is a finite number in
    ``(low, high]``: the search configs' real fields."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and low < value <= high):
        raise ValueError(
            f"{owner}.{name}: a number in ({low:g}, {high:g}], got {value!r}"
        )
