"""Batched PPO on two threads: the actor's and the critic's halves of the update."""

from __future__ import annotations

import copy
import math
import threading
import time
from typing import Any

import numpy as np
import pytest
import torch

from train.learn import batched_ppo as bp
from train.learn.halves import Halves

#: A small trainer exercising every loss term: central critic, CAPS, the mask.
SMALL: dict[str, Any] = {
    "scenario": "nominal",
    "num_envs": 8,
    "n_steps": 8,
    "episode_seconds": 0.1,
    "total_steps": 1,
    "hidden": (16,),
    "critic_hidden": (16,),
    "critic": "central",
    "caps_temporal": 0.1,
    "mask_seconds": 0.04,
    "ent_coef": 0.01,
    "epochs": 2,
    "minibatches": 3,
}


def _params(trainer: bp.BatchedPPO) -> list[torch.Tensor]:
    return [
        p.detach().clone()
        for p in (*trainer.actor.parameters(), *trainer.critic.parameters())
    ]


def test_two_threads_train_exactly_like_one() -> None:
    runs = []
    for threads in (1, 2):
        trainer = bp.BatchedPPO(bp.BatchedPPOConfig(**SMALL, threads=threads))
        logs = [trainer.iterate() for _ in range(2)]
        runs.append((_params(trainer), logs))
    (p1, log1), (p2, log2) = runs
    assert log1 == log2
    assert all(torch.equal(a, b) for a, b in zip(p1, p2, strict=True))


@pytest.mark.parametrize("threads", [1, 2])
def test_update_is_one_step_on_the_joint_loss(threads: int) -> None:
    """The halves' gradients equal those of the whole loss
    ``policy + c_v value - c_e entropy + lambda_T caps`` (one minibatch)."""
    cfg = bp.BatchedPPOConfig(
        **{**SMALL, "epochs": 1, "minibatches": 1}, threads=threads
    )
    trainer = bp.BatchedPPO(cfg)
    trainer.iterate()
    batch = trainer.collect()
    ref = copy.deepcopy(trainer)
    trainer.update(batch)

    # the reference: the loss written out as one expression, one backward
    adv, target = bp.gae(
        batch["reward"], batch["value"], batch["next_value"], batch["done"],
        batch["term"], cfg.gamma, cfg.gae_lambda,
    )  # fmt: skip
    flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in batch.items() if v.numel()}
    idx = torch.randperm(adv.numel(), generator=ref.gen)
    obs = flat["obs"][idx]
    mean = ref.actor(obs)
    std = torch.exp(ref.actor.log_std)
    z = (flat["act"][idx] - mean) / std
    logp = (-0.5 * z * z - ref.actor.log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    a = adv.reshape(-1)[idx]
    a = (a - a.mean()) / (a.std() + 1e-8)
    ratio = torch.exp(logp - flat["logp"][idx])
    surr = torch.minimum(ratio * a, torch.clamp(ratio, 0.8, 1.2) * a)
    w = flat["weight"][idx]
    policy = -(surr * w).sum() / w.sum().clamp_min(1.0)
    value = ((ref._value_t(flat["cin"][idx]) - target.reshape(-1)[idx]) ** 2).mean()
    entropy = (ref.actor.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
    cont = (~flat["done"][idx]).float()[:, None]
    caps = (((ref.actor(flat["next_obs"][idx]) - mean) ** 2) * cont).sum(-1).mean()
    loss = policy + cfg.vf_coef * value - cfg.ent_coef * entropy
    loss = loss + cfg.caps_temporal * caps
    ref.optimizer.zero_grad()
    loss.backward()
    params = [q for g in ref.optimizer.param_groups for q in g["params"]]
    torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
    ref.optimizer.step()
    for got, want in zip(_params(trainer), _params(ref), strict=True):
        np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-5, atol=1e-7)


def test_halves_run_the_second_on_a_helper_thread() -> None:
    main = threading.get_ident()
    got = Halves(True).run(threading.get_ident, threading.get_ident)
    assert got[0] == main
    assert got[1] != main
    order: list[str] = []
    seq = Halves(False).run(lambda: order.append("a"), lambda: order.append("b"))
    assert seq == (None, None)
    assert order == ["a", "b"]


def test_halves_wait_for_the_helper_when_the_first_half_fails() -> None:
    finished = threading.Event()

    def slow() -> None:
        time.sleep(0.05)
        finished.set()

    def fail() -> None:
        raise RuntimeError("first half")

    with pytest.raises(RuntimeError, match="first half"):
        Halves(True).run(fail, slow)
    assert finished.is_set()


def test_halves_re_raise_the_helper_error_and_refuse_a_non_bool() -> None:
    def fail() -> None:
        raise KeyError("second half")

    with pytest.raises(KeyError, match="second half"):
        Halves(True).run(lambda: None, fail)
    with pytest.raises(TypeError, match="parallel"):
        Halves(1)  # type: ignore[arg-type]


def test_halves_copy_carries_the_setting_not_the_thread() -> None:
    h = Halves(True)
    h.run(lambda: None, lambda: None)
    twin = copy.deepcopy(h)
    assert twin.parallel
    got = twin.run(threading.get_ident, threading.get_ident)
    assert got[1] != threading.get_ident()


def test_halves_submit_queues_on_the_helper_or_runs_now() -> None:
    calls: list[int] = []

    def record(x: int) -> int:
        calls.append(x)
        return threading.get_ident()

    now = Halves(False).submit(record, 1)
    assert calls == [1]
    assert now.result() == threading.get_ident()
    h = Halves(True)
    later = [h.submit(record, i) for i in (2, 3)]
    assert [f.result() != threading.get_ident() for f in later] == [True, True]
    assert calls == [1, 2, 3]  # in submission order
