r"""Tuning a scripted row's design constants with ARS (``masenv tune``).

The optimiser is the update of the learned ``ars`` row
(:func:`train.learn.random_search.ars_step`) over the log-space vector of
:mod:`train.learn.tune_space` (z = 0: the specification constants), and the cost
is that row's :func:`train.learn.ars.episode_cost` (mean log RMS + w_TV mean
log(1 + TV / s_TV) over the last leader period of ``horizon``-second episodes),
with the controller at its own 2 ms design rate and the outputs and the command
sampled at every control tick. Training episodes from ``train_seed`` on (fresh
seeds every iteration, the same for every direction), selection on ``val_seeds``
every ``eval_every`` iterations (the best validation cost is the result, or with
``select_tv_ratio`` the lowest validation RMS within a TV bound), test seeds never.

Every perturbed vector is its own controller and runs its ``seeds_per_direction``
episodes as one batch of the core (the packed controllers hold one parameter row
per agent, shared by the envs of a batch). The budget is simulated env-seconds of
training and validation episodes; the iterations are the most that fit in it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import controllers
from agents.rollout import BENCH_X0_STD
from masenv import scenarios
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import reference
from train.common.outputs import RunDirectory, check_target
from train.common.overrides import parse_value, split_assignment
from train.common.provenance import command_line
from train.learn.ars import (
    DIVERGED_COST,
    EpisodeBatch,
    agent_tv_weights,
    episode_cost,
    kind_weights,
)
from train.learn.random_search import (
    ars_step,
    blockwise_ars_step,
    check_config_int,
    check_config_real,
)
from train.learn.tune_inverse import InverseSpace
from train.learn.tune_space import ROWS, TunedSpace, space_for

__all__ = ["TUNED_FILE", "TuneConfig", "TuneResult", "cli", "tune"]

#: File of a tuning run (and of a shipped tuned row) holding the tuned values.
TUNED_FILE = "tuned.json"
#: Target whose search space is the per-agent backlash inverse.
INVERSE_TARGET = "inverse"
#: Most env-seconds of one tuning run.
MAX_BUDGET = 1e7
#: Reference row of the TV selection rule: ATCBAIC with the true actuator's inverse.
ORACLE = "oracle"
#: Reference rows of the TV selection rule.
REFERENCES: tuple[str, str] = ("designer", ORACLE)


def _check_int(name: str, value: Any, low: int, high: int | None = None) -> None:
    check_config_int("TuneConfig", name, value, low, high)


def _check_real(name: str, value: Any, low: float, high: float) -> None:
    check_config_real("TuneConfig", name, value, low, high)


@dataclass(frozen=True, slots=True, kw_only=True)
class TuneConfig:
    """Settings of one tuning run (frozen, validated).

    Parameters
    ----------
    target : {"atcbaic", "pid-ff", "inverse"}
        Row family tuned (rows ``atcbaic-tuned``, ``pid-ff`` and
        ``atcbaic-ars-inverse``: ATCBAIC's per-agent backlash inverse,
        :mod:`train.learn.tune_inverse`).
    scenario : str
        Registered training scenario.
    seed : int
        Seed of the directions.
    budget_env_s : float
        Simulated env-seconds of training and validation episodes.
    directions, top : int
        ARS directions per iteration and how many the update uses.
    noise, step : float
        Exploration std and step size (log units).
    seeds_per_direction : int
        Training episodes per perturbed vector (averaged).
    horizon : float
        Episode length (s).
    tv_weight, tv_scale : float
        The cost's :math:`w_{TV}`, :math:`s_{TV}`.
    tv_weight_by_kind : tuple of (str, float)
        Per agent kind :math:`w_{TV}` (others use ``tv_weight``), as the ``ars``
        row's option of that name: one objective for every tuned row.
    train_seed : int
        First training episode seed.
    val_seeds : tuple of int
        Selection seeds.
    eval_every : int
        Validation (and checkpoint) period in iterations.
    decay : float
        Per-iteration factor of the exploration std and the step size (1: fixed;
        iteration k uses ``noise * decay**k`` and ``step * decay**k``), in (0, 1].
    per_agent : bool
        ``inverse`` only: update each agent's parameters with that agent's own
        cost in the same episodes (:func:`train.learn.random_search.blockwise_ars_step`)
        instead of the team cost.
    cost_window : float
        Seconds at the end of every episode the cost (and the validation RMS and
        TV) is computed over; 0 (default): the last leader period (half the
        horizon for a leader without a period). ``horizon=40, cost_window=20``
        scores what the bench scores (seconds 20-40 of 40 s episodes).
    select_tv_ratio : float
        0 (default): the result is the checkpoint of the best validation cost.
        Otherwise the checkpoint of the lowest validation team RMS among those
        whose validation team TV(u) is at most this multiple of the reference
        row's on the same seeds (if none is, the lowest TV ratio, and the record
        says so).
    select_reference : {"designer", "oracle"}
        The reference row of ``select_tv_ratio`` (``inverse`` only for
        ``oracle``): the controller with the designer's constants (z = 0), or
        ATCBAIC whose inverse is the true actuator's (the bench's oracle inverse).
    """

    target: str = "atcbaic"
    scenario: str = "default"
    seed: int = 0
    budget_env_s: float = 50_000.0
    directions: int = 8
    top: int = 4
    noise: float = 0.15
    step: float = 0.08
    seeds_per_direction: int = 2
    horizon: float = 20.0
    tv_weight: float = 0.1
    tv_scale: float = 10.0
    tv_weight_by_kind: tuple[tuple[str, float], ...] = ()
    train_seed: int = 1000
    val_seeds: tuple[int, ...] = (100, 101, 102, 103, 104)
    eval_every: int = 5
    decay: float = 1.0
    per_agent: bool = False
    cost_window: float = 0.0
    select_tv_ratio: float = 0.0
    select_reference: str = "designer"

    def __post_init__(self) -> None:
        if self.target not in ROWS:
            raise ValueError(
                f"TuneConfig.target: one of {sorted(ROWS)}, got {self.target!r}"
            )
        if self.scenario not in scenarios.names():
            raise ValueError(
                f"TuneConfig.scenario: a registered scenario, got {self.scenario!r}"
            )
        _check_int("seed", self.seed, 0)
        _check_int("directions", self.directions, 1)
        _check_int("top", self.top, 1, self.directions)
        _check_int("seeds_per_direction", self.seeds_per_direction, 1)
        _check_int("eval_every", self.eval_every, 1)
        _check_int("train_seed", self.train_seed, 0)
        _check_real("budget_env_s", self.budget_env_s, 0.0, MAX_BUDGET)
        _check_real("noise", self.noise, 0.0, 1e3)
        _check_real("step", self.step, 0.0, 1e3)
        _check_real("horizon", self.horizon, 0.0, 1e4)
        _check_real("tv_weight", self.tv_weight, -1e-300, 1e3)
        _check_real("tv_scale", self.tv_scale, 0.0, 1e6)
        _check_real("decay", self.decay, 0.0, 1.0)
        if not isinstance(self.per_agent, bool):
            raise ValueError(f"TuneConfig.per_agent: a bool, got {self.per_agent!r}")
        if self.per_agent and self.target != INVERSE_TARGET:
            raise ValueError(
                f"TuneConfig.per_agent: only for target {INVERSE_TARGET!r} (the "
                f"constants of {self.target!r} are shared by all agents)"
            )
        _check_real("cost_window", self.cost_window, -1e-300, self.horizon)
        _check_real("select_tv_ratio", self.select_tv_ratio, -1e-300, 1e3)
        if self.select_reference not in REFERENCES:
            raise ValueError(
                f"TuneConfig.select_reference: one of {list(REFERENCES)}, got "
                f"{self.select_reference!r}"
            )
        if self.select_reference == ORACLE and self.target != INVERSE_TARGET:
            raise ValueError(
                f"TuneConfig.select_reference: {ORACLE!r} only for target "
                f"{INVERSE_TARGET!r}"
            )
        object.__setattr__(
            self,
            "tv_weight_by_kind",
            kind_weights(self.tv_weight_by_kind, "TuneConfig.tv_weight_by_kind"),
        )
        vals = tuple(self.val_seeds)
        if not vals or len(set(vals)) != len(vals):
            raise ValueError("TuneConfig.val_seeds: distinct seeds, at least one")
        for s in vals:
            _check_int("val_seeds", s, 0)
        if self.iterations < 1:
            raise ValueError(
                f"TuneConfig.budget_env_s: {self.budget_env_s:g} env-s holds no "
                f"iteration (one costs {self.iteration_env_s:g} + validation "
                f"{self.validation_env_s:g} env-s)"
            )
        if set(vals) & set(range(self.train_seed, self.train_seed + self.seeds_used)):
            raise ValueError("TuneConfig.val_seeds: overlap the training seeds")
        object.__setattr__(self, "val_seeds", vals)

    @property
    def iteration_env_s(self) -> float:
        """Env-seconds of one iteration's training episodes."""
        return 2 * self.directions * self.seeds_per_direction * self.horizon

    @property
    def validation_env_s(self) -> float:
        """Env-seconds of one validation."""
        return len(self.val_seeds) * self.horizon

    @property
    def iterations(self) -> int:
        """The most iterations whose episodes (with the validations at 0,
        ``eval_every``, ... and at the end) fit in the budget."""
        n = 0
        while self.spent_env_s(n + 1) <= self.budget_env_s:
            n += 1
        return n

    def spent_env_s(self, n: int) -> float:
        """Env-seconds of a run of ``n`` iterations (with the reference row's
        validation episodes when the selection needs them)."""
        validations = (n - 1) // self.eval_every + 2 + int(self.select_tv_ratio > 0)
        return n * self.iteration_env_s + validations * self.validation_env_s

    @property
    def seeds_used(self) -> int:
        """Training seeds of the whole run."""
        return self.iterations * self.seeds_per_direction

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        out = dataclasses.asdict(self)
        out["val_seeds"] = list(self.val_seeds)
        out["tv_weight_by_kind"] = [list(p) for p in self.tv_weight_by_kind]
        return out


