r"""Batched on-policy PPO on the compiled core: IPPO and MAPPO with one shared actor.

Pipeline, per iteration (``T = n_steps`` env steps of ``B = num_envs`` copies, N
agents each, so ``T B N`` agent-steps)::

    BatchedCore (B copies) -> LearnerStepper (command scale, features)
      -> InputBinding (policy inputs, kind one-hot) -> GaussianActor (shared)

The actor (:class:`agents.torch_policy.GaussianActor`) acts for every agent of
every copy in one call; agents are told apart by the ``kind`` one-hot of the policy
input (parameter sharing with agent-kind conditioning). By default the input
holds relative signals only (:data:`POLICY_ENTRIES`) and the view applies the
identified actuator inverse and a local consensus-error reward
(:data:`DEFAULT_OPTIONS`): with the absolute outputs in the input and the raw
reward, this trainer made validation RMS *worse* (1.27 -> 5.7 m on ``nominal``
in 430k agent-steps, at 4 epochs of 2 minibatches). The critic is an MLP on
the agent's policy input (``critic="local"``: IPPO) or on the policy input followed
by the copy's global state of :class:`masenv.simulator.layout.StateLayout`
(``critic="central"``: MAPPO, the agent-specific global state of Yu et al. 2022).
The state is a training device only: it never reaches the actor, and the bundle
(:class:`agents.torch_policy.TorchPolicy`) holds the actor alone.

Learning rule (per sample: advantage A, ratio rho = pi(a|s) / pi_old(a|s)):

.. math::

    \delta_t = r_t + \gamma (1 - d^{term}_t) V(s_{t+1}) - V(s_t), \qquad
    A_t = \delta_t + \gamma \lambda (1 - d_t) A_{t+1},

    L = -\min(\rho A, \mathrm{clip}(\rho, 1 \pm \epsilon) A)
        + c_v (V - \hat R)^2 - c_e H + \lambda_T \lVert\mu(s_{t+1}) - \mu(s_t)\rVert^2,

with ``d`` every episode end (horizon or divergence) and ``d^term`` divergence
only: at the horizon the value of the true last observation is bootstrapped
(time limits are not terminal). The last term is the temporal smoothness term of
CAPS (Mysore et al. 2021, optional). Advantages are normalised per minibatch;
rewards are divided by a running standard deviation of the discounted return
(optional), so the value targets stay O(1) whatever the reward's units.

Why not TorchRL's ``ClipPPOLoss``/``GAE`` modules: the data are already dense
arrays ``(T, B N, .)`` from one compiled call per step; the TensorDict plumbing
would add per-call overhead and a second copy of every batch, for a loss of ten
lines. The advantage recursion is tested against TorchRL's functional
``generalized_advantage_estimate`` and the loss against a hand computation.

Recipe options (each a field of :class:`BatchedPPOConfig`, default off unless
stated): the reward ``-log(1 + eps^2 / eps0^2)`` (``reward="log"``; the shift by
``log eps0^2`` makes it 0 at zero error and keeps a gradient of order
``1 / eps0`` down to ``eps ~ eps0``), fixed input scales from a warm-up rollout
(``input_norm="warmup"``) or running ones (the default), a fixed exploration std
(``learn_std=False``), desynchronised episode ends (``stagger``: the first
episode of copy b ends after a uniform random number of steps, so the batch covers
every phase of the episode at every iteration), the transient masked from the
policy loss (``mask_seconds``), gamma and the CAPS weight.

Batch shape: learning is shown (tests) at 8 copies x 256 steps per rollout, 10
epochs of 20 minibatches (the SB3 pipeline's shape): validation RMS 0.724 -> 0.419 m
on ``nominal`` in 225k agent-steps. At 64 copies x 32 steps (synchronised short
rollouts: every batch is one phase of the episode) the same budget did not learn
(0.72 -> 0.86 m); the throughput defaults (256 x 32) are not yet shown to learn.

Seeds: copy b is seeded with ``seed_offset + seed + b`` once (later episodes
continue its stream); validation uses ``eval_seeds``; the benchmark's test seeds
0..4 are refused for both.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.learned_rollout import learner_view, rollout_learned
from agents.policy_input import DEFAULT_MAX_NEIGHBOURS, PolicyInput, default_entries
from agents.policy_input import entries_of as _entries_of
from agents.rollout import BENCH_X0_STD
from agents.torch_policy import (
    ACTIVATIONS,
    GaussianActor,
    TorchPolicy,
    mlp,
    orthogonal_init,
)
from masenv import scenarios
from masenv.clients.infos import divergence_reward
from masenv.clients.learner_view import LearnerOptions
from masenv.simulator import metrics
from masenv.simulator.config import AGENT_KINDS, Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import StateLayout
from masenv.simulator.leader import reference
from train.learn.config import LEARNER_PRESET, TEST_SEEDS

__all__ = [
    "CRITICS",
    "REWARDS",
    "BatchedPPO",
    "BatchedPPOConfig",
    "RunningStats",
    "gae",
    "ppo_loss",
    "train",
]

#: Policy-input blocks by default: relative signals only (consensus error and
#: rates, own last command, pinning weight, leader velocity, agent kind), the
#: blocks of the shipped ``default/ppo`` model. Absolute outputs (``y``,
#: ``y_ref``, the neighbours' ``y``) drift with the leader over an episode, so a
#: policy keyed on them meets inputs late in the episode it never saw early on.
POLICY_ENTRIES: tuple[str, ...] = (
    "u_prev",
    "leader_weight",
    "yd_ref",
    "kind",
    "xi",
    "xi_rate",
    "y_rate",
    "nb_rate",
)
#: The learner view by default: ``masenv train``'s preset plus the identified
#: actuator inverse and the local consensus-error reward of the shipped
#: ``default/ppo`` model (reward scale 0.1, xi weight 1).
DEFAULT_OPTIONS = dataclasses.replace(
    LEARNER_PRESET, reward_scale=0.1, xi_weight=1.0, actuator_inverse=True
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


def _fail(name: str, problem: str) -> ValueError:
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
        ``input_norm="fixed"`` only: designer divisors of named policy-input
        blocks, e.g. ``(("xi", 0.1),)`` reads the consensus error in units of
        10 cm (fixed, so a millimetre stays a millimetre whatever the early
        drift of training was). Default none.
    input_symlog : tuple of str
        ``input_norm="fixed"`` only: blocks read through the signed logarithm
        ``sign(z) log(1 + |z|)`` of their scaled value ``z`` (actor and critic),
        so a block resolves one scale unit near zero and still grades errors
        four decades larger without saturating (the untrained agents drift by
        metres). Default none.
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
        bench is charged where it is made; a kind not listed: 0. Default none.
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
        ``torch.set_num_threads`` during training.
    seed, seed_offset : int
        Run seed; copy b is seeded ``seed_offset + seed + b``.
    eval_seeds : tuple of int
        Validation seeds (model selection); never the test seeds 0..4.
    eval_seconds : float
        Validation horizon (s); RMS over its second half (the bench's window).
    eval_every : int
        Validate every this many iterations (0: only before and after training).
    policy_entries : tuple of str or None
        Observation blocks of the policy input; None: every block of the view
        but ``time`` (:func:`agents.policy_input.default_entries`).
    options : LearnerOptions
        The learner view (command scale, features, reward terms, actuator
        inverse).
    """

    scenario: str = "default"
    critic: str = "local"
    num_envs: int = 256
    n_steps: int = 32
    total_steps: int = 20_000_000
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
    log_std_init: float = -1.0
    learn_std: bool = True
    input_norm: str = "running"
    input_scales: tuple[tuple[str, float], ...] = ()
    input_symlog: tuple[str, ...] = ()
    reward: str = "env"
    log_eps0: float = 0.01
    tv_weight_by_kind: tuple[tuple[str, float], ...] = ()
    reward_norm: bool = True
    episode_seconds: float | None = None
    x0_std: float = BENCH_X0_STD
    stagger: bool = False
    mask_seconds: float = 0.0
    caps_temporal: float = 0.0
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS
    threads: int = 1
    seed: int = 0
    seed_offset: int = 1000
    eval_seeds: tuple[int, ...] = (100, 101, 102, 103, 104)
    eval_seconds: float = 40.0
    eval_every: int = 0
    policy_entries: tuple[str, ...] | None = POLICY_ENTRIES
    options: LearnerOptions = field(default_factory=lambda: DEFAULT_OPTIONS)

    def __post_init__(self) -> None:  # noqa: C901 (one check per field)
        if self.scenario not in scenarios.names():
            raise _fail(
                "scenario", f"one of {scenarios.names()}, got {self.scenario!r}"
            )
        for name, allowed in (
            ("critic", CRITICS),
            ("reward", REWARDS),
            ("input_norm", INPUT_NORMS),
            ("activation", ACTIVATIONS),
        ):
            if getattr(self, name) not in allowed:
                raise _fail(name, f"one of {allowed}, got {getattr(self, name)!r}")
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
                raise _fail(name, f"an int >= {low}, got {v!r}")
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
                raise _fail(name, f"a number in ({lo}, {hi}], got {v!r}")
        for name in ("ent_coef", "vf_coef", "max_grad_norm", "x0_std"):
            v = getattr(self, name)
            if not (_is_real(v) and v >= 0):
                raise _fail(name, f"a number >= 0, got {v!r}")
        for name in ("mask_seconds", "caps_temporal"):
            v = getattr(self, name)
            if not (_is_real(v) and v >= 0):
                raise _fail(name, f"a number >= 0, got {v!r}")
        if not _is_real(self.log_std_init):
            raise _fail("log_std_init", f"a finite number, got {self.log_std_init!r}")
        ep = self.episode_seconds
        if ep is not None and not (_is_real(ep) and ep > 0):
            raise _fail("episode_seconds", f"None or a number > 0, got {ep!r}")
        for name in ("hidden", "critic_hidden"):
            widths = tuple(getattr(self, name))
            if not all(_is_int(w) and w >= 1 for w in widths):
                raise _fail(name, f"ints >= 1, got {widths!r}")
            object.__setattr__(self, name, widths)
        for name in ("learn_std", "reward_norm", "stagger"):
            if not isinstance(getattr(self, name), bool):
                raise _fail(name, f"a bool, got {getattr(self, name)!r}")
        seeds = tuple(self.eval_seeds)
        if not seeds or not all(_is_int(s) and s >= 0 for s in seeds):
            raise _fail("eval_seeds", f"ints >= 0, got {seeds!r}")
        held = sorted(set(seeds) & set(TEST_SEEDS))
        if held:
            raise _fail("eval_seeds", f"{held} are the benchmark's test seeds")
        object.__setattr__(self, "eval_seeds", seeds)
        first = self.seed_offset + self.seed
        if first <= max(TEST_SEEDS):
            raise _fail(
                "seed_offset",
                f"copies would be seeded from {first}, a test seed of the benchmark",
            )
        if not isinstance(self.options, LearnerOptions):
            raise _fail("options", "expected LearnerOptions")
        object.__setattr__(self, "input_scales", _input_scales(self))
        object.__setattr__(self, "tv_weight_by_kind", _kind_weights(self))
        symlog = self.input_symlog
        if isinstance(symlog, (str, bytes)) or not isinstance(symlog, (tuple, list)):
            raise _fail("input_symlog", f"a tuple of block names, got {symlog!r}")
        symlog = tuple(symlog)
        if not all(isinstance(n, str) for n in symlog) or len(set(symlog)) < len(
            symlog
        ):
            raise _fail("input_symlog", f"distinct block names, got {symlog!r}")
        if symlog and self.input_norm != "fixed":
            raise _fail("input_symlog", 'only with input_norm="fixed"')
        object.__setattr__(self, "input_symlog", symlog)
        names = self.policy_entries
        if names is not None:
            names = tuple(names)
            if not names or not all(isinstance(e, str) for e in names):
                raise _fail("policy_entries", f"block names, got {names!r}")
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
        return out


