"""LLVM intrinsics that numba does not expose, so that the row loops vectorise.

numba lowers ``min``/``max`` on floats to compare-and-select without fast-math flags, which
LLVM will not turn into a vector reduction; ``fmin``/``fmax`` call ``llvm.minnum``/``maxnum``
with ``nnan nsz`` (inputs are finite by contract) and do vectorise. ``pow2`` builds 2.0**n
from its bits, replacing a table gather in :func:`canon._kernels.softmap.exp_nonpos`.
"""
from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _binary_float_intrinsic(llvm_name):
    def typer(typingctx, a, b):
        if not (isinstance(a, types.Float) and a == b):
            return None

        def codegen(context, builder, sig, args):
            ty = args[0].type
            suffix = "f32" if isinstance(ty, ir.FloatType) else "f64"
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ty, [ty, ty]),
                                                f"{llvm_name}.{suffix}")
            return builder.call(fn, args, fastmath=("nnan", "nsz"))

        return a(a, b), codegen

    return typer


fmin = intrinsic(_binary_float_intrinsic("llvm.minnum"))
fmin.__doc__ = "min(a, b) for finite floats of one type (vectorisable)."
fmax = intrinsic(_binary_float_intrinsic("llvm.maxnum"))
fmax.__doc__ = "max(a, b) for finite floats of one type (vectorisable)."


@intrinsic
def pow2(typingctx, n):
    """2.0 ** n for an integer-valued float n whose result is a normal number (bit assembly)."""
    if not isinstance(n, types.Float):
        return None
    ity, bias, shift = (ir.IntType(32), 127, 23) if n.bitwidth == 32 else (ir.IntType(64), 1023, 52)

    def codegen(context, builder, sig, args):
        bits = builder.add(builder.fptosi(args[0], ity), ir.Constant(ity, bias))
        return builder.bitcast(builder.shl(bits, ir.Constant(ity, shift)), args[0].type)

    return n(n), codegen
