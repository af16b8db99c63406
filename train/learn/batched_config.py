"""Configuration of the batched PPO trainer (:mod:`train.learn.batched_ppo`).

:class:`BatchedPPOConfig` is one run: the batch shape, the PPO constants, the
networks, and the recipe options (reward, input scales, episode regime,
exploration, smoothness), every field validated on construction with a
``ValueError`` naming it. The recipe defaults are those of the shipped
``default/ppo`` bundle (see ``docs/rl.md``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from agents.policy_input import DEFAULT_MAX_NEIGHBOURS
from agents.rollout import BENCH_X0_STD
from agents.torch_policy import ACTIVATIONS
from masenv import scenarios
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator.config import AGENT_KINDS
from train.learn.ars import DEFAULT_FEATURES as ARS_FEATURES
from train.learn.config import LEARNER_PRESET, TEST_SEEDS

__all__ = [
    "CRITICS",
    "DEFAULT_OPTIONS",
    "INPUT_NORMS",
    "KIND_OF_CRITIC",
    "MIN_INPUT_SCALE",
    "POLICY_ENTRIES",
    "RECIPE_FEATURES",
    "RECIPE_INPUT_SCALES",
    "RECIPE_SYMLOG",
    "RECIPE_TV_WEIGHTS",
    "REWARDS",
    "VAR_EPS",
    "BatchedPPOConfig",
    "config_error",
    "selection_score",
]

#: Learner-view features of the recipe: the linear ``ars`` row's (consensus
#: error, its rate and clipped integral, own rate and acceleration, the received
#: consensus velocity and its rate, the previous command).
RECIPE_FEATURES: tuple[str, ...] = ARS_FEATURES
#: Policy-input blocks by default: relative signals only (the recipe's features,
#: pinning weight, leader velocity, agent kind). Absolute outputs (``y``,
#: ``y_ref``, the neighbours' ``y``) drift with the leader over an episode, so a
#: policy keyed on them meets inputs late in the episode it never saw early on.
POLICY_ENTRIES: tuple[str, ...] = ("kind", "leader_weight", "yd_ref", *RECIPE_FEATURES)
#: The learner view by default: ``masenv train``'s preset (command scale 2,
#: ATCBAIC's inverse dead band) with the recipe's features and the identified
#: actuator inverse; the env-reward terms (reward scale 0.1, xi weight 1) serve
#: ``reward="env"`` only.
DEFAULT_OPTIONS = dataclasses.replace(
    LEARNER_PRESET,
    features=RECIPE_FEATURES,
    reward_scale=0.1,
    xi_weight=1.0,
    actuator_inverse=True,
)
#: Fixed input scales of the recipe (``input_norm="fixed"``): the consensus error
#: and its integral in millimetres (mm s), its rate in cm/s; the other blocks raw
#: (rates in m/s, the command in command units, the one-hot).
RECIPE_INPUT_SCALES: tuple[tuple[str, float], ...] = (
    ("xi", 0.001),
    ("xi_int", 0.001),
    ("xi_rate", 0.01),
)
#: Blocks the recipe reads through the signed logarithm (millimetres to metres).
RECIPE_SYMLOG: tuple[str, ...] = ("xi", "xi_int", "xi_rate")
#: TV weights of the recipe's reward per agent kind (the quadrotors' commands
#: act on the fastest dynamics and have the smallest TV budget).
RECIPE_TV_WEIGHTS: tuple[tuple[str, float], ...] = (
    ("ugv", 1.0),
    ("wmr", 1.0),
    ("quad", 5.0),
)
#: Critic inputs: the agent's policy input (IPPO) or it and the global state (MAPPO).
CRITICS: tuple[str, ...] = ("local", "central")
#: Bench row of each critic (the bundle's kind).
KIND_OF_CRITIC = {"local": "ppo", "central": "mappo"}
#: Training rewards: the env's (through the learner view) or the log error.
REWARDS: tuple[str, ...] = ("env", "log", "log_xi")
#: Input normalisation: frozen after a warm-up rollout, running, fixed designer
#: scales (``input_scales``), or none.
INPUT_NORMS: tuple[str, ...] = ("warmup", "running", "fixed", "none")
#: Largest designer input scale of ``input_norm="fixed"``.
MAX_INPUT_SCALE = 1e6
#: Largest per-kind TV weight of the reward.
MAX_TV_WEIGHT = 1e3
#: Smallest input scale (an entry that is constant in the warm-up keeps scale 1e-3:
#: a millimetre is then one normalised unit).
MIN_INPUT_SCALE = 1e-3
#: Epsilon of the running variances.
VAR_EPS = 1e-8


def config_error(name: str, problem: str) -> ValueError:
    """The ``ValueError`` of a bad field ``name`` (``BatchedPPOConfig.NAME: ...``)."""
    return ValueError(f"BatchedPPOConfig.{name}: {problem}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True, slots=True, kw_only=True)
class BatchedPPOConfig:
    """One batched PPO run (every field validated on construction).

    Parameters
    ----------
    scenario : str
        Training scenario (registered name).
    critic : str
        ``"local"`` (IPPO) or ``"central"`` (MAPPO; the critic reads the state).
    num_envs : int
        Copies B stepped per call.
    n_steps : int
        Env steps per copy and iteration T.
    total_steps : int
        Budget in agent-steps (rounded up to whole iterations of ``T B N``).
    epochs, minibatches : int
        Passes over each batch, minibatches per pass.
    learning_rate, gamma, gae_lambda, clip_range : float
        Adam step, discount, GAE lambda, PPO clip epsilon.
    ent_coef, vf_coef, max_grad_norm : float
        Entropy and value weights, gradient-norm clip.
    hidden, critic_hidden : tuple of int
        Hidden widths of the actor and the critic.
    activation : str
        ``"tanh"`` or ``"relu"``.
    log_std_init : float
        Initial log-std of the actions ([-1, 1] units).
    learn_std : bool
        Learn the log-std (False: it stays at ``log_std_init``).
    input_norm : str
        ``"running"`` (statistics of every rollout so far, updated after each
        update; the first rollout only sets them), ``"warmup"`` (those of the
        first rollout, then frozen), ``"fixed"`` (no shift; every entry of a
        block named in ``input_scales`` divided by its scale, the others read
        raw; the global state of a central critic keeps running statistics) or
        ``"none"``.
    input_scales : tuple of (str, float)
        Read by ``input_norm="fixed"`` only: designer divisors of named policy-input
        blocks, e.g. ``(("xi", 0.1),)`` reads the consensus error in units of
        10 cm (fixed, so a millimetre stays a millimetre whatever the early
        drift of training was). Default :data:`RECIPE_INPUT_SCALES`.
    input_symlog : tuple of str
        Read by ``input_norm="fixed"`` only: blocks read through the signed logarithm
        ``sign(z) log(1 + |z|)`` of their scaled value ``z`` (actor and critic),
        so a block resolves one scale unit near zero and still grades errors
        four decades larger without saturating (the untrained agents drift by
        metres). Default :data:`RECIPE_SYMLOG`.
    reward : str
        ``"env"`` (the learner view's reward), ``"log"``
        (``-log(1 + (y_j - y_r)^2 / eps0^2)``, true outputs) or ``"log_xi"``
        (``-log(1 + xi_j^2 / eps0^2)``, the agent's local consensus error as it
        measures and receives it: the learner view's ``xi`` feature, which the
        options must compute; every agent can observe what it is rewarded
        for, unlike the leader error of agents not pinned to the leader).
    log_eps0 : float
        ``eps0`` of the log reward (output units, m).
    tv_weight_by_kind : tuple of (str, float)
        Smoothness term of the reward, per agent kind: agent j of kind k loses
        ``w_k |u_j(n) - u_j(n-1)|`` per step (``u`` the motor command, command
        units, after the actuator inverse), so the total variation TV(u) of the
        bench is charged where it is made; a kind not listed: 0. Default
        :data:`RECIPE_TV_WEIGHTS`.
    reward_norm : bool
        Divide rewards by the running std of the discounted return.
    episode_seconds : float or None
        Training episode length (s); None: the scenario's horizon.
    x0_std : float
        Initial-state jitter of training episodes (the benchmark's by default).
    stagger : bool
        Desynchronise episode ends (see the module docstring).
    mask_seconds : float
        Samples earlier than this in their episode get no policy-loss weight.
    caps_temporal : float
        Weight of the CAPS temporal smoothness term (0: off).
    max_neighbours : int
        Neighbour slots of the policy input.
    threads : int
        CPU threads: from 2 on, the actor's and the critic's halves of every
        minibatch run side by side (:mod:`train.learn.halves`) with
        ``threads // 2`` torch intra-op threads each; the result is the same.
    seed, seed_offset : int
        Run seed; copy b is seeded ``seed_offset + seed + b``.
    eval_seeds : tuple of int
        Validation seeds (model selection); never the test seeds 0..4.
    eval_seconds : float
        Validation horizon (s); RMS over its second half (the bench's window).
    eval_every : int
        Validate every this many iterations (0: only before and after training).
    select_reference : tuple of (float, float)
        Model selection against a reference row: one (RMS in m, TV(u)) pair per
        agent of the scenario. Given, the selected policy is the validation with
        the lowest score ``max_j max(RMS_j / RMS_ref_j, TV_j / (f TV_ref_j))``
        (``f = select_tv_factor``; a validation with a diverged seed scores
        infinity): the target "RMS at or below the reference, TV within f times
        it" met when the score is at most 1. Default none: the lowest mean RMS.
    select_tv_factor : float
        ``f`` of ``select_reference``.
    policy_entries : tuple of str or None
        Observation blocks of the policy input; None: every block of the view
        but ``time`` (:func:`agents.policy_input.default_entries`).
    options : LearnerOptions
        The learner view (command scale, features, reward terms, actuator
        inverse).
    """

    scenario: str = "default"
    critic: str = "local"
    num_envs: int = 64
    n_steps: int = 128
    total_steps: int = 10_000_000
    epochs: int = 10
    minibatches: int = 20
    learning_rate: float = 1e-3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: tuple[int, ...] = (64, 64)
    critic_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    log_std_init: float = -2.0
    learn_std: bool = True
    input_norm: str = "fixed"
    input_scales: tuple[tuple[str, float], ...] = RECIPE_INPUT_SCALES
    input_symlog: tuple[str, ...] = RECIPE_SYMLOG
    reward: str = "log_xi"
    log_eps0: float = 0.002
    tv_weight_by_kind: tuple[tuple[str, float], ...] = RECIPE_TV_WEIGHTS
    reward_norm: bool = True
    episode_seconds: float | None = 20.0
    x0_std: float = BENCH_X0_STD
    stagger: bool = True
    mask_seconds: float = 0.0
    caps_temporal: float = 5.0
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS
    threads: int = 1
    seed: int = 0
    seed_offset: int = 1000
    eval_seeds: tuple[int, ...] = (100, 101, 102, 103, 104)
    eval_seconds: float = 40.0
    eval_every: int = 10
    select_reference: tuple[tuple[float, float], ...] = ()
    select_tv_factor: float = 1.5
    policy_entries: tuple[str, ...] | None = POLICY_ENTRIES
    options: LearnerOptions = field(default_factory=lambda: DEFAULT_OPTIONS)

    def __post_init__(self) -> None:  # noqa: C901 (one check per field)
        if self.scenario not in scenarios.names():
            raise config_error(
                "scenario", f"one of {scenarios.names()}, got {self.scenario!r}"
            )
        for name, allowed in (
            ("critic", CRITICS),
            ("reward", REWARDS),
            ("input_norm", INPUT_NORMS),
            ("activation", ACTIVATIONS),
        ):
            if getattr(self, name) not in allowed:
                raise config_error(
                    name, f"one of {allowed}, got {getattr(self, name)!r}"
                )
        for name, low in (
            ("num_envs", 1),
            ("n_steps", 1),
            ("total_steps", 1),
            ("epochs", 1),
            ("minibatches", 1),
            ("max_neighbours", 0),
            ("threads", 1),
            ("seed", 0),
            ("seed_offset", 0),
            ("eval_every", 0),
        ):
            v = getattr(self, name)
            if not _is_int(v) or v < low:
                raise config_error(name, f"an int >= {low}, got {v!r}")
        for name, lo, hi in (
            ("learning_rate", 0.0, 1.0),
            ("gamma", 0.0, 1.0),
            ("gae_lambda", 0.0, 1.0),
            ("clip_range", 0.0, 1.0),
            ("log_eps0", 0.0, math.inf),
            ("eval_seconds", 0.0, math.inf),
        ):
            v = getattr(self, name)
            if not (_is_real(v) and lo < v <= hi):
                raise config_error(name, f"a number in ({lo}, {hi}], got {v!r}")
        for name in ("ent_coef", "vf_coef", "max_grad_norm", "x0_std"):
            v = getattr(self, name)
            if not (_is_real(v) and v >= 0):
                raise config_error(name, f"a number >= 0, got {v!r}")
        for name in ("mask_seconds", "caps_temporal"):
            v = getattr(self, name)
            if not (_is_real(v) and v >= 0):
                raise config_error(name, f"a number >= 0, got {v!r}")
        if not _is_real(self.log_std_init):
            raise config_error(
                "log_std_init", f"a finite number, got {self.log_std_init!r}"
            )
        ep = self.episode_seconds
        if ep is not None and not (_is_real(ep) and ep > 0):
            raise config_error("episode_seconds", f"None or a number > 0, got {ep!r}")
        for name in ("hidden", "critic_hidden"):
            widths = tuple(getattr(self, name))
            if not all(_is_int(w) and w >= 1 for w in widths):
                raise config_error(name, f"ints >= 1, got {widths!r}")
            object.__setattr__(self, name, widths)
        for name in ("learn_std", "reward_norm", "stagger"):
            if not isinstance(getattr(self, name), bool):
                raise config_error(name, f"a bool, got {getattr(self, name)!r}")
        seeds = tuple(self.eval_seeds)
        if not seeds or not all(_is_int(s) and s >= 0 for s in seeds):
            raise config_error("eval_seeds", f"ints >= 0, got {seeds!r}")
        held = sorted(set(seeds) & set(TEST_SEEDS))
        if held:
            raise config_error("eval_seeds", f"{held} are the benchmark's test seeds")
        object.__setattr__(self, "eval_seeds", seeds)
        first = self.seed_offset + self.seed
        if first <= max(TEST_SEEDS):
            raise config_error(
                "seed_offset",
                f"copies would be seeded from {first}, a test seed of the benchmark",
            )
        if not isinstance(self.options, LearnerOptions):
            raise config_error("options", "expected LearnerOptions")
        object.__setattr__(self, "input_scales", _input_scales(self))
        object.__setattr__(self, "tv_weight_by_kind", _kind_weights(self))
        object.__setattr__(self, "select_reference", _reference(self))
        symlog = self.input_symlog
        if isinstance(symlog, (str, bytes)) or not isinstance(symlog, (tuple, list)):
            raise config_error(
                "input_symlog", f"a tuple of block names, got {symlog!r}"
            )
        symlog = tuple(symlog)
        if not all(isinstance(n, str) for n in symlog) or len(set(symlog)) < len(
            symlog
        ):
            raise config_error("input_symlog", f"distinct block names, got {symlog!r}")
        object.__setattr__(self, "input_symlog", symlog)
        names = self.policy_entries
        if names is not None:
            names = tuple(names)
            if not names or not all(isinstance(e, str) for e in names):
                raise config_error("policy_entries", f"block names, got {names!r}")
            object.__setattr__(self, "policy_entries", names)

    @property
    def kind(self) -> str:
        """Bench row of the trained actor (``"ppo"`` or ``"mappo"``)."""
        return KIND_OF_CRITIC[self.critic]

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible dict (the bundle's ``train_config``)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["options"] = self.options.to_dict()
        out["hidden"] = list(self.hidden)
        out["critic_hidden"] = list(self.critic_hidden)
        out["eval_seeds"] = list(self.eval_seeds)
        if self.policy_entries is not None:
            out["policy_entries"] = list(self.policy_entries)
        out["input_scales"] = [list(p) for p in self.input_scales]
        out["input_symlog"] = list(self.input_symlog)
        out["tv_weight_by_kind"] = [list(p) for p in self.tv_weight_by_kind]
        out["select_reference"] = [list(p) for p in self.select_reference]
        return out


def _kind_weights(cfg: BatchedPPOConfig) -> tuple[tuple[str, float], ...]:
    """Validated ``tv_weight_by_kind``: (agent kind, weight >= 0) pairs."""
    value = cfg.tv_weight_by_kind
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise config_error("tv_weight_by_kind", f"(kind, weight) pairs, got {value!r}")
    pairs: list[tuple[str, float]] = []
    for item in value:
        ok = isinstance(item, (tuple, list)) and len(item) == 2
        pair: tuple[Any, ...] = tuple(item) if ok else (None, None)
        kind, w = pair
        if not (kind in AGENT_KINDS and _is_real(w) and 0 <= w <= MAX_TV_WEIGHT):
            raise config_error(
                "tv_weight_by_kind",
                f"(kind, weight) pairs, kinds of {AGENT_KINDS}, weights in "
                f"[0, {MAX_TV_WEIGHT:g}], got {item!r}",
            )
        pairs.append((str(kind), float(w)))
    if len({k for k, _ in pairs}) != len(pairs):
        raise config_error("tv_weight_by_kind", "a kind is listed twice")
    return tuple(pairs)


def _reference(cfg: BatchedPPOConfig) -> tuple[tuple[float, float], ...]:
    """Validated ``select_reference``: one (RMS > 0, TV > 0) pair per agent."""
    value = cfg.select_reference
    f = cfg.select_tv_factor
    if not (_is_real(f) and f > 0):
        raise config_error("select_tv_factor", f"a number > 0, got {f!r}")
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise config_error("select_reference", f"(rms, tv) pairs, got {value!r}")
    pairs: list[tuple[float, float]] = []
    for item in value:
        ok = isinstance(item, (tuple, list)) and len(item) == 2
        pair: tuple[Any, ...] = tuple(item) if ok else (None, None)
        if not all(_is_real(v) and v > 0 for v in pair):
            raise config_error(
                "select_reference", f"(rms, tv) pairs of numbers > 0, got {item!r}"
            )
        pairs.append((float(pair[0]), float(pair[1])))
    n = len(scenarios.resolve(cfg.scenario).agents)
    if pairs and len(pairs) != n:
        raise config_error(
            "select_reference", f"one pair per agent ({n}), got {len(pairs)}"
        )
    return tuple(pairs)


def selection_score(cfg: BatchedPPOConfig, res: dict[str, Any]) -> float:
    """The selection score of a validation result (lower is better): the mean
    RMS, or against ``select_reference`` the worst ratio (its docstring)."""
    if res["diverged"]:
        return math.inf
    if not cfg.select_reference:
        rms = float(res["rms_mean"])
        return rms if math.isfinite(rms) else math.inf
    ratios = []
    for (ref_rms, ref_tv), rms, tv in zip(
        cfg.select_reference, res["rms"], res["u_tv"], strict=True
    ):
        ratios += [rms / ref_rms, tv / (cfg.select_tv_factor * ref_tv)]
    worst = max(ratios)
    return worst if math.isfinite(worst) else math.inf


def _input_scales(cfg: BatchedPPOConfig) -> tuple[tuple[str, float], ...]:
    """Validated ``input_scales``: (block, scale) pairs, fixed mode only."""
    value = cfg.input_scales
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise config_error("input_scales", f"(block, scale) pairs, got {value!r}")
    pairs: list[tuple[str, float]] = []
    for item in value:
        ok = isinstance(item, (tuple, list)) and len(item) == 2
        pair: tuple[Any, ...] = tuple(item) if ok else (None, None)
        name, scale = pair
        if not (
            isinstance(name, str)
            and _is_real(scale)
            and MIN_INPUT_SCALE <= scale <= MAX_INPUT_SCALE
        ):
            raise config_error(
                "input_scales",
                f"(block, scale) pairs with scales in [{MIN_INPUT_SCALE:g}, "
                f"{MAX_INPUT_SCALE:g}], got {item!r}",
            )
        pairs.append((name, float(scale)))
    if len({n for n, _ in pairs}) != len(pairs):
        raise config_error("input_scales", "a block is listed twice")
    return tuple(pairs)
