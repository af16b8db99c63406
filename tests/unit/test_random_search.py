"""The factored ARS update against its formula, written out independently."""

from __future__ import annotations

import numpy as np

from train.learn.random_search import ars_step


def _cost(params: np.ndarray) -> np.ndarray:
    """A quadratic bowl around (1, -2, 0.5): cost of every perturbed vector."""
    centre = np.array([1.0, -2.0, 0.5])
    return ((params - centre) ** 2).sum(axis=-1)


def test_ars_step_is_the_written_update() -> None:
    theta = np.array([0.3, 0.1, -0.4])
    d, b, nu, alpha = 6, 3, 0.2, 0.05
    got = ars_step(theta, np.random.default_rng(7), _cost, d, b, nu, alpha)
    delta = np.random.default_rng(7).standard_normal((d, 3))
    r_plus = np.array([-_cost(theta + nu * delta[i]) for i in range(d)])
    r_minus = np.array([-_cost(theta - nu * delta[i]) for i in range(d)])
    best = sorted(range(d), key=lambda i: -max(r_plus[i], r_minus[i]))[:b]
    sigma = np.std(np.concatenate([r_plus[best], r_minus[best]]))
    step = sum((r_plus[i] - r_minus[i]) * delta[i] for i in best)
    want = theta + alpha / (b * sigma) * step
    np.testing.assert_allclose(got.theta, want, rtol=1e-12, atol=1e-14)
    assert sorted(got.used.tolist()) == sorted(best)


def test_ars_step_descends_and_stays_put_on_a_flat_cost() -> None:
    theta = np.zeros(3)
    rng = np.random.default_rng(0)
    start = float(_cost(theta))
    for _ in range(200):
        theta = ars_step(theta, rng, _cost, 8, 4, 0.1, 0.05).theta
    assert float(_cost(theta)) < 0.01 * start

    def flat(params: np.ndarray) -> np.ndarray:
        return np.zeros(params.shape[:2])

    same = ars_step(np.ones(3), np.random.default_rng(1), flat, 4, 2, 0.1, 0.1)
    np.testing.assert_array_equal(same.theta, np.ones(3))
