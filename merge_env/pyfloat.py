"""CPython's float operations in compiled code, bit for bit.

The env's step glue ran in Python until the batched env needed it compiled
(merge_env/world.py). Two Python float operations round differently from what numba emits:

* ``math.hypot(x, y)``: CPython computes it with its own compensated algorithm
  (``vector_norm`` in Modules/mathmodule.c); numba calls the C library's ``hypot``, which
  differed in 0.24 % of random pairs.
* ``x ** 2``: CPython calls the C library's ``pow(x, 2.0)``, which is not always the correctly
  rounded ``x * x`` (0.085 % of random values differed); LLVM rewrites ``pow(x, 2.0)`` into
  ``x * x`` when it sees a call to ``pow``. :func:`py_pow` calls the same C function under a
  name LLVM does not know.

With these the compiled kernels give the single env the same episodes it had in Python.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math

import llvmlite.binding as ll
import numba as nb
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_DBL_MIN = 2.2250738585072014e-308
_SPLIT = 134217729.0  # 2**27 + 1, Veltkamp's split constant

# The process's C library pow (the one CPython's float ** calls), registered under a name of
# our own: LLVM's library-call simplifier only rewrites calls to a symbol named ``pow``.
_libm = ctypes.CDLL(ctypes.util.find_library("m"))
ll.add_symbol("merge_env_libm_pow", ctypes.cast(_libm.pow, ctypes.c_void_p).value)


@intrinsic
def _libm_pow(typingctx, x, y):  # noqa: ANN001, ANN202  (numba intrinsic signature)
    sig = types.float64(types.float64, types.float64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(dbl, [dbl, dbl])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "merge_env_libm_pow")
        return builder.call(fn, args)

    return sig, codegen


@nb.njit(cache=True)
def py_pow(x: float, y: float) -> float:
    """``x ** y`` as CPython computes it for finite floats (the C library's pow)."""
    return _libm_pow(x, y)


@nb.njit(cache=True, inline="always")
def _two_product(x: float, y: float) -> tuple[float, float]:
    """x * y as an exact sum hi + lo (Dekker; CPython's dl_mul gives the same bits)."""
    z = x * y
    tx = _SPLIT * x
    xh = tx - (tx - x)
    xl = x - xh
    ty = _SPLIT * y
    yh = ty - (ty - y)
    yl = y - yh
    return z, xh * yh - z + xh * yl + xl * yh + xl * yl


@nb.njit(cache=True)
def _vector_norm2(a: float, b: float, big: float) -> float:
    if big == 0.0:
        return big
    _, max_e = math.frexp(big)
    if max_e < -1023:  # subnormal: ldexp(1, -max_e) would overflow
        return _DBL_MIN * _vector_norm2(a / _DBL_MIN, b / _DBL_MIN, big / _DBL_MIN)
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (a * scale, b * scale):
        hi, lo = _two_product(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_product(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@nb.njit(cache=True)
def py_hypot(x: float, y: float) -> float:
    """``math.hypot(x, y)`` as CPython 3.11 computes it, for finite x and y."""
    a, b = abs(x), abs(y)
    return _vector_norm2(a, b, max(a, b))
