"""Frozen configuration of ``masenv train``: PPO hyper-parameters, run settings.

:class:`TrainConfig` nests :class:`PPOConfig` and the residual settings
(:class:`agents.residual.ResidualConfig`). Every field can be overridden with a
dotted path (:func:`replace_dotted`, ``--set ppo.learning_rate=1e-4`` on the
command line); unknown paths raise ``TypeError`` naming the known fields.
:meth:`TrainConfig.resolved` fills the kind-dependent defaults (``None`` fields,
from the kind's entry in :mod:`agents.registry`) and is what gets written next to
the model (``config.json``).

Seeds: training copies are seeded with ``seed_offset + seed + b`` (``PPO(seed=)``
seeds copy b with its seed + b), validation rollouts of the evaluation callback use
``eval_seeds`` and the benchmark's test seeds are 0..4, so the three sets are
disjoint by default.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Union

from agents import registry
from agents.policy_input import DEFAULT_MAX_NEIGHBOURS
from agents.residual import ResidualConfig
from agents.rollout import BENCH_X0_STD
from controllers.inverse import SHARED_EPS_INV
from masenv import scenarios
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator.validation import OptionError
from train.common.overrides import OPTION, parse_value, split_assignment

__all__ = [
    "LEARNER_PRESET",
    "TEST_SEEDS",
    "PPOConfig",
    "SACConfig",
    "TrainConfig",
    "config_from_args",
    "config_from_dict",
    "config_to_dict",
    "parse_override",
    "replace_dotted",
]

#: The benchmark's test seeds (``masenv bench`` default, ``BenchConfig.seeds``):
#: a run may neither train on them (copy seeds) nor select on them (eval seeds).
TEST_SEEDS: tuple[int, ...] = (0, 1, 2, 3, 4)
#: The learner view of the kinds acting with the env's own action (registry
#: families ``scratch`` and ``imitation``) when ``TrainConfig.env`` is None
#: (:class:`masenv.clients.learner_view.LearnerOptions`): commands of +-2 (the
#: designer's bound on the commands the task needs; see ``command_scale``) and
#: the local consensus error with the filtered rates of xi, of the own output and
#: of each received neighbour output. The learner ablation (docs/rl-experiments.md)
#: shows the raw env view (+-50 commands, outputs only) does not learn. Residuals
#: act on the raw env (their base controller's command). With
#: ``actuator_inverse`` on, the inverse's direction dead band is ATCBAIC's
#: (``controllers.inverse.SHARED_EPS_INV``), the one band of every row that runs
#: the identified inverse; bundles trained before that field load with theirs.
LEARNER_PRESET = LearnerOptions(
    command_scale=2.0,
    features=("xi", "xi_rate", "y_rate", "nb_rate"),
    inverse_dead_band=SHARED_EPS_INV,
)
#: Model-selection rules (see ``TrainConfig.select``).
SELECT_KINDS: tuple[str, ...] = registry.SELECT_RULES
#: Registry ``algorithm`` of the learners whose hyper-parameters are ``sac.*``.
SAC_ALGORITHM = "SAC"


def _check(owner: str, name: str, ok: bool, problem: str) -> None:
    if not ok:
        raise ValueError(f"{owner}.{name}: {problem}")


def _check_network(cfg: Any, owner: str, arch_fields: tuple[str, ...]) -> None:
    """Layer sizes (stored as tuples), activation and initial log-std of a policy
    network section; an unset (None) ``vf_arch`` means the actor's."""
    for name in arch_fields:
        v = getattr(cfg, name)
        if v is None and name == "vf_arch":
            continue
        arch = tuple(v)
        object.__setattr__(cfg, name, arch)
        _check(
            owner,
            name,
            bool(arch) and all(_is_int(h) and h >= 1 for h in arch),
            f"needs positive layer sizes, got {arch!r}",
        )
    _check(
        owner,
        "activation",
        cfg.activation in ("tanh", "relu"),
        f"tanh or relu, got {cfg.activation!r}",
    )
    if cfg.log_std_init is not None:
        _check(owner, "log_std_init", _is_num(cfg.log_std_init), "must be finite")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True, slots=True, kw_only=True)
