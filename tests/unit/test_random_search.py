"""The factored ARS update against its formula, written out independently."""

from __future__ import annotations

import numpy as np

from train.learn.random_search import ars_step, blockwise_ars_step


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


def _block_cost(params: np.ndarray) -> np.ndarray:
    """Per-block costs (D, 2, 2) of the bowl: block 0 = entries 0-1, block 1 = 2."""
    sq = (params - np.array([1.0, -2.0, 0.5])) ** 2
    return np.stack([sq[..., :2].sum(axis=-1), sq[..., 2]], axis=-1)


def test_blockwise_step_with_one_block_is_the_ars_step() -> None:
    theta = np.array([0.3, 0.1, -0.4])

    def one(params: np.ndarray) -> np.ndarray:
        return _cost(params)[..., None]

    got = blockwise_ars_step(
        theta, np.random.default_rng(3), one, 6, 3, 0.2, 0.05, np.zeros(3, int)
    )
    want = ars_step(theta, np.random.default_rng(3), _cost, 6, 3, 0.2, 0.05)
    np.testing.assert_array_equal(got.theta, want.theta)
    np.testing.assert_array_equal(got.rewards, want.rewards)


def test_blockwise_step_updates_each_block_with_its_own_rewards() -> None:
    theta = np.array([0.3, 0.1, -0.4])
    blocks = np.array([0, 0, 1])
    d, b, nu, alpha = 6, 3, 0.2, 0.05
    got = blockwise_ars_step(
        theta, np.random.default_rng(5), _block_cost, d, b, nu, alpha, blocks
    )
    delta = np.random.default_rng(5).standard_normal((d, 3))
    for k in (0, 1):
        m = blocks == k
        rp = -_block_cost(theta + nu * delta)[:, k]
        rm = -_block_cost(theta - nu * delta)[:, k]
        best = sorted(range(d), key=lambda i: -max(rp[i], rm[i]))[:b]
        sigma = np.std(np.concatenate([rp[best], rm[best]]))
        step = sum((rp[i] - rm[i]) * delta[i, m] for i in best)
        want = theta[m] + alpha / (b * sigma) * step
        np.testing.assert_allclose(got.theta[m], want, rtol=1e-12, atol=1e-14)

    # a block whose own cost is flat stays put while the other descends
    def half_flat(params: np.ndarray) -> np.ndarray:
        c = _block_cost(params)
        c[..., 1] = 0.0
        return c

    th = np.zeros(3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        th = blockwise_ars_step(th, rng, half_flat, 8, 4, 0.1, 0.05, blocks).theta
    assert th[2] == 0.0
    np.testing.assert_allclose(th[:2], [1.0, -2.0], atol=0.1)
