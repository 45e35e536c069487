"""A numpy Generator's own random numbers, drawn inside compiled kernels (:mod:`pipeloc_cli.jit`).

A kernel that draws its random numbers itself, in the order the numpy code
drew them, keeps every seeded result of the filters while it saves the calls
(``rng.random(n)`` costs a microsecond and a pass over memory). The stream is
the generator's own: after a kernel has drawn k doubles the generator stands
where ``rng.random(k)`` would have left it.

- :func:`uniform` and :func:`fill_uniform` are ``Generator.random()``:
  numpy's ``next_double``;
- :func:`fill_normal` and :func:`normal` are ``Generator.standard_normal()``:
  numpy's ziggurat (``random_standard_normal`` in numpy's distributions.c),
  on its tables (:mod:`._ziggurat`), with libm's ``exp`` and ``log1p`` as
  numpy's C code calls them. ``standard_normal(n)`` is n of these in turn.

tests/test_draws.py holds them to the Generator's methods, bit for bit.

numpy's PCG64 (``default_rng``'s, every generator pipeloc makes) is stepped
in the kernels themselves: its 128-bit state is ``state * MULTIPLIER +
increment`` and each draw is the XSL-RR output of the new state (numpy's
pcg64.h): an LLVM intrinsic on 128-bit integers (:data:`pcg64_next`, the
state in registers), with a load and a store of the state's words in
numpy's order (:func:`pcg64_step`: a draw here and there). The fills keep
the state in registers through their loops: :func:`fill_normal` draws in
batches, then takes the ziggurat's common case of a whole batch as a loop of
its own, twice as fast as a normal at a time, where a call to the bit
generator through its address cost a fifth of a normal's time. Any other
generator (or a PCG64 whose memory is not laid out as here,
:func:`_pcg64_state`) is drawn through its own C functions (``next_uint64``
and ``next_double``, numpy's ``bit_generator.ctypes`` interface), a value at
a time.

A kernel gets the generator as :func:`handle`'s four addresses, an array
that keeps the generator alive. numba can take a Generator itself as an
argument, but unboxes it at 20 us a call, more than a filter's whole step.
Unlike numpy's own methods, the kernels do not take the generator's lock:
one generator is not to be drawn from in two threads at once.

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


# Where the words of a PCG64's state and increment are, by word order: (state's low, high, increment's low,
# high). numpy's pcg64.h holds them as two native 128-bit integers where the compiler has them (low word first
# on a little-endian machine), else as structs of (high, low) (MSVC).
_ORDERS = ((0, 1, 2, 3), (1, 0, 3, 2))
_LAYOUT: list = []  # (the C state's and the words' offsets in the object, word order), once found in this process


def _pcg64_state(bg) -> tuple[int, int]:
    """(The address of a PCG64's 128-bit state and increment, their word order), or (0, 0) where they are not
    where pipeloc steps them.

    numpy keeps them (``pcg64_random_t``) inside the bit generator's own object, and its C state
    (``state_address``) begins with a pointer to them. That pointer is read from memory only after the C
    state is found inside the object, aligned, and used only if it too points inside the object, aligned, at
    the four words ``bit_generator.state`` gives in one order and not the other. Any other layout reads as
    (0, 0): drawn through the C functions. The layout found is kept: a later PCG64 whose C state and words lie
    at the same offsets in its object is taken without reading its state (``bit_generator.state`` costs
    5 us)."""
    if type(bg) is not np.random.PCG64:
        return 0, 0
    lo, hi = id(bg), id(bg) + type(bg).__basicsize__
    c_state = bg.ctypes.state_address
    if not (lo <= c_state <= hi - 8 and c_state % 8 == 0):
        return 0, 0
    addr = ctypes.c_void_p.from_address(c_state).value or 0
    if not (lo <= addr <= hi - 32 and addr % 8 == 0):
        return 0, 0
    offsets = (c_state - lo, addr - lo)
    if _LAYOUT and _LAYOUT[0][0] == offsets:
        return addr, _LAYOUT[0][1]
    w = (ctypes.c_uint64 * 4).from_address(addr)
    st = bg.state["state"]
    found = [k for k, (a, b, c, d) in enumerate(_ORDERS)
             if (w[b] << 64 | w[a]) == st["state"] and (w[d] << 64 | w[c]) == st["inc"]]
    if len(found) != 1:  # neither order, or both (equal halves): not known
        return 0, 0
    _LAYOUT[:] = [(offsets, found[0])]
    return addr, found[0]


def handle(rng: np.random.Generator) -> np.ndarray:
    """The addresses a kernel draws ``rng``'s numbers by: its next_uint64, its next_double, its state, and
    where it is numpy's PCG64 its 128-bit state and their word order (:func:`_pcg64_state`; 0 and 0 where not).

    The array keeps ``rng`` alive (its buffer holds a reference), so the addresses stay valid while it does."""
    bg = rng.bit_generator
    c = bg.ctypes
    addr = [ctypes.cast(c.next_uint64, ctypes.c_void_p).value, ctypes.cast(c.next_double, ctypes.c_void_p).value,
            c.state_address, *_pcg64_state(bg)]
    buf = (ctypes.c_uint64 * 5)(*addr)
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
        v = self.proto(int(fn))(int(state))
        return np.uint64(v) if self.name == "next_uint64" else v  # as the kernel types it (numpy 1.x mixes no int)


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


class _Native(Lazy):
    """A part of PCG64's step for the kernels: an LLVM intrinsic (128-bit integers, which numba does not have)
    made by ``build``, and in Python (``NUMBA_DISABLE_JIT``) the same arithmetic on Python integers, ``python``."""

    def __init__(self, build, python):
        self.build, self.python = build, python
        self.dispatcher = None
        self.__doc__ = python.__doc__

    def compiled(self):
        if self.dispatcher is None:
            numba = import_numba()
            self.dispatcher = self.python if numba.config.DISABLE_JIT else self.build()
        return self.dispatcher

    def __call__(self, *args):
        return self.python(*args)


def _words(addr):
    return (ctypes.c_uint64 * 4).from_address(int(addr))


def _load_in_python(addr, order):
    """The PCG64 state and increment at ``addr`` in word ``order``: (state's low and high words, increment's)."""
    w, (a, b, c, d) = _words(addr), _ORDERS[int(order)]
    return np.uint64(w[a]), np.uint64(w[b]), np.uint64(w[c]), np.uint64(w[d])


def _store_in_python(addr, order, lo, hi) -> None:
    """The state at ``addr`` set to (lo, hi), in word ``order``."""
    w, (a, b, _, _) = _words(addr), _ORDERS[int(order)]
    w[a], w[b] = int(lo), int(hi)


def _next_in_python(lo, hi, inc_lo, inc_hi):
    """One step of the state (lo, hi): (its new low and high words, the draw of the new state)."""
    state = ((int(hi) << 64 | int(lo)) * PCG64_MULTIPLIER + (int(inc_hi) << 64 | int(inc_lo))) & _M128
    return np.uint64(state & _M64), np.uint64(state >> 64), np.uint64(pcg64_output(state))


def _intrinsics():
    """The three intrinsics: load, store, step in registers."""
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    i32, i64, i128 = ir.IntType(32), ir.IntType(64), ir.IntType(128)
    u64 = types.uint64

    def word(builder, p, order, k):
        """The address of word k of _ORDERS[0], in ``order`` (0 or 1): k, or k xor 1."""
        k = builder.xor(ir.Constant(i64, k), builder.and_(order, ir.Constant(i64, 1)))
        return builder.gep(p, [builder.trunc(k, i32)])

    @intrinsic
    def load(typingctx, addr, order):
        def codegen(context, builder, signature, args):
            p = builder.inttoptr(args[0], i64.as_pointer())
            vals = [builder.load(word(builder, p, args[1], k), align=8) for k in range(4)]
            return context.make_tuple(builder, signature.return_type, vals)

        return types.UniTuple(u64, 4)(types.int64, types.int64), codegen

    @intrinsic
    def store(typingctx, addr, order, lo, hi):
        def codegen(context, builder, signature, args):
            p = builder.inttoptr(args[0], i64.as_pointer())
            builder.store(args[2], word(builder, p, args[1], 0), align=8)
            builder.store(args[3], word(builder, p, args[1], 1), align=8)
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, u64, u64), codegen

    @intrinsic
    def next_(typingctx, lo, hi, inc_lo, inc_hi):
        def codegen(context, builder, signature, args):
            def join(lo, hi):
                return builder.or_(builder.shl(builder.zext(hi, i128), ir.Constant(i128, 64)), builder.zext(lo, i128))

            state = builder.add(builder.mul(join(args[0], args[1]), ir.Constant(i128, PCG64_MULTIPLIER)),
                                join(args[2], args[3]))
            x = builder.xor(builder.trunc(builder.lshr(state, ir.Constant(i128, 64)), i64), builder.trunc(state, i64))
            rot = builder.trunc(builder.lshr(state, ir.Constant(i128, 122)), i64)
            rotr = builder.module.declare_intrinsic("llvm.fshr", [i64], fnty=ir.FunctionType(i64, [i64, i64, i64]))
            out = builder.call(rotr, [x, x, rot])  # XSL-RR: a funnel shift of x with itself is x rotated right
            vals = [builder.trunc(state, i64), builder.trunc(builder.lshr(state, ir.Constant(i128, 64)), i64), out]
            return context.make_tuple(builder, signature.return_type, vals)

        return types.UniTuple(u64, 3)(u64, u64, u64, u64), codegen

    return load, store, next_


_BUILT: list = []


def _built(k):
    if not _BUILT:
        _BUILT.extend(_intrinsics())
    return _BUILT[k]


pcg64_load = _Native(lambda: _built(0), _load_in_python)
pcg64_store = _Native(lambda: _built(1), _store_in_python)
pcg64_next = _Native(lambda: _built(2), _next_in_python)  # a step of the state held in registers, and its draw


@jit(inline=True)
def pcg64_step(gen):
    """The next draw of the PCG64 of handle ``gen``, its state stepped in memory (a draw here and there)."""
    lo, hi, inc_lo, inc_hi = pcg64_load(gen[3], gen[4])
    lo, hi, r = pcg64_next(lo, hi, inc_lo, inc_hi)
    pcg64_store(gen[3], gen[4], lo, hi)
    return r


_KI, _WI, _FI = _z.KI, _z.WI, _z.FI
_NOR_R, _NOR_INV_R = _z.ZIGGURAT_NOR_R, _z.ZIGGURAT_NOR_INV_R
# Draws made at a time for the normals that take them (fill_normal): at most one a normal still to draw.
_BATCH = 64


@jit(inline=True)
def _unit(r):
    """PCG64's ``next_double`` of the draw ``r``: its top 53 bits, scaled (exact, and as exact through a signed
    integer, which converts in one instruction)."""
    return np.float64(np.int64(r >> np.uint64(11))) * _TWO_M53


@jit(inline=True)
def uniform(gen):
    """``rng.random()``: the bit generator's next double in [0, 1)."""
    if gen[3]:
        return _unit(pcg64_step(gen))
    return next_double(gen[1], gen[2])