class ScriptedRunner:
    """Episodes of a scripted row with given constants, one batch per vector."""

    def __init__(self, cfg: TuneConfig) -> None:
        self.cfg = cfg
        base = scenarios.resolve(cfg.scenario)
        sim = dataclasses.replace(  # the bench's scripted rows: 2 ms, x0 jitter
            base.sim, substeps=1, horizon=cfg.horizon, x0_std=BENCH_X0_STD
        )
        self.scenario: Scenario = base.replace(sim=sim)
        self.ctx = controllers.ControlContext.from_scenario(self.scenario)
        self.space: TunedSpace | InverseSpace
        if cfg.target == INVERSE_TARGET:
            self.space = InverseSpace.from_nominal(self.ctx.nominal)
        else:
            self.space = space_for(cfg.target, self.ctx.orders)
        self.steps = sim.max_steps
        times = sim.env_dt * np.arange(1, self.steps + 1)
        self.y_ref = reference(self.scenario.leader, times)[0]
        freqs = [f for f in self.scenario.leader.freqs if f > 0]
        if cfg.cost_window > 0:
            window = cfg.cost_window
        elif self.scenario.leader.kind == "sine" and freqs:
            window = 2 * math.pi / min(freqs)
        else:
            window = cfg.horizon / 2
        self.first = int(np.searchsorted(times, times[-1] - window - 1e-9))
        self.tv_weights = agent_tv_weights(
            self.scenario, cfg.tv_weight, cfg.tv_weight_by_kind
        )
        self._cores: dict[int, BatchedCore] = {}

    def _core(self, n: int) -> BatchedCore:
        if n not in self._cores:
            self._cores[n] = BatchedCore(self.scenario, n)
        return self._cores[n]

    def run(self, z: np.ndarray, seeds: Sequence[int]) -> EpisodeBatch:
        """Episodes of the constants ``z`` on ``seeds`` (one batch)."""
        return self._episodes(self.space.options(z), seeds)

    def reference_options(self) -> dict[str, Any]:
        """Controller options of the selection's reference row."""
        if self.cfg.select_reference != ORACLE:
            return self.space.options(np.zeros(self.space.dim))
        acts = [a.actuator for a in self.scenario.agents]
        if any(a.kind != "backlash" for a in acts):
            raise ValueError(
                "TuneConfig.select_reference: 'oracle' needs a backlash actuator "
                f"on every agent of {self.cfg.scenario!r}"
            )
        return {
            "inverse_slope": tuple(float(a.slope) for a in acts),
            "inverse_gap_right": tuple(float(a.gap_right) for a in acts),
            "inverse_gap_left": tuple(float(a.gap_left) for a in acts),
        }

    def run_reference(self, seeds: Sequence[int]) -> EpisodeBatch:
        """Episodes of the selection's reference row on ``seeds``."""
        return self._episodes(self.reference_options(), seeds)

    def _episodes(self, options: dict[str, Any], seeds: Sequence[int]) -> EpisodeBatch:
        b, n = len(seeds), self.scenario.size
        try:
            ctrl = controllers.make(self.space.controller, self.ctx, **options)
        except ValueError:  # constants the controller refuses: a failed episode
            nan = np.full((b, n), np.nan)
            return EpisodeBatch(
                cost=np.full(b, DIVERGED_COST),
                rms=nan,
                tv=nan.copy(),
                diverged=np.ones(b, dtype=bool),
            )
        core = self._core(b)
        core.reset(list(seeds))
        ctrl.reset(b)
        if self.first:
            core.run_closed_loop(ctrl, self.first)
        rec = core.run_closed_loop(ctrl, self.steps - self.first, record=True)[1]
        err = rec["y"] - self.y_ref[self.first :, None, None]
        rms = np.sqrt((err * err).mean(axis=0))
        tv = np.abs(np.diff(rec["u"], axis=0)).sum(axis=0)
        div = np.array(core.diverged, dtype=bool)
        rms[div] = np.nan
        tv[div] = np.nan
        cost = episode_cost(rms, tv, div, self.tv_weights, self.cfg.tv_scale)
        return EpisodeBatch(cost=cost, rms=rms, tv=tv, diverged=div)

    def agent_costs(self, res: EpisodeBatch) -> np.ndarray:
        """Each agent's cost term of ``res``, averaged over its episodes (N,)."""
        n, s = res.rms.shape[1], self.cfg.tv_scale
        return np.array(
            [
                episode_cost(
                    res.rms[:, j : j + 1],
                    res.tv[:, j : j + 1],
                    res.diverged,
                    self.tv_weights[j : j + 1],
                    s,
                ).mean()
                for j in range(n)
            ]
        )


