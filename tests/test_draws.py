"""Kernels draw a numpy Generator's own numbers (pipeloc_cli.draws): the same stream, bit for bit."""

from __future__ import annotations

import copy
import ctypes
import gc
import os
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli import draws
from pipeloc_cli._ziggurat import ZIGGURAT_NOR_R


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2**63 - 1), st.integers(0, 3000), st.integers(0, 300))
def test_kernel_draws_are_the_generators_own(seed, n_normal, n_uniform):
    ours, numpys = np.random.default_rng(seed), np.random.default_rng(seed)
    h = draws.handle(ours)
    out = np.empty(n_normal)
    draws.fill_normal(h, out)
    assert np.array_equal(out, numpys.standard_normal(n_normal))
    out = np.empty(n_uniform)
    draws.fill_uniform(h, out)
    assert np.array_equal(out, numpys.random(n_uniform))
    assert draws.normal(h) == numpys.standard_normal()
    assert draws.uniform(h) == numpys.random()
    # The generator stands where numpy's calls would have left it, for numpy's own methods too.
    assert ours.integers(0, 2**62) == numpys.integers(0, 2**62)
    assert np.array_equal(ours.standard_normal(5), numpys.standard_normal(5))


def _pcg64(state: int, inc: int) -> np.random.PCG64:
    bg = np.random.PCG64(0)
    bg.state = {"bit_generator": "PCG64", "state": {"state": state, "inc": inc}, "has_uint32": 0, "uinteger": 0}
    return bg


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**128 - 1), st.integers(0, 2**127 - 1), st.integers(1, 40))
def test_pcg64_stepped_here_is_numpys_from_any_state(state, inc, k):
    """PCG64's step as the kernels take it is numpy's from any state and increment: in Python (the load, the
    step in registers, the store), and compiled, through the fills and the single draws."""
    ours, numpys = _pcg64(state, 2 * inc + 1), _pcg64(state, 2 * inc + 1)
    addr, order = draws._pcg64_state(ours)
    assert addr
    raw = []
    for _ in range(k):
        lo, hi, inc_lo, inc_hi = draws._load_in_python(addr, order)
        lo, hi, r = draws._next_in_python(lo, hi, inc_lo, inc_hi)
        draws._store_in_python(addr, order, lo, hi)
        raw.append(int(r))
    assert raw == [int(v) for v in numpys.random_raw(k)]
    assert ours.state == numpys.state
    g, ref = np.random.Generator(ours), np.random.Generator(numpys)
    h = draws.handle(g)
    out = np.empty(k)
    draws.fill_uniform(h, out)
    assert np.array_equal(out, ref.random(k))
    draws.fill_normal(h, out)
    assert np.array_equal(out, ref.standard_normal(k))
    assert draws.uniform(h) == ref.random() and draws.normal(h) == ref.standard_normal()
    assert ours.state == numpys.state


@pytest.mark.parametrize("order", [0, 1])
def test_either_word_order_is_stepped_as_numpy_steps_it(order):
    """The state's words in numpy's other layout (structs of high and low words, as MSVC builds it), on a
    buffer of four words with a handle made for it: the same draws, and the buffer left holding numpy's
    state in that order."""
    state, inc = 0x0123456789ABCDEF_FEDCBA9876543210, 0x5851F42D4C957F2D_14057B7EF767814F
    words = [state & (2**64 - 1), state >> 64, inc & (2**64 - 1), inc >> 64]
    buf = (ctypes.c_uint64 * 4)(*(words if order == 0 else [words[1], words[0], words[3], words[2]]))
    h = np.array([0, 0, 0, ctypes.addressof(buf), order], dtype=np.int64)
    ref = np.random.Generator(_pcg64(state, inc))
    for n in (1, 70, 3000):
        out = np.empty(n)
        draws.fill_normal(h, out)
        assert np.array_equal(out, ref.standard_normal(n))
        draws.fill_uniform(h, out)
        assert np.array_equal(out, ref.random(n))
    assert draws.uniform(h) == ref.random()
    st_ = ref.bit_generator.state["state"]
    want = [st_["state"] & (2**64 - 1), st_["state"] >> 64, st_["inc"] & (2**64 - 1), st_["inc"] >> 64]
    assert list(buf) == (want if order == 0 else [want[1], want[0], want[3], want[2]])


def test_rare_normals_at_a_batch_edge_are_numpys():
    """Normals outside their rectangle (the wedge's uniform, the tail's two) as the last or next to last draw
    of fill_normal's batch, or the first of a batch of one: their uniforms come from the next batch, which
    holds no more draws than normals still to draw. Found in a raw stream, then reached with advance()."""
    from pipeloc_cli._ziggurat import KI

    raw = np.random.PCG64(123).random_raw(400_000)
    idx = (raw & 0xFF).astype(np.int64)
    outside = ((raw >> 9) & 0x000FFFFFFFFFFFFF) >= KI[idx]
    tails, wedges = np.flatnonzero(outside & (idx == 0))[:6], np.flatnonzero(outside & (idx != 0))[:6]
    assert len(tails) == 6 and len(wedges) == 6
    b = draws._BATCH
    for p in np.concatenate([tails, wedges]):
        for at in (b - 1, b - 2, 0):
            if p < at:
                continue
            for m in (b, at + 1, at + 2, 3 * b):
                ours, numpys = np.random.PCG64(123), np.random.PCG64(123)
                ours.advance(int(p - at))
                numpys.advance(int(p - at))
                out = np.empty(m)
                draws.fill_normal(draws.handle(np.random.Generator(ours)), out)
                assert np.array_equal(out, np.random.Generator(numpys).standard_normal(m)), (p, at, m)
                assert ours.state == numpys.state


