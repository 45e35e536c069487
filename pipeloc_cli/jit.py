"""Compiled kernels (numba): one loop in place of many numpy calls, with the same results bit for bit.

A filter step at a hundred particles costs what its numpy calls cost, about a
microsecond each whatever their size, and at 100 000 particles what its passes
over memory cost; a kernel makes one call and one pass. Each kernel is the only
implementation of its equation (there is no numpy copy to keep in step), and is
written to do the same IEEE operations in the same order as the numpy
expressions it replaced, so seeded results do not change
(``benchmarks/check_identity.py``):

- no ``fastmath``: no reassociation, no fused multiply-add;
- sums of many floats use :func:`pipeloc_cli.exact.pairwise_sum`, numpy's own summation order;
- in the hybrid filter, functions whose numpy and libm results can differ in
  the last bit (``exp``, ``sin``, ``cos`` have SIMD versions in numpy) stay in
  numpy, outside the kernels; the continuous filter's distances and ``exp``
  are its kernels' since decision D23 (docs/decisions.md);
- the random numbers are numpy's generator's: drawn by numpy, or in a kernel
  in the order numpy drew them, PCG64 stepped there and any other generator
  by its own C functions (:mod:`pipeloc_cli.draws`);
- a kernel's ``exp``, ``sin`` and ``cos`` are libm's, but in the continuous
  step's loops over particles, which take :mod:`pipeloc_cli.elementary`'s
  (fdlibm's algorithms in IEEE operations: vectorised, and the same bits on
  every host and C library, D26). numba would replace libm's in a vectorised
  loop by Intel's SVML where its LLVM is built for it and ``icc_rt`` is
  installed (conda's numba), whose last bits differ from libm's (D25).
  ``NUMBA_DISABLE_INTEL_SVML`` is set here, before numba is imported, unless
  the environment sets it.

A kernel called once per element of a loop should take no arrays: numba
counts references to each array argument at every call, which costs more
than a few multiplies. At the filter's level, each array argument costs a
tenth of a microsecond a call and each array a kernel returns half a
microsecond: a step passes a map's tables packed in one array
(:func:`pack`) and gathers into arrays numpy made.

A kernel is compiled at its first use (so a command that runs no filter never
imports numba) and the compiled code is cached on disk (``cache=True``:
``__pycache__`` beside the module, or numba's user-wide cache where that is
not writable), so only the first run on a machine pays the compilation; ``NUMBA_DISABLE_JIT=1`` runs the
same kernels as plain Python, for debugging. Numba keys a kernel's cache by
its own file, but links the kernels it calls, and the constants it reads,
from other files into the cached code: a kernel's cache here is keyed by the
source of every module kernels are made of too (:func:`kernels_stamp`), so
that editing one, or updating the package in place, compiles them afresh
rather than running a callee's old code (or crashing, where its arguments
changed). Numba cannot load a recursive function from its cache (the process
crashes), so no kernel recurses; tests/test_jit.py runs the cached kernels in
a second process. Each compile runs with the garbage collector paused
(:func:`_collector_paused_listener`), from a frame that leaves room on
CPython's frame stack (:func:`_in_room`) and with numba's inliner copying a
callee's scope once (:func:`_share_scope_copies`); no kernel has a C-callable
wrapper (``no_cfunc_wrapper``). All of these only make compiling quicker: each
kernel's own code is the same.
"""

from __future__ import annotations

import functools
import hashlib
import os
import threading
from pathlib import Path

os.environ.setdefault("NUMBA_DISABLE_INTEL_SVML", "1")  # libm's bits on every install (D25); read at numba's import

import numpy as np