class PPOConfig:
    """PPO hyper-parameters (Stable-Baselines3 names).

    Defaults are SB3's (``stable_baselines3.PPO``) except ``n_steps`` and
    ``batch_size``, which follow performance-notes section 6: with SB3's 64-sample
    minibatches the gradient steps cap end-to-end throughput at ~2k samples/s on
    the 2-core dev box; n_steps=256 per sub-env (10,240 samples per rollout with 8
    copies x 5 agents) and minibatches of 512 keep ten epochs at ~1.5 s per
    rollout. ``None`` fields get the defaults of the run's kind
    (:class:`agents.registry.Learner`: ``log_std_init``, ``critic_warmup``,
    ``gamma``).
    """

    learning_rate: float = 3e-4
    n_steps: int = 256
    batch_size: int = 512
    n_epochs: int = 10
    gamma: float | None = None
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None
    net_arch: tuple[int, ...] = (64, 64)
    vf_arch: tuple[int, ...] | None = None
    activation: str = "tanh"
    ortho_init: bool = True
    log_std_init: float | None = None
    normalize_obs: bool = True
    normalize_reward: bool = True
    clip_obs: float = 10.0
    critic_warmup_rollouts: int | None = None

    def __post_init__(self) -> None:
        o = "PPOConfig"
        for name in ("learning_rate", "clip_range", "max_grad_norm", "clip_obs"):
            v = getattr(self, name)
            _check(o, name, _is_num(v) and v > 0, f"must be > 0, got {v!r}")
        for name in ("ent_coef", "vf_coef"):
            v = getattr(self, name)
            _check(o, name, _is_num(v) and v >= 0, f"must be >= 0, got {v!r}")
        for name in ("gamma", "gae_lambda"):
            v = getattr(self, name)
            if v is None and name == "gamma":
                continue
            _check(o, name, _is_num(v) and 0 < v <= 1, f"must be in (0, 1], got {v!r}")
        for name in ("n_steps", "batch_size", "n_epochs"):
            v = getattr(self, name)
            _check(o, name, _is_int(v) and v >= 1, f"must be an int >= 1, got {v!r}")
        if self.target_kl is not None:
            _check(
                o, "target_kl", _is_num(self.target_kl) and self.target_kl > 0, "> 0"
            )
        _check_network(self, o, ("net_arch", "vf_arch"))
        w = self.critic_warmup_rollouts
        if w is not None:
            _check(o, "critic_warmup_rollouts", _is_int(w) and w >= 0, "int >= 0")


@dataclass(frozen=True, slots=True, kw_only=True)
class SACConfig:
    """SAC hyper-parameters (Stable-Baselines3 names), kind ``"sac"``.

    Defaults are SB3's (``stable_baselines3.SAC``) except: ``learning_starts``
    5000 (SB3: 100; a random policy's first episodes are not worth more),
    ``buffer_size`` 1e6 transitions (SB3's), ``gradient_steps`` 2 per VecEnv step
    (each step adds B x N transitions: with 2 copies x 5 agents, one gradient step
    per 5 transitions), ``log_std_init`` -1 (SB3: -3 for gSDE only, 0 otherwise).
    ``gamma`` None: the SAC learner's (:mod:`agents.registry`).
    """

    learning_rate: float = 3e-4
    buffer_size: int = 1_000_000
    learning_starts: int = 5000
    batch_size: int = 256
    tau: float = 0.005
    gamma: float | None = None
    train_freq: int = 1
    gradient_steps: int = 2
    ent_coef: str = "auto"
    target_entropy: str = "auto"
    net_arch: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    log_std_init: float | None = None
    normalize_obs: bool = True
    normalize_reward: bool = True
    clip_obs: float = 10.0

    def __post_init__(self) -> None:
        o = "SACConfig"
        for name in ("learning_rate", "tau", "clip_obs"):
            v = getattr(self, name)
            _check(o, name, _is_num(v) and v > 0, f"must be > 0, got {v!r}")
        _check(o, "tau", self.tau <= 1, f"must be <= 1, got {self.tau!r}")
        if self.gamma is not None:
            g = self.gamma
            _check(o, "gamma", _is_num(g) and 0 < g <= 1, f"in (0, 1], got {g!r}")
        for name in ("buffer_size", "batch_size", "train_freq", "gradient_steps"):
            v = getattr(self, name)
            _check(o, name, _is_int(v) and v >= 1, f"must be an int >= 1, got {v!r}")
        v = self.learning_starts
        _check(o, "learning_starts", _is_int(v) and v >= 0, f"an int >= 0, got {v!r}")
        for name in ("ent_coef", "target_entropy"):
            v = getattr(self, name)
            ok = v == "auto" or (isinstance(v, str) and v.startswith("auto_"))
            if not ok and isinstance(v, str):
                try:
                    ok = math.isfinite(float(v)) and (
                        name != "ent_coef" or float(v) > 0
                    )
                except ValueError:
                    ok = False
            _check(
                o, name, ok, f"'auto', 'auto_<init>' or a number (string), got {v!r}"
            )
        _check_network(self, o, ("net_arch",))

    def sb3_kwargs(self) -> dict[str, Any]:
        """Fields as SB3 takes them (numeric entropy settings as floats)."""
        out = dataclasses.asdict(self)
        for name in ("ent_coef", "target_entropy"):
            v = out[name]
            if not v.startswith("auto"):
                out[name] = float(v)
        return out


