"""Kernels draw a numpy Generator's own numbers (pipeloc_cli.draws): the same stream, bit for bit."""

from __future__ import annotations

import copy
import gc
import os
import pickle
import subprocess
import sys
import textwrap

import numpy as np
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


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**128 - 1), st.integers(0, 2**127 - 1), st.integers(1, 40))
def test_pcg64_stepped_in_place_is_numpys(state, inc, k):
    """The step kernels take (pcg64_step, in Python here; the fills above hold the kernels' to numpy) is
    numpy's PCG64: its raw draws from any state."""
    ours, numpys = np.random.PCG64(0), np.random.PCG64(0)
    for bg in (ours, numpys):
        bg.state = {"bit_generator": "PCG64", "state": {"state": state, "inc": 2 * inc + 1}, "has_uint32": 0,
                    "uinteger": 0}
    addr = draws._pcg64_state(ours)
    assert addr
    assert [draws.pcg64_step_in_python(addr) for _ in range(k)] == [int(v) for v in numpys.random_raw(k)]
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
        c, d = np.random.Generator(np.random.MT19937(11)), np.random.Generator(np.random.MT19937(11))
        draws.fill_normal(draws.handle(c), out)
        assert np.array_equal(out, d.standard_normal(2000)) and draws.uniform(draws.handle(c)) == d.random()
        print("ok")
    """)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