def import_numba():
    """numba, its compiler's registries loaded without scipy's linear algebra (where nothing imported it yet).

    numba loads its registries at a process's first compile or cache load, and one of their modules
    (``numba.np.arraymath``) imports ``scipy.linalg`` only to learn whether ``np.dot`` and ``np.convolve`` in a
    kernel may call BLAS: 0.2 s of CPU in a process that runs the hybrid or grid filter (the continuous
    filter's candidate grid imports it anyway, with ``scipy.spatial``). No kernel here calls either
    (tests/test_jit.py), so the registries are loaded here, by numba's own ``refresh`` and in its order,
    with ``scipy.linalg`` unimportable for the moment; numba's own linear algebra still imports scipy when a
    kernel uses it, and every other importer finds it as ever. It also registers, once, the listener that
    pauses the garbage collector while a kernel compiles (:func:`_collector_paused_listener`), and makes
    numba's inliner copy a callee's scope once while one does (:func:`_share_scope_copies`).
    """
    import sys

    import numba

    if "numba.np.arraymath" not in sys.modules and "scipy.linalg" not in sys.modules:
        from numba.core.registry import cpu_target

        sys.modules["scipy.linalg"] = None  # import raises ImportError: numba takes it as "no BLAS"
        try:
            cpu_target.target_context.refresh()  # what numba runs before every compile and cache load
        finally:
            del sys.modules["scipy.linalg"]
    if not _PAUSE:
        from numba.core import event

        _PAUSE.append(_collector_paused_listener(event.Listener)())
        event.register("numba:compile", _PAUSE[0])
        _share_scope_copies(lambda: _PAUSE[0].ours)
    return numba


_PAUSE: list = []  # the listener of import_numba, once registered


def _collector_paused_listener(base):
    """A numba ``numba:compile`` listener that pauses Python's cyclic garbage collector while numba compiles
    one of pipeloc's kernels (with its callees, whose compiles nest in it).

    Compiling allocates millions of short-lived objects (numba's IR, typing, LLVM's IR text), which set off
    collections that each scan every tracked object of the process, numba's own registries and, in a test
    run or a sweep, everything else alive: 1.0-1.1 s of CPU of a hybrid localize's 15 s from an empty
    cache, more in a large process (docs/benchmarks.md, "Kernels compiled once"). Paused, the compile's
    objects stay in the youngest generation; one collection of that generation at the end frees the
    compile's cycles, having scanned them once. The price is the garbage of one kernel's compile held until
    it ends: 40-45 MB more at the peak of a first localize. A compile that is not pipeloc's (the caller's own
    kernels) is left as numba runs it, and a collector the caller disabled stays disabled. numba compiles
    under its global compiler lock, so ``depth`` counts the compiles nested in one thread's."""
    import gc

    class Paused(base):
        def __init__(self):
            self.depth = 0
            self.ours = False  # a compile of pipeloc's is under way (the outermost one, callees' nested in it)
            self.paused = False

        def on_start(self, event):
            if self.depth == 0:
                self.ours = _ours(event)
                if self.ours and gc.isenabled():
                    gc.disable()
                    self.paused = True
            self.depth += 1

        def on_end(self, event):
            self.depth -= 1
            if self.depth == 0:
                self.ours = False
                if self.paused:
                    self.paused = False
                    gc.collect(0)
                    gc.enable()

    return Paused


def _share_scope_copies(active) -> None:
    """Make numba's inliner copy a callee's scope once, not once for each of its blocks, while ``active()``.

    numba inlines a call to an ``inline="always"`` kernel by copying the callee's IR
    (``InlineWorker.inline_ir``), twice, each block by a ``copy.deepcopy`` of its own. Every block refers to the
    callee's scope, which holds every variable of the callee, so each block's copy copies all of them again: the
    cost is the callee's blocks times its variables. The copies of the mode's kernel
    (:func:`~pipeloc_cli.filters.mode._mode`), a large one, and of its callees were about a tenth of the hybrid
    filter's first compile (docs/benchmarks.md, "A fresh install's compiling, by stage"). Here, while one of
    pipeloc's kernels compiles (``active``: the listener of :func:`import_numba`), the blocks that share a scope
    share one ``deepcopy`` memo within an inlining: one copy of the scope and its variables, which numba then
    renames into the caller and drops, as before. The blocks' copies are otherwise the same, and the code numba
    emits is the same, byte for byte (tests/test_jit.py). Any other compile, and a numba whose inliner is not
    laid out as this expects, are left as numba makes them."""
    import copy

    try:
        from numba.core import inline_closurecall as ic
        from numba.core import ir
    except ImportError:  # pragma: no cover - another numba's layout
        return
    worker = getattr(ic, "InlineWorker", None)
    inline_ir = getattr(worker, "inline_ir", None)
    if inline_ir is None or getattr(inline_ir, "shares_scope", False) or getattr(ic, "copy", None) is not copy:
        return

    class BlockCopies:
        """The ``copy`` module as inline_ir sees it: a block's deepcopy with the memo of its scope's blocks."""

        def __init__(self):
            self.memos = {}

        def deepcopy(self, x, memo=None):
            if memo is None and isinstance(x, ir.Block):
                memo = self.memos.setdefault(id(x.scope), {})
            return copy.deepcopy(x, memo)

        def __getattr__(self, name):
            return getattr(copy, name)

    @functools.wraps(inline_ir)
    def shared(self, *args, **kwargs):
        if not active():
            return inline_ir(self, *args, **kwargs)
        ic.copy = BlockCopies()  # inline_ir's module global: its two copies of the callee, and nothing else
        try:
            return inline_ir(self, *args, **kwargs)
        finally:
            ic.copy = copy

    shared.shares_scope = True
    worker.inline_ir = shared


