"""A numpy Generator's own random numbers, drawn inside compiled kernels (:mod:`pipeloc_cli.jit`).

A kernel that draws its random numbers itself, in the order the numpy code
drew them, keeps every seeded result of the filters while it saves the calls
(``rng.random(n)`` costs a microsecond and a pass over memory). The kernel
calls the bit generator's own C functions (``next_uint64`` and
``next_double``, numpy's ``bit_generator.ctypes`` interface) on its state, so
the stream is the generator's: after a kernel has drawn k doubles the
generator stands where ``rng.random(k)`` would have left it.

- :func:`uniform` is ``Generator.random()``: numpy's ``next_double``;
- :func:`normal` is ``Generator.standard_normal()``: numpy's ziggurat
  (``random_standard_normal`` in numpy's distributions.c), on its tables
  (:mod:`._ziggurat`), with libm's ``exp`` and ``log1p`` as numpy's C code
  calls them. ``standard_normal(n)`` is n of these in turn.

tests/test_draws.py holds both to the Generator's methods, bit for bit.

A kernel gets the generator as :func:`handle`'s three addresses, an array
that keeps the generator alive. numba can take a Generator itself as an
argument, but unboxes it at 20 us a call, more than a filter's whole step.
Unlike numpy's own methods, the kernels do not take the generator's lock:
one generator is not to be drawn from in two threads at once.
Under ``NUMBA_DISABLE_JIT=1`` the same C functions are called through ctypes.
"""

from __future__ import annotations

import ctypes

import numpy as np

from . import _ziggurat as _z
from .jit import Lazy, import_numba, jit

_U64 = ctypes.CFUNCTYPE(ctypes.c_uint64, ctypes.c_void_p)
_F64 = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p)


def handle(rng: np.random.Generator) -> np.ndarray:
    """The addresses a kernel draws ``rng``'s numbers by: its next_uint64, its next_double and its state.

    The array keeps ``rng`` alive (its buffer holds a reference), so the addresses stay valid while it does."""
    c = rng.bit_generator.ctypes
    addr = [ctypes.cast(c.next_uint64, ctypes.c_void_p).value, ctypes.cast(c.next_double, ctypes.c_void_p).value,
            c.state_address]
    buf = (ctypes.c_uint64 * 3)(*addr)
    buf.generator = rng
    return np.frombuffer(buf, dtype=np.int64)


class Handles:
    """The handle of a holder's generator, rebuilt when the holder's ``rng`` is another object.

    A copy (``copy``, ``pickle``) starts empty: addresses do not survive into another generator object."""

    __slots__ = ("_rng", "_h")

    def __init__(self):
        self._rng, self._h = None, None

    def __reduce__(self):
        return Handles, ()

    def of(self, rng) -> np.ndarray:
        if rng is not self._rng:
            self._h, self._rng = handle(rng), rng
        return self._h


class _Call(Lazy):
    """``fn(state)`` for a C function at an address: an LLVM call in a kernel, a ctypes call in Python."""

    def __init__(self, name: str, proto):
        self.name, self.proto = name, proto
        self.dispatcher = None

    def compiled(self):
        if self.dispatcher is None:
            numba = import_numba()
            self.dispatcher = self.__call__ if numba.config.DISABLE_JIT else _intrinsic(self.name)
        return self.dispatcher

    def __call__(self, fn, state):
        return self.proto(int(fn))(int(state))


def _intrinsic(name: str):
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    restype = types.uint64 if name == "next_uint64" else types.float64

    @intrinsic
    def call(typingctx, fn, state):
        def codegen(context, builder, signature, args):
            ll_ret = context.get_value_type(restype)
            fnty = ir.FunctionType(ll_ret, (ir.IntType(8).as_pointer(),))
            f = builder.inttoptr(args[0], fnty.as_pointer())
            return builder.call(f, (builder.inttoptr(args[1], ir.IntType(8).as_pointer()),))

        return restype(types.int64, types.int64), codegen

    return call


next_uint64 = _Call("next_uint64", _U64)
next_double = _Call("next_double", _F64)

_KI, _WI, _FI = _z.KI, _z.WI, _z.FI
_NOR_R, _NOR_INV_R = _z.ZIGGURAT_NOR_R, _z.ZIGGURAT_NOR_INV_R


@jit(inline=True)
def uniform(gen):
    """``rng.random()``: the bit generator's next double in [0, 1)."""
    return next_double(gen[1], gen[2])


@jit(inline=True)
def normal(gen):
    """``rng.standard_normal()``: numpy's ziggurat, operation for operation."""
    while True:
        r = next_uint64(gen[0], gen[2])
        idx = np.int64(r & np.uint64(0xFF))
        r = r >> np.uint64(8)
        sign = r & np.uint64(1)
        rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
        x = np.float64(rabs) * _WI[idx]
        if sign:
            x = -x
        if rabs < _KI[idx]:
            return x  # 99.3 % of draws
        if idx == 0:  # the tail beyond r
            while True:
                xx = -_NOR_INV_R * np.log1p(-next_double(gen[1], gen[2]))
                yy = -np.log1p(-next_double(gen[1], gen[2]))
                if yy + yy > xx * xx:
                    return -(_NOR_R + xx) if (rabs >> np.uint64(8)) & np.uint64(1) else _NOR_R + xx
        elif (_FI[idx - 1] - _FI[idx]) * next_double(gen[1], gen[2]) + _FI[idx] < np.exp(-0.5 * x * x):
            return x


@jit(inline=True)
def fill_uniform(gen, out):
    """``out[:] = rng.random(len(out))``."""
    for i in range(len(out)):
        out[i] = next_double(gen[1], gen[2])


@jit
def fill_normal(gen, out):
    """``out[:] = rng.standard_normal(len(out))``."""
    for i in range(len(out)):
        out[i] = normal(gen)
