"""Throughput benchmark (``masenv speed``).

All cases run on the same scenario (``default``: N = 5, 2 ms RK4, 10 plant steps per
env step, state delays and backlash on) in one process, measured like this:

* actions are presampled (``Box.sample()`` costs ~40 us per call on the dev box and
  would dominate), in one batched draw per case;
* every case is warmed up first (numba compiles or loads its cache on the first
  call), then its steps per repeat are calibrated so one repeat takes about
  ``seconds``;
* the cases are interleaved round-robin, ``repeats`` rounds, and reported as the
  median with the spread ``(max - min) / median``; ratios between cases are taken
  per round (same machine state) and their median is reported;
* every round also times the Python calibration loop ``sum(range(100000))``, so
  numbers from other machines (and load changes during the run) can be compared;
* episodes end at the scenario's horizon (2000 env steps by default) and are reset
  inside the timed loop, for our envs and for mpe2 (``max_cycles`` = the same
  2000), as a training loop would.

Default cases (:data:`~train.speed.registry.CASES`;
:func:`~train.speed.registry.register_case` adds more, e.g. closed-loop
controller cases or PPO, which then appear in the table and JSON):

1. ``parallel_env``: the PettingZoo ``ParallelEnv`` API, one env, dict actions.
2. ``mpe2``: mpe2 ``simple_spread_v3`` with N = 5 agents, continuous actions, same
   loop (skipped with a reason if mpe2 is not installed).
3. ``batched``: :class:`~masenv.simulator.core.BatchedCore` with B envs, arrays in and
out,
   no dicts; env-steps/s = batch steps/s * B. The kernels are serial (no
   ``prange``), so this runs on one thread.
4. ``floor``: a no-physics ``ParallelEnv`` with the same agents, spaces, action
   validation and output dicts: the cost of the Python API layer alone.
5. ``batched_threads``: case 3 with :data:`~train.speed.loops.BATCHED_THREADS`
   numba threads.
6. ``vmas`` / ``vmas_threads``: VMAS ``simple_spread`` with N = 5 agents, B envs
   on CPU, continuous actions, ``torch.no_grad()``, presampled actions, torch on 1
   and on :data:`~train.speed.loops.BATCHED_THREADS` threads (skipped with "not
   installed" if vmas, from the ``peers`` extra, is absent). The ratio rows
   (3)/(VMAS) and (3b)/(VMAS, 2 threads) are the per-round ratios of the batched
   cases to these.

For cases that simulate our plant the table also gives ns per agent-substep:
wall time per env step / (N agents x substeps plant steps).

Non-default PPO cases (``--cases`` with the keys of
:data:`train.speed.ppo_cases.PPO_CASES`):
PPO end-to-end timesteps/s (timesteps / wall time of ``learn``, whole rollouts
per repeat) with ATCBAIC inside every env step
(:class:`agents.residual.ResidualCore`, 8 copies), next to the same PPO on
:class:`~train.speed.ppo_cases.NullStepper` (same observation/action sizes and
sub-envs, no work), with SB3's default hyper-parameters and with ``masenv
train``'s (n_steps=256, batch_size=512); target: the first ratio >= 0.85.

Memory (:func:`~train.speed.harness.measure_memory`): the ParallelEnv is stepped
for L and for 10 L steps; the tracemalloc peak of both runs and the resident set
size (RSS) growth over the 9 L extra steps show whether memory grows with episode
length.

The functions here return plain data (JSON-serialisable dicts);
:func:`train.speed.markdown.format_markdown` renders the tables the CLI prints.
The case and target registries are in :mod:`train.speed.registry`, the default
cases in :mod:`train.speed.loops`, the PPO cases in :mod:`train.speed.ppo_cases`,
timing and memory in :mod:`train.speed.harness`.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import statistics
import sys
from typing import Any

import numpy as np

from train.speed import ppo_cases  # noqa: F401  (registers the PPO cases)
from train.speed.harness import calibrate_steps, calibration_ms, measure_memory, timed
from train.speed.harness import stats as rate_stats
from train.speed.loops import BatchedLoop
from train.speed.registry import (
    CASES,
    KIB,
    MEMORY_FLAT_BYTES,
    TARGETS,
    BenchSettings,
    Case,
    CaseUnavailable,
    Runner,
)

__all__ = ["run_speed"]


def _machine() -> dict[str, Any]:
    import numba

    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "loadavg": load,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threads": numba.get_num_threads(),
        "utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds"
        ),
    }


def _selected(settings: BenchSettings) -> list[Case]:
    if settings.cases is None:
        return [c for c in CASES.values() if c.default]
    unknown = [k for k in settings.cases if k not in CASES]
    if unknown:
        raise ValueError(
            f"unknown benchmark case(s) {unknown}; known: {', '.join(CASES)}"
        )
    return [CASES[k] for k in settings.cases]


def run_speed(settings: BenchSettings | None = None) -> dict[str, Any]:
    """Run the benchmark and return its results as a JSON-serialisable dict.

    Parameters
    ----------
    settings : BenchSettings, optional
        Defaults: 5 repeats of 2 s per case, B = 1024, the ``default`` scenario.

    Returns
    -------
    dict
        ``settings``, ``machine``, ``calibration`` (ms of the calibration loop,
        per round), ``cases`` (per key: ``label``, ``status`` ``"ok"`` or
        ``"skipped"`` with ``reason``, ``rates`` in env-steps/s per round,
        ``median``/``min``/``max``/``spread``, ``steps_per_repeat``,
        ``units_per_step``, ``warmup_s``, ``real_time_factor`` = simulated seconds
        per wall second, ``ratio_vs_mpe2`` = median of per-round ratios),
        ``memory`` (see :func:`measure_memory`, or ``None``) and ``targets``
        (``label``, ``value``, ``threshold``, ``unit``, ``passed``: bool, or None if
        not measured).
    """
    st = BenchSettings() if settings is None else settings
    selected = _selected(st)
    cases: dict[str, dict[str, Any]] = {}
    runners: dict[str, tuple[Runner, int]] = {}
    calib_start = calibration_ms()
    for case in selected:
        entry: dict[str, Any] = {"label": case.label}
        cases[case.key] = entry
        try:
            runner = case.build(st)
        except CaseUnavailable as exc:
            entry.update(status="skipped", reason=str(exc))
            continue
        n, warm = calibrate_steps(runner, st.seconds)
        runners[case.key] = (runner, n)
        entry.update(
            status="ok",
            steps_per_repeat=n,
            units_per_step=runner.units_per_step,
            warmup_s=warm,
            rates=[],
        )
    calib_rounds = []
    for _ in range(st.repeats):
        calib_rounds.append(calibration_ms())
        for key, (runner, n) in runners.items():
            elapsed = timed(runner, n)
            cases[key]["rates"].append(n * runner.units_per_step / elapsed)
    mpe = cases.get("mpe2", {}).get("rates")
    for key, (runner, _) in runners.items():
        entry = cases[key]
        entry.update(rate_stats(entry["rates"]))
        entry["real_time_factor"] = (
            entry["median"] * runner.sim_dt if runner.sim_dt > 0 else None
        )
        entry["ratio_vs_mpe2"] = (
            statistics.median(
                r / m for r, m in zip(entry["rates"], mpe, strict=True) if m > 0
            )
            if mpe and key != "mpe2"
            else None
        )
        if isinstance(runner, BatchedLoop):
            entry["diverged_envs"] = runner.diverged_envs
        per_env = getattr(runner, "agent_substeps", 0)
        entry["ns_per_agent_substep"] = (
            1e9 / (entry["median"] * per_env)
            if per_env and entry["median"] > 0
            else None
        )
    memory = (
        measure_memory(st.scenario, st.memory_steps, st.seed)
        if st.memory_steps > 0
        else None
    )
    result: dict[str, Any] = {
        "settings": dataclasses.asdict(st),
        "machine": _machine(),
        "calibration": {
            "ms_before": calib_start,
            "ms_per_round": calib_rounds,
            "ms_median": statistics.median(calib_rounds),
        },
        "cases": cases,
        "memory": memory,
    }
    targets = []
    for tgt in TARGETS.values():
        value = tgt.value(result)
        targets.append(
            {
                "key": tgt.key,
                "label": tgt.label,
                "value": value,
                "threshold": tgt.threshold,
                "unit": tgt.unit,
                "passed": None if value is None else bool(value >= tgt.threshold),
            }
        )
    if memory is not None:
        targets.append(
            {
                "key": "memory_flat",
                "label": "memory flat in episode length",
                "value": memory["tracemalloc_growth_kib"],
                "threshold": MEMORY_FLAT_BYTES / KIB,
                "unit": "KiB growth",
                "passed": bool(memory["flat"]),
            }
        )
    result["targets"] = targets
    return result