def _ours(event) -> bool:
    fn = getattr(event.data.get("dispatcher"), "py_func", None)
    return (getattr(fn, "__module__", None) or "").startswith(__package__ + ".")  # None: a function made by exec


class Lazy:
    """A name kernels call that becomes numba's when the first of them is compiled (:meth:`compiled`)."""

    def compiled(self):  # pragma: no cover - every subclass has its own
        raise NotImplementedError


class _Kernel(Lazy):
    """A kernel compiled with numba on first use: commands that run no filter (simulate, score, plot, ...)
    import neither numba nor LLVM (0.3 s and 56 MB a process).

    On first call, or when a kernel that calls it is compiled, the kernel is compiled (or loaded from the
    cache) and the name in its module is rebound to numba's dispatcher, so later calls go straight to it.
    """

    def __init__(self, fn, options=None):
        self.fn, self.options = fn, options or {}
        self.dispatcher = None
        self.__doc__, self.__name__, self.__wrapped__ = fn.__doc__, fn.__name__, fn

    def compiled(self):
        if self.dispatcher is None:
            numba = import_numba()
            g = self.fn.__globals__
            for name in self.fn.__code__.co_names:  # the kernels it calls must be numba's before it is typed
                if isinstance(g.get(name), Lazy):
                    g[name] = g[name].compiled()
            # no_cfunc_wrapper: no C-callable wrapper (for ctypes or a first-class function, neither used here) to
            # lower, optimize and emit with every kernel: 1.3-2.8 % of a filter's first compile
            options = {"nogil": True, "no_cfunc_wrapper": True, **self.options}
            try:
                self.dispatcher = numba.njit(cache=True, **options)(self.fn)
            except RuntimeError:  # "cannot cache function ...: no locator available": compile in every process
                self.dispatcher = numba.njit(**options)(self.fn)
            else:
                _key_by_kernels(self.dispatcher)
            _give_room(self.dispatcher)
            if g.get(self.fn.__name__) is self:
                g[self.fn.__name__] = self.dispatcher
        return self.dispatcher

    def __call__(self, *args):
        return self.compiled()(*args)


def _in_room(compile_, sig):
    """``compile_(sig)``, called from a frame that leaves room on CPython's frame stack for the whole compile.

    CPython (3.11 on) keeps Python frames on a stack of 16 KiB chunks and frees a chunk the moment the first
    frame in it returns, so a recursion whose depth goes up and down across a chunk's edge maps and unmaps
    a chunk at every crossing. numba's inliner copies each block of a callee's IR with ``copy.deepcopy``,
    which goes down and up a few frames for every variable of the callee. Where the edge falls among them,
    which depends only on how deep the stack was when the compile began (a command, a test, a sweep's
    worker and the demo's each begin at a depth of their own), a hybrid localize made a million ``mmap``
    and ``munmap`` calls: 9.7 s of system time in a test, against 0.3 s (docs/benchmarks.md, "Compiling
    with room on the frame stack"). This frame declares a value stack of
    :data:`_ROOM_SLOTS` slots, which it never uses: CPython makes it a chunk of 8 MiB, and every frame of
    the compile fits in the half this frame leaves, so no recursion in it crosses an edge. The pages are
    only mapped, never touched, but for the first."""
    return compile_(sig)


