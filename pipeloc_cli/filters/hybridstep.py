"""The hybrid filter's step as compiled loops (:mod:`pipeloc_cli.jit`): eq. 18's move, the passage through
nodes (eq. 19's transition), eq. 21's weights without a detection and eq. 22-23's turn kernel.

Each loop does numpy's operations in numpy's order, so the filter's seeded numbers are the numpy
code's; ``exp`` stays in numpy, in :mod:`.hybrid`, which calls these. The random numbers are the
filter's generator's, drawn here (:mod:`pipeloc_cli.draws`) in the order the numpy code drew them.
"""

from __future__ import annotations

import numpy as np

from ..draws import fill_uniform, normal, uniform
from ..jit import jit, pack, pairwise_sum, part
from .resampling import residual_hits
from ..network.model import TWO_PI


# The map's integer tables a step reads, packed in this order into one array (pipeloc_cli.jit.pack): the
# incidence of each link at its start and end node (link_end_slot, flattened), each link's end nodes, and the
# CSR adjacency's degree, row pointer, link and end of each row.
NET = ("slot", "u", "v", "deg", "ptr", "alink", "aend")


def pack_net(hmap) -> np.ndarray:
    return pack([hmap.link_end_slot.ravel(), hmap.link_u, hmap.link_v, hmap.degree, hmap.adj_ptr, hmap.adj_link,
                 hmap.adj_end], np.int64)


@jit
def predict(gen, u, scale, dx, x, d, idx, rows, net, L, passed, arr_row, max_passes):
    """Eq. 18 and the passage through nodes, in place: returns how many particles reached a node. Where some
    did, ``passed`` gets the nodes each particle passed and ``arr_row`` (with ``rows``) the row of its last
    arrival (-1: none); both are left as they were where none did.

    ``u``: each particle's eq. 4 drift, or empty for eq. 18's standard normals, drawn here as
    ``rng.standard_normal(M)`` would; then each pass draws its uniforms as ``rng.random(len(j))``."""
    M = len(x)
    over = np.empty(M)
    j = np.empty(M, dtype=np.int64)
    n = advance(gen, u, scale, dx, x, d, idx, L, over, j)
    n_first = n
    if n == 0:
        return 0
    passed[:] = 0
    if rows:
        arr_row[:] = -1
    for _ in range(max_passes):
        if n == 0:
            break
        # Into another link at the node ahead, uniformly (eq. 19's transition); those still beyond its far
        # end pass the next node too.
        n = pass_nodes(gen, j[:n], idx, d, x, over, passed, arr_row, rows, net, L)
    for q in range(n):  # only a cycle of zero-length links gets here
        i = j[q]
        x[i] = min(max(x[i], 0.0), L[idx[i]])
    return n_first


@jit(inline=True)
def advance(gen, u, scale, dx, x, d, idx, L, over, beyond):
    """Eq. 18's move ``s = max(dx + scale u, 0)`` (D5: no turning round in a pipe) along each particle's
    direction; ``beyond`` gets the particles past the end ahead and ``over`` (at theirs alone) how far. Returns
    how many there are. ``u`` empty: standard normals drawn from ``gen``."""
    n_over = 0
    draw = len(u) == 0
    for i in range(len(x)):
        s = (normal(gen) if draw else u[i]) * scale + dx
        if s < 0.0:
            s = 0.0
        x[i] += s * d[i]
        o = d[i] * x[i] - (L[idx[i]] if d[i] > 0 else 0.0)
        if o > 0:  # only these are read: no store for the others
            over[i] = o
            beyond[n_over] = i
            n_over += 1
    return n_over


@jit(inline=True)
def eq21(passed, w_passed, w_stayed, prev, share, w_reg, w):
    """Eq. 21 without a detection: ``w_reg`` is w_passed for a particle past a node, w_stayed otherwise; ``w``
    that times the particle's share (``prev``, or ``share`` each when empty). Returns sum(w), as numpy's."""
    for i in range(len(passed)):
        w_reg[i] = w_passed if passed[i] > 0 else w_stayed
        w[i] = w_reg[i] * (prev[i] if len(prev) else share)
    return pairwise_sum(w)