@dataclass(frozen=True, slots=True, kw_only=True)
class TrainConfig:
    """One ``masenv train`` run.

    Parameters
    ----------
    kind : str
        A learner's ``masenv train`` name (:func:`agents.registry.commands`):
        ``"ppo"``, ``"sac"``, ``"mappo"`` (from scratch) or ``"residual"`` (PPO
        residual over ``residual.base``).
    scenario : str
        Training scenario name.
    timesteps : int
        SB3 timesteps (one per agent and env step); rounded up to whole rollouts.
    seed : int
        Run seed (torch, action sampling, env copies via ``seed_offset``).
    n_envs : int
        Simulated copies B (SB3 sees B x N sub-envs). Default 8.
    out : str
        Output directory.
    horizon : float or None
        Training episode length (s); ``None``: the scenario's (40 s).
    x0_std : float
        Initial-state jitter of training episodes; default the benchmark's
        :data:`agents.rollout.BENCH_X0_STD` (train on the test distribution).
    seed_offset : int
        Copy b of the training env is seeded with ``seed_offset + seed + b``.
        Default 1000: disjoint from the test seeds 0..4 and ``eval_seeds``.
    eval_seeds : tuple of int
        Validation seeds of the evaluation callback (model selection). Default
        100..104: held out from training and from the benchmark's test seeds.
    eval_freq : int
        Evaluate every this many timesteps (at the end of a rollout); 0 disables
        periodic evaluation (the final policy is still evaluated).
    eval_horizon : float
        Horizon of the validation rollouts (s); metrics over its second half, as
        the benchmark. Default 40 s (the benchmark's).
    checkpoint_freq : int
        Save a bundle every this many timesteps (0: none).
    select : str or None
        Which bundle becomes ``policy/``: ``"best"`` (lowest validation mean RMS),
        ``"best-tv"`` (lowest validation mean RMS among the evaluations whose
        total variation of u, summed over agents, is at most ``select_tv_ratio``
        times that of the first evaluation, i.e. of the base controller for a
        residual, whose first evaluation is exactly the base controller) or
        ``"last"``. ``None``: ``"best-tv"`` for residuals (the residual's acceptance
        bounds the TV
        increase), ``"best"`` for PPO from scratch (its first evaluation is a
        random policy).
    select_tv_ratio : float
        TV bound of ``"best-tv"``. Default 1.5 (at most +50 %).
    policy_entries : tuple of str or None
        Observation blocks the policy reads (:mod:`agents.policy_input`); ``None``:
        the env's blocks except ``time``, plus every residual extra
        (:func:`agents.policy_input.default_entries`).
    max_neighbours : int
        Neighbour slots of the policy input: the policy then runs on any scenario
        of the same agent types whose agents have at most this many in-neighbours.
    torch_threads : int
        ``torch.set_num_threads`` (1: performance-notes section 6).
    progress_bar : bool
        SB3's progress bar (tqdm + rich).
    tensorboard : bool
        Also log to TensorBoard (``logs/``).
    ppo : PPOConfig
        Hyper-parameters.
    residual : ResidualConfig
        Residual settings (residual kinds).
    sac : SACConfig
        Hyper-parameters of the kinds whose registry ``algorithm`` is SAC.
    env : LearnerOptions or None
        The learner's view of the env (command scale, observation features, reward
        terms; :mod:`masenv.clients.learner_view`). ``None``: :data:`LEARNER_PRESET` for
        the scratch kinds, the raw env for residuals (which must keep it).
    """

    kind: str = "residual"
    scenario: str = "default"
    timesteps: int = 200_000
    seed: int = 0
    n_envs: int = 8
    out: str = "runs/default"
    horizon: float | None = None
    x0_std: float = BENCH_X0_STD
    seed_offset: int = 1000
    eval_seeds: tuple[int, ...] = (100, 101, 102, 103, 104)
    eval_freq: int = 51_200
    eval_horizon: float = 40.0
    checkpoint_freq: int = 102_400
    select: str | None = None
    select_tv_ratio: float = 1.5
    policy_entries: tuple[str, ...] | None = None
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS
    torch_threads: int = 1
    progress_bar: bool = True
    tensorboard: bool = True
    ppo: PPOConfig = field(default_factory=PPOConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    residual: ResidualConfig = field(default_factory=ResidualConfig)
    env: LearnerOptions | None = None

    def __post_init__(self) -> None:
        o = "TrainConfig"
        known = registry.commands()
        _check(o, "kind", self.kind in known, f"one of {known}, got {self.kind!r}")
        try:  # a registered name or a scenario JSON file
            scenarios.resolve(self.scenario)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{o}.scenario: {exc}") from None
        for name in ("timesteps", "n_envs", "torch_threads"):
            v = getattr(self, name)
            _check(o, name, _is_int(v) and v >= 1, f"must be an int >= 1, got {v!r}")
        if self.policy_entries is not None:
            names = tuple(self.policy_entries)
            object.__setattr__(self, "policy_entries", names)
            _check(
                o,
                "policy_entries",
                bool(names) and all(isinstance(n, str) for n in names),
                f"needs block names, got {names!r}",
            )
        for name in (
            "seed",
            "seed_offset",
            "eval_freq",
            "checkpoint_freq",
            "max_neighbours",
        ):
            v = getattr(self, name)
            _check(o, name, _is_int(v) and v >= 0, f"must be an int >= 0, got {v!r}")
        if self.horizon is not None:
            _check(o, "horizon", _is_num(self.horizon) and self.horizon > 0, "> 0")
        _check(o, "x0_std", _is_num(self.x0_std) and self.x0_std >= 0, ">= 0")
        seeds = tuple(self.eval_seeds)
        object.__setattr__(self, "eval_seeds", seeds)
        _check(
            o,
            "eval_seeds",
            bool(seeds) and all(_is_int(s) and s >= 0 for s in seeds),
            "needs seeds >= 0",
        )
        held = sorted(set(seeds) & set(TEST_SEEDS))
        _check(
            o,
            "eval_seeds",
            not held,
            f"{held} are test seeds of the benchmark ({TEST_SEEDS}): never train, "
            "select or tune on them (the comparison protocol)",
        )
        first = self.seed_offset + self.seed
        copies = set(range(first, first + self.n_envs))
        held = sorted(copies & set(TEST_SEEDS))
        _check(
            o,
            "seed_offset",
            not held,
            f"training copies seeded {held}, test seeds of the benchmark "
            f"({TEST_SEEDS}); keep seed_offset + seed >= {max(TEST_SEEDS) + 1}",
        )
        _check(o, "eval_horizon", _is_num(self.eval_horizon), "must be a number")
        _check(o, "eval_horizon", self.eval_horizon > 0, "must be > 0")
        _check(
            o,
            "select",
            self.select in (None, *SELECT_KINDS),
            f"None or one of {SELECT_KINDS}",
        )
        _check(o, "select_tv_ratio", _is_num(self.select_tv_ratio), "a number")
        _check(o, "select_tv_ratio", self.select_tv_ratio > 0, "must be > 0")
        if not isinstance(self.ppo, PPOConfig):
            raise TypeError(f"{o}.ppo: expected PPOConfig")
        if not isinstance(self.residual, ResidualConfig):
            raise TypeError(f"{o}.residual: expected ResidualConfig")
        if not isinstance(self.sac, SACConfig):
            raise TypeError(f"{o}.sac: expected SACConfig")
        if self.env is not None and not isinstance(self.env, LearnerOptions):
            raise TypeError(f"{o}.env: expected LearnerOptions or None")
        if (
            self.learner.is_residual
            and self.env is not None
            and not self.env.is_identity
        ):
            raise ValueError(
                f"{o}.env: learner options apply to scratch learners; a residual "
                "acts on its base controller's command (residual.* settings)"
            )

    @property
    def learner(self) -> registry.Learner:
        """The registry entry of :attr:`kind`."""
        return registry.by_command(self.kind)

    @property
    def policy_kind(self) -> str:
        """Bundle kind (e.g. ``"ppo"`` or ``"ppo-residual"``)."""
        return self.learner.kind

    def resolved(self) -> TrainConfig:
        """Copy with the kind-dependent ``None`` defaults set.

        ``select`` and the ``ppo`` section take the defaults of the run's kind;
        the ``sac`` section those of the run's kind if it trains SAC, else of the
        first registered SAC learner (so ``config.json`` is complete either way).
        """
        ppo = self.ppo
        learner = self.learner
        top: dict[str, Any] = {}
        if self.select is None:
            top["select"] = learner.select
        changes: dict[str, Any] = {}
        if ppo.gamma is None:
            changes["gamma"] = learner.gamma
        if ppo.log_std_init is None:
            changes["log_std_init"] = learner.log_std_init
        if ppo.critic_warmup_rollouts is None:
            changes["critic_warmup_rollouts"] = learner.critic_warmup
        if ppo.vf_arch is None:
            changes["vf_arch"] = ppo.net_arch
        if changes:
            top["ppo"] = dataclasses.replace(ppo, **changes)
        sac = _sac_learner(learner)
        sac_changes: dict[str, Any] = {}
        if self.sac.gamma is None:
            sac_changes["gamma"] = sac.gamma
        if self.sac.log_std_init is None:
            sac_changes["log_std_init"] = sac.log_std_init
        if sac_changes:
            top["sac"] = dataclasses.replace(self.sac, **sac_changes)
        if self.env is None:
            top["env"] = self.options
        return dataclasses.replace(self, **top) if top else self

    def section_default(self, name: str) -> Any:
        """What an unset (None) section means, for dotted overrides into it."""
        if name == "env":
            return self.options
        return None

    @property
    def options(self) -> LearnerOptions:
        """The learner view (resolved: :data:`LEARNER_PRESET` / the raw env)."""
        if self.env is not None:
            return self.env
        return LEARNER_PRESET if self.learner.acts_on_env_action else LearnerOptions()


def _sac_learner(learner: registry.Learner) -> registry.Learner:
    """Whose defaults fill the ``sac`` section: ``learner`` if it trains SAC, else
    the first registered SAC learner (``learner`` if there is none)."""
    if learner.algorithm == SAC_ALGORITHM:
        return learner
    return next(
        (e for e in registry.LEARNERS.values() if e.algorithm == SAC_ALGORITHM),
        learner,
    )


# ------------------------------------------------------------------ (de)serialise
def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)
        }
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return value