@dataclass(slots=True)
class TuneResult:
    """What a run produced: the selected constants and the history."""

    z: np.ndarray
    table: dict[str, float]
    selected: dict[str, Any]
    history: list[dict[str, Any]]
    env_s: float
    cpu_s: float
    wall_s: float


def tune(
    cfg: TuneConfig,
    progress: bool = False,
    checkpoint: Callable[[int, dict[str, Any]], None] | None = None,
) -> TuneResult:
    """Run ARS on the row's constants; return those of the selected checkpoint
    (the best validation cost, or :func:`select_checkpoint`'s with
    ``cfg.select_tv_ratio``).

    ``checkpoint(iteration, record)`` is called after every validation with the
    validation record (incl. the constants ``values``).
    """
    start_wall, start_cpu = time.perf_counter(), time.process_time()
    run = ScriptedRunner(cfg)
    space = run.space
    rng = np.random.default_rng(cfg.seed)
    theta = np.zeros(space.dim)
    history: list[dict[str, Any]] = []
    best: tuple[float, np.ndarray, dict[str, Any]] | None = None
    env_s = 0.0
    m = cfg.seeds_per_direction
    bar = _bar(cfg.iterations, progress)
    blocks = np.repeat(np.arange(run.scenario.size), 3)  # inverse: 3 entries per agent
    reference: dict[str, Any] | None = None
    if cfg.select_tv_ratio > 0:
        ref = run.run_reference(cfg.val_seeds)
        env_s += cfg.validation_env_s
        reference = {"row": cfg.select_reference, **_summary(ref)}

    def validate(it: int) -> None:
        nonlocal best, env_s
        res = run.run(theta, cfg.val_seeds)
        env_s += cfg.validation_env_s
        cost = float(res.cost.mean())
        val: dict[str, Any] = {
            "iteration": it,
            "cost": cost,
            **_summary(res),
            "diverged": int(res.diverged.sum()),
            "env_s": env_s,
            "cpu_s": time.process_time() - start_cpu,
            "values": space.table(theta),
            "z": [float(v) for v in space.clip(theta)],
        }
        if reference is not None:
            val["tv_ratio"] = val["team_tv"] / reference["team_tv"]
        history.append(val)
        if best is None or cost < best[0]:
            best = (cost, space.clip(theta).copy(), val)
        if checkpoint is not None:
            checkpoint(it, val)

    for it in range(cfg.iterations):
        if it % cfg.eval_every == 0:
            validate(it)
        seeds = [cfg.train_seed + it * m + s for s in range(m)]

        def batch_cost(pert: np.ndarray, seeds: list[int] = seeds) -> np.ndarray:
            nonlocal env_s
            flat = pert.reshape(-1, space.dim)
            if cfg.per_agent:
                costs = np.array([run.agent_costs(run.run(z, seeds)) for z in flat])
            else:
                costs = np.array([run.run(z, seeds).cost.mean() for z in flat])
            env_s += len(flat) * len(seeds) * cfg.horizon
            return costs.reshape(*pert.shape[:2], *costs.shape[1:])

        scale = cfg.decay**it
        noise, step = cfg.noise * scale, cfg.step * scale
        if cfg.per_agent:
            upd = blockwise_ars_step(
                theta, rng, batch_cost, cfg.directions, cfg.top, noise, step, blocks
            )
        else:
            upd = ars_step(theta, rng, batch_cost, cfg.directions, cfg.top, noise, step)
        theta = space.clip(upd.theta)
        bar(f"iter {it + 1}: train cost {float(-upd.rewards.mean()):.3f}")
    validate(cfg.iterations)
    bar(None)
    assert best is not None
    selected = best[2]
    if reference is not None:
        selected = {
            **select_checkpoint(history, cfg.select_tv_ratio),
            "reference": reference,
        }
    z = np.asarray(selected["z"], dtype=np.float64)
    return TuneResult(
        z=z,
        table=space.table(z),
        selected=selected,
        history=history,
        env_s=env_s,
        cpu_s=time.process_time() - start_cpu,
        wall_s=time.perf_counter() - start_wall,
    )


