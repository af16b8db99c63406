r"""Vectorisable sin, cos, tanh and expm1 for the compiled kernels.

Why this module exists: numba lowers ``math.sin`` and friends to one libm call per
element. The llvmlite build here has no vector math library (SVML/libmvec), so LLVM
cannot vectorise a loop that calls them, and each call costs ~5 ns. The functions
below use plain arithmetic only (range reduction, minimax polynomials, selects; no
branches on the data, no calls), so a loop over the envs of a chunk compiles to
SIMD code at ~0.5 ns per element. numba's defaults (no ``fastmath``, no FMA
contraction) make every lane compute exactly what the scalar code computes, so a
batch of envs stays bit-identical to a single env.

Accuracy (tested against :mod:`math` in ``tests/unit/test_vecmath.py``): sin/cos
within 1 ulp for :math:`|x| \le` :data:`TRIG_LIMIT`; tanh and expm1 within 2 ulp.
Beyond :data:`TRIG_LIMIT` the kernels fall back to libm (:func:`sin_row` and
:func:`cos_row` fix those lanes up after the vector pass), so the result is right
for every finite input.

Symbol table:

============  ===================  ==========================================
code          symbol               meaning
============  ===================  ==========================================
``x``         x                    argument
``k``         k                    quadrant count, x = k pi/2 + r (trig)
                                   or exponent, x = k ln 2 + r (expm1)
``r``         r                    reduced argument, :math:`|r| \le \pi/4`
                                   or :math:`|r| \le \ln 2 / 2`
``z``         z = r^2              square of the reduced argument
============  ===================  ==========================================

Reduction: Cody-Waite with :math:`\pi/2` split in three parts of 33 bits (products
:math:`k P_i` are exact for :math:`|k| < 2^{20}`), as in fdlibm's ``__ieee754_rem_pio2``
medium case, applied without its data-dependent branches. Polynomials: the fdlibm
kernels ``__kernel_sin``/``__kernel_cos`` (minimax on :math:`[-\pi/4, \pi/4]`,
< 1 ulp) and a degree-13 Taylor polynomial for :math:`e^r - 1` on
:math:`|r| \le \ln 2/2` (truncation < 1e-17 relative).

.. math::

    \sin x = \begin{cases} s(r) & k \equiv 0 \\ c(r) & k \equiv 1 \\
             -s(r) & k \equiv 2 \\ -c(r) & k \equiv 3 \end{cases} \pmod 4,
    \qquad
    \tanh |x| = \frac{t}{t + 2},\ t = e^{2|x|} - 1,
    \qquad
    e^x - 1 = 2^k (e^r - 1) + (2^k - 1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = [
    "EXPM1_LIMIT",
    "TANH_SATURATION",
    "TRIG_LIMIT",
    "cos_row",
    "cos_v",
    "expm1_v",
    "sin_row",
    "sin_v",
    "tanh_v",
]

#: Largest |x| reduced exactly by the three-part Cody-Waite split (k < 2^20).
TRIG_LIMIT = 1.6e6
#: tanh(x) == 1.0 in float64 for x >= 19.06; the argument is clamped here.
TANH_SATURATION = 22.0
#: expm1 is evaluated for |x| <= this (2^k stays a normal float64).
EXPM1_LIMIT = 700.0

_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # second 33 bits
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - _PIO2_1 - _PIO2_2
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (v + R) - R rounds v to the nearest int

_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10

_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11

_LN2_HI = 6.93147180369123816490e-01  # ln 2 with 32 trailing zero bits
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
# 1/n!, n = 2..13: Taylor coefficients of (e^r - 1 - r) / r^2
_E2 = 1.0 / 2.0
_E3 = 1.0 / 6.0
_E4 = 1.0 / 24.0
_E5 = 1.0 / 120.0
_E6 = 1.0 / 720.0
_E7 = 1.0 / 5040.0
_E8 = 1.0 / 40320.0
_E9 = 1.0 / 362880.0
_E10 = 1.0 / 3628800.0
_E11 = 1.0 / 39916800.0
_E12 = 1.0 / 479001600.0
_E13 = 1.0 / 6227020800.0


def _bits_to_float_impl(typingctx, bits):  # type: ignore[no-untyped-def]
    """Reinterpret an int64 as a float64 (a free register move, vectorisable)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


