"""The single-env step (chunk width 1 fixed at compile time) equals the generic one.

A core of one env steps with :data:`masenv.simulator.kernels.core_step_single` and
its fused closed loop with ``closed_loop_for(kernel, single=True)``; both must give
the bits of the generic kernels, which the batched cores use.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest

import controllers
from controllers.base import ControlContext
from masenv.simulator import kernels as K
from masenv.simulator import plant
from masenv.simulator.core import BatchedCore
from masenv.simulator.vecmath import TRIG_LIMIT
from tests.physics.conftest import with_sim
from tests.physics.test_batch_determinism import SCENARIOS, STEPS, _random_actions

#: Elementary-function kinds of the plant terms (``plant.G_*``).
KINDS = (
    plant.G_CONST,
    plant.G_LINEAR,
    plant.G_SIN,
    plant.G_COS,
    plant.G_TANH,
    plant.G_XABSX,
    plant.G_SQUARE,
)
#: Arguments: ordinary, signed zeros, past the exact trig reduction, not finite.
VALUES = (0.3, -2.7, 0.0, -0.0, 1e3, -7.5e5, 3.0 * TRIG_LIMIT, -TRIG_LIMIT * 1.5)
VALUES_NONFINITE = (math.inf, -math.inf, math.nan)


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("pre", [-1, 3])
def test_the_lane_helper_adds_the_bits_of_the_chunk_helper(kind: int, pre: int) -> None:
    """``_acc_g_lane`` == ``_acc_g`` on one lane, for every kind, coefficient row
    or constant, and arguments past the trig limit, at zero and not finite."""
    for v in VALUES + VALUES_NONFINITE:
        for start in (0.0, -0.0, 1.25):
            for coef in (0.7, -1.3, 0.0):
                w = np.zeros((5, 1))
                w[0, 0] = v  # src
                w[1, 0] = start  # dst
                w[3, 0] = -0.45 if v != 0.3 else math.nan  # the pre row
                lane = w.copy()
                plant._acc_g(kind, w, 0, 1, coef, pre, 1)
                plant._acc_g_lane(kind, lane, 0, 1, coef, pre)
                assert _bits(lane) == _bits(w), (kind, pre, v, start, coef)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_single_env_core_steps_with_the_bits_of_the_generic_kernel(name: str) -> None:
    scn = SCENARIOS[name]()
    acts = _random_actions(scn, 1, steps=STEPS)
    core = BatchedCore(scn, 1)
    core.reset([7])
    twin = copy.deepcopy(core)
    bufs = twin.buffers
    for a in acts:
        obs, rew, div = core.step(a)
        twin.tick = K.core_step(
            twin.tick, bufs.pf, bufs.pi, bufs.sf, bufs.si, a, twin.obs, twin.rew
        )
        assert _bits(obs) == _bits(twin.obs)
        assert _bits(rew) == _bits(twin.rew)
        assert _bits(core.buffers.sf) == _bits(bufs.sf)
        assert _bits(core.buffers.si) == _bits(bufs.si)
        assert core.tick == twin.tick
        assert not div.any()


def test_a_single_env_core_runs_the_single_kernels(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """One env: the width-1 kernel (a threads setting does not change that); two
    envs: the generic one."""
    calls: list[str] = []

    def counting(name: str) -> object:
        kernel = getattr(K, name)

        def run(*args: object) -> int:
            calls.append(name)
            return int(kernel(*args))

        return run

    for name in ("core_step", "core_step_single", "core_step_parallel"):
        monkeypatch.setattr(K, name, counting(name))
    scn = SCENARIOS["default"]()
    one = BatchedCore(scn, 1, threads=2)
    one.reset([0])
    one.step(np.zeros((1, scn.size, 1)))
    assert calls == ["core_step_single"]
    two = BatchedCore(scn, 2)
    two.reset([0, 1])
    two.step(np.zeros((2, scn.size, 1)))
    assert calls == ["core_step_single", "core_step"]


@pytest.mark.parametrize("name", ["pid", "atcbaic"])
def test_the_single_env_closed_loop_equals_the_generic_loop(name: str) -> None:
    scn = with_sim(SCENARIOS["comm-delay"](), substeps=1)  # the design rate
    ctx = ControlContext.from_scenario(scn)
    core = BatchedCore(scn, 1)
    core.reset([3])
    ctl: Any = controllers.make(name, ctx)  # a packed controller (kernel, state)
    ctl.reset(1)
    twin, twin_ctl = copy.deepcopy(core), copy.deepcopy(ctl)
    n = 40
    rew_sum, rec = core.run_closed_loop(ctl, n, record=True)
    generic = K.closed_loop_for(twin_ctl.kernel, single=False)
    assert generic is not K.closed_loop_for(ctl.kernel, single=True)
    b, agents = 1, scn.size
    bufs = twin.buffers
    got = {k: np.zeros((n, b, agents)) for k in ("y", "u", "w")}
    twin_sum = np.zeros((b, agents))
    twin.tick = generic(
        n, twin.tick, bufs.pf, bufs.pi, bufs.sf, bufs.si, twin.obs, twin.rew,
        twin_ctl.state, twin_ctl.ticks, twin_ctl.par, twin_ctl.cfg,
        np.zeros((b, agents, twin.action_dim)), np.zeros((b, agents)), twin_sum,
        got["y"], got["u"], got["w"],
    )  # fmt: skip
    assert _bits(rew_sum) == _bits(twin_sum)
    for k in ("y", "u", "w"):
        assert _bits(rec[k]) == _bits(got[k]), k
    assert _bits(core.buffers.sf) == _bits(bufs.sf)
    assert _bits(ctl.state) == _bits(twin_ctl.state)
    assert core.tick == twin.tick


def test_closed_loop_for_names_a_bad_single_flag() -> None:
    from controllers.pid import pid_step

    with pytest.raises(TypeError, match="closed_loop_for: single"):
        K.closed_loop_for(pid_step, single=1)  # type: ignore[arg-type]


def test_a_core_refuses_to_step_until_every_env_was_reset() -> None:
    scn = SCENARIOS["default"]()
    core = BatchedCore(scn, 2)
    zeros = np.zeros((2, scn.size, 1))
    with pytest.raises(RuntimeError, match="before reset"):
        core.step(zeros)
    core.reset([0], envs=[1])
    with pytest.raises(RuntimeError, match="before reset"):
        core.step(zeros)
    core.reset([0], envs=[1])  # resetting the same env again is not the other one
    with pytest.raises(RuntimeError, match="before reset"):
        core.step(zeros)
    twin = copy.deepcopy(core)
    core.reset([1], envs=[0])
    core.step(zeros)
    with pytest.raises(RuntimeError, match="before reset"):
        twin.step(zeros)  # the copy was made before env 0's reset


def test_env_signals_reads_one_env_of_a_batch() -> None:
    """``env_signals(b)``: env b's states (a fresh copy), commands and outputs."""
    scn = SCENARIOS["default"]()
    core = BatchedCore(scn, 3)
    core.reset([0, 1, 2])
    core.step(_random_actions(scn, 3, steps=1)[0] * 10.0)
    for b in range(3):
        x, u, w = core.env_signals(b)
        assert _bits(x) == _bits(core.x[b].copy())
        assert u == core.u[b].tolist()
        assert w == core.w[b].tolist()
        assert len(set(u)) == scn.size  # distinct commands: rows not swapped
        x[:] = 7.0
        assert not np.array_equal(core.x[b], x)  # a copy, not a view
    assert core.env_signals(0)[1] != core.env_signals(1)[1]
