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

A kernel gets the generator as :func:`handle`'s four addresses, an array
that keeps the generator alive. numba can take a Generator itself as an
argument, but unboxes it at 20 us a call, more than a filter's whole step.
Unlike numpy's own methods, the kernels do not take the generator's lock:
one generator is not to be drawn from in two threads at once.

numpy's PCG64 (``default_rng``'s, every generator pipeloc makes) is stepped
in the kernel itself (:func:`next64`): its 128-bit state is ``state *
MULTIPLIER + increment`` and each draw is the XSL-RR output of the new
state (numpy's pcg64.h), three multiplications that LLVM inlines, where a
call to the bit generator through its address costs a fifth of a normal's
whole time. The handle's fourth address is that state's, found only where
numpy's memory holds exactly what ``bit_generator.state`` says
(:func:`_pcg64_state`); any other generator, or another layout, is drawn
through its C functions as before.

Under ``NUMBA_DISABLE_JIT=1`` the same steps run as Python: the state is
read and written through ctypes, the other C functions called through it.
"""

from __future__ import annotations

import ctypes

import numpy as np

from . import _ziggurat as _z
from .jit import Lazy, import_numba, jit

_U64 = ctypes.CFUNCTYPE(ctypes.c_uint64, ctypes.c_void_p)
_F64 = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p)


# PCG64's LCG multiplier (PCG_DEFAULT_MULTIPLIER_128 of numpy's pcg64.h) and the moduli of its arithmetic.
PCG64_MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645
_M64, _M128 = (1 << 64) - 1, (1 << 128) - 1
_TWO_M53 = 1.0 / 9007199254740992.0  # next_double's scale: the top 53 bits of a draw


def pcg64_output(state: int) -> int:
    """PCG's XSL-RR output of a 128-bit state: its two halves xored, rotated right by its top six bits."""
    x = ((state >> 64) ^ state) & _M64
    rot = state >> 122
    return ((x >> rot) | (x << (-rot & 63))) & _M64


def _pcg64_state(bg) -> int:
    """The address of a PCG64's 128-bit state and increment, or 0 where they are not where pipeloc steps them.

    numpy keeps them (``pcg64_random_t``, two little-endian 128-bit integers) inside the bit generator's
    own object, and its C state (``state_address``) begins with a pointer to them. That pointer is read
    from memory only after the C state is found inside the object, and used only if it too points inside
    the object, at the four words ``bit_generator.state`` gives: any other layout reads as 0 (drawn through
    the C functions)."""
    if type(bg) is not np.random.PCG64:
        return 0
    lo, hi = id(bg), id(bg) + type(bg).__basicsize__
    c_state = bg.ctypes.state_address
    if not lo <= c_state <= hi - 8:
        return 0
    addr = ctypes.c_void_p.from_address(c_state).value or 0
    if not lo <= addr <= hi - 32:
        return 0
    w = (ctypes.c_uint64 * 4).from_address(addr)
    st = bg.state["state"]
    if (w[1] << 64 | w[0]) != st["state"] or (w[3] << 64 | w[2]) != st["inc"]:
        return 0
    return addr


def handle(rng: np.random.Generator) -> np.ndarray:
    """The addresses a kernel draws ``rng``'s numbers by: its next_uint64, its next_double, its state, and
    where it is numpy's PCG64 its 128-bit state (:func:`_pcg64_state`; 0 where not).

    The array keeps ``rng`` alive (its buffer holds a reference), so the addresses stay valid while it does."""
    bg = rng.bit_generator
    c = bg.ctypes
    addr = [ctypes.cast(c.next_uint64, ctypes.c_void_p).value, ctypes.cast(c.next_double, ctypes.c_void_p).value,
            c.state_address, _pcg64_state(bg)]
    buf = (ctypes.c_uint64 * 4)(*addr)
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


class _Step(Lazy):
    """``pcg64_next64`` of the PCG64 state at an address: an LLVM intrinsic in a kernel (128-bit integers,
    which numba does not have), Python integers through ctypes in Python."""

    dispatcher = None

    def compiled(self):
        if self.dispatcher is None:
            numba = import_numba()
            self.dispatcher = self.__call__ if numba.config.DISABLE_JIT else _step_intrinsic()
        return self.dispatcher

    def __call__(self, addr):
        return pcg64_step_in_python(addr)


def pcg64_step_in_python(addr) -> int:
    """:data:`pcg64_step` in Python: the state at ``addr`` stepped, and the draw of the new state."""
    w = (ctypes.c_uint64 * 4).from_address(int(addr))
    state = ((w[1] << 64 | w[0]) * PCG64_MULTIPLIER + (w[3] << 64 | w[2])) & _M128
    w[0], w[1] = state & _M64, state >> 64
    return pcg64_output(state)


def _step_intrinsic():
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def step(typingctx, addr):
        def codegen(context, builder, signature, args):
            i64, i128 = ir.IntType(64), ir.IntType(128)
            p = builder.inttoptr(args[0], i128.as_pointer())
            inc = builder.load(builder.gep(p, [ir.Constant(ir.IntType(32), 1)]), align=8)
            state = builder.add(builder.mul(builder.load(p, align=8), ir.Constant(i128, PCG64_MULTIPLIER)), inc)
            builder.store(state, p, align=8)
            x = builder.xor(builder.trunc(builder.lshr(state, ir.Constant(i128, 64)), i64), builder.trunc(state, i64))
            rot = builder.trunc(builder.lshr(state, ir.Constant(i128, 122)), i64)
            rotr = builder.module.declare_intrinsic("llvm.fshr", [i64], fnty=ir.FunctionType(i64, [i64, i64, i64]))
            return builder.call(rotr, [x, x, rot])  # a funnel shift of x with itself: x rotated right

        return types.uint64(types.int64), codegen

    return step


pcg64_step = _Step()


@jit(inline=True)
def next64(gen):
    """The bit generator's next 64 bits (its ``next_uint64``): PCG64 stepped here, any other through its call."""
    if gen[3]:
        return pcg64_step(gen[3])
    return next_uint64(gen[0], gen[2])

_KI, _WI, _FI = _z.KI, _z.WI, _z.FI
_NOR_R, _NOR_INV_R = _z.ZIGGURAT_NOR_R, _z.ZIGGURAT_NOR_INV_R


@jit(inline=True)
def uniform(gen):
    """``rng.random()``: the bit generator's next double in [0, 1) (PCG64's ``next_double``: its top 53 bits
    of a draw, scaled; exact, and as exact through a signed integer, which converts in one instruction)."""
    if gen[3]:
        return np.float64(np.int64(pcg64_step(gen[3]) >> np.uint64(11))) * _TWO_M53
    return next_double(gen[1], gen[2])


@jit(inline=True)
def normal(gen):
    """``rng.standard_normal()``: numpy's ziggurat, operation for operation."""
    while True:
        r = next64(gen)
        idx = np.int64(r & np.uint64(0xFF))
        r = r >> np.uint64(8)
        sign = r & np.uint64(1)
        rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
        x = np.float64(np.int64(rabs)) * _WI[idx]  # rabs < 2^52: exact either way, signed in one instruction
        if sign:
            x = -x
        if rabs < _KI[idx]:
            return x  # 99.3 % of draws
        if idx == 0:  # the tail beyond r
            while True:
                xx = -_NOR_INV_R * np.log1p(-uniform(gen))
                yy = -np.log1p(-uniform(gen))
                if yy + yy > xx * xx:
                    return -(_NOR_R + xx) if (rabs >> np.uint64(8)) & np.uint64(1) else _NOR_R + xx
        elif (_FI[idx - 1] - _FI[idx]) * uniform(gen) + _FI[idx] < np.exp(-0.5 * x * x):
            return x


@jit(inline=True)
def fill_uniform(gen, out):
    """``out[:] = rng.random(len(out))``."""
    for i in range(len(out)):
        out[i] = uniform(gen)


@jit
def fill_normal(gen, out):
    """``out[:] = rng.standard_normal(len(out))``."""
    for i in range(len(out)):
        out[i] = normal(gen)
