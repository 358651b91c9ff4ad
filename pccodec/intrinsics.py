"""CPU instructions for numba kernels that LLVM does not emit from plain Python: a prefetch hint
and bit extraction (x86 PEXT). Neither changes a result: `prefetch` only says when memory is
read, and `pext64` falls back to a plain loop where the CPU lacks a fast PEXT."""
from __future__ import annotations

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils, config
from numba.extending import intrinsic


@intrinsic
def prefetch(typingctx, arr, row):
    """Hint that arr[row] (the first element of that row) will be read soon."""
    if not isinstance(arr, types.Array) or not isinstance(row, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        aryty, rowty = signature.args
        ary = context.make_array(aryty)(context, builder, args[0])
        i = context.cast(builder, args[1], rowty, types.intp)
        zero = ir.Constant(i.type, 0)
        ptr = cgutils.get_item_pointer2(context, builder, ary.data,
                                        cgutils.unpack_tuple(builder, ary.shape),
                                        cgutils.unpack_tuple(builder, ary.strides),
                                        aryty.layout, [i] + [zero] * (aryty.ndim - 1),
                                        wraparound=False, boundscheck=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
            "llvm.prefetch.p0")
        # read, keep in all cache levels, data cache
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3),
                          ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.void(arr, row), codegen


def _fast_pext() -> bool:
    """Whether the CPU numba compiles for has a fast PEXT. numba targets this host unless
    NUMBA_CPU_NAME / NUMBA_CPU_FEATURES name another CPU (portable caches use 'generic'): then
    only features given there count. AMD before Zen 3 implements PEXT in microcode (hundreds
    of cycles): the loop is faster there."""
    if config.CPU_NAME or config.CPU_FEATURES:
        name = config.CPU_NAME or ""
        has_bmi2 = "+bmi2" in (config.CPU_FEATURES or "").split(",")
    else:
        name = llvm.get_host_cpu_name()
        has_bmi2 = bool(llvm.get_host_cpu_features().get("bmi2"))
    return has_bmi2 and not name.startswith(("znver1", "znver2", "bdver", "btver"))


HAS_FAST_PEXT = _fast_pext()


@intrinsic
def _pext_instruction(typingctx, x, mask):
    if not (x == types.uint64 and mask == types.uint64):
        return None

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(i64, [i64, i64]),
                                            "llvm.x86.bmi.pext.64")
        return builder.call(fn, list(args))

    return types.uint64(types.uint64, types.uint64), codegen


@njit(cache=True, inline="always")
def _pext_loop(x, mask):
    r = np.uint64(0)
    bit = np.uint64(1)
    while mask:
        low = mask & (~mask + np.uint64(1))
        if x & low:
            r |= bit
        bit <<= np.uint64(1)
        mask ^= low
    return r


# pext64(x, mask): the bits of x where mask is set, packed toward bit 0 (uint64 both).
pext64 = _pext_instruction if HAS_FAST_PEXT else _pext_loop
