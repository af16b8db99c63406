r"""Augmented Random Search over a linear per-kind policy (``masenv train ars``).

Basic random search with the augmentations of Mania, Guy and Recht (2018): V1-t
(raw inputs, optionally divided by fixed per-feature scales) and V2-t (inputs
normalised by the running mean and standard deviation of every state visited so
far, per agent kind), top-b directions, update scaled by the standard deviation
of the rewards used. The policy is :class:`agents.linear_policy.LinearPolicy`,
acting through the learner view (:mod:`masenv.clients.learner_view`: command
scale, identified actuator inverse, features from received signals). Per
iteration, with parameters :math:`\theta` (every kind's weights, flattened),
directions :math:`\delta_i \sim N(0, I)`:

.. math::

    r^\pm_i = -\overline{c}(\theta \pm \nu\,\delta_i), \qquad
    \theta \leftarrow \theta + \frac{\alpha}{b\,\sigma_R}
        \sum_{i \in \text{top } b} (r^+_i - r^-_i)\,\delta_i,

the top b ranked by :math:`\max(r^+_i, r^-_i)`, :math:`\sigma_R` the standard
deviation of those 2b rewards, :math:`\overline c` the cost averaged over
``seeds_per_direction`` training episodes (the same seeds for every direction of
an iteration: common random numbers); the update is
:func:`train.learn.random_search.ars_step`, shared with the tuned scripted rows
(:mod:`train.learn.tune`). All :math:`2 \times` ``directions``
:math:`\times` ``seeds_per_direction`` episodes of an iteration run as one batch
of the core (each env with its own parameters).

Cost of an episode (:func:`episode_cost`), over the last leader period of the
episode (the last half for a reference without a period):

.. math::

    c = \frac1N\sum_j \log \mathrm{RMS}_j
        + \frac1N\sum_j w_{TV,k(j)} \log(1 + \mathrm{TV}_j / s_{TV}),

with :math:`w_{TV,k}` the TV weight of agent j's kind (``tv_weight``, overridden
per kind by ``tv_weight_by_kind``: a smoother command can be bought where it is
cheap in RMS without paying for it on the other kinds), the true outputs
sampled at every RL step and TV the total variation of the motor command (held
over the RL step, so equal to its plant-rate TV); a diverged episode costs
:data:`DIVERGED_COST`. Seeds: training episodes from ``train_seed`` on (fresh
seeds every iteration), selection on ``val_seeds`` (every ``eval_every``
iterations; the best validation cost is the shipped policy).
Test seeds never appear here.

Everything random comes from ``np.random.default_rng(seed)`` and the seeded
simulator: the same configuration gives the same weights bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.learned_rollout import eval_scenario, learner_view
from agents.linear_policy import (
    KIND_BLOCK,
    MIN_STD,
    LinearPolicy,
    linear_actions,
    std_from_moments,
    zero_policy_norm,
)
from agents.policy_input import PolicyInput, entries_of
from agents.rollout import BENCH_X0_STD
from controllers.inverse import SHARED_EPS_INV
from masenv import scenarios
from masenv.clients.learner_view import FEATURES, LearnerOptions
from masenv.simulator.config import AGENT_KINDS, Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import reference
from train.common.outputs import RunDirectory, check_target
from train.common.overrides import parse_value, split_assignment
from train.common.provenance import command_line
from train.learn.random_search import ars_step, check_config_int, check_config_real

__all__ = [
    "DEFAULT_FEATURES",
    "DIVERGED_COST",
    "ArsConfig",
    "ArsResult",
    "EpisodeBatch",
    "agent_tv_weights",
    "cli",
    "episode_cost",
    "kind_weights",
    "train",
]

#: Learner-view features the policy reads by default (plus a bias): the
#: consensus error, its rate and clipped integral, own rate and acceleration, the
#: received-rate consensus velocity and its rate, the previous command.
DEFAULT_FEATURES: tuple[str, ...] = (
    "xi",
    "xi_rate",
    "xi_int",
    "y_rate",
    "y_acc",
    "v_star",
    "a_star",
    "u_d_prev",
)
#: Cost of a diverged episode: above any finite cost (log RMS <= log of the state
#: bound, about 7, plus a TV term below 2).
DIVERGED_COST = 10.0
#: Largest batch of one iteration (envs of one core).
MAX_BATCH = 4096
#: Largest TV weight of the cost (the bound of ``tv_weight``).
MAX_TV_WEIGHT = 1e3
#: Largest fixed feature scale (V1-t preconditioning).
MAX_FEATURE_SCALE = 1e6


def _check_int(name: str, value: Any, low: int, high: int | None = None) -> None:
    check_config_int("ArsConfig", name, value, low, high)


def _check_real(name: str, value: Any, low: float, high: float) -> None:
    check_config_real("ArsConfig", name, value, low, high)


@dataclass(frozen=True, slots=True, kw_only=True)
class ArsConfig:
    """Settings of one ARS run (frozen, validated).

    Parameters
    ----------
    scenario : str
        Registered training scenario.
    seed : int
        Seed of the directions (the only randomness besides the episode seeds).
    iterations : int
        ARS iterations.
    directions, top : int
        Directions per iteration and how many of them the update uses (b <= N).
    noise : float
        Exploration standard deviation :math:`\\nu` (parameter units).
    step : float
        Step size :math:`\\alpha`.
    seeds_per_direction : int
        Training episodes per perturbed policy (averaged).
    horizon : float
        Episode length (s).
    normalize : bool
        V2-t (running state normalisation per kind) if True, V1-t if False.
    feature_scales : tuple of (str, float)
        V1-t only: fixed divisors of named features (the policy reads
        ``x / scale``; a feature not listed is read raw), a designer's
        preconditioning so that a weight step moves the gain of a small signal
        (e.g. ``xi`` in metres) as fast as that of a unit-size one. Stored in the
        bundle as its normalisation standard deviation. Default none.
    features : tuple of str
        Learner-view features read (with the ``kind`` one-hot that selects the
        weights).
    command_scale : float
        Command of a full action (command units), the learner view's scale.
    inverse_dead_band : float
        Direction dead-band of the identified actuator inverse (command units);
        default the band shared with ATCBAIC.
    tv_weight, tv_scale : float
        :math:`w_{TV}`, :math:`s_{TV}` of the cost.
    tv_weight_by_kind : tuple of (str, float)
        Per agent kind overrides of ``tv_weight`` (kinds of
        :data:`~masenv.simulator.config.AGENT_KINDS`, each at most once); a kind
        not listed uses ``tv_weight``. Default none.
    train_seed : int
        First training episode seed.
    val_seeds : tuple of int
        Selection seeds.
    eval_every : int
        Validation (and checkpoint) period in iterations.
    """

    scenario: str = "default"
    seed: int = 0
    iterations: int = 200
    directions: int = 16
    top: int = 8
    noise: float = 0.15
    step: float = 0.08
    seeds_per_direction: int = 4
    horizon: float = 20.0
    normalize: bool = True
    feature_scales: tuple[tuple[str, float], ...] = ()
    features: tuple[str, ...] = DEFAULT_FEATURES
    command_scale: float = 2.0
    inverse_dead_band: float = SHARED_EPS_INV
    tv_weight: float = 0.1
    tv_scale: float = 10.0
    tv_weight_by_kind: tuple[tuple[str, float], ...] = ()
    train_seed: int = 1000
    val_seeds: tuple[int, ...] = (100, 101, 102, 103, 104)
    eval_every: int = 10

    def __post_init__(self) -> None:
        if self.scenario not in scenarios.names():
            raise ValueError(
                f"ArsConfig.scenario: a registered scenario, got {self.scenario!r}"
            )
        _check_int("seed", self.seed, 0)
        _check_int("iterations", self.iterations, 1)
        _check_int("directions", self.directions, 1)
        _check_int("top", self.top, 1, self.directions)
        _check_int("seeds_per_direction", self.seeds_per_direction, 1)
        _check_int("eval_every", self.eval_every, 1)
        _check_int("train_seed", self.train_seed, 0)
        if self.batch_size > MAX_BATCH:
            raise ValueError(
                f"ArsConfig.directions/seeds_per_direction: batch {self.batch_size} "
                f"> {MAX_BATCH} envs"
            )
        _check_real("noise", self.noise, 0.0, 1e3)
        _check_real("step", self.step, 0.0, 1e3)
        _check_real("horizon", self.horizon, 0.0, 1e4)
        _check_real("command_scale", self.command_scale, 0.0, 1e3)
        _check_real("tv_weight", self.tv_weight, -1e-300, MAX_TV_WEIGHT)
        _check_real("tv_scale", self.tv_scale, 0.0, 1e6)
        object.__setattr__(
            self, "tv_weight_by_kind", kind_weights(self.tv_weight_by_kind)
        )
        if not isinstance(self.normalize, bool):
            raise ValueError(f"ArsConfig.normalize: a bool, got {self.normalize!r}")
        feats = tuple(self.features)
        if (
            not feats
            or any(f not in FEATURES for f in feats)
            or len(set(feats)) != len(feats)
        ):
            raise ValueError(f"ArsConfig.features: distinct names of {FEATURES}")
        object.__setattr__(self, "features", feats)
        object.__setattr__(self, "feature_scales", _feature_scales(self))
        vals = tuple(self.val_seeds)
        if not vals or len(set(vals)) != len(vals):
            raise ValueError("ArsConfig.val_seeds: distinct seeds, at least one")
        for s in vals:
            _check_int("val_seeds", s, 0)
        if set(vals) & set(range(self.train_seed, self.train_seed + self.seeds_used)):
            raise ValueError("ArsConfig.val_seeds: overlap the training seeds")
        object.__setattr__(self, "val_seeds", vals)
        self.learner_options()  # the view's own checks (dead band, scale)

    @property
    def batch_size(self) -> int:
        """Envs of one iteration: 2 x directions x seeds_per_direction."""
        return 2 * self.directions * self.seeds_per_direction

    @property
    def seeds_used(self) -> int:
        """Training seeds of the whole run."""
        return self.iterations * self.seeds_per_direction

    def tv_weights(self, scenario: Scenario) -> np.ndarray:
        """TV weight of every agent of ``scenario`` (N,), by its kind."""
        return agent_tv_weights(scenario, self.tv_weight, self.tv_weight_by_kind)

    def learner_options(self) -> LearnerOptions:
        """The learner view of the policy (identified inverse on)."""
        return LearnerOptions(
            command_scale=self.command_scale,
            features=self.features,
            actuator_inverse=True,
            inverse_dead_band=self.inverse_dead_band,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        out = dataclasses.asdict(self)
        out["features"] = list(self.features)
        out["val_seeds"] = list(self.val_seeds)
        out["tv_weight_by_kind"] = [list(p) for p in self.tv_weight_by_kind]
        out["feature_scales"] = [list(p) for p in self.feature_scales]
        return out


def _feature_scales(cfg: ArsConfig) -> tuple[tuple[str, float], ...]:
    """Validated ``feature_scales`` pairs (features of the run, scale > 0)."""
    name = "ArsConfig.feature_scales"
    value = cfg.feature_scales
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise ValueError(f"{name}: a tuple of (feature, scale) pairs, got {value!r}")
    if value and cfg.normalize:
        raise ValueError(f"{name}: V1-t only (normalize=false); V2-t learns them")
    pairs: list[tuple[str, float]] = []
    for item in value:
        ok = isinstance(item, (tuple, list)) and len(item) == 2
        pair: tuple[Any, ...] = tuple(item) if ok else (None, None)
        feat, v = pair
        good = (
            ok
            and feat in cfg.features
            and isinstance(v, (int, float))
            and not isinstance(v, bool)
            and math.isfinite(v)
            and MIN_STD <= v <= MAX_FEATURE_SCALE
        )
        if not good:
            raise ValueError(
                f"{name}: (feature, scale) pairs with features of {cfg.features} "
                f"and scales in [{MIN_STD:g}, {MAX_FEATURE_SCALE:g}], got {item!r}"
            )
        pairs.append((str(feat), float(v)))
    if len({f for f, _ in pairs}) != len(pairs):
        raise ValueError(f"{name}: a feature is listed twice")
    return tuple(pairs)


def agent_tv_weights(
    scenario: Scenario,
    default: float,
    by_kind: Sequence[tuple[str, float]],
) -> np.ndarray:
    """The cost's TV weight of every agent of ``scenario`` (N,): its kind's entry
    of ``by_kind``, else ``default``."""
    table = dict(by_kind)
    return np.array(
        [table.get(a.kind, default) for a in scenario.agents], dtype=np.float64
    )


def kind_weights(
    value: Any, name: str = "ArsConfig.tv_weight_by_kind"
) -> tuple[tuple[str, float], ...]:
    """Validated ``tv_weight_by_kind`` pairs (a tuple of (kind, weight >= 0))."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise ValueError(f"{name}: a tuple of (kind, weight) pairs, got {value!r}")
    pairs: list[tuple[str, float]] = []
    for item in value:
        ok = isinstance(item, (tuple, list)) and len(item) == 2
        kind, w = tuple(item) if ok else (None, None)
        good = (
            ok
            and kind in AGENT_KINDS
            and isinstance(w, (int, float))
            and not isinstance(w, bool)
            and math.isfinite(w)
            and 0.0 <= w <= MAX_TV_WEIGHT
        )
        if not good:
            raise ValueError(
                f"{name}: (kind, weight) pairs with kinds in {AGENT_KINDS} and "
                f"weights in [0, {MAX_TV_WEIGHT:g}], got {item!r}"
            )
        pairs.append((str(kind), float(w)))
    if len({k for k, _ in pairs}) != len(pairs):
        raise ValueError(f"{name}: a kind is listed twice")
    return tuple(pairs)


