"""A software prefetch for the kernels: numba has none, LLVM has llvm.prefetch.

All particles sit close together, so particle p + 1 reads nearly the same tiles of its map as particle p reads of
its own; scan_update asks for those lines while p is being worked on, and the next particle finds them in cache
instead of waiting ~100 ns for each. A prefetch never faults and changes no result, only when memory arrives.
"""
from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def prefetch(typingctx, arr, index):
    """prefetch(arr, i): fetch the cache line holding arr[i] (1-D array) for writing, kept in all cache levels."""
    if not isinstance(arr, types.Array) or arr.ndim != 1 or not isinstance(index, types.Integer):
        return None

    def codegen(context, builder, sig, args):
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        i = context.cast(builder, args[1], sig.args[1], types.intp)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                            "llvm.prefetch.p0")
        # (address, rw 1 = write, locality 3 = keep in every level, 1 = data cache)
        builder.call(fn, [builder.bitcast(builder.gep(ary.data, [i]), i8p), i32(1), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(arr, index), codegen