def _kind_weights(cfg: BatchedPPOConfig) -> tuple[tuple[str, float], ...]:
    """Validated ``tv_weight_by_kind``: (agent kind, weight >= 0) pairs."""
    value = cfg.tv_weight_by_kind
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise _fail("tv_weight_by_kind", f"(kind, weight) pairs, got {value!r}")
    pairs: list[tuple[str, float]] = []
    for item in value:
        ok = isinstance(item, (tuple, list)) and len(item) == 2
        kind, w = tuple(item) if ok else (None, None)
        if not (kind in AGENT_KINDS and _is_real(w) and 0 <= w <= MAX_TV_WEIGHT):
            raise _fail(
                "tv_weight_by_kind",
                f"(kind, weight) pairs, kinds of {AGENT_KINDS}, weights in "
                f"[0, {MAX_TV_WEIGHT:g}], got {item!r}",
            )
        pairs.append((str(kind), float(w)))
    if len({k for k, _ in pairs}) != len(pairs):
        raise _fail("tv_weight_by_kind", "a kind is listed twice")
    return tuple(pairs)


def _input_scales(cfg: BatchedPPOConfig) -> tuple[tuple[str, float], ...]:
    """Validated ``input_scales``: (block, scale) pairs, fixed mode only."""
    value = cfg.input_scales
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise _fail("input_scales", f"(block, scale) pairs, got {value!r}")
    if value and cfg.input_norm != "fixed":
        raise _fail("input_scales", 'only with input_norm="fixed"')
    pairs: list[tuple[str, float]] = []
    for item in value:
        ok = isinstance(item, (tuple, list)) and len(item) == 2
        name, scale = tuple(item) if ok else (None, None)
        if not (
            isinstance(name, str)
            and _is_real(scale)
            and MIN_INPUT_SCALE <= scale <= MAX_INPUT_SCALE
        ):
            raise _fail(
                "input_scales",
                f"(block, scale) pairs with scales in [{MIN_INPUT_SCALE:g}, "
                f"{MAX_INPUT_SCALE:g}], got {item!r}",
            )
        pairs.append((name, float(scale)))
    if len({n for n, _ in pairs}) != len(pairs):
        raise _fail("input_scales", "a block is listed twice")
    return tuple(pairs)