@dataclass(frozen=True, slots=True)
class EpisodeBatch:
    """Costs and per-agent metrics of one batch of episodes.

    ``cost`` (B,), ``rms`` and ``tv`` (B, N) over the cost window (nan where
    diverged), ``diverged`` (B,).
    """

    cost: np.ndarray
    rms: np.ndarray
    tv: np.ndarray
    diverged: np.ndarray


def episode_cost(
    rms: np.ndarray,
    tv: np.ndarray,
    diverged: np.ndarray,
    tv_weight: float | np.ndarray,
    tv_scale: float,
) -> np.ndarray:
    """Cost per episode from per-agent RMS and TV (B, N); see the module doc.

    ``tv_weight`` is one weight or one per agent (N,).
    """
    w = np.asarray(tv_weight, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.log(rms).mean(axis=1) + (w * np.log1p(tv / tv_scale)).mean(axis=1)
    return np.where(diverged | ~np.isfinite(c), DIVERGED_COST, c)


class Runner:
    """Runs batches of linear policies on one core (built once per batch size)."""

    def __init__(self, cfg: ArsConfig) -> None:
        self.cfg = cfg
        base = scenarios.resolve(cfg.scenario)
        self.scenario: Scenario = eval_scenario(base, cfg.horizon, BENCH_X0_STD)
        self.options = cfg.learner_options()
        probe = learner_view(BatchedCore(self.scenario, 1), self.options)
        names = (*cfg.features, KIND_BLOCK)
        self.policy_input = PolicyInput.for_source(
            names, entries_of(probe), self.scenario
        )
        self.kinds = self.policy_input.kinds
        self.rows = np.array(
            [self.kinds.index(a.kind) for a in self.scenario.agents], dtype=np.int64
        )
        self.n_features = self.policy_input.size - len(AGENT_KINDS)
        start = self.policy_input.offset(KIND_BLOCK)
        skip = set(range(start, start + len(AGENT_KINDS)))
        self.fidx = np.array(
            [i for i in range(self.policy_input.size) if i not in skip], dtype=np.int64
        )
        self.action_dim = 1 + self.scenario.comm.message_dim
        self.shape = (len(self.kinds), self.action_dim, self.n_features + 1)
        sim = self.scenario.sim
        self.steps = probe.max_steps
        h = sim.env_dt
        times = h * np.arange(1, self.steps + 1)
        self.y_ref = reference(self.scenario.leader, times)[0]
        freqs = [f for f in self.scenario.leader.freqs if f > 0]
        if self.scenario.leader.kind == "sine" and freqs:
            window = 2 * math.pi / min(freqs)
        else:
            window = cfg.horizon / 2
        self.first = int(np.searchsorted(times, times[-1] - window - 1e-9))
        self.tv_weights = cfg.tv_weights(self.scenario)
        self._steppers: dict[int, Any] = {}

    def columns(self, name: str) -> np.ndarray:
        """Positions of feature block ``name`` in the weighted input (F,)."""
        pi = self.policy_input
        i = pi.entries.index(name)
        width = pi.widths[i] * (pi.max_neighbours if pi.per_neighbour[i] else 1)
        start = pi.offset(name)
        return np.flatnonzero((self.fidx >= start) & (self.fidx < start + width))

    def _stepper(self, n: int) -> tuple[Any, Any]:
        if n not in self._steppers:
            st = learner_view(BatchedCore(self.scenario, n), self.options)
            self._steppers[n] = (
                st,
                self.policy_input.bind(entries_of(st), self.scenario),
            )
        return self._steppers[n]

    def run(
        self,
        params: np.ndarray,
        mean: np.ndarray,
        std: np.ndarray,
        seeds: Sequence[int],
        moments: list[np.ndarray] | None = None,
    ) -> EpisodeBatch:
        """Episodes of env b with parameters ``params[b]`` (B, K, A, F + 1).

        ``moments`` (count (K,), sum (K, F), sum of squares (K, F)) accumulate
        the states visited (V2 normalisation).
        """
        b = len(seeds)
        st, binding = self._stepper(b)
        w = params[:, self.rows]  # (B, N, A, F+1)
        mu, sd = mean[self.rows], std[self.rows]
        obs = st.reset(list(seeds))
        n = self.scenario.size
        sq = np.zeros((b, n))
        tv = np.zeros((b, n))
        u_last = np.zeros((b, n))
        count = 0
        acts = np.zeros((b, n, self.action_dim))
        for k in range(self.steps):
            x = binding.build(obs)[..., self.fidx].astype(np.float64)
            if moments is not None:
                for r in range(len(self.kinds)):
                    xs = x[:, self.rows == r].reshape(-1, self.n_features)
                    moments[0][r] += xs.shape[0]
                    moments[1][r] += xs.sum(axis=0)
                    moments[2][r] += (xs * xs).sum(axis=0)
            acts[:] = linear_actions(x, w, mu, sd)
            obs, _, _ = st.step(acts)
            if k >= self.first:
                e = st.x[:, :, 0] - self.y_ref[k]
                sq += e * e
                u = st.u
                if count:
                    tv += np.abs(u - u_last)
                u_last = np.array(u, dtype=np.float64)
                count += 1
        div = np.array(st.diverged, dtype=bool)
        rms = np.sqrt(sq / max(count, 1))
        rms[div] = np.nan
        tv[div] = np.nan
        cost = episode_cost(rms, tv, div, self.tv_weights, self.cfg.tv_scale)
        return EpisodeBatch(cost=cost, rms=rms, tv=tv, diverged=div)


@dataclass(slots=True)
class ArsResult:
    """What a run produced: the selected policy and its history."""

    policy: LinearPolicy
    history: list[dict[str, Any]]
    env_steps: int
    cpu_s: float
    wall_s: float


def train(
    cfg: ArsConfig,
    progress: bool = False,
    checkpoint: Callable[[int, LinearPolicy], None] | None = None,
    info: dict[str, Any] | None = None,
) -> ArsResult:
    """Run ARS; return the policy of the best validation cost.

    Parameters
    ----------
    cfg : ArsConfig
    progress : bool
        Show a progress bar (stderr).
    checkpoint : callable, optional
        Called with (iteration, policy) after every validation.
    info : dict, optional
        Provenance merged into the policy's ``info``.
    """
    start_wall, start_cpu = time.perf_counter(), time.process_time()
    run = Runner(cfg)
    rng = np.random.default_rng(cfg.seed)
    shape = run.shape
    dim = int(np.prod(shape))
    theta = np.zeros(dim)
    k_n, f_n = len(run.kinds), run.n_features
    mean, std = zero_policy_norm(k_n, f_n)
    for feat, scale in cfg.feature_scales:
        std[:, run.columns(feat)] = scale
    moments = [np.zeros(k_n), np.zeros((k_n, f_n)), np.zeros((k_n, f_n))]
    history: list[dict[str, Any]] = []
    best: tuple[float, LinearPolicy] | None = None
    env_steps = 0
    bar = _bar(cfg.iterations, progress)
    m = cfg.seeds_per_direction

    def snapshot(th: np.ndarray, it: int, val: dict[str, Any]) -> LinearPolicy:
        return LinearPolicy(
            scenario=cfg.scenario,
            policy_input=run.policy_input,
            weights=th.reshape(shape).copy(),
            obs_mean=mean.copy(),
            obs_std=std.copy(),
            options=run.options,
            period=run.scenario.sim.substeps,
            train_config=cfg.to_dict(),
            info={**(info or {}), "iteration": it, "validation": val},
        )

    def validate(it: int) -> None:
        nonlocal best, env_steps
        res = run.run(
            np.broadcast_to(theta.reshape(shape), (len(cfg.val_seeds), *shape)),
            mean,
            std,
            cfg.val_seeds,
        )
        env_steps += len(cfg.val_seeds) * run.steps
        val = {
            "iteration": it,
            "cost": float(res.cost.mean()),
            "rms_mm": [float(v) for v in 1e3 * np.nanmean(res.rms, axis=0)],
            "tv": [float(v) for v in np.nanmean(res.tv, axis=0)],
            "diverged": int(res.diverged.sum()),
            "env_steps": env_steps,
            "cpu_s": time.process_time() - start_cpu,
        }
        history.append(val)
        pol = snapshot(theta, it, val)
        if best is None or val["cost"] < best[0]:
            best = (val["cost"], pol)
        if checkpoint is not None:
            checkpoint(it, pol)

    for it in range(cfg.iterations):
        if it % cfg.eval_every == 0:
            validate(it)
        seeds = [cfg.train_seed + it * m + s for s in range(m)] * (2 * cfg.directions)

        def batch_cost(
            pert: np.ndarray,
            seeds: list[int] = seeds,
            mu: np.ndarray = mean,
            sd: np.ndarray = std,
        ) -> np.ndarray:
            nonlocal env_steps
            params = np.repeat(pert.reshape(-1, dim), m, axis=0).reshape(-1, *shape)
            res = run.run(params, mu, sd, seeds, moments if cfg.normalize else None)
            env_steps += len(seeds) * run.steps
            return res.cost.reshape(cfg.directions, 2, m).mean(axis=2)

        upd = ars_step(
            theta, rng, batch_cost, cfg.directions, cfg.top, cfg.noise, cfg.step
        )
        theta, r = upd.theta, upd.rewards
        if cfg.normalize:
            mean = moments[1] / np.maximum(moments[0], 1.0)[:, None]
            std = std_from_moments(*moments)
        bar(f"iter {it + 1}: train cost {float(-r.mean()):.3f}")
    validate(cfg.iterations)
    bar(None)
    assert best is not None
    return ArsResult(
        policy=best[1],
        history=history,
        env_steps=env_steps,
        cpu_s=time.process_time() - start_cpu,
        wall_s=time.perf_counter() - start_wall,
    )


def _bar(total: int, enabled: bool) -> Callable[[str | None], None]:
    """A progress bar callback (text: postfix; None: close)."""
    if not enabled:
        return lambda text: None
    from tqdm import tqdm

    pbar = tqdm(total=total, file=sys.stderr, unit="iter")

    def update(text: str | None) -> None:
        if text is None:
            pbar.close()
            return
        pbar.set_postfix_str(text)
        pbar.update(1)

    return update


# --------------------------------------------------------------------------- CLI
def _parse_sets(items: Sequence[str]) -> dict[str, Any]:
    """``--set key=value`` pairs in the one ``--set`` grammar of every command."""
    known = {f.name for f in dataclasses.fields(ArsConfig)}
    out: dict[str, Any] = {}
    for item in items:
        key, text = split_assignment(item)
        if key not in known:
            raise ValueError(
                f"--set {item!r}: KEY=VALUE with KEY in {sorted(known)} "
                "(masenv train ars)"
            )
        value = parse_value(text, key)
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def config_from_args(args: argparse.Namespace) -> ArsConfig:
    """An :class:`ArsConfig` from ``masenv train ars`` arguments."""
    if getattr(args, "timesteps", None) is not None:
        raise ValueError("masenv train ars: the budget is --set iterations=N")
    kw = _parse_sets(getattr(args, "set", []) or [])
    for name, attr in (
        ("scenario", "scenario"),
        ("seed", "seed"),
        ("horizon", "horizon"),
    ):
        value = getattr(args, attr, None)
        if value is not None:
            kw[name] = value
    return ArsConfig(**kw)


def write_run(out: Path, res: ArsResult, cfg: ArsConfig) -> Path:
    """Write ``policy/`` (best bundle), ``history.json`` and ``result.json``."""
    out.mkdir(parents=True, exist_ok=True)
    path = res.policy.save(out / "policy")
    (out / "history.json").write_text(json.dumps(res.history, indent=1) + "\n")
    summary = {
        "config": cfg.to_dict(),
        "env_steps": res.env_steps,
        "agent_steps": res.env_steps * scenarios.resolve(cfg.scenario).size,
        "cpu_s": res.cpu_s,
        "wall_s": res.wall_s,
        "selected": res.policy.info.get("validation"),
    }
    (out / "result.json").write_text(json.dumps(summary, indent=1) + "\n")
    return path


def cli(args: argparse.Namespace) -> int:
    """Entry point of ``masenv train ars``."""
    from train.learn.sb3 import provenance

    cfg = config_from_args(args)
    out = check_target(args.out or f"runs/{cfg.scenario}-ars")
    command = command_line(args) or None
    # everything (checkpoints too) is staged and committed as one run directory
    with RunDirectory(out, "train", command=command or "") as run:
        ckpt_dir = run.path / "checkpoints"

        def checkpoint(it: int, pol: LinearPolicy) -> None:
            pol.save(ckpt_dir / f"iter_{it:05d}")

        res = train(
            cfg,
            progress=not getattr(args, "no_progress", False),
            checkpoint=checkpoint,
            info={"provenance": provenance(command)},
        )
        staged = write_run(run.path, res, cfg)
        final = run.commit()
    path = final / staged.relative_to(run.path)
    sel = res.policy.info["validation"]
    print(
        f"masenv train ars on {cfg.scenario}: {cfg.iterations} iterations, "
        f"{res.env_steps} env-steps in {res.cpu_s:.1f} CPU-s ({res.wall_s:.1f} s wall)"
    )
    print(
        f"selected iteration {sel['iteration']}: validation cost {sel['cost']:.3f}, "
        f"RMS mm {', '.join(f'{v:.2f}' for v in sel['rms_mm'])}, "
        f"diverged {sel['diverged']}"
    )
    print(f"policy: {path}")
    return 0