def config_to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """JSON-compatible nested dict of a config."""
    out = _jsonable(cfg)
    assert isinstance(out, dict)
    return out


def config_from_dict(data: Mapping[str, Any]) -> TrainConfig:
    """Inverse of :func:`config_to_dict` (unknown keys raise ``TypeError``)."""
    flat: list[tuple[str, Any]] = []

    def walk(prefix: str, obj: Mapping[str, Any]) -> None:
        for k, v in obj.items():
            key = f"{prefix}{k}"
            if isinstance(v, Mapping) and k in ("ppo", "sac", "residual", "env"):
                walk(key + ".", v)
            else:
                flat.append((key, v))

    walk("", data)
    return replace_dotted(TrainConfig(), flat)


# ---------------------------------------------------------------------- overrides
# one branch per kind of type hint a TrainConfig field can carry
def _hint_accepts(hint: Any, value: Any) -> Any:  # noqa: C901
    """Coerce ``value`` (parsed literal) to the type hint of a field."""
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _hint_accepts(arg, value)
            except (TypeError, ValueError) as exc:
                errors.append(str(exc))
        raise TypeError("; ".join(errors))
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise TypeError(f"expected a sequence, got {value!r}")
        if args and (len(args) != 2 or args[1] is not Ellipsis):  # fixed length
            if len(value) != len(args):
                raise TypeError(f"expected {len(args)} entries, got {value!r}")
            return tuple(_hint_accepts(a, v) for a, v in zip(args, value, strict=True))
        inner = args[0] if args else Any
        return tuple(_hint_accepts(inner, v) for v in value)
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            raise TypeError(f"expected a mapping, got {value!r}")
        return dict(value)
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise TypeError(f"expected true/false, got {value!r}")
    if hint is int:
        if _is_int(value):
            return value
        raise TypeError(f"expected an int, got {value!r}")
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise TypeError(f"expected a number, got {value!r}")
    if hint is str:
        if isinstance(value, str):
            return value
        raise TypeError(f"expected a string, got {value!r}")
    return value