def _summary(res: EpisodeBatch) -> dict[str, Any]:
    """Per-agent and team (mean over agents) RMS (mm) and TV(u) of ``res``."""
    rms = 1e3 * np.nanmean(res.rms, axis=0)
    tv = np.nanmean(res.tv, axis=0)
    return {
        "rms_mm": [float(v) for v in rms],
        "tv": [float(v) for v in tv],
        "team_rms_mm": float(rms.mean()),
        "team_tv": float(tv.mean()),
    }


def select_checkpoint(
    history: Sequence[dict[str, Any]], ratio: float
) -> dict[str, Any]:
    """The validation record the TV rule selects.

    Parameters
    ----------
    history : sequence of dict
        Validation records, each with ``team_rms_mm``, ``tv_ratio`` and
        ``diverged``.
    ratio : float
        Most validation team TV(u) as a multiple of the reference row's.

    Returns
    -------
    dict
        A copy of the record of the lowest team RMS among the non-diverged ones
        whose ``tv_ratio`` is at most ``ratio``, with ``rule`` saying so; if none
        is, the record of the lowest ``tv_ratio``, with ``rule`` saying that.
    """
    if not history:
        raise ValueError("select_checkpoint: history: at least one record")
    ok = [
        h
        for h in history
        if h["diverged"] == 0
        and math.isfinite(h["tv_ratio"])
        and h["tv_ratio"] <= ratio
    ]
    if ok:
        rec = min(ok, key=lambda h: h["team_rms_mm"])
        rule = f"lowest validation team RMS with TV ratio <= {ratio:g}"
    else:
        rec = min(
            history,
            key=lambda h: h["tv_ratio"] if math.isfinite(h["tv_ratio"]) else math.inf,
        )
        rule = f"no checkpoint with TV ratio <= {ratio:g}: the lowest TV ratio"
    return {**rec, "rule": rule}


