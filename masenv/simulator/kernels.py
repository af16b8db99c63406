r"""The compiled environment step: plant steps, measurement, packets, obs, reward.

One call of :func:`core_step` advances every env of a batch by one environment step
(``substeps`` plant steps of :func:`masenv.simulator.plant.plant_step`); all loops live
in
numba, the Python layer only moves arrays. The envs are processed in chunks of
:data:`masenv.simulator.compile.CHUNK` (the chunk's work rows stay in L1 across the
substeps); :func:`core_step_parallel` spreads the chunks over numba's threads
(``prange``). Envs are independent (own state, own random stream) and every
chunk computes each env the same way, so a batch, a single env and any thread count
give bit-identical results.

The kernels receive the four flat buffers of :mod:`masenv.simulator.arrays` (four arrays
to
unbox instead of thirty) and read named views of them. Module contents, by file:

* :mod:`masenv.simulator.vecmath`: vectorisable sin/cos/tanh;
* :mod:`masenv.simulator.history`: cubic Hermite continuous extension of the delayed
states;
* :mod:`masenv.simulator.plant`: actuators and the RK4 step of eq. (1) over a chunk;
* :mod:`masenv.simulator.comm`: random numbers, measurement, packet delivery;
* :mod:`masenv.simulator.observe`: observations and rewards.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit, prange

from masenv.simulator import arrays as A
from masenv.simulator.arrays import Params, State
from masenv.simulator.comm import (
    COMM_JITTER,
    COMM_MARKOV,
    COMM_NONE,
    COMM_UNIFORM,
    ED_AGE,
    ED_DELAY,
    ED_NEXT,
    ED_RECV_TICK,
    ED_SIZE,
    ED_STATE,
    communicate,
    measure,
    uniform01,
)
from masenv.simulator.observe import observe, reward
from masenv.simulator.plant import (
    ACT_BACKLASH,
    ACT_HYST,
    ACT_NONE,
    ACT_PI,
    AG_SIZE,
    AG_U,
    AG_UACT,
    AG_ULAST,
    AG_W,
    AG_YMEAS,
    EV_CTR,
    EV_DIVERGED,
    EV_KEY,
    EV_SIZE,
    EV_STEP,
    plant_step,
    plant_step_single,
)

__all__ = [
    "ACT_BACKLASH",
    "ACT_HYST",
    "ACT_NONE",
    "ACT_PI",
    "AG_SIZE",
    "AG_U",
    "AG_UACT",
    "AG_ULAST",
    "AG_W",
    "AG_YMEAS",
    "COMM_JITTER",
    "COMM_MARKOV",
    "COMM_NONE",
    "COMM_UNIFORM",
    "ED_AGE",
    "ED_DELAY",
    "ED_NEXT",
    "ED_RECV_TICK",
    "ED_SIZE",
    "ED_STATE",
    "EV_CTR",
    "EV_DIVERGED",
    "EV_KEY",
    "EV_SIZE",
    "EV_STEP",
    "Params",
    "State",
    "closed_loop_for",
    "core_step",
    "core_step_parallel",
    "core_step_single",
    "observe_env",
    "scan_actions",
    "uniform01",
]


#: Compile-time chunk width of a specialisation: 0 in the generic kernels (the
#: width is read from the scratch block), 1 in the single-env copies made by
#: :func:`_specialise`. numba freezes a global at compile time, so with 1 every
#: loop over the envs of a chunk has a known trip count of one and LLVM drops the
#: loop machinery (vector body, remainder, alias checks) the batched layout needs.
_FIXED_WIDTH = 0


def _chunk_step(
    pf: np.ndarray,
    pi: np.ndarray,
    sf: np.ndarray,
    si: np.ndarray,
    chunk: int,
    tick: int,
    actions: np.ndarray,
    obs: np.ndarray,
    rew: np.ndarray,
) -> None:
    """One env step of the envs of ``chunk``: hold the actions, ``substeps`` plant
    steps (measuring and delivering packets as the comm model needs), observe.

    Takes the flat buffers, not the NamedTuples: a call with a NamedTuple of ~70
    arrays passes ~500 scalars, while building the views here costs a few ns each.
    Everything below is inlined into this function.
    """
    P = A.params(pf, pi)
    S = A.state(sf, si, pi)
    if _FIXED_WIDTH == 1:
        b0 = chunk
        nc = 1
    else:
        width = S.scratch.shape[2]
        b0 = chunk * width
        nc = min(width, S.x.shape[2] - b0)
    W = S.scratch[chunk]
    ag = S.ag
    umax = P.u_max
    md = P.message_dim
    live = 0
    for b in range(b0, b0 + nc):
        if S.ev[EV_DIVERGED, b] != 0:
            continue
        live += 1
        for j in range(P.n_agents):
            ag[AG_ULAST, j, b] = ag[AG_U, j, b]
            ag[AG_U, j, b] = actions[b, j, 0] * umax
            for m in range(md):
                S.msg[j, m, b] = actions[b, j, 1 + m]
    if live == 0:
        return  # every env of the chunk is frozen
    n_sub = P.substeps
    every_step = P.comm != COMM_NONE
    for s in range(n_sub):
        plant_step(P, S, W, tick + s, b0, nc)
        if every_step or s == n_sub - 1:
            for b in range(b0, b0 + nc):
                if S.ev[EV_DIVERGED, b] == 0:
                    measure(P, S, b)
                    communicate(P, S, b, tick + s + 1)
    for b in range(b0, b0 + nc):
        observe(P, S, b, obs)
        reward(P, S, b, rew)


def _core_step(
    tick: int,
    pf: np.ndarray,
    pi: np.ndarray,
    sf: np.ndarray,
    si: np.ndarray,
    actions: np.ndarray,
    obs: np.ndarray,
    rew: np.ndarray,
) -> int:
    """One environment step for every env; returns the new global tick.

    ``actions`` (B, N, 1 + m), float64 in [-1, 1]: command fraction of u_max, then
    the message. Diverged envs are frozen (their state stays at the last finite
    values, their observations and rewards are those of the divergence step).
    """
    # the parfor body gets the flat buffers, not the NamedTuples (numba's gufunc
    # builder cannot name NamedTuple types)
    n_chunks = pi[A.K_SCRATCH * A.DIR_COLS + 2]
    for c in prange(n_chunks):
        _chunk_step(pf, pi, sf, si, c, tick, actions, obs, rew)
    return tick + pi[pi[A.K_I_SCAL * A.DIR_COLS] + A.I_SUB]


def _specialise(func: Callable[..., Any], name: str, **bindings: Any) -> Any:
    """A copy of ``func`` named ``name`` whose globals are this module's, with
    ``bindings`` replacing some of them.

    numba reads a function's globals as compile-time constants, so each copy is its
    own specialisation; the new name gives it its own numba cache entries.
    """
    scope = dict(globals())
    scope.update(bindings)
    copy = types.FunctionType(func.__code__.replace(co_name=name), scope, name)
    copy.__qualname__ = name
    copy.__doc__ = func.__doc__
    return copy


_chunk_step_py = _chunk_step
#: The step body of one chunk, any chunk width.
_chunk_step = njit(cache=True, error_model="numpy")(_chunk_step_py)
#: The same for a single env (chunk width 1 known at compile time).
_chunk_step_single = njit(cache=True, error_model="numpy")(
    _specialise(
        _chunk_step_py,
        "_chunk_step_single",
        _FIXED_WIDTH=1,
        plant_step=plant_step_single,
    )
)
#: Serial env step (``prange`` runs as ``range`` without ``parallel=True``).
core_step = njit(cache=True, error_model="numpy")(_core_step)
#: The serial env step of a single env (a core of ``num_envs=1``): the same
#: arithmetic in the same order, bit-identical, without the chunk loop machinery.
core_step_single = njit(cache=True, error_model="numpy")(
    _specialise(_core_step, "_core_step_single", _chunk_step=_chunk_step_single)
)
#: The same with the chunks spread over numba's threads (a renamed copy, so that
#: its numba cache entries do not collide with the serial ones).
core_step_parallel = njit(cache=True, parallel=True, error_model="numpy")(
    _specialise(_core_step, "_core_step_parallel")
)


@njit(cache=True, error_model="numpy")
def observe_env(
    pf: np.ndarray,
    pi: np.ndarray,
    sf: np.ndarray,
    si: np.ndarray,
    b: int,
    obs: np.ndarray,
) -> None:
    """Observations of env ``b`` from its current state (used at reset)."""
    P = A.params(pf, pi)
    S = A.state(sf, si, pi)
    observe(P, S, b, obs)


def _closed_loop(
    n_steps: int,
    tick: int,
    pf: np.ndarray,
    pi: np.ndarray,
    sf: np.ndarray,
    si: np.ndarray,
    obs: np.ndarray,
    rew: np.ndarray,
    c_state: np.ndarray,
    c_ticks: np.ndarray,
    c_par: np.ndarray,
    c_cfg: np.ndarray,
    actions: np.ndarray,
    residual: np.ndarray,
    rew_sum: np.ndarray,
    rec_y: np.ndarray,
    rec_u: np.ndarray,
    rec_w: np.ndarray,
) -> int:
    """Template of the fused loop; :func:`closed_loop_for` binds ``_kernel``."""
    record = rec_y.shape[0] >= n_steps
    P = A.params(pf, pi)
    S = A.state(sf, si, pi)
    n_agents = P.n_agents
    n_chunks = S.scratch.shape[0]
    for k in range(n_steps):
        _kernel(obs, actions, c_state, c_ticks, c_par, c_cfg)
        for b in range(actions.shape[0]):
            for j in range(n_agents):
                a = actions[b, j, 0] + residual[b, j]
                actions[b, j, 0] = min(max(a, -1.0), 1.0) if math.isfinite(a) else 0.0
                for m in range(1, actions.shape[2]):
                    v = actions[b, j, m]
                    ok = math.isfinite(v)
                    actions[b, j, m] = min(max(v, -1.0), 1.0) if ok else 0.0
        for c in range(n_chunks):
            _chunk_step(pf, pi, sf, si, c, tick, actions, obs, rew)
        tick += P.substeps
        for b in range(rew.shape[0]):
            for j in range(n_agents):
                rew_sum[b, j] += rew[b, j]
                if record:
                    rec_y[k, b, j] = S.x[j, 0, b]
                    rec_u[k, b, j] = S.ag[AG_U, j, b]
                    rec_w[k, b, j] = S.ag[AG_W, j, b]
    return tick


def _no_kernel(*args: object) -> None:
    """Placeholder of ``_kernel`` in the module namespace (never compiled)."""
    raise RuntimeError("closed-loop template called without a controller kernel")


#: The controller kernel the template calls; rebound in each specialisation's globals.
_kernel: Callable[..., None] = _no_kernel
#: Specialisations built so far, by the kernel's module and qualified name and
#: whether the loop is the single-env one.
_LOOPS: dict[tuple[str, str, bool], Any] = {}


def closed_loop_for(kernel: Any, single: bool = False) -> Any:
    """The fused closed loop compiled for controller ``kernel`` (one per kernel).

    ``loop(n_steps, tick, pf, pi, sf, si, obs, rew, c_state, c_ticks, c_par, c_cfg,
    actions, residual, rew_sum, rec_y, rec_u, rec_w) -> tick`` runs ``n_steps`` env
    steps with the compiled controller in the loop. Each step: ``kernel(obs,
    actions, c_state, c_ticks, c_par, c_cfg)`` maps the current observations
    ``obs`` (float32, exactly what an agent observes) to ``actions``; ``residual``
    (B, N) is added to the command entry and clipped to [-1, 1] (all zeros: the
    controller alone, exactly); then one :func:`core_step`. Rewards are summed into
    ``rew_sum``; if ``rec_y`` has ``n_steps`` rows, true outputs, commands and
    actuator outputs are recorded. Equivalent, bit for bit, to calling the
    controller and :func:`core_step` from Python in turn, without the per-step
    dispatch cost. Actions that are not finite (a controller fault) are replaced by
    0 for that agent.

    The controller is a global of the specialisation, not an argument: numba can
    then cache the loop on disk (a dispatcher argument's type cannot be restored
    from the cache index in a new process). Each specialisation is a renamed copy of
    the template whose ``_kernel`` is the controller, so its cache entries are its
    own.

    Parameters
    ----------
    kernel : numba dispatcher
        A module-level ``@njit`` function ``kernel(obs, out, state, ticks, par,
        cfg)`` (see :class:`controllers.base.PackedController`).
    single : bool
        The loop of a core of one env (it steps with the width-1 chunk body of
        :data:`core_step_single`; bit-identical, and only valid for one env).

    Returns
    -------
    numba dispatcher
        The cached, compiled loop.

    Raises
    ------
    TypeError
        If ``kernel`` is not a numba dispatcher of a named module-level function.
    """
    py_func = getattr(kernel, "py_func", None)
    module = getattr(py_func, "__module__", None)
    qualname = getattr(py_func, "__qualname__", None)
    if not callable(kernel) or module is None or qualname is None:
        raise TypeError(
            f"closed_loop_for: kernel must be a numba dispatcher, got {kernel!r}"
        )
    if "<locals>" in qualname:
        raise TypeError(
            f"closed_loop_for: kernel {qualname!r} must be a module-level function"
        )
    if not isinstance(single, bool):
        raise TypeError(f"closed_loop_for: single must be a bool, got {single!r}")
    key = (module, qualname, single)
    loop = _LOOPS.get(key)
    if loop is None:
        name = "closed_loop__" + f"{module}__{qualname}".replace(".", "_")
        bindings: dict[str, Any] = {"_kernel": kernel}
        if single:
            name += "__single"
            bindings["_chunk_step"] = _chunk_step_single
        func = _specialise(_closed_loop, name, **bindings)
        func.__doc__ = closed_loop_for.__doc__
        loop = njit(cache=True, error_model="numpy")(func)
        _LOOPS[key] = loop
    return loop


@njit(cache=True)
def scan_actions(actions: np.ndarray, clipped: np.ndarray) -> int:
    """Clip ``actions`` (N, A) to [-1, 1] in place, flag clipped rows.

    Returns the index of the first row holding NaN/inf (and changes nothing in that
    case), or -1 when every entry is finite.
    """
    n, a = actions.shape
    for j in range(n):
        for m in range(a):
            if not math.isfinite(actions[j, m]):
                return j
    for j in range(n):
        c = False
        for m in range(a):
            v = actions[j, m]
            if v > 1.0:
                actions[j, m] = 1.0
                c = True
            elif v < -1.0:
                actions[j, m] = -1.0
                c = True
        clipped[j] = c
    return -1
