"""Cache control for the kernels, which numba does not offer and LLVM does: prefetch and streaming copies.

prefetch: all particles sit close together, so particle p + 1 reads nearly the same tiles of its map as particle p
reads of its own; scan_update asks for those lines while p is being worked on, and the next particle finds them in
cache instead of waiting ~100 ns for each. A prefetch never faults and changes no result, only when memory arrives.

stream_copy: resampling copies maps that the next scan reads only in small parts; non-temporal stores write them
without first reading every destination line into the cache (a third less memory traffic).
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


@intrinsic
def stream_copy(typingctx, dst, src):
    """stream_copy(dst, src): copy the 1-D int8 array src into dst, 64 bytes at a time with non-temporal stores,
    then a store fence. Both must start on a 64-byte boundary and hold the same whole number of 64-byte lines
    (grid.zeros_maps rows do); copy_lines checks that and copies plainly otherwise."""
    if not (isinstance(dst, types.Array) and isinstance(src, types.Array) and dst.ndim == src.ndim == 1):
        return None

    def codegen(context, builder, sig, args):
        d = context.make_array(sig.args[0])(context, builder, args[0])
        s = context.make_array(sig.args[1])(context, builder, args[1])
        line = ir.VectorType(ir.IntType(8), 64)
        dp = builder.bitcast(d.data, line.as_pointer())
        sp = builder.bitcast(s.data, line.as_pointer())
        nontemporal = builder.module.add_metadata([ir.Constant(ir.IntType(32), 1)])
        n = builder.udiv(d.nitems, ir.Constant(d.nitems.type, 64))
        with cgutils.for_range(builder, n) as loop:
            v = builder.load(builder.gep(sp, [loop.index]), align=64)
            builder.store(v, builder.gep(dp, [loop.index]), align=64).set_metadata("nontemporal", nontemporal)
        fence = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), []),
                                               "llvm.x86.sse.sfence")
        builder.call(fence, [])
        return context.get_dummy_value()

    return types.void(dst, src), codegen