def _bar(total: int, enabled: bool) -> Callable[[str | None], None]:
    from train.learn.ars import _bar as ars_bar

    return ars_bar(total, enabled)


# --------------------------------------------------------------------------- output
def tuning_record(cfg: TuneConfig, res: TuneResult) -> dict[str, Any]:
    """The ``tuning`` metadata of a tuned row (the key every bench row carries)."""
    dt = scenarios.resolve(cfg.scenario).sim.dt  # the scripted rows' control period
    n = scenarios.resolve(cfg.scenario).size
    what = (
        f"{len(res.table)} inverse parameters identified per agent (slope, right "
        "and left crossing; constants)"
        if cfg.target == INVERSE_TARGET
        else f"{len(res.table)} log-space constants"
    )
    return {
        "method": (
            f"ARS (train.learn.random_search) on {what}: "
            f"{cfg.directions} directions, top {cfg.top}, noise "
            f"{cfg.noise:g}, step {cfg.step:g}, {cfg.iterations} iterations"
        ),
        "budget_env_s": float(res.env_s),
        "budget_agent_steps": round(res.env_s / dt) * n,
        "cpu_s": float(res.cpu_s),
        "selection_seeds": list(cfg.val_seeds),
    }


def tuned_document(
    cfg: TuneConfig, res: TuneResult, provenance: dict[str, Any]
) -> dict[str, Any]:
    """The content of :data:`TUNED_FILE`."""
    return {
        "row": ROWS[cfg.target],
        "controller": ROWS[cfg.target],
        "scenario": cfg.scenario,
        "values": res.table,
        "tuning": tuning_record(cfg, res),
        "selected": res.selected,
        "config": cfg.to_dict(),
        "provenance": provenance,
    }


