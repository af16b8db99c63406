"""The threaded env step is bit-identical to the serial one."""

from __future__ import annotations

import dataclasses

import numpy as np

from masenv import scenarios
from masenv.simulator.core import BatchedCore


def test_parallel_step_equals_serial() -> None:
    base = scenarios.get("comm-delay")
    scn = base.replace(sim=dataclasses.replace(base.sim, noise_std=1e-3, x0_std=0.05))
    seeds = list(range(6))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, size=(40, len(seeds), scn.size, 1))
    serial = BatchedCore(scn, len(seeds))
    threaded = BatchedCore(scn, len(seeds), threads=2)
    for core in (serial, threaded):
        core.reset(seeds)
    for a in actions:
        o1, r1, _ = serial.step(a)
        o2, r2, _ = threaded.step(a)
        assert np.array_equal(o1, o2)
        assert np.array_equal(r1, r2)
    assert np.array_equal(serial.x, threaded.x)
    assert np.array_equal(serial.hist, threaded.hist)