@jit
def missed_nodes(passed, w_passed, w_stayed, prev, share, w_reg, w):
    """:func:`eq21`, then ``w`` divided by its sum (``w / sum``) where that is finite and positive. Returns
    the sum."""
    tot = eq21(passed, w_passed, w_stayed, prev, share, w_reg, w)
    if 0.0 < tot < np.inf:
        for i in range(len(w)):
            w[i] /= tot
    return tot


@jit(inline=True)
def _other_row(first, k, arr, u):
    """Incidence row of a node of degree ``k`` whose rows begin at ``first``, chosen by the uniform ``u`` among
    those other than ``arr`` (itself at a dead end; ``arr`` -1: among all). Scalars only: it is called per
    particle, and array arguments cost more than its arithmetic (pipeloc_cli.jit)."""
    if arr >= 0 and k == 1:
        return arr
    skip = 1 if arr >= 0 else 0
    row = first + np.int64(u * (k - skip))
    if skip and row >= arr:
        row += 1
    return row


@jit
def other_rows(node, arr, u, deg, ptr, out):
    for i in range(len(node)):
        out[i] = _other_row(ptr[node[i]], deg[node[i]], arr[i], u[i])


@jit
def turn_exponents(rows_u, turn, rho, row_node, deg, ptr, hout, rows, valid, arg):
    """Eq. 22-23 for each arrival row: its node's other rows (``valid``; itself at a dead end) and the
    exponent ``-0.5 (delta / rho)^2`` of the kernel of leaving by each, delta the wrapped difference
    between the row's heading and the arrival heading plus the measured turn (eq. 22)."""
    K = rows.shape[1]
    for r in range(len(rows_u)):
        arr = rows_u[r]
        n = row_node[arr]
        k = deg[n]
        theta_pred = hout[arr] + np.pi + turn
        for c in range(K):
            row = ptr[n] + c
            ok = c < k and (row != arr or k == 1)
            valid[r, c] = ok
            rows[r, c] = row if ok else 0
            delta = ((hout[rows[r, c]] - theta_pred) + np.pi) % TWO_PI - np.pi  # wrap_angle
            q = delta / rho
            arg[r, c] = -0.5 * (q * q)


@jit
def turn_draws(lik, valid, rows, inv, u, alpha, leave):
    """Each arrival's eq. 23 weight, the kernel's mean over the valid exits (D11), and the exit drawn by the
    uniform ``u`` in proportion to the kernel (uniform among the valid ones where every kernel underflows)."""
    n_u, K = lik.shape
    cum = np.empty((n_u, K))
    mean = np.empty(n_u)
    for r in range(n_u):
        n_valid = 0
        for c in range(K):
            if not valid[r, c]:
                lik[r, c] = 0.0
            else:
                n_valid += 1
        tot = pairwise_sum(lik[r])
        mean[r] = tot / n_valid
        run = 0.0
        for c in range(K):
            run += (lik[r, c] if tot > 0 else (1.0 if valid[r, c] else 0.0))
            cum[r, c] = run
        last = cum[r, K - 1]
        for c in range(K):
            cum[r, c] /= last
    for i in range(len(inv)):
        r = inv[i]
        c = 0
        for k in range(K):
            c += cum[r, k] <= u[i]
        c = min(c, K - 1)
        alpha[i] = mean[r]
        leave[i] = rows[r, c]


@jit(inline=True)
def pass_nodes(gen, j, idx, d, x, over, passed, arr_row, rows, net, L):
    """Particles ``j`` beyond the end ahead take another link at that node (by uniforms drawn in order, as
    ``rng.random(len(j))``) and carry the rest of their move into it; ``j`` is compacted in place to those
    beyond its far end too, and their number returned. ``arr_row`` gets each one's arrival incidence when
    ``rows``. ``net``: :func:`pack_net`."""
    slot, u_node, v_node, deg = part(net, 0), part(net, 1), part(net, 2), part(net, 3)
    ptr, alink, aend = part(net, 4), part(net, 5), part(net, 6)
    u = np.empty(len(j))
    for q in range(len(j)):
        u[q] = uniform(gen)
    k = 0
    for q in range(len(j)):
        i = j[q]
        l = idx[i]
        fwd = d[i] > 0
        a = slot[2 * l + (1 if fwd else 0)]  # incidence by which the particle arrives
        node = v_node[l] if fwd else u_node[l]
        row = _other_row(ptr[node], deg[node], a, u[q])
        nl = alink[row]
        start = aend[row] == 0
        rem = over[i]
        idx[i] = nl
        d[i] = 1 if start else -1
        x[i] = rem if start else L[nl] - rem
        passed[i] += 1
        if rows:
            arr_row[i] = a
        o = rem - L[nl]  # what remains beyond the new link's far end
        over[i] = o
        if o > 0:
            j[k] = i
            k += 1
    return k