#: numba intrinsic (typed as Any: mypy cannot see numba's call signature)
_bits_to_float: Any = intrinsic(_bits_to_float_impl)


@njit(cache=True, inline="always", error_model="numpy")
def _kernel_sin(r: float) -> float:
    z = r * r
    v = z * r
    p = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    return r + v * (_S1 + z * p)


@njit(cache=True, inline="always", error_model="numpy")
def _kernel_cos(r: float) -> float:
    z = r * r
    w = z * z
    p = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    one_m = 1.0 - hz
    return one_m + (((1.0 - one_m) - hz) + z * p)


@njit(cache=True, inline="always", error_model="numpy")
def _trig(x: float, shift: int) -> float:
    """sin(x + shift pi/2) for |x| <= TRIG_LIMIT (other inputs give garbage)."""
    xs = x if abs(x) <= TRIG_LIMIT else 0.0  # also maps NaN to 0: no poison below
    fk = (xs * _INV_PIO2 + _ROUND) - _ROUND
    r = ((xs - fk * _PIO2_1) - fk * _PIO2_2) - fk * _PIO2_2T
    q = (np.int64(fk) + shift) & 3
    s = _kernel_sin(r)
    c = _kernel_cos(r)
    v = c if (q & 1) != 0 else s
    return -v if (q & 2) != 0 else v


@njit(cache=True, inline="always", error_model="numpy")
def sin_v(x: float) -> float:
    """sin(x), branch-free; exact reduction for |x| <= :data:`TRIG_LIMIT`."""
    return _trig(x, 0)


@njit(cache=True, inline="always", error_model="numpy")
def cos_v(x: float) -> float:
    """cos(x) = sin(x + pi/2), branch-free; |x| <= :data:`TRIG_LIMIT`."""
    return _trig(x, 1)


@njit(cache=True, inline="always", error_model="numpy")
def expm1_v(x: float) -> float:
    r"""e^x - 1, branch-free, for :math:`|x| \le` :data:`EXPM1_LIMIT` (clamped)."""
    xc = min(max(x, -EXPM1_LIMIT), EXPM1_LIMIT)
    fk = (xc * _INV_LN2 + _ROUND) - _ROUND
    r = (xc - fk * _LN2_HI) - fk * _LN2_LO
    p = _E13
    p = _E12 + r * p
    p = _E11 + r * p
    p = _E10 + r * p
    p = _E9 + r * p
    p = _E8 + r * p
    p = _E7 + r * p
    p = _E6 + r * p
    p = _E5 + r * p
    p = _E4 + r * p
    p = _E3 + r * p
    p = _E2 + r * p
    em1 = r + r * r * p  # e^r - 1
    scale = _bits_to_float((np.int64(fk) + 1023) << 52)  # 2^k, exact
    return scale * em1 + (scale - 1.0)


@njit(cache=True, inline="always", error_model="numpy")
def tanh_v(x: float) -> float:
    r"""tanh(x) = sign(x) t / (t + 2), :math:`t = e^{2|x|} - 1`, branch-free."""
    a = abs(x)
    a = a if a < TANH_SATURATION else TANH_SATURATION  # tanh(22) == 1.0; NaN -> 1
    t = expm1_v(2.0 * a)
    v = t / (t + 2.0)
    return -v if x < 0.0 else v


@njit(cache=True, inline="always", error_model="numpy")
def sin_row(src: np.ndarray, dst: np.ndarray, n: int) -> None:
    """``dst[:n] = sin(src[:n])``: vector pass, then libm for lanes past the limit."""
    bad = 0
    for b in range(n):
        v = src[b]
        dst[b] = _trig(v, 0)
        bad += 0 if abs(v) <= TRIG_LIMIT else 1
    if bad:
        for b in range(n):
            if not abs(src[b]) <= TRIG_LIMIT:
                dst[b] = math.sin(src[b])


@njit(cache=True, inline="always", error_model="numpy")
def cos_row(src: np.ndarray, dst: np.ndarray, n: int) -> None:
    """``dst[:n] = cos(src[:n])`` (see :func:`sin_row`)."""
    bad = 0
    for b in range(n):
        v = src[b]
        dst[b] = _trig(v, 1)
        bad += 0 if abs(v) <= TRIG_LIMIT else 1
    if bad:
        for b in range(n):
            if not abs(src[b]) <= TRIG_LIMIT:
                dst[b] = math.cos(src[b])
