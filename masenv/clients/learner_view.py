r"""What a learner acts on: command scaling, local observation features, reward terms.

The raw environment asks a learned policy for a command *fraction of* ``u_max`` (50)
and shows it only its own output, the received neighbour outputs and (if pinned) the
leader. :class:`LearnerOptions` (frozen, validated, every default the raw env) and
:class:`LearnerStepper` (a :class:`~masenv.simulator.stepper.BatchedStepper` over
any batched
stepper) make that task learnable without changing what the environment is:

* **command scale** ``s_j``: the policy's action a in [-1, 1] becomes the command
  ``u_j = a s_j`` (a fraction ``a s_j / u_max`` of the env action). ``s_j`` is a
  designer's constant per agent *type* (``command_scale``, overridden per kind by
  ``command_scale_by_kind``), never the true plant;
* **local features**, appended to the observation as named blocks
  (:class:`masenv.simulator.layout.Entry`, selectable by
  :class:`agents.policy_input.PolicyInput`)
  and computed by a compiled kernel from the observation alone, so they carry no
  information the agent does not measure or receive;
* **reward terms** (training only): a scale, an absolute-error term and a local
  consensus-error term.

Symbol table (per env b, agent j, RL step n of period h):

===========  =============  =========  ========================================
code         symbol         shape      equation
===========  =============  =========  ========================================
``xi``       xi_j           (B, N)     sum_k a_jk (y_j - y_k) + b_j (y_j - y_r)
``xi_rate``  \dot{xi}_j^f   (B, N)     filtered backward difference of xi_j
``y_rate``   \dot{y}_j^f    (B, N)     filtered backward difference of y_j
``nb_rate``  \dot{y}_k^f    (B, N, S)  same for each received y_k (slot s)
``xi_hist``  xi_j(t - m h)  (B, N, M)  the last M values of xi_j (m = 1..M)
``xi_int``   I_j            (B, N)     clipped running integral of xi_j
``y_acc``    \ddot{y}_j^f   (B, N)     filtered difference of y_rate
``v_star``   v^*_j          (B, N)     received-rate consensus velocity, below
``a_star``   a^*_j          (B, N)     filtered difference of v_star
``u_d_prev`` u_{j,d}(n-1)   (B, N)     previous command entry of the action
``alpha``    exp(-h / tau)  scalar     rate filter pole
``beta``     exp(-h / tau2) scalar     acceleration filter pole
===========  =============  =========  ========================================

.. math::

    \dot v^f_n = \alpha\,\dot v^f_{n-1} + (1 - \alpha)\,\frac{v_n - v_{n-1}}{h},
    \qquad \dot v^f_0 = 0,

the discrete first-order low-pass (time constant :math:`\tau`) of the backward
difference, for every ``v`` in (xi_j, y_j, y_k).

The second group of features (opt-in, appended after the first) is built from the
same received signals:

.. math::

    I_n = \operatorname{clip}(I_{n-1} + h\,\xi_n, \pm I_{max}), \quad I_0 = 0,

    v^*_n = \frac{\sum_k a_{jk}\,\dot y^f_{k,n} + b_j\,\dot y_{r,n}}
                 {\sum_k a_{jk} + b_j},

with :math:`\dot y_r` the leader velocity the agent receives (0 unless pinned) and
:math:`\dot y^f_k` the filtered received neighbour rates (so noise and link delays
act on v* exactly as on the inputs it is made of); the accelerations
:math:`\ddot y^f_j` and :math:`a^*_j` are the first-order low-pass (time constant
:math:`\tau_2`, ``acc_tau``) of the backward difference of :math:`\dot y^f_j` and
:math:`v^*_j`, started at 0. A second difference of a noisy output amplifies the
noise by about :math:`1 / (h\,\tau)`, hence the separate, longer :math:`\tau_2`.
``u_d_prev`` is the command entry of the previous action (command units, after the
command scale; the desired actuator output when the actuator inverse is on), 0
after a reset: the agent's own last decision. Here ``y`` are *measured* outputs
(noise included), ``y_k`` the neighbour outputs as received (communication delays
and drops apply), ``y_r`` the leader where pinned: exactly the observation's own
entries. The features are computed at the learner's decision rate (one update per
``step()`` of the wrapped stepper), so a policy trained on the env at
``substeps = 10`` sees the same features when it is evaluated on a plant-rate stepper
that holds its action over 10 plant steps.

Why not inside the core's observe kernel: the core's observe runs once per *env*
step, which is every plant step in the evaluation steppers (they sample y and u at
2 ms for the metrics) and every 10th in training; a filter there would see a
different sampling rate at training and evaluation. The wrapper is also a proof of
fairness by construction: its kernel's only inputs are the observations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from masenv.simulator.config import AGENT_KINDS, Scenario
from masenv.simulator.consensus import consensus_velocity
from masenv.simulator.layout import Entry, ObsLayout
from masenv.simulator.leader import reference
from masenv.simulator.stepper import BatchedStepper, StepperSignals
from masenv.simulator.types import BoolArray, FloatArray
from masenv.simulator.validation import clip_actions

__all__ = [
    "EXTRA_STATE",
    "FEATURES",
    "LearnerOptions",
    "LearnerStepper",
    "command_scales",
    "extra_features_reset",
    "extra_features_step",
    "features_reset",
    "features_step",
]

#: Feature blocks :class:`LearnerStepper` can append (in this order).
FEATURES: tuple[str, ...] = (
    "xi",
    "xi_rate",
    "y_rate",
    "nb_rate",
    "xi_hist",
    "xi_int",
    "y_acc",
    "v_star",
    "a_star",
    "u_d_prev",
)
#: The features of the first kernel (:func:`features_step`); the rest are built
#: from its filtered rates by :func:`extra_features_step`.
BASE_FEATURES = 5
#: Largest ``xi_history``: the frame stack of xi stays a short memory.
MAX_XI_HISTORY = 16
#: Largest rate-filter time constant (s).
MAX_RATE_TAU = 10.0
#: Largest clip of the xi integral (units of xi times seconds).
MAX_XI_INT_CLIP = 1e3
#: Largest acceleration-filter time constant (s).
MAX_ACC_TAU = 10.0
#: Inverse dead-band of bundles that predate ``inverse_dead_band`` (command
#: units; the method's discrete-inverse band, ``controllers.inverse.EPS_INV``).
LEGACY_INVERSE_DEAD_BAND = 1e-4
#: Largest inverse dead-band (command units): far below any actuator gap would
#: still be a band; 1 is above every shipped gap, so the inverse would never move.
MAX_INVERSE_DEAD_BAND = 1.0
#: Largest reward scale / absolute-error weight (the reward stays float32-safe).
MAX_REWARD_FACTOR = 1e6


def _fail(name: str, problem: str) -> ValueError:
    return ValueError(f"LearnerOptions.{name}: {problem}")


def _sequence(value: Any, name: str, what: str) -> tuple[Any, ...]:
    """``value`` as a tuple if it is a tuple or list; else TypeError naming it."""
    if not isinstance(value, (tuple, list)):
        raise TypeError(f"LearnerOptions.{name}: expected {what}, got {value!r}")
    return tuple(value)


def _real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True, slots=True, kw_only=True)
class LearnerOptions:
    """Command scaling, observation features and reward terms of a learner's view.

    The defaults are the raw environment (no scaling, no features, the env reward):
    ``LearnerOptions().is_identity`` is True.

    Parameters
    ----------
    command_scale : float or None
        Command of a full action, ``u_j = a * command_scale`` (command units);
        ``None``: ``u_max`` (the raw env). Source of the value a learner uses (2.0
        in ``masenv train``'s learner presets): the designer's knowledge of the
        commands the task needs, not the true plant: the nominal actuators'
        identified dead-zones (gaps <= 0.5 command units in every shipped
        scenario) plus the nominal channel's command for the leader's
        acceleration, about 1 (docs/model.md §10.2: y_r = sin(0.5 t), identified
        gains 1-8). In (0, u_max].
    command_scale_by_kind : tuple of (str, float)
        Per agent type overrides of ``command_scale`` (kinds of
        :data:`masenv.simulator.config.AGENT_KINDS`), e.g. ``(("quad", 1.0),)``.
    features : tuple of str
        Observation blocks appended (a subset of :data:`FEATURES`, any order; the
        blocks are appended in :data:`FEATURES` order).
    rate_tau : float
        Time constant of the rate filters (s), in (0, MAX_RATE_TAU]. Default
        0.05 s, the PID baseline's dirty-derivative constant (docs/model.md §9.4).
    acc_tau : float
        Time constant of the acceleration filters of ``y_acc`` and ``a_star`` (s),
        in (0, MAX_ACC_TAU]. Default 0.1 s: twice ``rate_tau``, so the second
        difference of a noisy output stays a usable signal (at noise_std 1e-3 m its
        noise is a few tenths of m/s^2 instead of tens).
    xi_int_clip : float
        Bound of the ``xi_int`` integrator (anti wind-up; units of xi times s), in
        (0, MAX_XI_INT_CLIP]. Default 1.0: a consensus error of 0.1 m held for
        10 s, two orders above the steady errors of a tracking controller.
    xi_history : int
        Past values of xi in ``xi_hist`` (frame stack), 1..MAX_XI_HISTORY (used
        only if ``"xi_hist"`` is in ``features``).
    reward_scale : float
        Multiplies the env reward (training only), in (0, MAX_REWARD_FACTOR].
    abs_error_weight : float
        Adds ``-abs_error_weight * |y_j - y_r|`` (true outputs) to the reward of
        agent j (training only; a shaping term whose gradient does not vanish
        near zero error, unlike the quadratic one), in [0, MAX_REWARD_FACTOR].
    xi_weight : float
        Adds ``-xi_weight * xi_j^2`` with the local consensus error of the *true*
        outputs, ``sum_k a_jk (y_j - y_k) + b_j (y_j - y_r)`` (training only: a
        local credit signal, since y_j - y_r of an unpinned agent is mostly its
        neighbours' doing), in [0, MAX_REWARD_FACTOR].
    actuator_inverse : bool
        The command entry of the action is the *desired actuator output* u_d
        (scaled as above) and the motor command is the designer's identified
        inverse of the actuator applied to it, ``u = sat(B_hat^{-1}[u_d])``: the
        compensator the PID baseline and ATCBAIC run
        (:func:`controllers.compensator.compensate`, built from
        ``Scenario.nominal[j].actuator``, never the true actuator). Nominal
        knowledge the scripted controllers get too, so it stays a fair option.
        The controllers layer owns the inverse:
        :func:`agents.learned_rollout.learner_view` wraps the core with
        :class:`agents.actuator_inverse.InverseStepper`, and
        :class:`LearnerStepper` refuses a stepper that does not apply it.
        Default False (the policy commands the motor directly).
    inverse_dead_band : float
        Direction dead-band of that inverse (command units), in
        (0, MAX_INVERSE_DEAD_BAND]. Default :data:`LEGACY_INVERSE_DEAD_BAND`
        (1e-4), the band every bundle trained before this field existed ran with
        (a bundle without the field loads with it, so its numbers stay). New rows
        use ``controllers.inverse.SHARED_EPS_INV`` (1e-2), ATCBAIC's band.
    """

    command_scale: float | None = None
    command_scale_by_kind: tuple[tuple[str, float], ...] = ()
    features: tuple[str, ...] = ()
    rate_tau: float = 0.05
    acc_tau: float = 0.1
    xi_int_clip: float = 1.0
    xi_history: int = 4
    reward_scale: float = 1.0
    abs_error_weight: float = 0.0
    xi_weight: float = 0.0
    actuator_inverse: bool = False
    inverse_dead_band: float = LEGACY_INVERSE_DEAD_BAND

    def __post_init__(self) -> None:
        s = self.command_scale
        if s is not None and not (_real(s) and s > 0):
            raise _fail("command_scale", f"None or a number > 0, got {s!r}")
        pairs: tuple[tuple[Any, ...], ...] = tuple(
            _sequence(p, "command_scale_by_kind", "(kind, scale) pairs")
            for p in _sequence(
                self.command_scale_by_kind,
                "command_scale_by_kind",
                "a tuple of (kind, scale) pairs",
            )
        )
        for p in pairs:
            if len(p) != 2 or p[0] not in AGENT_KINDS or not (_real(p[1]) and p[1] > 0):
                raise _fail(
                    "command_scale_by_kind",
                    f"(kind, scale > 0) pairs with kinds in {AGENT_KINDS}, got {p!r}",
                )
        if len({p[0] for p in pairs}) != len(pairs):
            raise _fail("command_scale_by_kind", "a kind is listed twice")
        object.__setattr__(self, "command_scale_by_kind", pairs)
        feats = _sequence(self.features, "features", "a tuple of feature names")
        bad = [f for f in feats if f not in FEATURES]
        if bad or len(set(feats)) != len(feats):
            raise _fail("features", f"distinct names of {FEATURES}, got {feats!r}")
        object.__setattr__(self, "features", tuple(f for f in FEATURES if f in feats))
        tau = self.rate_tau
        if not (_real(tau) and 0 < tau <= MAX_RATE_TAU):
            raise _fail("rate_tau", f"in (0, {MAX_RATE_TAU}] s, got {tau!r}")
        tau2 = self.acc_tau
        if not (_real(tau2) and 0 < tau2 <= MAX_ACC_TAU):
            raise _fail("acc_tau", f"in (0, {MAX_ACC_TAU}] s, got {tau2!r}")
        c = self.xi_int_clip
        if not (_real(c) and 0 < c <= MAX_XI_INT_CLIP):
            raise _fail("xi_int_clip", f"in (0, {MAX_XI_INT_CLIP:g}], got {c!r}")
        m = self.xi_history
        if (
            isinstance(m, bool)
            or not isinstance(m, int)
            or not 1 <= m <= MAX_XI_HISTORY
        ):
            raise _fail("xi_history", f"an int in 1..{MAX_XI_HISTORY}, got {m!r}")
        r = self.reward_scale
        if not (_real(r) and 0 < r <= MAX_REWARD_FACTOR):
            raise _fail("reward_scale", f"in (0, {MAX_REWARD_FACTOR:g}], got {r!r}")
        for name in ("abs_error_weight", "xi_weight"):
            w = getattr(self, name)
            if not (_real(w) and 0 <= w <= MAX_REWARD_FACTOR):
                raise _fail(name, f"in [0, {MAX_REWARD_FACTOR:g}], got {w!r}")
        if not isinstance(self.actuator_inverse, bool):
            raise _fail("actuator_inverse", f"a bool, got {self.actuator_inverse!r}")
        eps = self.inverse_dead_band
        if not (_real(eps) and 0 < eps <= MAX_INVERSE_DEAD_BAND):
            raise _fail(
                "inverse_dead_band", f"in (0, {MAX_INVERSE_DEAD_BAND:g}], got {eps!r}"
            )

    @property
    def is_identity(self) -> bool:
        """True if the view is the raw environment (nothing to wrap)."""
        return self == LearnerOptions()

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible dict (bundles and training configs)."""
        return {
            "command_scale": self.command_scale,
            "command_scale_by_kind": [list(p) for p in self.command_scale_by_kind],
            "features": list(self.features),
            "rate_tau": self.rate_tau,
            "acc_tau": self.acc_tau,
            "xi_int_clip": self.xi_int_clip,
            "xi_history": self.xi_history,
            "reward_scale": self.reward_scale,
            "abs_error_weight": self.abs_error_weight,
            "xi_weight": self.xi_weight,
            "actuator_inverse": self.actuator_inverse,
            "inverse_dead_band": self.inverse_dead_band,
        }

    @classmethod
    def from_dict(cls, data: Any) -> LearnerOptions:
        """Inverse of :meth:`to_dict` (unknown keys raise ``ValueError``)."""
        if not isinstance(data, dict):
            raise ValueError("LearnerOptions: expected a mapping")
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(data) - known)
        if extra:
            raise ValueError(f"LearnerOptions: unknown field(s) {extra}")
        kw = dict(data)
        for key in ("features", "command_scale_by_kind"):
            if key in kw:
                if not isinstance(kw[key], (list, tuple)):
                    raise ValueError(f"LearnerOptions.{key}: expected a list")
                kw[key] = tuple(tuple(v) if isinstance(v, list) else v for v in kw[key])
        return cls(**kw)


def command_scales(options: LearnerOptions, scenario: Scenario) -> FloatArray:
    """Command of a full action per agent, ``s_j`` (N,), in command units.

    Raises
    ------
    ValueError
        If a scale exceeds ``u_max`` (the action could ask for more than the env
        accepts).
    """
    umax = scenario.sim.u_max
    base = umax if options.command_scale is None else options.command_scale
    by_kind = dict(options.command_scale_by_kind)
    out = np.array([by_kind.get(a.kind, base) for a in scenario.agents], dtype=float)
    if (out > umax * (1 + 1e-12)).any():
        raise ValueError(
            f"LearnerOptions: command scales {out.tolist()} exceed u_max = {umax:g} "
            f"of scenario {scenario.name!r}"
        )
    return out


# ----------------------------------------------------------------- the kernel
@njit(cache=True)
def features_reset(
    obs: np.ndarray,
    envs: np.ndarray,
    n_slots: int,
    stride: int,
    prev: np.ndarray,
    rate: np.ndarray,
    hist: np.ndarray,
) -> None:
    """Start the feature memory of ``envs`` at observation ``obs`` (rates 0).

    ``prev[b, j]`` holds the last (xi, y, y_k for every slot), ``rate`` the
    filtered rates in the same order, ``hist`` the last values of xi.
    """
    for b in envs:
        for j in range(obs.shape[1]):
            o = obs[b, j]
            xi = _xi(o, n_slots, stride)
            prev[b, j, 0] = xi
            prev[b, j, 1] = o[0]
            for s in range(n_slots):
                prev[b, j, 2 + s] = o[5 + s * stride + 1]
            rate[b, j, :] = 0.0
            hist[b, j, :] = xi


@njit(cache=True, inline="always")
def _xi(o: np.ndarray, n_slots: int, stride: int) -> float:
    """Local consensus error from one observation (its own entries only)."""
    y = float(o[0])
    xi = float(o[2]) * (y - float(o[3]))  # b_j (y_j - y_r); o[3] = 0 if unpinned
    for s in range(n_slots):
        base = 5 + s * stride
        xi += float(o[base]) * (y - float(o[base + 1]))  # a_jk = 0 in padded slots
    return xi


@njit(cache=True, inline="always")
def _advance_rates(
    o: np.ndarray,
    xi: float,
    prev: np.ndarray,
    rate: np.ndarray,
    b: int,
    j: int,
    nv: int,
    stride: int,
    inv_h: float,
    alpha: float,
) -> None:
    """Low-passed backward-difference rates of xi, y_j and the neighbours' y_k."""
    for v in range(nv):
        if v == 0:
            cur = xi
        elif v == 1:
            cur = float(o[0])
        else:
            cur = float(o[5 + (v - 2) * stride + 1])
        step = (cur - prev[b, j, v]) * inv_h
        rate[b, j, v] = alpha * rate[b, j, v] + (1.0 - alpha) * step
        prev[b, j, v] = cur


@njit(cache=True)
def features_step(
    obs: np.ndarray,
    envs: np.ndarray,
    advance: bool,
    n_slots: int,
    stride: int,
    h: float,
    alpha: float,
    clip: float,
    prev: np.ndarray,
    rate: np.ndarray,
    hist: np.ndarray,
    out: np.ndarray,
    which: np.ndarray,
) -> None:
    """Write the features of ``envs`` for ``obs`` (B, N, D); ``advance``: one step.

    ``out[b, j]`` receives ``obs[b, j]`` followed by the blocks flagged in
    ``which`` (xi, xi_rate, y_rate, nb_rate, xi_hist; :data:`FEATURES` order),
    each clipped to ``clip``. With ``advance`` the rates are updated with ``obs``
    first and the frame stack (xi(t - h), ..., xi(t - M h), as written) is shifted
    after; without it (the observation of a reset) the memory is read only.
    """
    d = obs.shape[2]
    m = hist.shape[2]
    inv_h = 1.0 / h
    nv = 2 + n_slots
    for b in envs:
        for j in range(obs.shape[1]):
            o = obs[b, j]
            r = out[b, j]
            for i in range(d):
                r[i] = o[i]
            xi = _xi(o, n_slots, stride)
            if advance:
                _advance_rates(o, xi, prev, rate, b, j, nv, stride, inv_h, alpha)
            k = d
            if which[0]:
                r[k] = min(max(xi, -clip), clip)
                k += 1
            if which[1]:
                r[k] = min(max(rate[b, j, 0], -clip), clip)
                k += 1
            if which[2]:
                r[k] = min(max(rate[b, j, 1], -clip), clip)
                k += 1
            if which[3]:
                for s in range(n_slots):
                    on = o[5 + s * stride] > 0.0
                    r[k] = min(max(rate[b, j, 2 + s], -clip), clip) if on else 0.0
                    k += 1
            if which[4]:
                for i in range(m):
                    r[k] = min(max(hist[b, j, i], -clip), clip)
                    k += 1
            if advance:
                for i in range(m - 1, 0, -1):
                    hist[b, j, i] = hist[b, j, i - 1]
                hist[b, j, 0] = xi


#: Memory of :func:`extra_features_step` per env and agent: the xi integral, the
#: last y rate, the filtered y acceleration, the last v*, the filtered a*, the
#: previous command entry.
EXTRA_STATE = 6


@njit(cache=True)
def extra_features_reset(
    obs: np.ndarray,
    envs: np.ndarray,
    n_slots: int,
    stride: int,
    rate: np.ndarray,
    ext: np.ndarray,
) -> None:
    """Start the second feature group of ``envs`` (after :func:`features_reset`)."""
    for b in envs:
        for j in range(obs.shape[1]):
            ext[b, j, :] = 0.0
            ext[b, j, 1] = rate[b, j, 1]
            ext[b, j, 3] = _v_star(obs[b, j], rate[b, j], n_slots, stride)


@njit(cache=True, inline="always")
def _v_star(o: np.ndarray, rate: np.ndarray, n_slots: int, stride: int) -> float:
    """Weighted mean of the received rates: neighbours' filtered, leader's own."""
    num = float(o[2]) * float(o[4])  # b_j dy_r/dt (both 0 if unpinned)
    den = float(o[2])
    for s in range(n_slots):
        a = float(o[5 + s * stride])
        num += a * rate[2 + s]
        den += a
    return consensus_velocity(num, den)


@njit(cache=True)
def extra_features_step(
    obs: np.ndarray,
    envs: np.ndarray,
    advance: bool,
    n_slots: int,
    stride: int,
    h: float,
    beta: float,
    int_clip: float,
    clip: float,
    start: int,
    u_d: np.ndarray,
    rate: np.ndarray,
    ext: np.ndarray,
    out: np.ndarray,
    which: np.ndarray,
) -> None:
    """Write the second feature group of ``envs`` from ``start`` on.

    Reads the rates :func:`features_step` has just filtered (``rate``); the blocks
    flagged in ``which`` are xi_int, y_acc, v_star, a_star, u_d_prev. With
    ``advance`` the memory first takes one step of h (``u_d``: the command entry
    of the action just applied, command units).
    """
    inv_h = 1.0 / h
    for b in envs:
        for j in range(obs.shape[1]):
            o = obs[b, j]
            e = ext[b, j]
            if advance:
                xi = _xi(o, n_slots, stride)
                e[0] = min(max(e[0] + h * xi, -int_clip), int_clip)
                yr = rate[b, j, 1]
                e[2] = beta * e[2] + (1.0 - beta) * (yr - e[1]) * inv_h
                e[1] = yr
                vs = _v_star(o, rate[b, j], n_slots, stride)
                e[4] = beta * e[4] + (1.0 - beta) * (vs - e[3]) * inv_h
                e[3] = vs
                e[5] = u_d[b, j]
            r = out[b, j]
            k = start
            for f in range(which.shape[0]):
                if which[f]:  # block f reads memory slot 0, 2, 3, 4, 5
                    v = e[f + 1 if f > 0 else 0]
                    r[k] = min(max(v, -clip), clip)
                    k += 1


# ---------------------------------------------------------------- the stepper
class LearnerStepper(StepperSignals):
    """A batched stepper seen through :class:`LearnerOptions`.

    Parameters
    ----------
    stepper : BatchedStepper
        The wrapped stepper (``BatchedCore`` for training,
        :class:`agents.residual.HoldCore` for plant-rate evaluation); its
        observations must have the env layout
        (:class:`masenv.simulator.layout.ObsLayout`).
    options : LearnerOptions
        The view.

    Notes
    -----
    Actions are ``(B, N, 1 + message_dim)`` in [-1, 1]: finite entries outside the
    box are clipped to it *before* the command entry is scaled by ``s_j / u_max``
    (:func:`command_scales`; the message entries pass through), so a command never
    exceeds ``s_j`` in magnitude, the same clip-then-scale order as every env view
    (they clip to the box before stepping). The rows clipped in the last
    :meth:`step` are flagged in :attr:`last_clipped` ``(B, N)``.
    Observations are the raw ones followed by the feature blocks
    (:meth:`entries`). The reward is ``reward_scale * r_j - abs_error_weight *
    |y_j - y_r|`` (true outputs: a training signal, never a policy input); the
    divergence penalty of the VecEnv views replaces it on the divergence step.
    """

    def __init__(self, stepper: BatchedStepper, options: LearnerOptions) -> None:
        if not isinstance(options, LearnerOptions):
            raise TypeError("LearnerStepper.options: expected LearnerOptions")
        if options.actuator_inverse and not getattr(stepper, "applies_inverse", False):
            raise ValueError(
                "LearnerStepper: options.actuator_inverse needs a stepper that applies "
                "the identified actuator inverse (agents.actuator_inverse."
                "InverseStepper; agents.learned_rollout.learner_view wraps it)"
            )
        self.stepper = stepper
        self.options = options
        self.scenario = stepper.scenario
        self.num_envs = stepper.num_envs
        scn = stepper.scenario
        self.layout = ObsLayout.for_scenario(scn)
        lo, _ = stepper.observation_bounds()
        if lo.shape != (self.layout.size,):
            raise ValueError(
                "LearnerStepper: the wrapped stepper's observation is not the env "
                f"layout ({lo.shape[0]} entries, the env has {self.layout.size})"
            )
        self._scale = command_scales(options, scn) / scn.sim.u_max
        self._adj = np.asarray(scn.graph.adjacency, dtype=float)
        self._pin = np.asarray(scn.graph.pinning, dtype=float)
        self._which = np.array([f in options.features for f in FEATURES])
        self._h = scn.sim.env_dt
        self._alpha = math.exp(-self._h / options.rate_tau)
        self._beta = math.exp(-self._h / options.acc_tau)
        self._which_extra = self._which[BASE_FEATURES:].copy()
        self._extra = bool(self._which_extra.any())
        first = [e for e in self._extras() if e.name in FEATURES[:BASE_FEATURES]]
        self._extra_start = first[-1].stop if first else self.layout.size
        self._clip = min(float(scn.sim.obs_clip), float(np.finfo(np.float32).max))
        b, n, slots = self.num_envs, stepper.n_agents, self.layout.max_in_degree
        self._prev = np.zeros((b, n, 2 + slots))
        self._rate = np.zeros((b, n, 2 + slots))
        self._hist = np.zeros((b, n, options.xi_history))
        self._ext = np.zeros((b, n, EXTRA_STATE))
        self._u_d = np.zeros((b, n))
        self._out = np.zeros((b, n, self._size), dtype=np.float32)
        self._all = np.arange(b, dtype=np.int64)
        #: Per (env, agent): whether the last step's action was clipped to the box.
        self.last_clipped = np.zeros((b, n), dtype=bool)

    # ------------------------------------------------------------ layout
    def _extras(self) -> list[Entry]:
        out: list[Entry] = []
        k = self.layout.size
        for name in self.options.features:
            if name == "nb_rate":
                e = Entry(name, k, 1, self.layout.max_in_degree)
            elif name == "xi_hist":
                e = Entry(name, k, self.options.xi_history)
            else:
                e = Entry(name, k, 1)
            out.append(e)
            k = e.stop
        return out

    @property
    def _size(self) -> int:
        extras = self._extras()
        return extras[-1].stop if extras else self.layout.size

    def entries(self) -> tuple[Entry, ...]:
        """Named blocks: the env's, then the features (:data:`FEATURES` order)."""
        return (*self.layout.entries(), *self._extras())

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """The env's bounds, then +-``obs_clip`` for every feature entry."""
        lo, hi = self.stepper.observation_bounds()
        extra = self._size - lo.shape[0]
        return (
            np.concatenate([lo, np.full(extra, -self._clip)]),
            np.concatenate([hi, np.full(extra, self._clip)]),
        )

    # ------------------------------------------------------------ stepping

    def _features(self, obs: np.ndarray, envs: np.ndarray, advance: bool) -> None:
        features_step(
            obs,
            envs,
            advance,
            self.layout.max_in_degree,
            self.layout.neighbour_stride,
            self._h,
            self._alpha,
            self._clip,
            self._prev,
            self._rate,
            self._hist,
            self._out,
            self._which,
        )
        if self._extra:
            extra_features_step(
                obs,
                envs,
                advance,
                self.layout.max_in_degree,
                self.layout.neighbour_stride,
                self._h,
                self._beta,
                self.options.xi_int_clip,
                self._clip,
                self._extra_start,
                self._u_d,
                self._rate,
                self._ext,
                self._out,
                self._which_extra,
            )

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs (default all); their features restart (rates 0, every past
        xi equal to the first). Other envs keep their current observation."""
        obs = np.asarray(self.stepper.reset(seeds, envs), dtype=np.float32)
        idx = np.arange(self.num_envs) if envs is None else np.asarray(envs, np.int64)
        features_reset(
            obs,
            idx,
            self.layout.max_in_degree,
            self.layout.neighbour_stride,
            self._prev,
            self._rate,
            self._hist,
        )
        if self._extra:
            extra_features_reset(
                obs,
                idx,
                self.layout.max_in_degree,
                self.layout.neighbour_stride,
                self._rate,
                self._ext,
            )
        self._features(obs, idx, False)
        return self._out.copy()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Clip to the box, scale the commands, step, append the features, shape
        the reward."""
        # a copy (scaled in place below), clipped to the box first
        acts, clipped = clip_actions(np.array(actions, dtype=np.float64))
        acts[..., 0] *= self._scale
        self._u_d[:] = acts[..., 0] * self.scenario.sim.u_max
        obs, rew, diverged = self.stepper.step(acts)
        self.last_clipped = np.broadcast_to(clipped, self.last_clipped.shape).copy()
        self._features(np.asarray(obs, dtype=np.float32), self._all, True)
        out = self._out.copy()
        opt = self.options
        if opt.reward_scale != 1.0 or opt.abs_error_weight > 0.0 or opt.xi_weight > 0:
            rew = opt.reward_scale * np.asarray(rew, dtype=np.float64)
            y_r, _, _ = reference(self.scenario.leader, self.stepper.t)
            y = np.clip(self.stepper.x[:, :, 0], -self._clip, self._clip)
            if opt.abs_error_weight > 0.0:
                rew = rew - opt.abs_error_weight * np.abs(y - y_r[:, None])
            if opt.xi_weight > 0.0:
                xi = (self._adj * (y[:, :, None] - y[:, None, :])).sum(axis=2)
                xi += self._pin * (y - y_r[:, None])
                rew = rew - opt.xi_weight * xi * xi
        return out, rew, diverged

    # ------------------------------------------------------------ pass-through

    def start_recording(self, n_steps: int) -> Any:
        """Plant-rate recording of the wrapped stepper (evaluation steppers)."""
        return self.stepper.start_recording(n_steps)
