"""Flat buffers of the compiled core and the named views the kernels read.

numba's dispatcher unboxes every array argument separately (~85 ns each on the dev
machine; a tuple or NamedTuple of 30 arrays costs several microseconds per call), so
the core hands its kernels four flat buffers: static parameters (float ``pf`` and
int ``pi``) and state (float ``sf`` and int ``si``). Every named array lives at an
offset of one of them; the directory of offsets and shapes is stored at the start
of ``pi``. Inside numba, :func:`params` and :func:`state` turn the buffers into the
NamedTuples :class:`Params` and :class:`State` of views, so the kernels read
``P.gain[j]`` and ``S.x[j, i, b]`` rather than packed columns, at no cost beyond a
few hundred nanoseconds per call.

The layout is struct-of-arrays with the env axis (B) last and contiguous, so the
loops over the envs of a chunk vectorise. Shapes (N agents, n = max order, D
delayed states, H history slots, M play operators, m message entries, C
disturbance components, E links, S neighbour slots, L leader components, K Markov
levels, T terms, R scratch rows, W chunk width):

==============  ================  ==========================================
field           shape             content
==============  ================  ==========================================
``x``           (N, n, B)         true plant state x_{j,i}
``hx``          (chunks, H, D, W) history of the delayed states, slot = tick % H
``hd0``         (chunks, H, D, W) right derivative at the slot's time (RK4 k1)
``hd1``         (chunks, H, D, W) left derivative at the next slot's time (k4)
``ag``          (AG, N, B)        per-agent signals, rows ``AG_*``
``piz``         (N, M, B)         Prandtl-Ishlinskii play states
``msg``         (N, m, B)         message each agent broadcasts
``d_amp``       (C, B)            disturbance amplitudes
``d_om``        (C, B)            disturbance angular frequencies
``d_ph``        (C, B)            disturbance phases
``tap_w``       (D, 3, 4, B)      per-env Hermite weights (``lags_per_env``)
``tap_o``       (D, 3, B)         per-env interval offsets (``lags_per_env``)
``ev``          (EV, B)           per-env integers, rows ``EV_*``
``send``        (B, Hc, N, 1+m)   broadcast ring (y_meas, message)
``edge``        (B, E, ED)        per-link delivery state, columns ``ED_*``
``arrive``      (B, E, Ha)        arrival tick of buffered packets (jitter)
``recv``        (B, E, 1+m)       packet currently held by each receiver
``scratch``     (chunks, R, W)    per-chunk work rows of the plant step
==============  ================  ==========================================

The history is chunk-major: each chunk of W envs owns one contiguous block
(H x D x W floats per array), so a chunk's history stays in L2 and its reads touch
a few pages instead of a 4 KiB page per (slot, state). Communication, observation
and reward are per-env scalar code, so their arrays keep the env axis first.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

__all__ = [
    "DIR_COLS",
    "FIELDS",
    "Buffers",
    "Params",
    "State",
    "pack",
    "params",
    "state",
    "view",
]

# ----------------------------------------------------------------- scalar slots
# pf[:PF_SCALARS] holds the float scalars, pi[dir end : + PI_SCALARS] the int ones
F_DT = 0
F_UMAX = 1
F_BOUND = 2
F_NOISE = 3
F_HORIZON = 4
F_OBSCLIP = 5
F_LC = 6
F_LU = 7
F_LDU = 8
F_RCLIP = 9
F_CDMIN = 10
F_CDMAX = 11
F_CJIT = 12
F_CDROP = 13
F_L_OFFSET = 14
F_L_T0 = 15
F_L_RISE = 16
F_L_SLOPE = 17
F_SCALARS = 18

I_N = 0
I_NMAX = 1
I_LEADER = 2
I_COMM = 3
I_MD = 4
I_HOLD = 5
I_NKINDS = 6
I_SUB = 7
I_LAGS_PER_ENV = 8
I_CHUNK = 9
I_SCALARS = 10

#: Every array field, in id order, with the buffer that holds it.
FIELDS: tuple[tuple[str, str], ...] = (
    # static float parameters
    ("f_scal", "pf"),
    ("gain", "pf"),
    ("bl_m", "pf"),
    ("bl_br", "pf"),
    ("bl_bl", "pf"),
    ("gap_drift", "pf"),
    ("gap_freq", "pf"),
    ("pi_p0", "pf"),
    ("pi_c", "pf"),
    ("pi_w", "pf"),
    ("pi_r", "pf"),
    ("h_alpha", "pf"),
    ("h_c", "pf"),
    ("h_b1", "pf"),
    ("pin", "pf"),
    ("t_coef", "pf"),
    ("u_tap_w", "pf"),
    ("nb_w", "pf"),
    ("l_amps", "pf"),
    ("l_freqs", "pf"),
    ("l_phases", "pf"),
    ("mk", "pf"),
    # static int parameters
    ("i_scal", "pi"),
    ("order", "pi"),
    ("act", "pi"),
    ("pi_n", "pi"),
    ("kind", "pi"),
    ("t_lo", "pi"),
    ("t_live", "pi"),
    ("t_eq", "pi"),
    ("t_k1", "pi"),
    ("t_s1", "pi"),
    ("t_d1", "pi"),
    ("t_k2", "pi"),
    ("t_s2", "pi"),
    ("t_d2", "pi"),
    ("d_lo", "pi"),
    ("d_state", "pi"),
    ("c_lo", "pi"),
    ("c_state", "pi"),
    ("c_fixed", "pi"),
    ("u_tap_o", "pi"),
    ("nb_i", "pi"),
    ("edge_i", "pi"),
    # float state
    ("x", "sf"),
    ("hx", "sf"),
    ("hd0", "sf"),
    ("hd1", "sf"),
    ("ag", "sf"),
    ("piz", "sf"),
    ("msg", "sf"),
    ("d_amp", "sf"),
    ("d_om", "sf"),
    ("d_ph", "sf"),
    ("tap_w", "sf"),
    ("send", "sf"),
    ("edge", "sf"),
    ("arrive", "sf"),
    ("recv", "sf"),
    ("scratch", "sf"),
    # int state
    ("ev", "si"),
    ("tap_o", "si"),
)
FIELD_ID: dict[str, int] = {name: k for k, (name, _) in enumerate(FIELDS)}
#: Columns of a directory row: offset, ndim, then up to four dimensions.
DIR_COLS = 6
N_FIELDS = len(FIELDS)
#: Length of the directory at the start of ``pi``.
DIR_SIZE = N_FIELDS * DIR_COLS


class Buffers(NamedTuple):
    """The four flat buffers of one core (see the module docstring)."""

    pf: np.ndarray
    pi: np.ndarray
    sf: np.ndarray
    si: np.ndarray


def pack(arrays: Mapping[str, np.ndarray]) -> Buffers:
    """Lay every field of :data:`FIELDS` out in its buffer; return the buffers.

    ``arrays`` maps each field name to an array of any shape (up to 4 dims); the
    values are copied. The directory (offset, ndim, dims) is written at the start of
    ``pi``, followed by the fields of ``pi``.
    """
    missing = [name for name, _ in FIELDS if name not in arrays]
    if missing:
        raise KeyError(f"pack: missing fields {missing}")
    sizes = {"pf": 0, "pi": DIR_SIZE, "sf": 0, "si": 0}
    directory = np.zeros((N_FIELDS, DIR_COLS), dtype=np.int64)
    for k, (name, buf) in enumerate(FIELDS):
        arr = np.asarray(arrays[name])
        if arr.ndim > DIR_COLS - 2:
            raise ValueError(f"pack: field {name} has {arr.ndim} > 4 dimensions")
        directory[k, 0] = sizes[buf]
        directory[k, 1] = arr.ndim
        directory[k, 2 : 2 + arr.ndim] = arr.shape
        sizes[buf] += arr.size
    out = {
        "pf": np.zeros(sizes["pf"]),
        "pi": np.zeros(sizes["pi"], dtype=np.int64),
        "sf": np.zeros(sizes["sf"]),
        "si": np.zeros(sizes["si"], dtype=np.int64),
    }
    out["pi"][:DIR_SIZE] = directory.ravel()
    bufs = Buffers(**out)
    for name, _ in FIELDS:
        view(bufs, name)[...] = arrays[name]
    return bufs


def view(bufs: Buffers, name: str) -> np.ndarray:
    """The numpy view of field ``name`` (writes go to the buffer)."""
    k = FIELD_ID[name]
    row = bufs.pi[k * DIR_COLS : (k + 1) * DIR_COLS]
    offset, ndim = int(row[0]), int(row[1])
    shape = tuple(int(d) for d in row[2 : 2 + ndim])
    buf = getattr(bufs, FIELDS[k][1])
    size = int(np.prod(shape, dtype=np.int64))
    return buf[offset : offset + size].reshape(shape)


# --------------------------------------------------------------- numba views
# The kernels build ~90 views per call. A slice + reshape costs ~30 ns each in numba
# (bounds arithmetic, size checks, reference counting); numba.carray over the raw
# data pointer costs a few: the views carry no meminfo (no reference counting) and
# stay valid because the caller holds the buffers for the whole call.
#
# The view helpers below are ordinary compiled functions with their signatures given
# up front, not numba-inlined: every kernel builds ~90 views, and numba's IR inlining
# re-runs its front end and copies the callee's IR at each of the ~430 call sites
# (several CPU-seconds per kernel on an empty cache). Typed up front, the constant
# buffer indices at the call sites do not each compile a literal specialisation;
# LLVM still inlines the small bodies.
def _float_ptr_impl(typingctx, addr):  # type: ignore[no-untyped-def]
    """An integer address as a float64 pointer."""
    sig = types.CPointer(types.float64)(types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


#: numba intrinsic (typed as Any: mypy cannot see numba's call signature)
_float_ptr: Any = intrinsic(_float_ptr_impl)


def _int_ptr_impl(typingctx, addr):  # type: ignore[no-untyped-def]
    """An integer address as an int64 pointer."""
    sig = types.CPointer(types.int64)(types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


#: numba intrinsic (typed as Any: mypy cannot see numba's call signature)
_int_ptr: Any = intrinsic(_int_ptr_impl)


@njit(
    ["(float64[::1], int64[::1], int64)", "(int64[::1], int64[::1], int64)"], cache=True
)
def _base(buf: np.ndarray, pi: np.ndarray, k: int) -> int:
    return buf.ctypes.data + pi[k * DIR_COLS] * 8  # 8 bytes per element


@njit("(int64[::1], int64, int64)", cache=True)
def _dims(pi: np.ndarray, k: int, d: int) -> int:
    return pi[k * DIR_COLS + 2 + d]


@njit("(float64[::1], int64[::1], int64)", cache=True)
def _f1(buf: np.ndarray, pi: np.ndarray, k: int) -> np.ndarray:
    return carray(_float_ptr(_base(buf, pi, k)), (_dims(pi, k, 0),))


@njit("(float64[::1], int64[::1], int64)", cache=True)
def _f2(buf: np.ndarray, pi: np.ndarray, k: int) -> np.ndarray:
    shape = (_dims(pi, k, 0), _dims(pi, k, 1))
    return carray(_float_ptr(_base(buf, pi, k)), shape)


@njit("(float64[::1], int64[::1], int64)", cache=True)
def _f3(buf: np.ndarray, pi: np.ndarray, k: int) -> np.ndarray:
    shape = (_dims(pi, k, 0), _dims(pi, k, 1), _dims(pi, k, 2))
    return carray(_float_ptr(_base(buf, pi, k)), shape)


@njit("(float64[::1], int64[::1], int64)", cache=True)
def _f4(buf: np.ndarray, pi: np.ndarray, k: int) -> np.ndarray:
    shape = (_dims(pi, k, 0), _dims(pi, k, 1), _dims(pi, k, 2), _dims(pi, k, 3))
    return carray(_float_ptr(_base(buf, pi, k)), shape)


@njit("(int64[::1], int64[::1], int64)", cache=True)
def _i1(buf: np.ndarray, pi: np.ndarray, k: int) -> np.ndarray:
    return carray(_int_ptr(_base(buf, pi, k)), (_dims(pi, k, 0),))


@njit("(int64[::1], int64[::1], int64)", cache=True)
def _i2(buf: np.ndarray, pi: np.ndarray, k: int) -> np.ndarray:
    shape = (_dims(pi, k, 0), _dims(pi, k, 1))
    return carray(_int_ptr(_base(buf, pi, k)), shape)


@njit("(int64[::1], int64[::1], int64)", cache=True)
def _i3(buf: np.ndarray, pi: np.ndarray, k: int) -> np.ndarray:
    shape = (_dims(pi, k, 0), _dims(pi, k, 1), _dims(pi, k, 2))
    return carray(_int_ptr(_base(buf, pi, k)), shape)


class Params(NamedTuple):
    """Static parameters of one scenario (built by :mod:`masenv.simulator.compile`).

    Scalars of :class:`masenv.simulator.config.SimConfig`, ``RewardConfig``,
    ``CommConfig``
    and ``LeaderConfig`` by their config names; per-agent arrays (N,) of the
    agents' and actuators' fields; terms (T,) of the drift nonlinearities, grouped
    by agent (``t_lo``), each agent's frozen terms (delayed or constant factors
    only) before its live ones (``t_live``); delayed states (D,) grouped by agent
    (``d_lo``); disturbance components (C,) grouped by agent (``c_lo``).
    """

    dt: float
    u_max: float
    state_bound: float
    noise_std: float
    horizon: float
    obs_clip: float
    lambda_c: float
    lambda_u: float
    lambda_du: float
    reward_clip: float
    delay_min: float
    delay_max: float
    jitter_mean: float
    drop_prob: float
    l_offset: float
    l_t0: float
    l_rise: float
    l_slope: float
    n_agents: int
    n_max: int
    leader: int
    comm: int
    message_dim: int
    hold: int
    n_kinds: int
    substeps: int
    lags_per_env: int
    chunk: int
    gain: np.ndarray
    bl_m: np.ndarray
    bl_br: np.ndarray
    bl_bl: np.ndarray
    gap_drift: np.ndarray
    gap_freq: np.ndarray
    pi_p0: np.ndarray
    pi_c: np.ndarray
    pi_w: np.ndarray
    pi_r: np.ndarray
    h_alpha: np.ndarray
    h_c: np.ndarray
    h_b1: np.ndarray
    pin: np.ndarray
    t_coef: np.ndarray
    u_tap_w: np.ndarray
    nb_w: np.ndarray
    l_amps: np.ndarray
    l_freqs: np.ndarray
    l_phases: np.ndarray
    mk: np.ndarray
    order: np.ndarray
    act: np.ndarray
    pi_n: np.ndarray
    kind: np.ndarray
    t_lo: np.ndarray
    t_live: np.ndarray
    t_eq: np.ndarray
    t_k1: np.ndarray
    t_s1: np.ndarray
    t_d1: np.ndarray
    t_k2: np.ndarray
    t_s2: np.ndarray
    t_d2: np.ndarray
    d_lo: np.ndarray
    d_state: np.ndarray
    c_lo: np.ndarray
    c_state: np.ndarray
    c_fixed: np.ndarray
    u_tap_o: np.ndarray
    nb_i: np.ndarray
    edge_i: np.ndarray


class State(NamedTuple):
    """Mutable per-env arrays (see the module docstring for shapes)."""

    x: np.ndarray
    hx: np.ndarray
    hd0: np.ndarray
    hd1: np.ndarray
    ag: np.ndarray
    piz: np.ndarray
    msg: np.ndarray
    d_amp: np.ndarray
    d_om: np.ndarray
    d_ph: np.ndarray
    tap_w: np.ndarray
    send: np.ndarray
    edge: np.ndarray
    arrive: np.ndarray
    recv: np.ndarray
    scratch: np.ndarray
    ev: np.ndarray
    tap_o: np.ndarray


def _k(name: str) -> int:
    return FIELD_ID[name]


_K = {name: _k(name) for name, _ in FIELDS}
# module-level ints are compile-time constants inside numba
K_F_SCAL, K_I_SCAL = _K["f_scal"], _K["i_scal"]
K_GAIN, K_BL_M, K_BL_BR, K_BL_BL = _K["gain"], _K["bl_m"], _K["bl_br"], _K["bl_bl"]
K_GAP_DRIFT, K_GAP_FREQ = _K["gap_drift"], _K["gap_freq"]
K_PI_P0, K_PI_C, K_PI_W, K_PI_R = _K["pi_p0"], _K["pi_c"], _K["pi_w"], _K["pi_r"]
K_H_ALPHA, K_H_C, K_H_B1, K_PIN = _K["h_alpha"], _K["h_c"], _K["h_b1"], _K["pin"]
K_T_COEF, K_U_TAP_W, K_NB_W = _K["t_coef"], _K["u_tap_w"], _K["nb_w"]
K_L_AMPS, K_L_FREQS, K_L_PHASES, K_MK = (
    _K["l_amps"],
    _K["l_freqs"],
    _K["l_phases"],
    _K["mk"],
)
K_ORDER, K_ACT, K_PI_N, K_KIND = _K["order"], _K["act"], _K["pi_n"], _K["kind"]
K_T_LO, K_T_LIVE, K_T_EQ = _K["t_lo"], _K["t_live"], _K["t_eq"]
K_T_K1, K_T_S1, K_T_D1 = _K["t_k1"], _K["t_s1"], _K["t_d1"]
K_T_K2, K_T_S2, K_T_D2 = _K["t_k2"], _K["t_s2"], _K["t_d2"]
K_D_LO, K_D_STATE = _K["d_lo"], _K["d_state"]
K_C_LO, K_C_STATE, K_C_FIXED = _K["c_lo"], _K["c_state"], _K["c_fixed"]
K_U_TAP_O, K_NB_I, K_EDGE_I = _K["u_tap_o"], _K["nb_i"], _K["edge_i"]
K_X, K_HX, K_HD0, K_HD1, K_AG = _K["x"], _K["hx"], _K["hd0"], _K["hd1"], _K["ag"]
K_PIZ, K_MSG = _K["piz"], _K["msg"]
K_D_AMP, K_D_OM, K_D_PH = _K["d_amp"], _K["d_om"], _K["d_ph"]
K_TAP_W, K_SEND, K_EDGE = _K["tap_w"], _K["send"], _K["edge"]
K_ARRIVE, K_RECV, K_SCRATCH = _K["arrive"], _K["recv"], _K["scratch"]
K_EV, K_TAP_O = _K["ev"], _K["tap_o"]


@njit(cache=True, inline="always")
def params(pf: np.ndarray, pi: np.ndarray) -> Params:
    """:class:`Params` of views into the parameter buffers."""
    fs = _f1(pf, pi, K_F_SCAL)
    ins = _i1(pi, pi, K_I_SCAL)
    return Params(
        fs[F_DT],
        fs[F_UMAX],
        fs[F_BOUND],
        fs[F_NOISE],
        fs[F_HORIZON],
        fs[F_OBSCLIP],
        fs[F_LC],
        fs[F_LU],
        fs[F_LDU],
        fs[F_RCLIP],
        fs[F_CDMIN],
        fs[F_CDMAX],
        fs[F_CJIT],
        fs[F_CDROP],
        fs[F_L_OFFSET],
        fs[F_L_T0],
        fs[F_L_RISE],
        fs[F_L_SLOPE],
        ins[I_N],
        ins[I_NMAX],
        ins[I_LEADER],
        ins[I_COMM],
        ins[I_MD],
        ins[I_HOLD],
        ins[I_NKINDS],
        ins[I_SUB],
        ins[I_LAGS_PER_ENV],
        ins[I_CHUNK],
        _f1(pf, pi, K_GAIN),
        _f1(pf, pi, K_BL_M),
        _f1(pf, pi, K_BL_BR),
        _f1(pf, pi, K_BL_BL),
        _f1(pf, pi, K_GAP_DRIFT),
        _f1(pf, pi, K_GAP_FREQ),
        _f1(pf, pi, K_PI_P0),
        _f1(pf, pi, K_PI_C),
        _f2(pf, pi, K_PI_W),
        _f2(pf, pi, K_PI_R),
        _f1(pf, pi, K_H_ALPHA),
        _f1(pf, pi, K_H_C),
        _f1(pf, pi, K_H_B1),
        _f1(pf, pi, K_PIN),
        _f1(pf, pi, K_T_COEF),
        _f3(pf, pi, K_U_TAP_W),
        _f2(pf, pi, K_NB_W),
        _f1(pf, pi, K_L_AMPS),
        _f1(pf, pi, K_L_FREQS),
        _f1(pf, pi, K_L_PHASES),
        _f2(pf, pi, K_MK),
        _i1(pi, pi, K_ORDER),
        _i1(pi, pi, K_ACT),
        _i1(pi, pi, K_PI_N),
        _i1(pi, pi, K_KIND),
        _i1(pi, pi, K_T_LO),
        _i1(pi, pi, K_T_LIVE),
        _i1(pi, pi, K_T_EQ),
        _i1(pi, pi, K_T_K1),
        _i1(pi, pi, K_T_S1),
        _i1(pi, pi, K_T_D1),
        _i1(pi, pi, K_T_K2),
        _i1(pi, pi, K_T_S2),
        _i1(pi, pi, K_T_D2),
        _i1(pi, pi, K_D_LO),
        _i1(pi, pi, K_D_STATE),
        _i1(pi, pi, K_C_LO),
        _i1(pi, pi, K_C_STATE),
        _i1(pi, pi, K_C_FIXED),
        _i2(pi, pi, K_U_TAP_O),
        _i2(pi, pi, K_NB_I),
        _i2(pi, pi, K_EDGE_I),
    )


@njit(cache=True, inline="always")
def state(sf: np.ndarray, si: np.ndarray, pi: np.ndarray) -> State:
    """:class:`State` of views into the state buffers."""
    return State(
        _f3(sf, pi, K_X),
        _f4(sf, pi, K_HX),
        _f4(sf, pi, K_HD0),
        _f4(sf, pi, K_HD1),
        _f3(sf, pi, K_AG),
        _f3(sf, pi, K_PIZ),
        _f3(sf, pi, K_MSG),
        _f2(sf, pi, K_D_AMP),
        _f2(sf, pi, K_D_OM),
        _f2(sf, pi, K_D_PH),
        _f4(sf, pi, K_TAP_W),
        _f4(sf, pi, K_SEND),
        _f3(sf, pi, K_EDGE),
        _f3(sf, pi, K_ARRIVE),
        _f3(sf, pi, K_RECV),
        _f3(sf, pi, K_SCRATCH),
        _i2(si, pi, K_EV),
        _i3(si, pi, K_TAP_O),
    )
