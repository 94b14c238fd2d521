"""Arrays handed to compiled code as one table of integers: the readers.

Numba unboxes every array argument on every call (about 0.1 us an array). A compiled entry that a
loop calls each step can instead take the address of an int64 table filled once per run, in which
each array is described by its data address followed by its shape; the entry rebuilds the arrays
with the readers below (no copy, no check: the caller keeps the arrays alive, C-contiguous and of
the declared dtype for as long as the table is used). :mod:`fwformation.sim.knowledge` uses them
for the generic loop's two calls per step; the JSBSim fast lane does the same for its arguments.

Each reader takes the table ``t`` (int64, 1-D) and the offset ``o`` of an array's description and
returns the array: ``f`` float64, ``g`` float32, ``i`` int64, ``b`` bool, then the dimensions.
"""

from __future__ import annotations

from numba import carray, njit, types
from numba.extending import intrinsic

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file

__all__ = ["pointer_intrinsic", "f1", "f2", "f3", "f4", "g4", "i1", "i2", "b1", "b2"]


def pointer_intrinsic(numba_type):
    """A compiled ``int64 -> CPointer(numba_type)`` cast (an address as a typed pointer)."""
    @intrinsic
    def as_pointer(typingctx, addr):
        sig = types.CPointer(numba_type)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_data_type(numba_type).as_pointer())

        return sig, codegen

    return as_pointer


_f64p = pointer_intrinsic(types.float64)
_i64p = pointer_intrinsic(types.int64)
_b8p = pointer_intrinsic(types.boolean)
_f32p = pointer_intrinsic(types.float32)


@njit(cache=True)
def f1(t, o):
    """The float64 (n,) array described at ``t[o:o + 2]``."""
    return carray(_f64p(t[o]), (t[o + 1],))


@njit(cache=True)
def f2(t, o):
    """The float64 (n, m) array described at ``t[o:o + 3]``."""
    return carray(_f64p(t[o]), (t[o + 1], t[o + 2]))


@njit(cache=True)
def f3(t, o):
    """The float64 3-D array described at ``t[o:o + 4]``."""
    return carray(_f64p(t[o]), (t[o + 1], t[o + 2], t[o + 3]))


@njit(cache=True)
def f4(t, o):
    """The float64 4-D array described at ``t[o:o + 5]``."""
    return carray(_f64p(t[o]), (t[o + 1], t[o + 2], t[o + 3], t[o + 4]))


@njit(cache=True)
def g4(t, o):
    """The float32 4-D array described at ``t[o:o + 5]``."""
    return carray(_f32p(t[o]), (t[o + 1], t[o + 2], t[o + 3], t[o + 4]))


@njit(cache=True)
def i1(t, o):
    """The int64 (n,) array described at ``t[o:o + 2]``."""
    return carray(_i64p(t[o]), (t[o + 1],))


@njit(cache=True)
def i2(t, o):
    """The int64 (n, m) array described at ``t[o:o + 3]``."""
    return carray(_i64p(t[o]), (t[o + 1], t[o + 2]))


@njit(cache=True)
def b1(t, o):
    """The bool (n,) array described at ``t[o:o + 2]``."""
    return carray(_b8p(t[o]), (t[o + 1],))


@njit(cache=True)
def b2(t, o):
    """The bool (n, m) array described at ``t[o:o + 3]``."""
    return carray(_b8p(t[o]), (t[o + 1], t[o + 2]))


@njit(cache=True)
def table(addr, length):
    """The int64 table of ``length`` words at ``addr``."""
    return carray(_i64p(addr), (length,))