_ROOM_SLOTS = (1 << 19) + 64  # 4 MiB and a little: CPython's chunk for it doubles to 8 MiB
try:
    _in_room.__code__ = _in_room.__code__.replace(co_stacksize=_ROOM_SLOTS)
except (AttributeError, TypeError, ValueError):  # not CPython's code objects: no such stack to make room on
    pass
_ROOM = threading.local()  # .on: this thread's compile runs in _in_room


def _give_room(dispatcher) -> None:
    """Make each of ``dispatcher``'s compiles, with the compiles nested in it, run from :func:`_in_room`'s frame
    (numba's dispatcher compiles a signature through its own ``compile`` method, wherever it is asked to)."""
    compile_ = getattr(dispatcher, "compile", None)
    if compile_ is None:  # NUMBA_DISABLE_JIT: the plain function
        return

    def compile(sig):
        if getattr(_ROOM, "on", False):  # a callee's, typed inside a compile already in the room
            return compile_(sig)
        _ROOM.on = True
        try:
            return _in_room(compile_, sig)
        finally:
            _ROOM.on = False

    compile.__wrapped__ = compile_
    dispatcher.compile = compile


# The modules kernels are made of, and the constants they read: the package's own, its filters' and its network's
# (not its commands', flows' or logs').
_KERNEL_DIRS = ("", "filters", "network")


@functools.lru_cache(maxsize=1)
def kernels_stamp() -> bytes:
    """The sha-256 of the names and source of every module in :data:`_KERNEL_DIRS`."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for sub in _KERNEL_DIRS:
        for path in sorted((root / sub).glob("*.py")):
            h.update(f"{sub}/{path.name}\0".encode())
            h.update(path.read_bytes())
    return h.digest()


def _key_by_kernels(dispatcher) -> None:
    """Add :func:`kernels_stamp` to the stamp numba's cache of ``dispatcher`` stores and checks (its source
    file's hash): its cached code is then used only with the modules it was compiled from. Where numba's
    cache is not laid out as this expects, it is left as numba makes it."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is not None and hasattr(cache_file, "_source_stamp"):
        cache_file._source_stamp = (cache_file._source_stamp, kernels_stamp())


def jit(fn=None, *, inline: bool = False):
    """Make ``fn`` a compiled kernel (:class:`_Kernel`): ``numba.njit`` with its code cached on disk,
    compiled at first use; where there is nowhere to cache (a read-only install without a writable home)
    compiled in every process, rather than failing.

    ``inline``: typed and compiled into each kernel that calls it (numba's ``inline="always"``); a call
    from Python compiles it on its own as ever. For small helpers, and for a kernel only one kernel calls
    on a filter's usual path: numba compiles a plain kernel as a library of its own, then links it into
    each caller, where LLVM optimizes it and emits its machine code again, so a callee of one caller is
    compiled twice (docs/benchmarks.md, "Kernels compiled once"). A kernel that several kernels of a run,
    or Python too, call on the usual path stays plain: each caller would compile an inlined one anew.
    numba's inliner copies the callee's IR at a cost that grows with the square of its size (a second for
    the mode's :func:`~pipeloc_cli.filters.mode._mode`), still less than its library cost. ``inline`` also
    spares a compilation for each constant a caller passes: numba types a constant argument as a literal
    and compiles a plain kernel once per literal value.
    """
    if fn is None:
        return lambda f: jit(f, inline=inline)
    return _Kernel(fn, {"inline": "always"} if inline else None)


def pack(tables, dtype) -> np.ndarray:
    """The 1-D tables in one array, for one kernel argument instead of many (numba unboxes each array argument
    at every call, a tenth of a microsecond): a header of k + 1 offsets for k tables, then the tables in
    turn, each converted to ``dtype``. :func:`part` reads table i back as a view."""
    sizes = [len(t) for t in tables]
    off = np.cumsum([len(tables) + 1] + sizes)
    return np.concatenate([off.astype(dtype)] + [np.asarray(t).astype(dtype) for t in tables])


@jit(inline=True)
def part(packed, i):
    """Table ``i`` of a :func:`pack`: a view."""
    return packed[np.int64(packed[i]) : np.int64(packed[i + 1])]
