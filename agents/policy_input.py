"""Learned policies' inputs: a fixed-size function of named observation blocks.

A shared policy network needs one input size for every agent of every scenario it
may be run on. The raw observations do not have one: the neighbour slots of
:class:`masenv.simulator.layout.ObsLayout` repeat up to the graph's maximum in-degree,
and a
follower-index one-hot would tie a policy to one agent count. :class:`PolicyInput`
therefore builds the input from *named* blocks (:class:`masenv.simulator.layout.Entry`)
of
whatever produces the observation (the env's :meth:`ObsLayout.entries`, or a
stepper that appends extras, :meth:`agents.residual.ResidualCore.entries`):

* a plain block (``y``, ``kind``, ``u_base``, ...) is copied;
* a per-neighbour block (``neighbours``, ``dy_neighbours``) is copied slot by slot
  and padded with zero slots up to ``max_neighbours`` (default
  :data:`DEFAULT_MAX_NEIGHBOURS`); a padded slot has weight 0, which is also the
  raw observation's mask for an absent neighbour.

The input size is then ``sum(width * (max_neighbours if per-neighbour else 1))``,
independent of N and of the graph, and agents are told apart by type (the
``kind`` one-hot), never by index. New observation blocks (e.g. a local consensus
error) become available to policies by name as soon as their producer lists them
in its entries.

Where a policy cannot apply, :meth:`PolicyInput.bind` raises a ``ValueError``
before any simulation: a block the producer does not have, a block whose width
differs from training (e.g. another ``message_dim``), more in-neighbours than
``max_neighbours``, or an agent kind the policy never saw.

:class:`FeatureStepper` applies a binding to a batched stepper, so that SB3 trains
on the policy input directly.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

from agents import registry
from masenv.simulator.config import AGENT_KINDS, Scenario
from masenv.simulator.layout import Entry, ObsLayout
from masenv.simulator.stepper import BatchedStepper, StepperSignals
from masenv.simulator.types import BoolArray, FloatArray

__all__ = [
    "DEFAULT_ENV_ENTRIES",
    "DEFAULT_MAX_NEIGHBOURS",
    "FeatureStepper",
    "InputBinding",
    "PolicyInput",
    "PolicyInputParallelEnv",
    "check_applicable",
    "default_entries",
    "entries_of",
]

#: Neighbour slots of a policy input: the largest in-degree a policy can serve.
#: 4 covers the paper's graph (2) and the generated large graphs (in-degree <= 3)
#: with one slot to spare; each slot costs ``2 + message_dim`` inputs.
DEFAULT_MAX_NEIGHBOURS = 4
#: Env blocks of a policy input by default: everything but ``time`` (t / horizon
#: would tie the policy to its training horizon; the value function does not need
#: it because learners bootstrap at the time limit).
DEFAULT_ENV_ENTRIES: tuple[str, ...] = (
    "y",
    "u_prev",
    "leader_weight",
    "y_ref",
    "yd_ref",
    "neighbours",
    "kind",
)


def _by_name(source: Iterable[Entry]) -> dict[str, Entry]:
    out: dict[str, Entry] = {}
    for e in source:
        if e.name in out:
            raise ValueError(f"observation block {e.name!r} listed twice")
        out[e.name] = e
    return out


def _refuse_privileged(names: Iterable[str], blocks: Mapping[str, Entry]) -> None:
    """The fairness rule: an actor reads only what its agent measures or receives."""
    bad = [n for n in names if n in blocks and blocks[n].privileged]
    if bad:
        raise ValueError(
            f"policy input: block(s) {bad} are privileged (true state for a "
            "centralised critic); a policy may read only what its agent measures "
            "or receives"
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class PolicyInput:
    """Which observation blocks a policy reads, and their sizes at training.

    Parameters
    ----------
    entries : tuple of str
        Block names, in input order.
    widths : tuple of int
        Width of each block (per neighbour slot for per-neighbour blocks).
    per_neighbour : tuple of bool
        Whether each block is per neighbour slot (padded to ``max_neighbours``).
    max_neighbours : int
        Neighbour slots of every per-neighbour block.
    kinds : tuple of str
        Agent kinds the policy was trained on
        (:data:`masenv.simulator.config.AGENT_KINDS`).
    """

    entries: tuple[str, ...]
    widths: tuple[int, ...]
    per_neighbour: tuple[bool, ...]
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS
    kinds: tuple[str, ...] = AGENT_KINDS

    def __post_init__(self) -> None:
        o = "PolicyInput"
        for name in ("entries", "widths", "per_neighbour", "kinds"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        n = len(self.entries)
        if n == 0:
            raise ValueError(f"{o}.entries: needs at least one block")
        if len(set(self.entries)) != n or not all(
            isinstance(e, str) for e in self.entries
        ):
            raise ValueError(f"{o}.entries: distinct block names, got {self.entries}")
        if len(self.widths) != n or len(self.per_neighbour) != n:
            raise ValueError(f"{o}.widths/per_neighbour: need one value per block")
        for w in self.widths:
            if isinstance(w, bool) or not isinstance(w, int) or w < 1:
                raise ValueError(f"{o}.widths: ints >= 1, got {self.widths}")
        if not all(isinstance(p, bool) for p in self.per_neighbour):
            raise ValueError(f"{o}.per_neighbour: booleans, got {self.per_neighbour}")
        k = self.max_neighbours
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"{o}.max_neighbours: an int >= 0, got {k!r}")
        bad = [kind for kind in self.kinds if kind not in AGENT_KINDS]
        if not self.kinds or bad:
            raise ValueError(f"{o}.kinds: a subset of {AGENT_KINDS}, got {self.kinds}")

    @classmethod
    def for_source(
        cls,
        names: Sequence[str],
        source: Iterable[Entry],
        scenario: Scenario,
        max_neighbours: int = DEFAULT_MAX_NEIGHBOURS,
    ) -> PolicyInput:
        """The input of ``names`` from a producer's blocks, trained on ``scenario``.

        Raises
        ------
        ValueError
            For a name the producer does not have, or a scenario the input cannot
            serve (see :meth:`bind`).
        """
        blocks = _by_name(source)
        missing = [n for n in names if n not in blocks]
        if missing:
            raise ValueError(
                f"policy input: unknown block(s) {missing}; available: "
                f"{', '.join(b for b, e in blocks.items() if not e.privileged)}"
            )
        _refuse_privileged(names, blocks)
        kinds = tuple(k for k in AGENT_KINDS if k in {a.kind for a in scenario.agents})
        out = cls(
            entries=tuple(names),
            widths=tuple(blocks[n].width for n in names),
            per_neighbour=tuple(blocks[n].slots is not None for n in names),
            max_neighbours=max_neighbours,
            kinds=kinds,
        )
        out.bind(blocks.values(), scenario)  # the training scenario must fit too
        return out

    @property
    def size(self) -> int:
        """Length of the policy input vector."""
        k = self.max_neighbours
        return sum(
            w * (k if p else 1)
            for w, p in zip(self.widths, self.per_neighbour, strict=True)
        )

    def offset(self, name: str) -> int:
        """Index of the first input entry of block ``name``."""
        if name not in self.entries:
            raise ValueError(f"policy input has no block {name!r} ({self.entries})")
        k = self.max_neighbours
        pos = 0
        for e, w, p in zip(self.entries, self.widths, self.per_neighbour, strict=True):
            if e == name:
                return pos
            pos += w * (k if p else 1)
        raise AssertionError("unreachable")

    def names(self) -> list[str]:
        """Name of every input entry (``neighbours[s].i`` for slotted blocks)."""
        out: list[str] = []
        for name, w, p in zip(
            self.entries, self.widths, self.per_neighbour, strict=True
        ):
            if p:
                out += [
                    f"{name}[{s}].{i}"
                    for s in range(self.max_neighbours)
                    for i in range(w)
                ]
            else:
                out += [name] if w == 1 else [f"{name}.{i}" for i in range(w)]
        return out

    def check(self, scenario: Scenario, slots: int) -> None:
        """Raise ``ValueError`` unless the policy can act on ``scenario``.

        Parameters
        ----------
        scenario : Scenario
            Scenario to run on.
        slots : int
            Neighbour slots of the producer's observation (its maximum in-degree).
        """
        if any(self.per_neighbour) and slots > self.max_neighbours:
            raise ValueError(
                f"scenario {scenario.name!r}: an agent has {slots} in-neighbours, "
                f"the policy reads at most {self.max_neighbours} (max_neighbours)"
            )
        for j, agent in enumerate(scenario.agents):
            if agent.kind not in self.kinds:
                raise ValueError(
                    f"scenario {scenario.name!r}: follower_{j} ({agent.name}) is of "
                    f"kind {agent.kind!r}; the policy was trained on {self.kinds}"
                )

    def bind(self, source: Iterable[Entry], scenario: Scenario) -> InputBinding:
        """Gather indices from a producer's observation (checked first).

        Raises
        ------
        ValueError
            A block is missing or has another width than at training, the scenario
            has more in-neighbours than ``max_neighbours`` or an unknown agent kind.
        """
        blocks = _by_name(source)
        _refuse_privileged(self.entries, blocks)
        slot_counts = {e.slots for e in blocks.values() if e.slots is not None}
        self.check(scenario, max(slot_counts, default=0))
        src: list[int] = []
        dst: list[int] = []
        pos = 0
        for name, w, per in zip(
            self.entries, self.widths, self.per_neighbour, strict=True
        ):
            if name not in blocks:
                raise ValueError(
                    f"policy input block {name!r} is not in this observation "
                    f"(available: {', '.join(blocks)})"
                )
            e = blocks[name]
            if (e.slots is not None) != per or e.width != w:
                what = "per neighbour slot " if per else ""
                raise ValueError(
                    f"policy input block {name!r}: the policy reads {w} entries "
                    f"{what}(as trained), this observation has {e.width}"
                    + ("" if (e.slots is not None) == per else " (slotting differs)")
                )
            n_slots = e.slots if e.slots is not None else 1
            for s in range(n_slots):
                src += range(e.start + s * w, e.start + (s + 1) * w)
                dst += range(pos + s * w, pos + (s + 1) * w)
            pos += w * (self.max_neighbours if per else 1)
        return InputBinding(
            size=self.size,
            src=np.asarray(src, dtype=np.int64),
            dst=np.asarray(dst, dtype=np.int64),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible dict (the bundle's ``policy_input``)."""
        return {
            "entries": list(self.entries),
            "widths": list(self.widths),
            "per_neighbour": list(self.per_neighbour),
            "max_neighbours": self.max_neighbours,
            "kinds": list(self.kinds),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PolicyInput:
        """Inverse of :meth:`to_dict`; unknown or missing keys raise ``ValueError``."""
        if not isinstance(data, Mapping):
            raise ValueError("policy_input: expected a mapping")
        keys = {"entries", "widths", "per_neighbour", "max_neighbours", "kinds"}
        if set(data) != keys:
            raise ValueError(
                f"policy_input: expected keys {sorted(keys)}, got {sorted(data)}"
            )
        for key in ("entries", "widths", "per_neighbour", "kinds"):
            if not isinstance(data[key], (list, tuple)):
                raise ValueError(f"policy_input.{key}: expected a list")
        return cls(
            entries=tuple(data["entries"]),
            widths=tuple(data["widths"]),
            per_neighbour=tuple(data["per_neighbour"]),
            max_neighbours=data["max_neighbours"],
            kinds=tuple(data["kinds"]),
        )


def entries_of(stepper: Any) -> tuple[Entry, ...]:
    """Named observation blocks of a stepper (its ``entries()`` or its layout's)."""
    if hasattr(stepper, "entries"):
        return tuple(stepper.entries())
    return stepper.layout.entries()


def default_entries(kind: str, stepper: Any) -> tuple[str, ...]:
    """Policy input blocks by default: the env's (no ``time``) plus every block the
    stepper appends (a residual stepper's extras, a learner view's features)."""
    del kind  # every kind reads what its stepper appends
    env_names = {e.name for e in ObsLayout(0, 0).entries()}
    extras = tuple(
        e.name
        for e in entries_of(stepper)
        if e.name not in env_names and not e.privileged
    )
    return DEFAULT_ENV_ENTRIES + extras


def check_applicable(
    policy_input: PolicyInput, scenario: Scenario, kind: str, action_dim: int
) -> None:
    """Raise ``ValueError`` (naming what differs) unless a policy can act there.

    Checked from the scenario alone, before any stepper is built: agent kinds the
    policy was not trained on, more in-neighbours than its ``max_neighbours``, and
    an action size the network does not output (a kind acting with the env's own
    action outputs the command and the message, a residual kind the residual
    command only; :mod:`agents.registry`).
    """
    layout = ObsLayout.for_scenario(scenario)
    policy_input.check(scenario, layout.max_in_degree)
    residual = registry.get(kind).is_residual
    need = 1 + scenario.comm.message_dim if not residual else 1
    if need != action_dim:
        raise ValueError(
            f"scenario {scenario.name!r}: needs {need} action entries per agent "
            f"(message_dim {scenario.comm.message_dim}), the {kind} policy "
            f"outputs {action_dim}"
        )


@dataclass(frozen=True, slots=True)
class InputBinding:
    """A :class:`PolicyInput` bound to one producer's observation layout.

    ``out[..., dst] = obs[..., src]``; every other input entry is a padded zero.
    """

    size: int
    src: np.ndarray
    dst: np.ndarray

    def build(self, obs: np.ndarray) -> np.ndarray:
        """Policy inputs (..., size), float32, for raw observations (..., D)."""
        arr = np.asarray(obs)
        out = np.zeros((*arr.shape[:-1], self.size), dtype=np.float32)
        out[..., self.dst] = arr[..., self.src]
        return out

    def bounds(self, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Bounds of the policy input from the producer's bounds (padding: 0)."""
        out_lo = np.zeros(self.size)
        out_hi = np.zeros(self.size)
        out_lo[self.dst] = np.asarray(lo)[self.src]
        out_hi[self.dst] = np.asarray(hi)[self.src]
        return out_lo, out_hi


class FeatureStepper(StepperSignals):
    """A batched stepper whose observations are policy inputs.

    Delegates everything to ``stepper`` and maps the observations (and their
    bounds) through ``binding``, so an SB3 ``VecEnv`` over it trains a network of
    input size ``binding.size``.
    """

    def __init__(self, stepper: BatchedStepper, binding: InputBinding) -> None:
        self.stepper = stepper
        self.binding = binding
        self.scenario = stepper.scenario
        self.num_envs = stepper.num_envs

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Bounds of the policy input."""
        return self.binding.bounds(*self.stepper.observation_bounds())

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset (see the wrapped stepper); policy inputs of every env."""
        return self.binding.build(self.stepper.reset(seeds, envs))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Step the wrapped stepper; policy inputs instead of observations."""
        obs, rew, diverged = self.stepper.step(actions)
        return self.binding.build(obs), rew, diverged


class PolicyInputParallelEnv(BaseParallelWrapper):
    """A PettingZoo ParallelEnv whose observations are policy inputs.

    For libraries that consume a ParallelEnv directly (RLlib's
    ``ParallelPettingZooEnv``): observations go through ``binding``, everything
    else is the wrapped env's. One Box space (the same object) serves every agent.
    """

    def __init__(self, env: Any, binding: InputBinding) -> None:
        super().__init__(env)
        self.binding = binding
        raw = env.observation_space(env.possible_agents[0])
        lo, hi = binding.bounds(raw.low, raw.high)
        self._space = spaces.Box(
            lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32
        )

    def observation_space(self, agent: str) -> spaces.Box:
        """The policy-input space (identical for every agent)."""
        return self._space

    def _map(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: self.binding.build(o) for a, o in obs.items()}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset the wrapped env; observations as policy inputs."""
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._map(obs), infos

    def step(self, actions: Mapping[str, Any]) -> tuple[Any, ...]:
        """Step the wrapped env; observations as policy inputs."""
        obs, rew, term, trunc, infos = self.env.step(actions)
        return self._map(obs), rew, term, trunc, infos