def parse_override(text: str) -> tuple[str, Any]:
    """``"ppo.learning_rate=1e-4"`` -> ``("ppo.learning_rate", 1e-4)``.

    The value grammar is every command's (:func:`train.common.overrides.parse_value`):
    JSON literals (``true``, ``false``, ``null``, numbers, arrays, objects), tuples,
    else the text itself.
    """
    key, raw = split_assignment(text)
    return key, parse_value(raw, key)


def _replace_path(obj: Any, path: Sequence[str], value: Any, full: str) -> Any:
    names = {f.name for f in dataclasses.fields(obj)}
    head = path[0]
    if head not in names:
        raise TypeError(
            f"unknown config field {full!r}; {type(obj).__name__} has: "
            f"{', '.join(sorted(names))}"
        )
    if len(path) > 1:
        child = getattr(obj, head)
        if child is None and hasattr(obj, "section_default"):
            child = obj.section_default(head)  # an unset section: start at its default
        if not dataclasses.is_dataclass(child):
            raise TypeError(f"config field {full!r}: {head} is not a section")
        return dataclasses.replace(
            obj, **{head: _replace_path(child, path[1:], value, full)}
        )
    hints = typing.get_type_hints(type(obj))
    try:
        coerced = _hint_accepts(hints[head], value)
    except TypeError as exc:
        raise ValueError(f"config field {full!r}: {exc}") from None
    return dataclasses.replace(obj, **{head: coerced})


