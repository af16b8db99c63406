"""Batched simulator: state arrays for B environments and their reset/step.

:class:`BatchedCore` owns the arrays of :mod:`masenv.kernels` for ``num_envs``
independent copies of one scenario. Environment b draws every random quantity from
its own :class:`numpy.random.Generator` (seeded per env), so env b of a batch is
bit-identical to a single environment with the same seed. There are no dicts and
no per-agent Python here: the PettingZoo, Gymnasium and SB3 views are thin layers
on top.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from masenv import kernels as K
from masenv.compile import Compiled, compile_scenario
from masenv.config import Scenario
from masenv.obs import ObsLayout
from masenv.types import BoolArray, FloatArray

__all__ = ["LAG_SNAP", "BatchedCore"]

#: Lags (in plant steps) closer than this to an integer are treated as integers.
LAG_SNAP = 1e-9


class BatchedCore:
    """``num_envs`` copies of a scenario advanced together by compiled kernels.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (see :mod:`masenv.scenarios`).
    num_envs : int
        Batch size B.
    threads : int, optional
        Spread the envs of :meth:`step` over this many numba threads (``prange``).
        Results are bit-identical for any value; default 1 (serial). Worth it
        only for large batches (B >= 256): thread start-up costs ~10 us a step.

    Attributes
    ----------
    x : ndarray, shape (B, N, n)
        True plant states (padded beyond each agent's order with zeros).
    obs : ndarray, shape (B, N, obs_dim), float32
        Last observations (a fresh copy is returned by :meth:`step`).
    """

    def __init__(self, scenario: Scenario, num_envs: int = 1, threads: int = 1) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be an int >= 1, got {threads!r}")
        self.threads = threads
        self.scenario = scenario
        self.num_envs = num_envs
        self.layout = ObsLayout.for_scenario(scenario)
        self.p: Compiled = compile_scenario(scenario)
        p = self.p
        b, n_agents, n_max = num_envs, p.n_agents, p.n_max
        ring, ring_c = int(p.si[K.SI_H]), int(p.si[K.SI_HC])
        md = scenario.comm.message_dim
        n_edges = p.edge_i.shape[0]
        self.x = np.zeros((b, n_agents, n_max))
        self.hist = np.zeros((b, ring, n_agents, n_max))
        self.ag = np.zeros((b, n_agents, K.AG_SIZE))
        self.dly = np.zeros((b, n_agents, n_max))
        self.piz = np.zeros((b, n_agents, p.api.shape[1]))
        self.msg = np.zeros((b, n_agents, md))
        self.ev = np.zeros((b, K.EV_SIZE), dtype=np.int64)
        self.key = np.zeros(b, dtype=np.uint64)
        self.dist = np.zeros((b, p.dist_idx.shape[0], 3))
        self.send = np.zeros((b, ring_c, n_agents, 1 + md))
        self.edge = np.zeros((b, n_edges, K.ED_SIZE))
        self.arrive = np.zeros((b, n_edges, ring_c))
        self.recv = np.zeros((b, n_edges, 1 + md))
        self.obs = np.zeros((b, n_agents, self.layout.size), dtype=np.float32)
        self.rew = np.zeros((b, n_agents))
        self.tick = ring  # global plant tick; starts past one ring so slots are >= 0
        # every kernel argument after (tick, n_sub), in kernel order; the arrays are
        # only ever modified in place, so the tuple stays valid
        self._arrays = (
            *(p.sp, p.si, p.ap, p.ai, p.api, p.tf, p.ti, p.ptr, p.dist_idx),
            *(p.nb_i, p.nb_w, p.edge_i, p.lc, p.mk),
            *(self.x, self.hist, self.ag, self.dly, self.piz, self.msg, self.ev),
            *(self.key, self.dist, self.send, self.edge, self.arrive, self.recv),
        )
        self.generators: list[np.random.Generator | None] = [None] * b
        self._needs_reset = np.ones(b, dtype=bool)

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
    def t(self) -> FloatArray:
        """Simulated time of every env (s)."""
        return np.asarray(
            self.ev[:, K.EV_STEP] * self.scenario.sim.dt, dtype=np.float64
        )

    @property
    def diverged(self) -> BoolArray:
        """Envs whose state left the bound or became non-finite."""
        return self.ev[:, K.EV_DIVERGED] != 0

    @property
    def u(self) -> FloatArray:
        """Commands held over the last env step (B, N), physical units."""
        return self.ag[:, :, K.AG_U]

    @property
    def w(self) -> FloatArray:
        """Actuator outputs w(u) (B, N)."""
        return self.ag[:, :, K.AG_W]

    @property
    def y_meas(self) -> FloatArray:
        """Measured outputs (B, N)."""
        return self.ag[:, :, K.AG_YMEAS]

    @property
    def link_age(self) -> FloatArray:
        """Age (s) of the information each link delivers (B, E)."""
        return self.edge[:, :, K.ED_AGE]

    def reference(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Leader y_r, dy_r/dt and d2y_r/dt2 at every env's time."""
        from masenv.leader import reference

        return reference(self.scenario.leader, self.t)

    # ------------------------------------------------------------------- reset/step
    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs ``envs`` (default all) and return a copy of all observations.

        Parameters
        ----------
        seeds : sequence of int or None, optional
            One seed per reset env. ``None`` (or a None entry) continues that env's
            random stream, creating it from OS entropy on first use.
        envs : sequence of int, optional
            Indices of the envs to reset.
        """
        idx = list(range(self.num_envs)) if envs is None else [int(e) for e in envs]
        if seeds is None:
            seeds = [None] * len(idx)
        if len(seeds) != len(idx):
            raise ValueError(f"seeds: got {len(seeds)} seeds for {len(idx)} envs")
        for b, seed in zip(idx, seeds, strict=True):
            if not 0 <= b < self.num_envs:
                raise ValueError(f"envs: index {b} out of range [0, {self.num_envs})")
            if seed is not None or self.generators[b] is None:
                self.generators[b] = np.random.default_rng(seed)
            gen = self.generators[b]
            assert gen is not None
            self._reset_env(b, gen)
        return self.obs.copy()

    def _reset_env(self, b: int, gen: np.random.Generator) -> None:
        p, scn = self.p, self.scenario
        sim = scn.sim
        n_max = p.n_max
        # draws in a fixed order: key, band noise, initial state, delays, noise
        self.key[b] = gen.integers(0, 2**64, dtype=np.uint64)
        n_fixed = p.n_fixed
        fixed_pos = np.flatnonzero(p.band_idx < 0)
        self.dist[b, fixed_pos] = p.fixed_dist[:n_fixed]
        for band, (std, fmax, k) in enumerate(
            zip(p.band_std, p.band_fmax, p.band_k, strict=True)
        ):
            pos = np.flatnonzero(p.band_idx == band)
            self.dist[b, pos, 0] = std * np.sqrt(2.0 / k)
            self.dist[b, pos, 1] = gen.uniform(0.0, fmax, size=len(pos))
            self.dist[b, pos, 2] = gen.uniform(0.0, 2 * np.pi, size=len(pos))
        mask = np.arange(n_max)[None, :] < p.ai[:, K.AI_ORDER][:, None]
        x0 = p.x0 + sim.x0_std * gen.standard_normal(p.x0.shape) * mask
        spread = 1.0 + sim.delay_spread * gen.uniform(-1.0, 1.0, size=p.delays.shape)
        delays = np.clip(p.delays * spread, 0.0, sim.state_delay_max) * mask
        y_noise = sim.noise_std * gen.standard_normal(p.n_agents)

        self.x[b] = x0
        self.hist[b] = x0[None]
        lag = delays / sim.dt
        whole = np.rint(lag)
        # delays given in decimal seconds: snap lags within round-off of a whole
        # number of steps, so they are exact shifts of the ring buffer
        self.dly[b] = np.where(np.abs(lag - whole) < LAG_SNAP, whole, lag)
        self.ag[b] = 0.0
        self.ag[b, :, K.AG_W] = p.ap[:, K.AP_W0]
        self.ag[b, :, K.AG_YMEAS] = x0[:, 0] + y_noise
        self.piz[b] = 0.0
        self.msg[b] = 0.0
        self.ev[b] = 0
        self.send[b] = 0.0
        self.send[b, :, :, 0] = self.ag[b, :, K.AG_YMEAS][None]
        self.edge[b] = 0.0
        self.edge[b, :, K.ED_NEXT] = self.tick
        self.edge[b, :, K.ED_RECV_TICK] = self.tick
        self.arrive[b] = -np.inf
        self.recv[b] = 0.0
        self.recv[b, :, 0] = self.ag[b, p.edge_i[:, 1], K.AG_YMEAS]
        K.observe(
            b,
            p.sp,
            p.si,
            p.ap,
            p.ai,
            p.lc,
            p.nb_i,
            p.nb_w,
            self.ag,
            self.ev,
            self.recv,
            self.obs,
        )
        self.rew[b] = 0.0
        self._needs_reset[b] = False

    def run_closed_loop(
        self,
        controller: Any,
        n_steps: int,
        residual: FloatArray | None = None,
        record: bool = False,
    ) -> tuple[FloatArray, dict[str, FloatArray]]:
        """Run ``n_steps`` env steps with a packed compiled controller in the loop.

        The whole loop runs in one compiled call (:func:`masenv.kernels.closed_loop`)
        and is bit-identical to alternating ``controller.act(obs)`` and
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
        if self._needs_reset.any():
            raise RuntimeError("BatchedCore.run_closed_loop called before reset")
        b, n = self.num_envs, self.n_agents
        if controller.state.shape[0] != b:
            raise ValueError(
                f"controller was reset for {controller.state.shape[0]} envs, "
                f"the core has {b}"
            )
        res = np.zeros((b, n)) if residual is None else np.ascontiguousarray(residual)
        if res.shape != (b, n):
            raise ValueError(f"residual: expected shape ({b}, {n}), got {res.shape}")
        rows = n_steps if record else 0
        rec = {k: np.zeros((rows, b, n)) for k in ("y", "u", "w")}
        rew_sum = np.zeros((b, n))
        actions = np.zeros((b, n, self.action_dim))
        self.tick = K.closed_loop(
            controller.kernel,
            n_steps,
            self.tick,
            *self._arrays,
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

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Advance every env by one env step (``substeps`` plant steps).

        Parameters
        ----------
        actions : ndarray, shape (B, N, 1 + message_dim)
            Normalised actions in [-1, 1] (validated by the caller; float64).

        Returns
        -------
        obs : ndarray, shape (B, N, obs_dim), float32
            Fresh copy of the observations.
        reward : ndarray, shape (B, N)
            Fresh copy of the per-agent rewards.
        diverged : ndarray, shape (B,)
            Envs that are (now or previously) diverged; they are frozen.
        """
        if self._needs_reset.any():
            raise RuntimeError("BatchedCore.step called before reset of every env")
        acts = np.ascontiguousarray(actions, dtype=np.float64)
        kernel = K.core_step
        if self.threads > 1:
            max_threads = int(getattr(numba.config, "NUMBA_NUM_THREADS", 1))
            numba.set_num_threads(min(self.threads, max_threads))
            kernel = K.core_step_parallel
        self.tick = kernel(
            self.tick,
            self.scenario.sim.substeps,
            *self._arrays,
            acts,
            self.obs,
            self.rew,
        )
        return self.obs.copy(), self.rew.copy(), self.diverged
