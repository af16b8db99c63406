"""Batched simulator: state buffers for B environments and their reset/step.

:class:`BatchedCore` owns the buffers of :mod:`masenv.simulator.arrays` for ``num_envs``
independent copies of one scenario. Environment b draws every random quantity from
its own :class:`numpy.random.Generator` (seeded per env), so env b of a batch is
bit-identical to a single environment with the same seed. There are no dicts and
no per-agent Python here: the PettingZoo, Gymnasium and SB3 views are thin layers
on top. The state is struct-of-arrays with the env axis last (what the compiled
loops need); the public properties (``x``, ``u``, ``w``, ...) are views with the
env axis first.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from masenv.simulator import arrays as A
from masenv.simulator import kernels as K
from masenv.simulator.compile import Compiled, compile_scenario
from masenv.simulator.config import Scenario
from masenv.simulator.history import LAG_SNAP, taps
from masenv.simulator.layout import ObsLayout
from masenv.simulator.types import BoolArray, FloatArray, IntArray
from masenv.simulator.validation import (
    check_action_array,
    check_int,
    check_seeds,
    clip_actions,
)

__all__ = ["LAG_SNAP", "BatchedCore"]


class BatchedCore:
    """``num_envs`` copies of a scenario advanced together by compiled kernels.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (see :mod:`masenv.scenarios`).
    num_envs : int
        Batch size B.
    threads : int, optional
        Spread the chunks of envs of :meth:`step` over this many numba threads
        (``prange``). Results are bit-identical for any value; default 1 (serial).
        Worth it only for large batches (B >= 256): thread start-up costs ~10 us a
        step.

    Attributes
    ----------
    obs : ndarray, shape (B, N, obs_dim), float32
        Last observations (a fresh copy is returned by :meth:`step`).
    """

    def __init__(self, scenario: Scenario, num_envs: int = 1, threads: int = 1) -> None:
        num_envs = check_int(num_envs, "num_envs", 1)
        threads = check_int(threads, "threads", 1)
        self.threads = threads
        self.scenario = scenario
        self.num_envs = num_envs
        self.layout = ObsLayout.for_scenario(scenario)
        self.p: Compiled = compile_scenario(scenario)
        p = self.p
        b, n_agents, n_max = num_envs, p.n_agents, p.n_max
        md = scenario.comm.message_dim
        n_edges = p.edge_i.shape[0]
        n_comp = p.fixed_dist.shape[0]
        per_env = int(p.arrays["i_scal"][A.I_LAGS_PER_ENV])
        chunk = int(p.arrays["i_scal"][A.I_CHUNK])
        width = min(chunk, b)
        n_chunks = -(-b // width)
        d_env = p.n_delayed if per_env else 0
        state: dict[str, np.ndarray] = {
            "x": np.zeros((n_agents, n_max, b)),
            "hx": np.zeros((n_chunks, p.ring, p.n_delayed, width)),
            "hd0": np.zeros((n_chunks, p.ring, p.n_delayed, width)),
            "hd1": np.zeros((n_chunks, p.ring, p.n_delayed, width)),
            "ag": np.zeros((K.AG_SIZE, n_agents, b)),
            "piz": np.zeros((n_agents, p.arrays["pi_w"].shape[1], b)),
            "msg": np.zeros((n_agents, md, b)),
            "d_amp": np.zeros((n_comp, b)),
            "d_om": np.zeros((n_comp, b)),
            "d_ph": np.zeros((n_comp, b)),
            "tap_w": np.zeros((d_env, 3, 4, b)),
            "send": np.zeros((b, p.ring_comm, n_agents, 1 + md)),
            "edge": np.zeros((b, n_edges, K.ED_SIZE)),
            "arrive": np.zeros((b, n_edges, p.arrive_slots)),
            "recv": np.zeros((b, n_edges, 1 + md)),
            "scratch": np.zeros((n_chunks, p.scratch_rows(), width)),
            "ev": np.zeros((K.EV_SIZE, b), dtype=np.int64),
            "tap_o": np.zeros((d_env, 3, b), dtype=np.int64),
        }
        self.buffers = A.pack({**p.arrays, **state})
        self._bind_views()
        self._width = width
        self.obs = np.zeros((b, n_agents, self.layout.size), dtype=np.float32)
        self._w0 = np.array([a.actuator.w0 for a in scenario.agents])
        self._lags = np.zeros((b, p.n_delayed))
        self.rew = np.zeros((b, n_agents))
        # global plant tick; starts past one ring so history slots are >= 0
        self.tick = max(p.ring, p.ring_comm)
        self.generators: list[np.random.Generator | None] = [None] * b
        self._needs_reset = np.ones(b, dtype=bool)
        # how many envs were never reset (a Python int: the step's check is a
        # truth test, not a numpy reduction)
        self._unreset = b

    # views into the buffers: rebuilt after unpickling, since pickle (and deepcopy,
    # which SuperSuit's vector wrappers apply to the env) copies a view as an
    # independent array that the kernels would never write again
    _VIEWS = ("_x", "_ag", "_ev", "_div", "_hx", "_hd0", "_hd1", "_views")

    def _bind_views(self) -> None:
        bufs = self.buffers
        self._x = A.view(bufs, "x")
        self._ag = A.view(bufs, "ag")
        self._ev = A.view(bufs, "ev")
        self._div = self._ev[K.EV_DIVERGED]
        self._hx = A.view(bufs, "hx")
        self._hd0 = A.view(bufs, "hd0")
        self._hd1 = A.view(bufs, "hd1")
        self._views = {name: A.view(bufs, name) for name, _ in A.FIELDS}

    def __getstate__(self) -> dict[str, Any]:
        """Pickle the buffers, not the views into them."""
        state = self.__dict__.copy()
        for name in self._VIEWS:
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore, then point the views at the restored buffers."""
        self.__dict__.update(state)
        self._bind_views()

    # ------------------------------------------------------------------ properties
    @property
    def n_agents(self) -> int:
        """Number of followers N."""
        return self.p.n_agents

    @property
    def action_dim(self) -> int:
        """Action length per agent: command plus message."""
        return 1 + self.scenario.comm.message_dim

    @property
    def max_steps(self) -> int:
        """The scenario horizon in env steps."""
        return self.scenario.sim.max_steps

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Finite bounds of every per-agent observation entry (:class:`ObsLayout`)."""
        return self.layout.bounds(self.scenario)

    @property
    def x(self) -> FloatArray:
        """True plant states (B, N, n), padded beyond each order with zeros (view)."""
        return self._x.transpose(2, 0, 1)

    @property
    def t(self) -> FloatArray:
        """Simulated time of every env (s)."""
        return np.asarray(self._ev[K.EV_STEP] * self.scenario.sim.dt, dtype=np.float64)

    @property
    def diverged(self) -> BoolArray:
        """Envs whose state left the bound or became non-finite."""
        return self._div != 0

    @property
    def u(self) -> FloatArray:
        """Commands held over the last env step (B, N), physical units (view)."""
        return self._ag[K.AG_U].T

    @property
    def w(self) -> FloatArray:
        """Actuator outputs w(u) (B, N) (view)."""
        return self._ag[K.AG_W].T

    @property
    def y_meas(self) -> FloatArray:
        """Measured outputs (B, N) (view)."""
        return self._ag[K.AG_YMEAS].T

    def env_signals(self, b: int) -> tuple[FloatArray, list[float], list[float]]:
        """True states, commands and actuator outputs of env ``b`` in one read.

        Returns
        -------
        x : ndarray, shape (N, n_max)
            A fresh copy of the padded true states.
        u, w : list of float
            Commands held over the last env step and actuator outputs (N each).
        """
        w, u = self._ag[K.AG_W : K.AG_U + 1, :, b].tolist()
        return self._x[:, :, b].copy(), u, w

    @property
    def ag(self) -> FloatArray:
        """Per-agent signals (B, N, AG), columns ``K.AG_*`` (view)."""
        return self._ag.transpose(2, 1, 0)

    @property
    def ev(self) -> IntArray:
        """Per-env integers (B, EV), columns ``K.EV_*`` (view)."""
        return self._ev.T

    @property
    def hist(self) -> FloatArray:
        """State history of the delayed states (H, D, B), slot = tick % H (a copy;
        the buffer itself is chunk-major, see :mod:`masenv.simulator.arrays`)."""
        return self._env_major(self._hx)

    def _env_major(self, block: FloatArray) -> FloatArray:
        n_chunks, h, d, width = block.shape
        flat = block.transpose(1, 2, 0, 3).reshape(h, d, n_chunks * width)
        return flat[:, :, : self.num_envs]

    @property
    def recv(self) -> FloatArray:
        """Packet held by each receiver (B, E, 1 + message_dim) (view)."""
        return self._views["recv"]

    @property
    def link_age(self) -> FloatArray:
        """Age (s) of the information each link delivers (B, E) (view)."""
        return self._views["edge"][:, :, K.ED_AGE]

    @property
    def link_delay(self) -> FloatArray:
        """Current drawn delay (s) of each link (B, E) (view; uniform/markov models).

        The age of what a link delivers (:attr:`link_age`) equals it except while
        the delivered stream catches up after a step up of the delay, when the
        newest sample is held and the age is smaller.
        """
        return self._views["edge"][:, :, K.ED_DELAY]

    @property
    def lags(self) -> FloatArray:
        """Realised delays of every env in plant steps (B, D), per delayed state.

        The delayed states are ``p.d_agent``/``p.d_state``; the lags are those of
        the last reset (constant over an episode).
        """
        return self._lags

    def reference(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Leader y_r, dy_r/dt and d2y_r/dt2 at every env's time."""
        from masenv.simulator.leader import reference

        return reference(self.scenario.leader, self.t)

    # ------------------------------------------------------------------- reset/step
    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs ``envs`` (default all) and return a copy of all observations.

        Every seed and index is checked before any env changes: a rejected call
        leaves the core as it was.

        Parameters
        ----------
        seeds : sequence of int or None, optional
            One seed per reset env (ints >= 0: Python or numpy integers, 0-d integer
            arrays). ``None`` (or a None entry) continues that env's random stream,
            creating it from OS entropy on first use.
        envs : sequence of int, optional
            Indices of the envs to reset, each in ``[0, num_envs)``.
        """
        if envs is None:
            idx = list(range(self.num_envs))
        else:
            if isinstance(envs, (str, bytes)) or not hasattr(envs, "__len__"):
                raise TypeError("envs: expected a sequence of env indices")
            idx = [
                check_int(e, f"envs[{k}]", 0, self.num_envs - 1)
                for k, e in enumerate(envs)
            ]
        checked = [None] * len(idx) if seeds is None else check_seeds(seeds)
        if len(checked) != len(idx):
            raise ValueError(f"seeds: got {len(checked)} seeds for {len(idx)} envs")
        for b, seed in zip(idx, checked, strict=True):
            if seed is not None or self.generators[b] is None:
                self.generators[b] = np.random.default_rng(seed)
            gen = self.generators[b]
            assert gen is not None
            self._reset_env(b, gen)
        return self.obs.copy()

    def _reset_env(self, b: int, gen: np.random.Generator) -> None:
        p, scn = self.p, self.scenario
        sim = scn.sim
        v = self._views
        # draws in a fixed order: key, band noise, initial state, delays, noise
        key = gen.integers(0, 2**64, dtype=np.uint64)
        fixed = p.band_idx < 0
        v["d_amp"][fixed, b] = p.fixed_dist[fixed, 0]
        v["d_om"][fixed, b] = p.fixed_dist[fixed, 1]
        v["d_ph"][fixed, b] = p.fixed_dist[fixed, 2]
        for band, (std, fmax, k) in enumerate(
            zip(p.band_std, p.band_fmax, p.band_k, strict=True)
        ):
            pos = np.flatnonzero(p.band_idx == band)
            v["d_amp"][pos, b] = std * np.sqrt(2.0 / k)
            v["d_om"][pos, b] = gen.uniform(0.0, fmax, size=len(pos))
            v["d_ph"][pos, b] = gen.uniform(0.0, 2 * np.pi, size=len(pos))
        order = p.arrays["order"]
        mask = np.arange(p.n_max)[None, :] < order[:, None]
        x0 = p.x0 + sim.x0_std * gen.standard_normal(p.x0.shape) * mask
        spread = 1.0 + sim.delay_spread * gen.uniform(-1.0, 1.0, size=p.delays.shape)
        delays = np.clip(p.delays * spread, 0.0, sim.state_delay_max) * mask
        y_noise = sim.noise_std * gen.standard_normal(p.n_agents)

        self._x[:, :, b] = x0
        lags = delays[p.d_agent, p.d_state] / sim.dt
        self._lags[b] = lags
        if v["tap_o"].shape[0]:
            offs, wts = taps(lags, sim.dt)
            v["tap_o"][:, :, b] = offs
            v["tap_w"][:, :, :, b] = wts
        # constant initial history x(s) = x(0), zero derivative, for s <= 0
        ch, lb = divmod(b, self._width)
        self._hx[ch, :, :, lb] = x0[p.d_agent, p.d_state][None, :]
        self._hd0[ch, :, :, lb] = 0.0
        self._hd1[ch, :, :, lb] = 0.0
        ag = self._ag
        ag[:, :, b] = 0.0
        ag[K.AG_W, :, b] = self._w0
        ag[K.AG_YMEAS, :, b] = x0[:, 0] + y_noise
        v["piz"][:, :, b] = 0.0
        v["msg"][:, :, b] = 0.0
        self._ev[:, b] = 0
        self._ev[K.EV_KEY, b] = np.int64(key.view(np.int64))
        v["send"][b] = 0.0
        v["send"][b, :, :, 0] = ag[K.AG_YMEAS, :, b][None]
        edge = v["edge"]
        edge[b] = 0.0
        edge[b, :, K.ED_NEXT] = self.tick
        # the jitter model holds the packet sent at reset; the interpolating models
        # have delivered nothing newer than the (constant) history yet
        jitter = self.scenario.comm.model == "jitter"
        edge[b, :, K.ED_RECV_TICK] = self.tick if jitter else -np.inf
        v["arrive"][b] = -np.inf
        v["recv"][b] = 0.0
        v["recv"][b, :, 0] = ag[K.AG_YMEAS, p.edge_i[:, 1], b]
        bufs = self.buffers
        K.observe_env(bufs.pf, bufs.pi, bufs.sf, bufs.si, b, self.obs)
        self.rew[b] = 0.0
        if self._needs_reset[b]:
            self._needs_reset[b] = False
            self._unreset -= 1

    def run_closed_loop(
        self,
        controller: Any,
        n_steps: int,
        residual: FloatArray | None = None,
        record: bool = False,
    ) -> tuple[FloatArray, dict[str, FloatArray]]:
        """Run ``n_steps`` env steps with a packed compiled controller in the loop.

        The whole loop runs in one compiled call (the loop of
        :func:`masenv.simulator.kernels.closed_loop_for` for the controller's kernel),
        cached
        on disk, and is bit-identical to alternating ``controller.act(obs)`` and
        :meth:`step` from Python.

        Parameters
        ----------
        controller : PackedController
            A controller exposing ``kernel``, ``state``, ``ticks``, ``par`` and
            ``cfg`` (see :mod:`controllers.base`), reset for ``num_envs`` envs.
        n_steps : int
            Env steps to run.
        residual : ndarray, shape (B, N), optional
            Added to the command entry (normalised units) before clipping to
            [-1, 1], held over the ``n_steps`` steps (residual policies).
        record : bool
            Also return the true outputs, commands and actuator outputs of every
            step, arrays of shape (n_steps, B, N).

        Returns
        -------
        reward_sum : ndarray, shape (B, N)
            Sum of the per-step rewards.
        records : dict of str to ndarray
            ``{"y", "u", "w"}`` if ``record``, else empty.
        """
        if self._unreset:
            raise RuntimeError("BatchedCore.run_closed_loop called before reset")
        n_steps = check_int(n_steps, "n_steps", 0)
        b, n = self.num_envs, self.n_agents
        if controller.state.shape[0] != b:
            raise ValueError(
                f"controller was reset for {controller.state.shape[0]} envs, "
                f"the core has {b}"
            )
        if residual is None:
            res = np.zeros((b, n))
        else:
            res = np.ascontiguousarray(check_action_array(residual, (b, n), "residual"))
        rows = n_steps if record else 0
        rec = {k: np.zeros((rows, b, n)) for k in ("y", "u", "w")}
        rew_sum = np.zeros((b, n))
        actions = np.zeros((b, n, self.action_dim))
        bufs = self.buffers
        loop = K.closed_loop_for(controller.kernel, single=self._width == 1)
        self.tick = loop(
            n_steps,
            self.tick,
            bufs.pf,
            bufs.pi,
            bufs.sf,
            bufs.si,
            self.obs,
            self.rew,
            controller.state,
            controller.ticks,
            controller.par,
            controller.cfg,
            actions,
            res,
            rew_sum,
            rec["y"],
            rec["u"],
            rec["w"],
        )
        return rew_sum, (rec if record else {})

    def step(self, actions: Any) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Advance every env by one env step (``substeps`` plant steps).

        Parameters
        ----------
        actions : array_like, shape (B, N, 1 + message_dim)
            Normalised actions: real numbers (a TypeError names ``actions``
            otherwise), exactly this shape, finite (a ValueError names the env and
            agent of a NaN/inf); entries outside [-1, 1] are clipped, as in the env
            views. Nothing changes when the actions are rejected.

        Returns
        -------
        obs : ndarray, shape (B, N, obs_dim), float32
            Fresh copy of the observations.
        reward : ndarray, shape (B, N)
            Fresh copy of the per-agent rewards.
        diverged : ndarray, shape (B,)
            Envs that are (now or previously) diverged; they are frozen.
        """
        shape = (self.num_envs, self.n_agents, self.action_dim)
        arr = check_action_array(actions, shape)
        arr, _ = clip_actions(arr)
        return self.step_unchecked(np.ascontiguousarray(arr, dtype=np.float64))

    def step_unchecked(
        self, actions: FloatArray
    ) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """:meth:`step` without validation: the views' internal fast path.

        ``actions`` must already be float64, C-contiguous, of shape
        (B, N, 1 + message_dim), finite and inside [-1, 1] (the caller validated
        them with :mod:`masenv.simulator.validation`). Returns what :meth:`step`
        returns.
        """
        if self._unreset:
            raise RuntimeError("BatchedCore.step called before reset of every env")
        kernel = K.core_step_single if self._width == 1 else K.core_step
        if self.threads > 1 and self._width > 1:
            max_threads = int(getattr(numba.config, "NUMBA_NUM_THREADS", 1))
            numba.set_num_threads(min(self.threads, max_threads))
            kernel = K.core_step_parallel
        bufs = self.buffers
        self.tick = kernel(
            self.tick, bufs.pf, bufs.pi, bufs.sf, bufs.si, actions, self.obs, self.rew
        )
        return self.obs.copy(), self.rew.copy(), self._div != 0