@jit
def take(a, is_node, idx, x, d, node_too, n_is, n_idx, n_x, n_d):
    """The particles ``a`` (resampling's survivors) gathered into ``n_is``, ``n_idx``, ``n_x``, ``n_d``;
    ``n_is`` all False unless ``node_too``. (Arrays made by numpy and passed in cost half of arrays a kernel
    makes and returns.)"""
    for k in range(len(a)):
        _copy(k, a[k], is_node, idx, x, d, node_too, n_is, n_idx, n_x, n_d)


@jit(inline=True)
def _copy(k, i, is_node, idx, x, d, node_too, n_is, n_idx, n_x, n_d):
    """Particle i into place k of the new arrays (inlined: a call per particle with arrays would cost more)."""
    n_is[k] = is_node[i] if node_too else False
    n_idx[k], n_x[k], n_d[k] = idx[i], x[i], d[i]


@jit
def missed_resample(gen, passed, w_passed, w_stayed, is_node, idx, x, d, b, node_too, w_reg, n_is, n_idx, n_x, n_d,
                    n_b):
    """A step without a detection where some particle passed a node, after the move: eq. 21's weights
    (:func:`missed_nodes`, equal shares; equal weights where they all vanish), stratified_systematic
    resampling of as many particles, and the survivors taken (:func:`take`; ``b`` into ``n_b`` unless it
    is empty). One call where the step made four. Returns (the weights' sum, whether it resampled: False
    where the rounding needs resampling's repair, nothing drawn).

    The normalised weights take two values, one for the particles past a node and one for the others, and
    so do their floor counts and residuals (:func:`stratified_counts`): those are computed once for each,
    the same operations on the same numbers, and only the sums, which numpy takes pairwise over the
    particles, and the residual walk go over them."""
    M = len(passed)
    w = np.empty(M)
    share = 1.0 / M
    tot = eq21(passed, w_passed, w_stayed, np.empty(0), share, w_reg, w)
    if 0.0 < tot < np.inf:
        v_passed, v_stayed = (w_passed * share) / tot, (w_stayed * share) / tot
    else:  # every hypothesis ruled out: keep them all, equally weighted
        v_passed = v_stayed = 1.0 / M
    c_passed, c_stayed = np.int64(M * v_passed), np.int64(M * v_stayed)  # _floor_counts, for each value
    r_passed, r_stayed = M * v_passed - c_passed, M * v_stayed - c_stayed
    n_passed = 0
    r = w  # w is summed: its room takes the residuals
    for i in range(M):
        if passed[i] > 0:
            n_passed += 1
            r[i] = r_passed
        else:
            r[i] = r_stayed
    rest = M - (n_passed * c_passed + (M - n_passed) * c_stayed)
    r_sum = pairwise_sum(r)
    if rest < 0 or (rest > 0 and r_sum <= 0):
        return tot, False
    hits = np.empty(max(rest, 0), dtype=np.int64)  # the particle of each residual draw, in increasing order
    if rest > 0:
        U = np.empty(rest)
        fill_uniform(gen, U)
        residual_hits(U, r, r_sum, hits)
    k = 0  # take(a, ...) for the ancestors a, in order, each repeated by its count, without making a
    h = 0
    with_b = len(n_b) > 0
    for i in range(M):
        c = c_passed if passed[i] > 0 else c_stayed
        while h < rest and hits[h] == i:
            c += 1
            h += 1
        for _ in range(c):
            _copy(k, i, is_node, idx, x, d, node_too, n_is, n_idx, n_x, n_d)
            if with_b:
                n_b[k] = b[i]
            k += 1
    return tot, True