# ------------------------------------------------------------------ statistics
class RunningStats:
    """Running mean and variance of vectors (parallel merge of batch moments)."""

    def __init__(self, size: int) -> None:
        self.mean = np.zeros(size)
        self.var = np.ones(size)
        self.count = 0.0

    def update(self, batch: np.ndarray) -> None:
        """Merge the moments of ``batch`` (M, size)."""
        arr = np.asarray(batch, dtype=np.float64).reshape(-1, self.mean.shape[0])
        n = float(arr.shape[0])
        if n == 0:
            return
        mean, var = arr.mean(axis=0), arr.var(axis=0)
        if self.count == 0:
            self.mean, self.var, self.count = mean, var, n
            return
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta**2 * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.var = m2 / total
        self.count = total

    def scale(self) -> np.ndarray:
        """Standard deviations, floored at :data:`MIN_INPUT_SCALE`."""
        return np.maximum(np.sqrt(self.var + VAR_EPS), MIN_INPUT_SCALE)


# ------------------------------------------------------------------ the algebra
def gae(
    reward: torch.Tensor,
    value: torch.Tensor,
    next_value: torch.Tensor,
    done: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and value targets, time axis first.

    Parameters
    ----------
    reward, value, next_value : Tensor, shape (T, M)
        r_t, V(s_t) and V(s_{t+1}) (the true next observation, also at an episode
        end).
    done, terminated : Tensor, shape (T, M), bool
        The episode ended after step t (any reason); it ended by termination
        (no bootstrap).
    gamma, lam : float
        Discount and GAE lambda.

    Returns
    -------
    advantage, target : Tensor, shape (T, M)
        ``A_t`` and ``A_t + V(s_t)``.
    """
    keep = 1.0 - terminated.to(reward.dtype)
    cont = 1.0 - done.to(reward.dtype)
    delta = reward + gamma * keep * next_value - value
    adv = torch.zeros_like(reward)
    last = torch.zeros_like(reward[0])
    for t in range(reward.shape[0] - 1, -1, -1):
        last = delta[t] + gamma * lam * cont[t] * last
        adv[t] = last
    return adv, adv + value


def ppo_loss(
    logp: torch.Tensor,
    old_logp: torch.Tensor,
    advantage: torch.Tensor,
    weight: torch.Tensor,
    clip_range: float,
) -> torch.Tensor:
    """Clipped surrogate loss ``-mean_w min(rho A, clip(rho, 1 +- eps) A)``.

    ``weight`` (0 or 1 per sample) masks samples out of the mean.
    """
    ratio = torch.exp(logp - old_logp)
    surr = torch.minimum(
        ratio * advantage,
        torch.clamp(ratio, 1.0 - clip_range, 1.0 + clip_range) * advantage,
    )
    return -(surr * weight).sum() / weight.sum().clamp_min(1.0)


def _gaussian_logp(
    act: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
) -> torch.Tensor:
    z = (act - mean) / torch.exp(log_std)
    return (-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


# ------------------------------------------------------------------ the trainer
def training_scenario(cfg: BatchedPPOConfig) -> Scenario:
    """``cfg.scenario`` with the run's episode length and initial jitter."""
    scn = scenarios.resolve(cfg.scenario)
    horizon = scn.sim.horizon if cfg.episode_seconds is None else cfg.episode_seconds
    sim = dataclasses.replace(scn.sim, horizon=horizon, x0_std=cfg.x0_std)
    return scn.replace(sim=sim)


def _block_slice(pin: PolicyInput, name: str, field_name: str) -> slice:
    """Entries of block ``name`` in the policy input (ValueError naming the field)."""
    if name not in pin.entries:
        raise _fail(field_name, f"{name!r} is not a policy-input block {pin.entries}")
    i = pin.entries.index(name)
    width = pin.widths[i] * (pin.max_neighbours if pin.per_neighbour[i] else 1)
    start = pin.offset(name)
    return slice(start, start + width)


def _fixed_scale_vector(
    cfg: BatchedPPOConfig, pin: PolicyInput
) -> tuple[np.ndarray, np.ndarray]:
    """Per-entry divisors of ``input_norm="fixed"`` (1 outside ``input_scales``)
    and the signed-log mask (``input_symlog``).

    Raises
    ------
    ValueError
        For a block of ``input_scales`` or ``input_symlog`` the policy input does
        not read.
    """
    scale = np.ones(pin.size)
    for name, value in cfg.input_scales:
        scale[_block_slice(pin, name, "input_scales")] = value
    symlog = np.zeros(pin.size, dtype=bool)
    for name in cfg.input_symlog:
        symlog[_block_slice(pin, name, "input_symlog")] = True
    return scale, symlog


class BatchedPPO:
    """The trainer: rollouts of all copies at once, then PPO epochs.

    Parameters
    ----------
    config : BatchedPPOConfig
        The run.
    stepper_factory : callable, optional
        Replaces the learner-view stepper after the policy input is bound (the
        throughput benchmark's zero-cost stepper of the same sizes).
    """

    def __init__(
        self,
        config: BatchedPPOConfig,
        stepper_factory: Callable[[Any], Any] | None = None,
    ) -> None:
        if not isinstance(config, BatchedPPOConfig):
            raise TypeError("BatchedPPO.config: expected BatchedPPOConfig")
        cfg = self.config = config
        torch.set_num_threads(cfg.threads)
        self.scenario = scn = training_scenario(cfg)
        real = learner_view(BatchedCore(scn, cfg.num_envs), cfg.options)
        names = cfg.policy_entries or default_entries(cfg.kind, real)
        source = _entries_of(real)
        self.policy_input = PolicyInput.for_source(
            names, source, scn, cfg.max_neighbours
        )
        self.binding = self.policy_input.bind(source, scn)
        self.stepper = real if stepper_factory is None else stepper_factory(real)
        table = dict(cfg.tv_weight_by_kind)
        self._tv_w = np.array([table.get(ag.kind, 0.0) for ag in scn.agents])
        self._xi_col = -1
        if cfg.reward == "log_xi":
            cols = {e.name: e.start for e in source}
            if "xi" not in cols:
                raise _fail("reward", '"log_xi" needs the view\'s "xi" feature')
            self._xi_col = cols["xi"]
        self.n_agents = n = real.n_agents
        self.action_dim = real.action_dim
        self.episode_steps = real.max_steps
        p = self.policy_input.size
        self.state_layout = StateLayout.for_scenario(scn)
        self._state_bounds = self.state_layout.bounds(scn)
        s = self.state_layout.size if cfg.critic == "central" else 0
        self.critic_dim = p + s
        torch.manual_seed(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.np_rng = np.random.default_rng(cfg.seed)
        self.actor = GaussianActor(
            p, cfg.hidden, self.action_dim, cfg.activation, cfg.log_std_init
        )
        self.actor.log_std.requires_grad_(cfg.learn_std)
        width = cfg.critic_hidden[-1] if cfg.critic_hidden else self.critic_dim
        body = mlp(self.critic_dim, cfg.critic_hidden, cfg.activation)
        head = torch.nn.Linear(width, 1)
        orthogonal_init(body, head, 1.0)
        self.critic = torch.nn.Sequential(body, head)
        self.critic_stats = RunningStats(self.critic_dim)
        self.input_stats = RunningStats(p)
        self._fixed_scale, symlog = _fixed_scale_vector(cfg, self.policy_input)
        self._critic_symlog = torch.zeros(self.critic_dim, dtype=torch.bool)
        self._critic_symlog[:p] = torch.from_numpy(symlog)
        self._critic_loc = torch.zeros(self.critic_dim)
        self._critic_scale = torch.ones(self.critic_dim)
        params = [q for q in self.actor.parameters() if q.requires_grad]
        params += list(self.critic.parameters())
        self.optimizer = torch.optim.Adam(params, lr=cfg.learning_rate, eps=1e-5)
        # reward scale: running std of the discounted return of every agent stream
        self.ret_stats = RunningStats(1)
        self._ret = np.zeros((cfg.num_envs, n))
        # leader on the env-step grid (the kernels' time: step * substeps * dt)
        k = np.arange(self.episode_steps + 1) * scn.sim.substeps
        y_r, yd_r, _ = reference(scn.leader, k * scn.sim.dt)
        self._y_ref, self._yd_ref = y_r, yd_r
        self._penalty = self._divergence_reward()
        self.env_steps = 0
        self.agent_steps = 0
        self.iterations = 0
        self._started = False

    # ------------------------------------------------------------ env plumbing
    def _divergence_reward(self) -> float:
        cfg, scn = self.config, self.scenario
        if cfg.reward == "env":
            return divergence_reward(scn)
        worst = math.log1p((scn.sim.state_bound / cfg.log_eps0) ** 2)
        return -worst / (1.0 - cfg.gamma) if cfg.gamma < 1 else -worst

    def _reward(self, env_reward: np.ndarray, raw: np.ndarray) -> np.ndarray:
        if self.config.reward == "env":
            return np.asarray(env_reward, dtype=np.float64)
        if self.config.reward == "log_xi":
            xi = np.asarray(raw[:, :, self._xi_col], dtype=np.float64)
            return -np.log1p((xi / self.config.log_eps0) ** 2)
        y = self.stepper.x[:, :, 0]
        err = y - self._y_ref[self._k][:, None]
        return -np.log1p((err / self.config.log_eps0) ** 2)

    def _critic_input(self, pin: np.ndarray) -> np.ndarray:
        if self.config.critic == "local":
            return pin
        st = self.stepper
        idx = self._k
        sim = self.scenario.sim
        t = np.asarray(idx * sim.substeps * sim.dt, dtype=np.float64)
        state = self.state_layout.build(
            st.x, st.w, st.u, self._y_ref[idx], self._yd_ref[idx], t, self._state_bounds
        )
        b, n = pin.shape[0], pin.shape[1]
        full = np.broadcast_to(state[:, None, :], (b, n, state.shape[1]))
        return np.concatenate([pin, full], axis=2)

    def _start(self) -> None:
        cfg = self.config
        b = cfg.num_envs
        seeds = [cfg.seed_offset + cfg.seed + i for i in range(b)]
        raw = self.stepper.reset(seeds)
        self._u_last = np.array(self.stepper.u, dtype=np.float64)
        self._k = np.zeros(b, dtype=np.int64)
        self._limit = np.full(b, self.episode_steps, dtype=np.int64)
        if cfg.stagger:
            self._limit = self.np_rng.integers(1, self.episode_steps + 1, size=b)
        self._pin = self.binding.build(raw)
        self._cin = self._critic_input(self._pin)
        self._started = True

    def _value(self, cin: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(cin, dtype=np.float32))
        return self._value_t(x)

    def _refresh_critic_scales(self) -> None:
        norm = self.config.input_norm
        if norm == "none":
            return
        loc, scale = self.critic_stats.mean.copy(), self.critic_stats.scale()
        if norm == "fixed":
            p = self.policy_input.size
            loc[:p], scale[:p] = 0.0, self._fixed_scale
            self.actor.set_input_scales(
                np.zeros(p), self._fixed_scale, self._critic_symlog[:p].numpy()
            )
        else:
            self.actor.set_input_scales(self.input_stats.mean, self.input_stats.scale())
        self._critic_loc = torch.as_tensor(loc, dtype=torch.float32)
        self._critic_scale = torch.as_tensor(scale, dtype=torch.float32)

    # ------------------------------------------------------------ rollout
    def collect(self) -> dict[str, torch.Tensor]:
        """One rollout of ``n_steps`` steps of every copy (no gradients)."""
        if not self._started:
            self._start()
        cfg = self.config
        t_len, m = cfg.n_steps, cfg.num_envs * self.n_agents
        p, a = self.policy_input.size, self.action_dim
        caps = cfg.caps_temporal > 0
        buf = {
            "obs": torch.zeros(t_len, m, p),
            "next_obs": torch.zeros(t_len if caps else 0, m, p),
            "cin": torch.zeros(t_len, m, self.critic_dim),
            "act": torch.zeros(t_len, m, a),
            "logp": torch.zeros(t_len, m),
            "value": torch.zeros(t_len, m),
            "next_value": torch.zeros(t_len, m),
            "reward": torch.zeros(t_len, m),
            "done": torch.zeros(t_len, m, dtype=torch.bool),
            "term": torch.zeros(t_len, m, dtype=torch.bool),
            "weight": torch.ones(t_len, m),
        }
        env_dt = self.scenario.sim.env_dt
        n = self.n_agents
        with torch.no_grad():
            std = torch.exp(self.actor.log_std)
            obs_t = torch.from_numpy(self._pin.reshape(m, p))
            value = self._value(self._cin.reshape(m, -1))
            for t in range(t_len):
                mean = self.actor(obs_t)
                act = mean + std * torch.randn(mean.shape, generator=self.gen)
                buf["obs"][t] = obs_t
                buf["cin"][t] = torch.from_numpy(self._cin.reshape(m, -1))
                buf["act"][t] = act
                buf["logp"][t] = _gaussian_logp(act, mean, self.actor.log_std)
                buf["value"][t] = value
                if cfg.mask_seconds > 0:
                    early = np.repeat(self._k * env_dt < cfg.mask_seconds, n)
                    buf["weight"][t] = torch.from_numpy(~early).float()
                env_act = np.clip(act.numpy().reshape(cfg.num_envs, n, a), -1.0, 1.0)
                raw, env_rew, diverged = self.stepper.step(env_act)
                self._k += 1
                rew = self._reward(env_rew, raw)
                if self._tv_w.any():
                    u_now = np.array(self.stepper.u, dtype=np.float64)
                    rew = rew - self._tv_w * np.abs(u_now - self._u_last)
                    self._u_last = u_now
                diverged = np.asarray(diverged, dtype=bool)
                if diverged.any():
                    rew[diverged] = self._penalty
                ended = diverged | (self._k >= self._limit)
                rew = self._scale_reward(rew, ended)
                pin = self.binding.build(raw)
                cin = self._critic_input(pin)
                next_obs = torch.from_numpy(pin.reshape(m, p))
                next_value = self._value(cin.reshape(m, -1))
                buf["next_value"][t] = next_value
                if caps:
                    buf["next_obs"][t] = next_obs
                buf["reward"][t] = torch.from_numpy(rew.reshape(m)).float()
                buf["done"][t] = torch.from_numpy(np.repeat(ended, n))
                buf["term"][t] = torch.from_numpy(np.repeat(diverged, n))
                if ended.any():
                    idx = np.flatnonzero(ended)
                    raw = self.stepper.reset(None, idx.tolist())
                    self._u_last[idx] = np.asarray(self.stepper.u)[idx]
                    self._k[idx] = 0
                    self._limit[idx] = self.episode_steps
                    pin = self.binding.build(raw)
                    cin = self._critic_input(pin)
                    next_obs = torch.from_numpy(pin.reshape(m, p))
                    value = self._value(cin.reshape(m, -1))
                else:
                    value = next_value
                self._pin, self._cin, obs_t = pin, cin, next_obs
        self.env_steps += t_len * cfg.num_envs
        self.agent_steps += t_len * m
        return buf

    def _scale_reward(self, rew: np.ndarray, ended: np.ndarray) -> np.ndarray:
        if not self.config.reward_norm:
            return rew
        self._ret = self._ret * self.config.gamma + rew
        self.ret_stats.update(self._ret.reshape(-1, 1))
        self._ret[ended] = 0.0
        return rew / float(np.sqrt(self.ret_stats.var[0] + VAR_EPS))

    # ------------------------------------------------------------ update
    def warm_up(self) -> None:
        """Input statistics from one rollout of the initial policy (not learned
        from): the starting point of ``running``, the final ones of ``warmup``."""
        if self.config.input_norm == "none":
            return
        batch = self.collect()
        self.input_stats.update(
            batch["obs"].reshape(-1, self.policy_input.size).numpy()
        )
        self.critic_stats.update(batch["cin"].reshape(-1, self.critic_dim).numpy())
        self._refresh_critic_scales()

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """PPO epochs on one rollout; returns mean losses, the approximate KL
        divergence from the rollout policy and the clipped fraction."""
        cfg = self.config
        adv, target = gae(
            batch["reward"],
            batch["value"],
            batch["next_value"],
            batch["done"],
            batch["term"],
            cfg.gamma,
            cfg.gae_lambda,
        )
        flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in batch.items() if v.numel()}
        adv_f, target_f = adv.reshape(-1), target.reshape(-1)
        total = adv_f.shape[0]
        size = max(1, total // cfg.minibatches)
        log: dict[str, float] = {
            "policy": 0.0,
            "value": 0.0,
            "caps": 0.0,
            "kl": 0.0,
            "clip_fraction": 0.0,
        }
        count = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(total, generator=self.gen)
            for start in range(0, total - size + 1, size):
                idx = perm[start : start + size]
                mean = self.actor(flat["obs"][idx])
                logp = _gaussian_logp(flat["act"][idx], mean, self.actor.log_std)
                a = adv_f[idx]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pl = ppo_loss(
                    logp, flat["logp"][idx], a, flat["weight"][idx], cfg.clip_range
                )
                v = self._value_t(flat["cin"][idx])
                vl = ((v - target_f[idx]) ** 2).mean()
                ent = (self.actor.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
                loss = pl + cfg.vf_coef * vl - cfg.ent_coef * ent
                caps = torch.zeros(())
                if cfg.caps_temporal > 0:
                    nxt = self.actor(flat["next_obs"][idx])
                    cont = (~flat["done"][idx]).float()[:, None]
                    caps = (((nxt - mean) ** 2) * cont).sum(-1).mean()
                    loss = loss + cfg.caps_temporal * caps
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(
                    [q for g in self.optimizer.param_groups for q in g["params"]],
                    cfg.max_grad_norm,
                )
                self.optimizer.step()
                log["policy"] += pl.item()
                log["value"] += vl.item()
                log["caps"] += caps.item()
                with torch.no_grad():
                    log_ratio = logp - flat["logp"][idx]
                    log["kl"] += float(((log_ratio.exp() - 1) - log_ratio).mean())
                    clipped = (log_ratio.exp() - 1).abs() > cfg.clip_range
                    log["clip_fraction"] += float(clipped.float().mean())
                count += 1
        if cfg.input_norm == "running":
            self.input_stats.update(flat["obs"].numpy())
            self.critic_stats.update(flat["cin"].numpy())
            self._refresh_critic_scales()
        self.iterations += 1
        return {k: v / max(count, 1) for k, v in log.items()}

    def _value_t(self, cin: torch.Tensor) -> torch.Tensor:
        z = (cin - self._critic_loc) / self._critic_scale
        z = torch.where(self._critic_symlog, torch.sign(z) * torch.log1p(z.abs()), z)
        return self.critic(torch.clamp(z, -10.0, 10.0)).squeeze(-1)

    def iterate(self) -> dict[str, float]:
        """One rollout and its update."""
        if not self._started and self.config.input_norm != "none":
            self.warm_up()
        return self.update(self.collect())

    # ------------------------------------------------------------ the policy
    def policy(self, info: dict[str, Any] | None = None) -> TorchPolicy:
        """The current deterministic actor as a bench-ready bundle object."""
        cfg = self.config
        train_config = cfg.to_dict()
        train_config["period"] = self.scenario.sim.substeps
        return TorchPolicy.from_actor(
            self.actor,
            kind=cfg.kind,
            scenario=cfg.scenario,
            policy_input=self.policy_input,
            options=cfg.options,
            train_config=train_config,
            info=dict(info or {}),
        )


# ------------------------------------------------------------------ validation
def validate(
    policy: TorchPolicy, seeds: Sequence[int], seconds: float, x0_std: float
) -> dict[str, Any]:
    """Bench metrics of ``policy`` (plant-rate rollout, second-half window).

    Returns
    -------
    dict
        ``rms`` (per agent, mean over seeds, NaN if every seed diverged),
        ``rms_mean``, ``u_tv`` (per agent), ``diverged`` (count).
    """
    from train.bench.scoring import bench_scenario, evaluate

    ro = rollout_learned(policy, policy.scenario, seeds, seconds, x0_std)
    scn = bench_scenario(policy.scenario, seconds, x0_std)
    per = evaluate(scn, ro, metrics.default_window(np.array([0.0, seconds])))
    finite = np.isfinite(per["rms"]).any()
    rms = np.nanmean(per["rms"], axis=0) if finite else np.full(scn.size, np.nan)
    tv = np.nanmean(per["u_tv"], axis=0) if finite else np.full(scn.size, np.nan)
    return {
        "rms": [float(v) for v in rms],
        "rms_mean": float(np.mean(rms)),
        "u_tv": [float(v) for v in tv],
        "diverged": int(ro.diverged.sum()),
    }


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    policy: TorchPolicy
    best: TorchPolicy
    history: list[dict[str, Any]]
    agent_steps: int
    wall_s: float


def train(
    config: BatchedPPOConfig,
    out: str | Path | None = None,
    log: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train for ``config.total_steps`` agent-steps; select on the validation seeds.

    The policy is validated before the first update, every ``eval_every``
    iterations and after the last; the one with the lowest finite mean RMS is
    ``best`` (saved to ``out/best`` with ``out/last``, if ``out`` is given).
    """
    cfg = config
    start = time.perf_counter()
    trainer = BatchedPPO(cfg)
    per_iter = cfg.n_steps * cfg.num_envs * trainer.n_agents
    n_iter = -(-cfg.total_steps // per_iter)
    history: list[dict[str, Any]] = []
    best: tuple[float, TorchPolicy] | None = None

    def check() -> None:
        nonlocal best
        pol = trainer.policy()
        res = validate(pol, cfg.eval_seeds, cfg.eval_seconds, cfg.x0_std)
        res["agent_steps"] = trainer.agent_steps
        res["wall_s"] = time.perf_counter() - start
        history.append(res)
        if log is not None:
            log(
                f"agent-steps {trainer.agent_steps}: validation RMS "
                f"{res['rms_mean']:.4g} ({res['diverged']} diverged)"
            )
        rms = res["rms_mean"]
        if math.isfinite(rms) and (best is None or rms < best[0]):
            best = (rms, pol)

    check()
    for k in range(1, n_iter + 1):
        trainer.iterate()
        if cfg.eval_every and k % cfg.eval_every == 0 and k < n_iter:
            check()
    check()
    wall = time.perf_counter() - start
    info = {"agent_steps": trainer.agent_steps, "wall_s": wall}
    last = trainer.policy(info)
    chosen = last if best is None else best[1]
    chosen.info.update(info)
    if out is not None:
        root = Path(out)
        last.save(root / "last")
        chosen.save(root / "best")
    return TrainResult(
        policy=last,
        best=chosen,
        history=history,
        agent_steps=trainer.agent_steps,
        wall_s=wall,
    )