def test_pcg64_is_stepped_in_the_kernels_and_other_generators_through_their_functions():
    assert draws.handle(np.random.default_rng(1))[3] != 0  # every generator pipeloc makes

    class Sub(np.random.PCG64):
        pass

    for make in (np.random.MT19937, np.random.Philox, np.random.SFC64, np.random.PCG64DXSM, Sub):
        ours, numpys = np.random.Generator(make(4)), np.random.Generator(make(4))
        h = draws.handle(ours)
        assert h[3] == 0, make  # not stepped in place: through its C functions
        out = np.empty(3000)
        draws.fill_normal(h, out)
        assert np.array_equal(out, numpys.standard_normal(3000)), make
        draws.fill_uniform(h, out)
        assert np.array_equal(out, numpys.random(3000)), make
        assert draws.normal(h) == numpys.standard_normal() and draws.uniform(h) == numpys.random()
        assert ours.integers(0, 2**62, 5).tolist() == numpys.integers(0, 2**62, 5).tolist()  # left where numpy leaves it


def test_every_path_of_the_ziggurat_is_numpys():
    """Enough normals to take the tail beyond r (idx 0) and the wedges' rejections many times over:
    P(|x| > r) = 2.6e-4, so 400 000 draws hold about a hundred tail draws."""
    ours, numpys = np.random.default_rng(7), np.random.default_rng(7)
    out = np.empty(400_000)
    draws.fill_normal(draws.handle(ours), out)
    assert np.array_equal(out, numpys.standard_normal(len(out)))
    assert (np.abs(out) > ZIGGURAT_NOR_R).sum() > 30


def test_normals_across_batches_are_numpys():
    """fill_normal draws PCG64 in batches of _BATCH (at most one a normal still to draw), a normal outside its
    rectangle taking the batch's next draws as its uniforms: every size around a batch's edges, fill after fill
    from one generator, with numpy's calls between, is numpy's stream."""
    b = draws._BATCH
    ours, numpys = np.random.default_rng(21), np.random.default_rng(21)
    h = draws.handle(ours)
    for n in (1, 2, b - 1, b, b + 1, 2 * b - 1, 2 * b, 2 * b + 1, 3 * b + 5, 1000, 5000):
        for _ in range(3):
            out = np.empty(n)
            draws.fill_normal(h, out)
            assert np.array_equal(out, numpys.standard_normal(n)), n
        assert ours.random() == numpys.random()


def test_a_handle_keeps_its_generator_alive():
    rng = np.random.default_rng(5)
    assert draws.handle(rng).base.generator is rng
    del rng
    h = draws.handle(np.random.default_rng(5))  # the only reference to the generator is the handle's
    gc.collect()
    out = np.empty(100)
    draws.fill_normal(h, out)
    assert np.array_equal(out, np.random.default_rng(5).standard_normal(100))


def test_interleaved_with_numpys_calls():
    ours, numpys = np.random.default_rng(3), np.random.default_rng(3)
    h = draws.handle(ours)
    for k in range(50):
        a = np.empty(k)
        draws.fill_normal(h, a)
        assert np.array_equal(a, numpys.standard_normal(k))
        assert np.array_equal(ours.random(k), numpys.random(k))


class Holder:
    """A filter's two attributes: its generator and the kernels' handle on it."""


def test_handles_follow_the_generator_and_copies_start_empty():
    hold = Holder()
    hold.handles, hold.rng = draws.Handles(), np.random.default_rng(1)
    first = hold.handles.of(hold.rng)
    assert hold.handles.of(hold.rng) is first
    hold.rng = np.random.default_rng(1)
    assert not np.array_equal(hold.handles.of(hold.rng), first)  # another generator: another state address
    before = hold.rng.bit_generator.state
    for twin in (copy.deepcopy(hold), pickle.loads(pickle.dumps(hold))):
        assert twin.handles._rng is None
        a = np.empty(10)
        draws.fill_uniform(twin.handles.of(twin.rng), a)
        assert np.array_equal(a, copy.deepcopy(hold.rng).random(10))
    assert hold.rng.bit_generator.state == before  # the copies drew from their own generators


def test_the_same_draws_without_numba():
    """Under NUMBA_DISABLE_JIT the kernels run as Python and call the bit generator through ctypes."""
    code = textwrap.dedent("""
        import numpy as np
        from pipeloc_cli import draws
        a, b = np.random.default_rng(11), np.random.default_rng(11)
        out = np.empty(2000)
        draws.fill_normal(draws.handle(a), out)
        assert np.array_equal(out, b.standard_normal(2000))
        assert draws.uniform(draws.handle(a)) == b.random()
        u = np.empty(300)
        draws.fill_uniform(draws.handle(a), u)
        assert np.array_equal(u, b.random(300))
        c, d = np.random.Generator(np.random.MT19937(11)), np.random.Generator(np.random.MT19937(11))
        draws.fill_normal(draws.handle(c), out)
        assert np.array_equal(out, d.standard_normal(2000)) and draws.uniform(draws.handle(c)) == d.random()
        print("ok")
    """)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