def load_tuned(path: str | Path) -> dict[str, Any]:
    """Read a :data:`TUNED_FILE` (``path``: the file or its directory).

    Raises
    ------
    ValueError
        If it is missing, not JSON or lacks ``row`` / ``values`` / ``tuning``.
    """
    p = Path(path)
    if p.is_dir():
        p = p / TUNED_FILE
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a tuned row ({exc})") from None
    if not isinstance(doc, dict) or not {"row", "values", "tuning"} <= set(doc):
        raise ValueError(f"{path}: not a tuned row (needs row, values, tuning)")
    return doc


# --------------------------------------------------------------------------- CLI
def config_from_args(args: argparse.Namespace) -> TuneConfig:
    """A :class:`TuneConfig` from ``masenv tune`` arguments."""
    known = {f.name for f in dataclasses.fields(TuneConfig)} - {"target", "seed"}
    kw: dict[str, Any] = {"target": args.target, "seed": args.seed}
    for item in getattr(args, "set", []) or []:
        key, text = split_assignment(item)
        if key not in known:
            raise ValueError(
                f"--set {item!r}: KEY=VALUE with KEY in {sorted(known)} (masenv tune)"
            )
        value = parse_value(text, key)
        kw[key] = tuple(value) if isinstance(value, list) else value
    return TuneConfig(**kw)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of ``masenv tune``."""
    parser.add_argument("target", choices=sorted(ROWS), help="row family to tune")
    parser.add_argument("--seed", type=int, default=0, help="seed of the directions")
    parser.add_argument("--out", default=None, help="run directory (new)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a TuneConfig field, e.g. budget_env_s=20000 or directions=4",
    )
    parser.add_argument("--no-progress", action="store_true")


def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv tune``: every option checked before any episode."""
    from train.common.provenance import provenance

    cfg = config_from_args(args)
    out = check_target(args.out or f"runs/{cfg.scenario}-{ROWS[cfg.target]}")
    command = command_line(args)
    with RunDirectory(out, "tune", command=command) as rd:
        ckpt = rd.path / "checkpoints"

        def checkpoint(it: int, val: dict[str, Any]) -> None:
            ckpt.mkdir(exist_ok=True)
            (ckpt / f"iter_{it:05d}.json").write_text(json.dumps(val, indent=1) + "\n")

        res = tune(cfg, progress=not args.no_progress, checkpoint=checkpoint)
        doc = tuned_document(cfg, res, provenance(command))
        (rd.path / TUNED_FILE).write_text(json.dumps(doc, indent=1) + "\n")
        (rd.path / "history.json").write_text(json.dumps(res.history, indent=1) + "\n")
        final = rd.commit()
    sel = res.selected
    print(
        f"masenv tune {cfg.target}: {cfg.iterations} iterations, "
        f"{res.env_s:g} env-s in {res.cpu_s:.1f} CPU-s ({res.wall_s:.1f} s wall)"
    )
    print(
        f"selected iteration {sel['iteration']}: validation cost {sel['cost']:.3f}, "
        f"RMS mm {', '.join(f'{v:.2f}' for v in sel['rms_mm'])}, "
        f"diverged {sel['diverged']}"
    )
    print("values: " + ", ".join(f"{k}={v:.4g}" for k, v in res.table.items()))
    print(f"tuned row: {final / TUNED_FILE}")
    return 0