def replace_dotted(
    cfg: TrainConfig, overrides: Sequence[tuple[str, Any]] | Mapping[str, Any]
) -> TrainConfig:
    """A copy of ``cfg`` with fields replaced by dotted path (``("ppo.n_steps",
    128)``), in order, each value coerced to the field's type and validated.

    Not :func:`masenv.simulator.config.apply_overrides` (flat scenario field names,
    each found in its section): here every key is a full path into the nested
    :class:`TrainConfig`.

    Raises
    ------
    TypeError
        For an unknown path (the message lists the known fields).
    ValueError
        For a value of the wrong type or out of range.
    """
    items = overrides.items() if isinstance(overrides, Mapping) else overrides
    out = cfg
    for key, value in items:
        out = _replace_path(out, key.split("."), value, key)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``masenv train``."""
    parser.add_argument(
        "kind",
        choices=(*registry.commands(), "curve"),
        help="a registered learner (agents.registry: ppo, sac, mappo from "
        "scratch, residual, ...) or curve (plot the learning curves of --runs)",
    )
    parser.add_argument(
        "--runs",
        default="",
        help="curve: comma list of run directories (their eval.csv)",
    )
    parser.add_argument(
        "--labels", default="", help="curve: comma list of legend labels"
    )
    parser.add_argument("--scenario", default=None, help="training scenario")
    parser.add_argument("--timesteps", type=int, default=None, help="SB3 timesteps")
    parser.add_argument("--seed", type=int, default=None, help="run seed")
    parser.add_argument("--n-envs", type=int, default=None, help="simulated copies B")
    parser.add_argument("--out", default=None, help="output directory")
    parser.add_argument(
        "--horizon", type=float, default=None, help="training episode length (s)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any config field by dotted path, e.g. ppo.learning_rate=1e-4 "
        "or env.actuator_inverse=true (repeatable; values: JSON literals, tuples, "
        "else the text)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The :class:`TrainConfig` of parsed ``masenv train`` arguments."""
    pairs: list[tuple[str, Any]] = [("kind", args.kind)]
    flags = {
        "scenario": args.scenario,
        "timesteps": args.timesteps,
        "seed": args.seed,
        "n_envs": args.n_envs,
        "out": args.out,
        "horizon": args.horizon,
    }
    pairs += [(k, v) for k, v in flags.items() if v is not None]
    if args.no_progress:
        pairs.append(("progress_bar", False))
    try:
        cfg = replace_dotted(TrainConfig(), pairs)
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    for key, value in (parse_override(s) for s in args.set):
        try:
            cfg = replace_dotted(cfg, [(key, value)])
        except (TypeError, ValueError) as exc:
            message = str(exc).removeprefix(f"config field {key!r}: ")
            raise OptionError(f"{OPTION} {key}: {message}", OPTION) from None
    return cfg
