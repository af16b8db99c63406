"""Cost of one controller kernel tick alone, without the plant (a manual tool).

Records the observations of a real closed loop (``default`` at the 2 ms design rate,
``B`` envs, seeds 0..B-1), then replays them through the controller kernel inside
one compiled loop, so only the kernel is measured. Two ways to read it:

* ``time``: median ns per tick over interleaved repeats (noisy on a shared machine;
  compare A and B only within one run);
* ``count``: run it twice under ``valgrind --tool=callgrind`` with two tick counts;
  the difference of the instruction totals divided by the difference of the ticks
  is the instruction count per tick (deterministic, compile and start-up cancel).

The recorded observations are cached in ``--obs-cache`` (a ``.npz`` per batch
size), so under valgrind only the replay runs. Usage (from the worktree root)::

    .venv/bin/python tests/controllers/kernel_cost.py time --batch 1
    .venv/bin/python tests/controllers/kernel_cost.py record --batch 1
    valgrind --tool=callgrind --callgrind-out-file=/dev/null \\
        .venv/bin/python tests/controllers/kernel_cost.py run --batch 1 --ticks 2000

The recording always uses the ``atcbaic`` controller (every controller then sees the
same observations).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

import controllers
from masenv import scenarios
from masenv.simulator.core import BatchedCore

#: Ticks recorded (and replayed, cyclically restarted from the recorded start).
RECORD_TICKS = 2000


# not cached: numba cannot pickle a dispatcher-typed cache key (see
# masenv.simulator.kernels.closed_loop); the compile cancels in the two-run difference
@njit(cache=False)
def replay(
    kernel: Callable[..., None],
    obs_seq: np.ndarray,
    out: np.ndarray,
    state: np.ndarray,
    ticks: np.ndarray,
    par: np.ndarray,
    cfg: np.ndarray,
    n: int,
) -> float:
    """Call ``kernel`` on ``n`` recorded observations; returns a checksum."""
    acc = 0.0
    for k in range(n):
        kernel(obs_seq[k % obs_seq.shape[0]], out, state, ticks, par, cfg)
        acc += out[0, 0, 0]
    return acc


def design_rate_context(scenario: str = "default") -> controllers.ControlContext:
    """Controller context of ``scenario`` at the 2 ms design rate."""
    scn = scenarios.get(scenario)
    scn = scn.replace(sim=dataclasses.replace(scn.sim, substeps=1))
    return controllers.ControlContext.from_scenario(scn)


def record(batch: int, scenario: str = "default") -> np.ndarray:
    """Observations (RECORD_TICKS, B, N, obs_dim) of an ``atcbaic`` closed loop."""
    scn = scenarios.get(scenario)
    scn = scn.replace(sim=dataclasses.replace(scn.sim, substeps=1))
    ctrl = controllers.make("atcbaic", design_rate_context(scenario))
    core = BatchedCore(scn, batch)
    obs = core.reset(seeds=list(range(batch)))
    ctrl.reset(batch)
    seq = np.zeros((RECORD_TICKS, *obs.shape), dtype=np.float32)
    for k in range(RECORD_TICKS):
        seq[k] = obs
        obs, _, _ = core.step(ctrl.act(obs))
    return seq


def observations(batch: int, cache: pathlib.Path) -> np.ndarray:
    """Recorded observations for ``batch`` envs, from ``cache`` if it holds them."""
    path = cache / f"kernel_cost_obs_b{batch}.npz"
    if path.exists():
        return np.load(path)["obs"]
    seq = record(batch)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, obs=seq)
    return seq


def setup(name: str, batch: int, seq: np.ndarray) -> tuple[Any, np.ndarray]:
    """Controller ``name`` reset for ``batch`` envs, with the observations."""
    ctrl = controllers.make(name, design_rate_context())
    ctrl.reset(batch)
    return ctrl, seq


def run(ctrl: Any, seq: np.ndarray, n: int) -> float:
    out = np.zeros((seq.shape[1], ctrl.ctx.num_agents, ctrl.ctx.action_dim))
    return float(
        replay(ctrl.kernel, seq, out, ctrl.state, ctrl.ticks, ctrl.par, ctrl.cfg, n)
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=["time", "run", "record"])
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--ticks", type=int, default=RECORD_TICKS)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--controllers", default="atcbaic")
    ap.add_argument("--obs-cache", type=pathlib.Path, default=pathlib.Path("out"))
    args = ap.parse_args(argv)
    names = args.controllers.split(",")
    seq = observations(args.batch, args.obs_cache)
    if args.mode == "record":
        return 0
    setups = {nm: setup(nm, args.batch, seq) for nm in names}
    for ctrl, seq in setups.values():  # compile / load the cache
        run(ctrl, seq, 2)
    if args.mode == "run":
        for ctrl, seq in setups.values():
            ctrl.reset(args.batch)
            run(ctrl, seq, args.ticks)
        return 0
    per_tick: dict[str, list[float]] = {nm: [] for nm in names}
    for _ in range(args.repeats):  # interleaved round-robin
        for nm, (ctrl, seq) in setups.items():
            ctrl.reset(args.batch)
            t0 = time.perf_counter()
            run(ctrl, seq, args.ticks)
            per_tick[nm].append((time.perf_counter() - t0) / args.ticks * 1e9)
    for nm, vals in per_tick.items():
        med = statistics.median(vals)
        print(
            f"{nm:24s} B={args.batch:<3d} {med:9.0f} ns/tick "
            f"({med / args.batch:8.0f} ns per env-tick, min {min(vals):.0f}; "
            "noisy, shared machine)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