@jit(inline=True)
def _rectangle(r):
    """numpy's ziggurat on the draw ``r``, its common case: (x, its layer, the bits of |x|, whether x lies in
    the layer's rectangle, as 98.5 % of draws do)."""
    idx = np.int64(r & np.uint64(0xFF))
    r = r >> np.uint64(8)
    sign = r & np.uint64(1)
    rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
    x = np.float64(np.int64(rabs)) * _WI[idx]  # rabs < 2^52: exact either way, signed in one instruction
    if sign:
        x = -x
    return x, idx, rabs, rabs < _KI[idx]


@jit(inline=True)
def _tail(rabs, u1, u2):
    """numpy's ziggurat beyond r (layer 0), given two uniforms: the normal, or NaN where they are rejected."""
    xx = -_NOR_INV_R * np.log1p(-u1)
    yy = -np.log1p(-u2)
    if yy + yy > xx * xx:
        return -(_NOR_R + xx) if (rabs >> np.uint64(8)) & np.uint64(1) else _NOR_R + xx
    return np.nan


@jit(inline=True)
def _wedge(idx, x, u):
    """numpy's ziggurat: whether ``x``, outside its layer's rectangle, lies under the density, given a uniform."""
    return (_FI[idx - 1] - _FI[idx]) * u + _FI[idx] < np.exp(-0.5 * x * x)


