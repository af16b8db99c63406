r"""What a controller may know, the controller interface, and packed-state helpers.

A controller is built from a :class:`ControlContext` only: the designer's identified
knowledge of each follower (:class:`masenv.simulator.config.NominalAgent`), the
observation
layout, its sampling period and the action scaling. It never receives a
:class:`masenv.simulator.config.Scenario` or an
:class:`masenv.simulator.config.AgentConfig`, so it
cannot read the true plant (delays, gains, backlash, drift). That is what makes the
comparison between the adaptive controllers, the baselines and learned policies
fair (style guide rule 32).

The compiled kernels take few, packed arguments: numba's dispatcher costs about
85 ns per array argument on the dev machine (and several microseconds for a tuple
or NamedTuple of arrays), a noticeable share of a 1 us control tick.
:class:`BlockLayout` names the blocks of such a packed float64 vector; a kernel
receives the block starts (in its int64 ``cfg``) and indexes the flat row,
``row[start + i]``: a numba array view would cost two atomic reference-count
updates each.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from masenv.simulator.config import NominalAgent, Scenario
from masenv.simulator.layout import ObsLayout
from masenv.simulator.types import FloatArray, IntArray

__all__ = [
    "BlockLayout",
    "ControlContext",
    "Controller",
    "PackedController",
    "check_finite",
    "check_nonneg",
    "check_positive",
    "float_tuple",
]


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlContext:
    """Everything a controller may know about the system it controls.

    Build it with :meth:`from_scenario`, which copies only the fields below and never
    the true plant (:class:`masenv.simulator.config.AgentConfig`).

    Parameters
    ----------
    nominal : tuple of NominalAgent
        Designer's knowledge of each follower j: kind, order n_j, identified channel
        gain :math:`\\hat b_j` (b_{j,0} times the actuator slope) and identified
        actuator parameters.
    layout : ObsLayout
        Index map of the per-agent observation vector.
    dt : float
        Controller period (s): the environment step ``scenario.sim.env_dt``.
    u_max : float
        Command saturation; ``action[..., 0] = u / u_max``.
    message_dim : int
        Length of the message each agent broadcasts with its action.
    message_scale : float
        ``action[..., 1:] = message / message_scale``.
    """

    nominal: tuple[NominalAgent, ...]
    layout: ObsLayout
    dt: float
    u_max: float
    message_dim: int
    message_scale: float

    def __post_init__(self) -> None:
        o = "ControlContext"
        object.__setattr__(self, "nominal", tuple(self.nominal))
        if not self.nominal:
            raise ValueError(f"{o}.nominal: needs at least one follower")
        for nom in self.nominal:
            if not isinstance(nom, NominalAgent):
                raise TypeError(f"{o}.nominal: expected NominalAgent, got {type(nom)}")
        if not isinstance(self.layout, ObsLayout):
            raise TypeError(f"{o}.layout: expected ObsLayout")
        check_positive(o, "dt", self.dt)
        check_positive(o, "u_max", self.u_max)
        check_positive(o, "message_scale", self.message_scale)
        if not isinstance(self.message_dim, int) or self.message_dim < 0:
            raise ValueError(f"{o}.message_dim: must be an int >= 0")
        if self.message_dim != self.layout.message_dim:
            raise ValueError(
                f"{o}.message_dim: {self.message_dim} != layout.message_dim "
                f"{self.layout.message_dim}"
            )

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ControlContext:
        """Copy the designer-visible fields of ``scenario`` (never its plant)."""
        return cls(
            nominal=scenario.nominal,
            layout=ObsLayout.for_scenario(scenario),
            dt=scenario.sim.env_dt,
            u_max=scenario.sim.u_max,
            message_dim=scenario.comm.message_dim,
            message_scale=scenario.comm.message_scale,
        )

    @property
    def num_agents(self) -> int:
        """Number of followers N."""
        return len(self.nominal)

    @property
    def orders(self) -> tuple[int, ...]:
        """Order n_j of every follower."""
        return tuple(nom.order for nom in self.nominal)

    @property
    def max_order(self) -> int:
        """Largest order: the padded state dimension of the controllers."""
        return max(self.orders)

    @property
    def action_dim(self) -> int:
        """Action length per agent: command plus message."""
        return 1 + self.message_dim


@runtime_checkable
class Controller(Protocol):
    """A batched scripted policy on the environment's observations.

    ``act`` maps observations of shape (B, N, obs_dim) to actions of shape
    (B, N, 1 + message_dim) in [-1, 1]: the command :math:`u_j / u_{max}` (clipped)
    followed by the message divided by ``message_scale`` (clipped). ``act`` must be
    called once per controller period ``ctx.dt``, for all envs in lockstep.
    """

    name: str

    def reset(self, num_envs: int) -> None:
        """Reset every internal state for a batch of ``num_envs`` environments."""
        ...

    def act(self, obs: npt.NDArray[np.floating]) -> FloatArray:
        """Compute the actions of every agent of every env for one tick."""
        ...


# --------------------------------------------------------------- packed state
@dataclass(frozen=True, slots=True)
class BlockLayout:
    """Named contiguous blocks of a packed float64 vector.

    Parameters
    ----------
    names : tuple of str
        Block names, in order; the kernels refer to block ``names[i]`` by the integer
        id ``i``.
    sizes : tuple of int
        Length of every block (>= 0).

    Examples
    --------
    >>> lay = BlockLayout(("x_hat", "q_hat"), (3, 1))
    >>> lay.size, lay.slice("q_hat")
    (4, slice(3, 4, None))
    >>> lay.table().tolist()
    [[0, 3], [3, 4]]
    """

    names: tuple[str, ...]
    sizes: tuple[int, ...]

    def __post_init__(self) -> None:
        if len(self.names) != len(self.sizes):
            raise ValueError("BlockLayout.sizes: one size per name")
        if len(set(self.names)) != len(self.names):
            raise ValueError("BlockLayout.names: names must be unique")
        if any(s < 0 for s in self.sizes):
            raise ValueError("BlockLayout.sizes: sizes must be >= 0")

    @property
    def size(self) -> int:
        """Total length of the packed vector."""
        return int(sum(self.sizes))

    def table(self) -> IntArray:
        """``(n_blocks, 2)`` int64 table of [start, stop) offsets."""
        stops = np.cumsum(np.asarray(self.sizes, dtype=np.int64))
        starts = stops - np.asarray(self.sizes, dtype=np.int64)
        return np.stack([starts, stops], axis=1).astype(np.int64)

    def slice(self, name: str) -> slice:
        """Slice of block ``name`` in the packed vector."""
        i = self.names.index(name)
        start = int(sum(self.sizes[:i]))
        return slice(start, start + self.sizes[i])


#: Signature of a packed controller kernel: (obs, out, state, ticks, par, cfg).
Kernel = Callable[..., None]


class PackedController:
    """Plumbing shared by the packed-kernel controllers (reset, act, views).

    A subclass builds, once, the per-agent parameter rows ``par`` (N, P), the int64
    configuration ``cfg``, the initial per-agent state ``initial`` (N, S) with its
    :class:`BlockLayout`, and passes its numba kernel
    ``kernel(obs, out, state, ticks, par, cfg)``. ``act`` is then one shape check
    and one kernel call for the whole batch.

    Parameters
    ----------
    ctx : ControlContext
        What the controller may know.
    name : str
        Registry name.
    kernel : callable
        The compiled per-tick kernel.
    state_layout : BlockLayout
        Layout of one agent's packed state.
    initial : ndarray, shape (N, S)
        State of every agent right after a reset.
    par : ndarray, shape (N, P)
        Packed per-agent parameters.
    cfg : ndarray, int64
        Packed configuration (header and block tables).
    """

    def __init__(
        self,
        ctx: ControlContext,
        name: str,
        kernel: Kernel,
        state_layout: BlockLayout,
        initial: FloatArray,
        par: FloatArray,
        cfg: IntArray,
    ) -> None:
        self.ctx = ctx
        self.name = name
        self.state_layout = state_layout
        self.par = np.ascontiguousarray(par, dtype=np.float64)
        self.cfg = np.ascontiguousarray(cfg, dtype=np.int64)
        self._kernel = kernel
        self._initial = np.ascontiguousarray(initial, dtype=np.float64)
        self.state: FloatArray = np.zeros((0, ctx.num_agents, state_layout.size))
        self.ticks: IntArray = np.zeros(0, dtype=np.int64)
        self._obs_shape: tuple[int, ...] = (0, ctx.num_agents, ctx.layout.size)
        self._act_shape: tuple[int, ...] = (0, ctx.num_agents, ctx.action_dim)

    def reset(self, num_envs: int) -> None:
        """Allocate and initialise the state of ``num_envs`` environments."""
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.state = np.repeat(self._initial[None], num_envs, axis=0)
        self.ticks = np.zeros(num_envs, dtype=np.int64)
        n, o, a = self.ctx.num_agents, self.ctx.layout.size, self.ctx.action_dim
        self._obs_shape = (num_envs, n, o)
        self._act_shape = (num_envs, n, a)

    def reset_envs(self, envs: npt.ArrayLike) -> None:
        """Re-initialise the environments with indices ``envs`` (others continue)."""
        idx = np.asarray(envs, dtype=np.int64)
        self.state[idx] = self._initial
        self.ticks[idx] = 0

    def act(
        self, obs: npt.NDArray[np.floating], out: FloatArray | None = None
    ) -> FloatArray:
        """Actions (B, N, 1 + message_dim) in [-1, 1] for observations (B, N, obs).

        Parameters
        ----------
        obs : ndarray, shape (B, N, obs_dim)
            Observations of one tick (float32 or float64).
        out : ndarray, shape (B, N, 1 + message_dim), optional
            Preallocated float64 output (C-contiguous); a new array by default.
        """
        if obs.shape != self._obs_shape:
            raise ValueError(
                f"{self.name}: observations of shape {obs.shape}, expected "
                f"{self._obs_shape} (call reset(num_envs) first)"
            )
        if out is None:
            out = np.empty(self._act_shape)
        elif out.shape != self._act_shape or out.dtype != np.float64:
            raise ValueError(f"{self.name}: out must be float64 {self._act_shape}")
        self._kernel(obs, out, self.state, self.ticks, self.par, self.cfg)
        return out

    @property
    def kernel(self) -> Kernel:
        """The compiled per-tick kernel ``kernel(obs, out, state, ticks, par, cfg)``.

        Exposed so that a fused simulation loop can call it without Python in
        between (:meth:`masenv.simulator.core.BatchedCore.run_closed_loop`).
        """
        return self._kernel

    def view(self, name: str) -> FloatArray:
        """View (B, N, size) of state block ``name`` (writes go to the state)."""
        return self.state[:, :, self.state_layout.slice(name)]


# ---------------------------------------------------------------- validation
def check_finite(owner: str, name: str, value: float) -> None:
    """Raise ValueError naming ``owner.name`` unless ``value`` is a finite number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{owner}.{name}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{owner}.{name}: must be finite, got {value!r}")


def check_positive(owner: str, name: str, value: float) -> None:
    """Raise ValueError naming ``owner.name`` unless ``value`` > 0."""
    check_finite(owner, name, value)
    if value <= 0:
        raise ValueError(f"{owner}.{name}: must be > 0, got {value!r}")


def check_nonneg(owner: str, name: str, value: float) -> None:
    """Raise ValueError naming ``owner.name`` unless ``value`` >= 0."""
    check_finite(owner, name, value)
    if value < 0:
        raise ValueError(f"{owner}.{name}: must be >= 0, got {value!r}")


def float_tuple(owner: str, name: str, value: object) -> tuple[float, ...]:
    """``value`` as a tuple of floats; ValueError naming ``owner.name`` unless it is
    a sequence (not a string) of real numbers, each within the float range."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise ValueError(
            f"{owner}.{name}: expected a sequence of numbers, got {value!r}"
        )
    items = tuple(value)
    for v in items:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ValueError(
                f"{owner}.{name}: expected numbers, got {v!r} in {value!r}"
            )
    try:
        return tuple(float(v) for v in items)
    except OverflowError:
        raise ValueError(f"{owner}.{name}: a value beyond the float range") from None
