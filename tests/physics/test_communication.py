"""Packet delivery between followers (docs/model.md §5.2) against the recorded history.

All runs use ``substeps=1`` so every plant step is observed, and measurement noise
(sigma = 0.01) so consecutive samples differ by ~0.01: delivering the packet of a
neighbouring tick would miss the exact comparisons below by ~1e-2.
"""

from __future__ import annotations

import numpy as np
import pytest

from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import ObsLayout
from tests.physics.conftest import (
    Trace,
    edge_index,
    get,
    in_neighbours,
    run_core,
    with_comm,
    with_sim,
)

STEPS = 300  # 0.6 s at dt = 2 ms: four times the longest link delay (0.15 s)
#: Interpolation of float64 samples is reproduced with the same formula, so only
#: rounding (~1e-16 on |y| ~ 1) may separate the two; a one-tick slip costs ~1e-2.
TOL = 1e-12


def _scenario(model: str, **comm) -> Scenario:
    scn = with_sim(get("default"), substeps=1, noise_std=0.01)
    return with_comm(scn, model=model, **comm)


def _run(scn: Scenario, steps: int = STEPS, seed: int = 4) -> tuple[Trace, BatchedCore]:
    core = BatchedCore(scn, 1)
    acts = np.zeros((steps, 1, scn.size, 1 + scn.comm.message_dim))
    acts[..., 0] = 0.01  # a small push so the outputs move
    return run_core(scn, acts, seeds=[seed], core=core), core


def _links(scn: Scenario, core: BatchedCore):
    """(j, slot, k, edge) for every in-neighbour slot of every follower."""
    for j in range(scn.size):
        for s, k in enumerate(in_neighbours(scn, j)):
            yield j, s, k, edge_index(core, j, k)


def _interp(y: np.ndarray, pos: float) -> float:
    """Linear interpolation of the recorded samples at fractional step index ``pos``.

    Before the first sample the history is the initial measurement.
    """
    if pos <= 0.0:
        return float(y[0])
    lo = int(np.floor(pos))
    phi = pos - lo
    return float(y[lo]) if phi == 0.0 else float((1 - phi) * y[lo] + phi * y[lo + 1])


# ----------------------------------------------------------------------- none
def test_model_none_delivers_the_current_measurement() -> None:
    """obs neighbour slot = [a_jk, y_meas_k(t)] in ascending k; padded slots are 0."""
    scn = _scenario("none")
    trace, _core = _run(scn, steps=60)
    layout = ObsLayout.for_scenario(scn)
    for j in range(scn.size):
        nbrs = in_neighbours(scn, j)
        for s in range(layout.max_in_degree):
            i = layout.neighbour(s)
            slot = trace.obs[:, 0, j, i : i + layout.neighbour_stride]
            if s >= len(nbrs):
                assert np.all(slot == 0.0)
                continue
            k = nbrs[s]
            assert np.all(slot[:, 0] == np.float32(scn.graph.adjacency[j][k]))
            assert np.array_equal(slot[:, 1], trace.y_meas[:, 0, k].astype(np.float32))
        assert np.array_equal(
            trace.obs[:, 0, j, layout.Y], trace.y_meas[:, 0, j].astype(np.float32)
        )
    assert np.all(trace.link_age == 0.0)


# -------------------------------------------------------------------- uniform
def _check_interpolated_links(scn: Scenario, trace: Trace, core: BatchedCore) -> None:
    """What the interpolating models (uniform, markov) deliver on every link.

    The delivered send time ``step - age / dt`` never moves back: after a step up
    of the drawn delay the receiver holds the newest sample it has (age below the
    drawn delay, growing one tick per tick) until the delayed stream catches up;
    otherwise the age is the drawn delay. The value is ``y_k`` interpolated at the
    delivered send time, exactly.
    """
    dt = scn.sim.dt
    steps = trace.link_age.shape[0] - 1
    layout = ObsLayout.for_scenario(scn)
    holds = 0
    for j, s, k, e in _links(scn, core):
        age, delay = trace.link_age[1:, 0, e], trace.link_delay[1:, 0, e]
        assert np.all(age <= delay + 1e-12)
        sent = np.arange(1, steps + 1) - age / dt
        assert np.all(np.diff(sent) >= -1e-9), "the delivered send time moved back"
        held = age < delay - 1e-12
        holds += int(held.sum())
        # while held, the same sample is delivered (age grows by dt per step)
        assert np.allclose(np.diff(sent)[held[1:]], 0.0, atol=1e-9)
        y_k = trace.y_meas[:, 0, k]
        for step in range(1, steps + 1):
            want = _interp(y_k, step - trace.link_age[step, 0, e] / dt)
            assert abs(trace.recv[step, 0, e, 0] - want) <= TOL, (j, k, step)
        obs_y = trace.obs[:, 0, j, layout.neighbour(s) + 1]
        assert np.array_equal(obs_y, trace.recv[:, 0, e, 0].astype(np.float32))
    assert holds > 0, "no step up of a delay was exercised"