# What fill_normal's next draw is for: a new normal, the wedge's uniform, the first or the second of the
# tail's. It draws at one place and calls each of the ziggurat's functions there once: numba types and
# inlines each call on its own, a tenth of a second each.
_NEW, _WEDGE, _TAIL, _TAIL2 = 0, 1, 2, 3


@jit(inline=True)
def normal(gen):
    """``rng.standard_normal()``: :func:`fill_normal` of one."""
    out = np.empty(1)
    fill_normal(gen, out)
    return out[0]


@jit(inline=True)
def fill_uniform(gen, out):
    """``out[:] = rng.random(len(out))``; PCG64's state in registers through the loop."""
    s, order = gen[3], gen[4]
    if s == 0:
        for i in range(len(out)):
            out[i] = uniform(gen)
        return
    lo, hi, inc_lo, inc_hi = pcg64_load(s, order)
    for i in range(len(out)):
        lo, hi, r = pcg64_next(lo, hi, inc_lo, inc_hi)
        out[i] = _unit(r)
    pcg64_store(s, order, lo, hi)


@jit
def fill_normal(gen, out):
    """``out[:] = rng.standard_normal(len(out))``: numpy's ziggurat, operation for operation.

    For PCG64 the draws come in batches of :data:`_BATCH`: drawing, with the state in registers, and the
    ziggurat's common case each run as a loop of their own, twice as fast as a normal at a time. The normals
    then take the draws in order, one outside its rectangle (1.5 % of draws) the next as its uniforms, as
    the ziggurat takes the generator's next. Any other generator is drawn a value at a time, through its C
    functions: a draw for a new normal by ``next_uint64``, a uniform by ``next_double``."""
    m = len(out)
    s, order = gen[3], gen[4]
    raw, xs, inside = np.empty(_BATCH, dtype=np.uint64), np.empty(_BATCH), np.empty(_BATCH, dtype=np.bool_)
    lo = hi = inc_lo = inc_hi = np.uint64(0)
    if s:
        lo, hi, inc_lo, inc_hi = pcg64_load(s, order)
    cur = n = i = 0
    want = _NEW
    x, idx, rabs, u1 = 0.0, 0, np.uint64(0), 0.0
    while i < m:
        if s and cur == n:
            n = min(_BATCH, m - i)  # at most one draw a normal still to draw: none that numpy would not make
            for k in range(n):
                lo, hi, r = pcg64_next(lo, hi, inc_lo, inc_hi)
                raw[k] = r
            for k in range(n):
                xs[k], _, _, inside[k] = _rectangle(raw[k])
            cur = 0
        if want == _NEW:
            if s:
                while cur < n and inside[cur]:  # the common case, a run of them
                    out[i] = xs[cur]
                    i += 1
                    cur += 1
                if cur == n:
                    continue
                r = raw[cur]
                cur += 1
            else:
                r = next_uint64(gen[0], gen[2])
            x, idx, rabs, ok = _rectangle(r)
            if ok:  # another generator's common case
                out[i] = x
                i += 1
            else:
                want = _TAIL if idx == 0 else _WEDGE
            continue
        if s:
            u = _unit(raw[cur])
            cur += 1
        else:
            u = next_double(gen[1], gen[2])
        if want == _WEDGE:
            want = _NEW  # x, or the normal drawn again
            if _wedge(idx, x, u):
                out[i] = x
                i += 1
        elif want == _TAIL:
            u1, want = u, _TAIL2
        else:
            t = _tail(rabs, u1, u)
            want = _NEW if t == t else _TAIL
            if t == t:
                out[i] = t
                i += 1
    if s:
        pcg64_store(s, order, lo, hi)