def test_model_uniform_delivers_the_interpolated_past() -> None:
    """Drawn delay in [delay_min, delay_max], held for `hold`; y_k(t - age) exactly."""
    scn = _scenario("uniform")
    trace, core = _run(scn)
    dt, comm = scn.sim.dt, scn.comm
    hold = round(comm.hold / dt)
    for _j, _s, _k, e in _links(scn, core):
        delay = trace.link_delay[1:, 0, e]  # index 0 is the reset (no draw yet)
        assert np.all((delay >= comm.delay_min) & (delay <= comm.delay_max))
        age = trace.link_age[1:, 0, e]
        assert np.all((age >= comm.delay_min - 1e-12) & (age <= comm.delay_max))
        # piecewise constant: resampled only every `hold` plant steps
        assert len(delay) % hold == 0
        blocks = delay.reshape(-1, hold)
        assert np.all(blocks == blocks[:, :1])
        assert len(np.unique(blocks[:, 0])) > 1
    _check_interpolated_links(scn, trace, core)


def test_a_delay_step_up_never_delivers_older_information() -> None:
    """Regression: a resampled, longer delay used to re-deliver older samples.

    The delay is resampled every 10 ms, so it steps up by more than a plant step
    many times; each time the receiver must hold what it has (the delivered send
    time stays put, the value does not change) instead of going back in time.
    """
    scn = _scenario("uniform", delay_min=0.02, delay_max=0.15, hold=0.01)
    trace, core = _run(scn, steps=400)
    dt = scn.sim.dt
    steps = trace.link_age.shape[0] - 1
    ups = 0
    for _j, _s, _k, e in _links(scn, core):
        delay = trace.link_delay[1:, 0, e]
        ups += int(np.sum(np.diff(delay) > dt))
        sent = np.arange(1, steps + 1) - trace.link_age[1:, 0, e] / dt
        assert np.all(np.diff(sent) >= -1e-9)
        got = trace.recv[1:, 0, e, 0]
        still = np.abs(np.diff(sent)) <= 1e-9
        # the same send time read at later ticks: equal up to interpolation rounding
        assert np.allclose(got[1:][still], got[:-1][still], rtol=0.0, atol=TOL)
    assert ups > 20, ups


# --------------------------------------------------------------------- jitter
@pytest.mark.parametrize(
    ("drop_prob", "delay_min", "delay_max"),
    [
        (0.0, 0.02, 0.15),  # the default link delays without loss
        # heavy loss on a short link: 5 lost packets in a row (p = 0.08 per tick)
        # already outlast delay_max = 5 ticks, so ages beyond it must show up
        (0.6, 0.004, 0.01),
    ],
)
def test_model_jitter_delivers_whole_past_packets_in_order(
    drop_prob: float, delay_min: float, delay_max: float
) -> None:
    """Every delivered value is one past packet; send times never go backwards.

    Without loss the age of the held packet is within [delay_min, delay_max] once
    the first packet has arrived (before that the receiver holds the measurement
    taken at reset, whose age is t). With loss, ages may exceed delay_max.
    """
    scn = _scenario(
        "jitter", drop_prob=drop_prob, delay_min=delay_min, delay_max=delay_max
    )
    trace, core = _run(scn)
    dt, comm = scn.sim.dt, scn.comm
    longest = 0.0
    for _j, _s, k, e in _links(scn, core):
        age = trace.link_age[:, 0, e]
        lag = age / dt
        assert np.allclose(lag, np.round(lag), atol=1e-9)  # ages are whole ticks
        sent = np.arange(STEPS + 1) - np.round(lag).astype(int)  # send step of packet
        assert np.all(sent >= 0)
        assert np.all(np.diff(sent) >= 0)
        y_k = trace.y_meas[:, 0, k]
        assert np.array_equal(trace.recv[:, 0, e, 0], y_k[sent])
        initial = sent == 0
        t = trace.t[:, 0]
        assert np.allclose(age[initial], t[initial], atol=1e-12)
        later = ~initial
        assert np.all(age[later] >= comm.delay_min - 1e-12)
        if drop_prob == 0.0:
            assert np.all(age[later] <= comm.delay_max + 1e-12)
            # the reset packet is superseded by the latest at t = delay_max + dt
            assert not initial[t > comm.delay_max + dt + 1e-12].any()
        longest = max(longest, age[later].max())
    if drop_prob > 0.0:
        assert longest > comm.delay_max  # losses make the held packet grow old


# --------------------------------------------------------------------- markov
def test_model_markov_delays_take_only_the_configured_levels() -> None:
    """Delays are the levels, no 0.02 <-> 0.15 jump (P = 0), stay rate 0.98, exact."""
    scn = _scenario("markov")
    steps = 1000
    trace, core = _run(scn, steps=steps)
    comm = scn.comm
    levels = np.array(comm.markov_levels)
    stays = moves = 0
    for _j, _s, _k, e in _links(scn, core):
        delay = trace.link_delay[1:, 0, e]
        match = delay[:, None] == levels[None, :]
        assert np.all(match.sum(axis=1) == 1), "delay outside the configured levels"
        state = match.argmax(axis=1)
        assert np.all(np.abs(np.diff(state)) <= 1)  # P[0][2] = P[2][0] = 0
        stays += int(np.sum(np.diff(state) == 0))
        moves += len(state) - 1
    _check_interpolated_links(scn, trace, core)
    # the diagonal of P is 0.98 for every level, so the stay rate is Binomial(n, 0.98)
    # with sd sqrt(0.98 * 0.02 / n) ~ 0.0018 for n ~ 6000; 5 sd = 0.009
    rate = stays / moves
    assert abs(rate - 0.98) < 5 * np.sqrt(0.98 * 0.02 / moves), rate
