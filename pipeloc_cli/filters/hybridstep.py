"""The hybrid filter's step as compiled loops (:mod:`pipeloc_cli.jit`): eq. 18's move, the passage through
nodes (eq. 19's transition), eq. 21's weights without a detection, and at a node detection eq. 19-20's
transitions, eq. 22-23's turn kernel and eq. 24-28's proposals.

Each loop does numpy's operations in numpy's order, so the filter's seeded numbers are the numpy
code's; ``exp`` stays in numpy, in :mod:`.hybrid`, which calls these. The random numbers are the
filter's generator's (:mod:`pipeloc_cli.draws`), in the order the numpy code drew them: eq. 18's normals
by the caller before :func:`predict`, the uniforms here.
"""

from __future__ import annotations

import numpy as np

from ..draws import fill_uniform, uniform
from ..exact import pairwise_sum
from ..jit import jit, pack, part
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

    ``u``: each particle's eq. 4 drift, or eq. 18's standard normals (``rng.standard_normal(M)``, which the
    caller draws by :func:`pipeloc_cli.draws.fill_normal`); then each pass draws its uniforms from ``gen`` as
    ``rng.random(len(j))``."""
    M = len(x)
    over = np.empty(M)
    j = np.empty(M, dtype=np.int64)
    n = advance(u, scale, dx, x, d, idx, L, over, j)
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
def advance(u, scale, dx, x, d, idx, L, over, beyond):
    """Eq. 18's move ``s = max(dx + scale u, 0)`` (D5: no turning round in a pipe) along each particle's
    direction; ``beyond`` gets the particles past the end ahead and ``over`` (at theirs alone) how far. Returns
    how many there are."""
    n_over = 0
    for i in range(len(x)):
        s = u[i] * scale + dx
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


_GOLDEN = np.int64(-0x61C8864680B583EB)  # 2^64 / golden ratio, as a signed 64-bit integer


@jit
def turn_exponents(arr_row, turn, rho, row_node, deg, ptr, hout, inv, rows, valid, arg):
    """Eq. 22-23 for each distinct row of the arrivals ``arr_row`` (``inv``: each arrival's; returns their
    number): its node's other rows (``valid``; itself at a dead end) and the exponent ``-0.5 (delta / rho)^2``
    of the kernel of leaving by each, delta the wrapped difference between the row's heading and the arrival
    heading plus the measured turn (eq. 22). The kernel depends only on the arrival row, so the particles
    that arrived by one share it. The distinct rows, in the order they first arrive (any order would do: each
    one's kernel is its own), are found by a hash table twice their number's size, so the cost follows the
    particles, not the map (and no sort is compiled)."""
    n = len(arr_row)
    size = 16
    while size < 2 * n:
        size *= 2
    key, slot = np.empty(size, dtype=np.int64), np.full(size, -1, dtype=np.int64)
    n_u = 0
    for i in range(n):
        a = arr_row[i]
        h = ((a * _GOLDEN) >> 40) & (size - 1)  # Fibonacci hashing (wrapping int64 multiply), linear probing
        while slot[h] >= 0 and key[h] != a:
            h = (h + 1) & (size - 1)
        if slot[h] < 0:
            key[h], slot[h] = a, n_u
            _exponents(a, n_u, turn, rho, row_node, deg, ptr, hout, rows, valid, arg)
            n_u += 1
        inv[i] = slot[h]
    return n_u


@jit(inline=True)
def _exponents(arr, r, turn, rho, row_node, deg, ptr, hout, rows, valid, arg):
    """turn_exponents for the arrival row ``arr``, into row ``r``."""
    K = rows.shape[1]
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
def turn_draws(gen, lik, valid, rows, inv, alpha, leave):
    """Each arrival's eq. 23 weight, the kernel's mean over the valid exits (D11), and the exit drawn in
    proportion to the kernel (uniform among the valid ones where every kernel underflows) by a uniform of
    the generator ``gen`` (as ``rng.random(len(inv))``, in the arrivals' order)."""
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
        u = uniform(gen)
        r = inv[i]
        c = 0
        for k in range(K):
            c += cum[r, k] <= u
        c = min(c, K - 1)
        alpha[i] = mean[r]
        leave[i] = rows[r, c]


@jit
def detection_exponents(idx, x, link_length, sigma_n, L, to_v, arg):
    """Eq. 9 and eq. 19's exponent for each particle in a link: its link's length ``L``, whether its nearest
    node is the link's end (``to_v``), and ``-0.5 (xi / sigma_n)^2`` for its distance xi to that node."""
    for i in range(len(idx)):
        Li = link_length[idx[i]]
        xi = x[i]
        far = Li - xi
        L[i] = Li
        to_v[i] = xi > far
        q = (far if xi > far else xi) / sigma_n
        arg[i] = -0.5 * (q * q)


@jit
def detection_transitions(gen, p_trans, to_v, idx, d, passed, cross_arr, w_in, w_out, slot, row_node, row_k, w, j,
                          node, new_d, fwd, arr_fwd):
    """Eq. 19-20 at a node detection: each particle reaches its nearest node with probability ``p_trans``
    (by a uniform of ``gen``, as ``rng.random(M)``), weight ``w_in`` if it does and ``w_out`` if not. For those
    that do (``j``): the node, the direction of leaving by the link they are in (``new_d``, +k), and whether
    they arrive forwards (``fwd``): heading into the node, or having passed the node behind during this step
    (its arrival row ``cross_arr``). The forward arrivals' rows go into ``arr_fwd``, for the turn kernel.
    Returns (number reaching a node, number of them forwards)."""
    m = len(idx)
    n_j = 0
    for i in range(m):
        if uniform(gen) < p_trans[i]:
            w[i] = w_in
            j[n_j] = i
            n_j += 1
        else:
            w[i] = w_out
    n_f = 0
    for q in range(n_j):
        i = j[q]
        tv = to_v[i]
        row = slot[idx[i], 1 if tv else 0]  # this link's incidence at the node
        node[q] = row_node[row]
        new_d[q] = row_k[row]  # backward: leaving by the link it is in (+k)
        ahead = (d[i] > 0) == tv
        arr = row if ahead else (cross_arr[i] if passed[i] > 0 else -1)
        fwd[q] = arr >= 0
        if arr >= 0:
            arr_fwd[n_f] = arr
            n_f += 1
    return n_j, n_f


@jit
def detection_arrivals(j, n_j, node, new_d, fwd, alpha, leave, halve_backward, row_k, w, is_node, idx, x, d):
    """The particles ``j[:n_j]`` that reached a node (:func:`detection_transitions`) become node poses: the
    forward arrivals' weights times their turn kernel ``alpha`` (eq. 22-23), leaving by its exit ``leave``; the
    backward ones' times 0.5 when a turn was measured (eq. 23, d > 0), leaving by the link they were in."""
    f = 0
    for q in range(n_j):
        i = j[q]
        if fwd[q]:
            w[i] *= alpha[f]
            new_d[q] = row_k[leave[f]]
            f += 1
    for q in range(n_j):
        i = j[q]
        if halve_backward and not fwd[q]:
            w[i] *= 0.5
        is_node[i] = True
        idx[i] = node[q]
        x[i] = 0.0
        d[i] = new_d[q]


@jit
def with_proposals(w, p_w, is_node, idx, x, d, b, p_node, p_d, p_b, w_all, is_node_all, idx_all, x_all, d_all,
                   b_all):
    """The particles followed by the proposals (at their nodes, x = 0), the weights and the state each in one
    array (the drift too unless ``b_all`` is empty)."""
    m, P = len(w), len(p_w)
    for i in range(m):
        w_all[i], is_node_all[i], idx_all[i], x_all[i], d_all[i] = w[i], is_node[i], idx[i], x[i], d[i]
    for r in range(P):
        w_all[m + r], is_node_all[m + r], idx_all[m + r] = p_w[r], True, p_node[r]
        x_all[m + r], d_all[m + r] = 0.0, p_d[r]
    if len(b_all):
        for i in range(m):
            b_all[i] = b[i]
        for r in range(P):
            b_all[m + r] = p_b[r]


@jit
def proposal_exponents(idx, x, L, s2, u_node, v_node, arg, keys):
    """Eq. 28's exponents ``-0.5 x^2 / s2`` towards each particle's start node and ``-0.5 (L - x)^2 / s2``
    towards its end node, into ``arg``'s two rows, and those nodes into ``keys`` (the starts, then the ends)."""
    n = len(idx)
    for i in range(n):
        xi = x[i]
        far = L[i] - xi
        arg[0, i] = (-0.5 * (xi * xi)) / s2
        arg[1, i] = (-0.5 * (far * far)) / s2
        keys[i] = u_node[idx[i]]
        keys[n + i] = v_node[idx[i]]


@jit
def proposal_kernel(e, c0, mass, b, kernel, kb):
    """Eq. 28's kernel ``c0 exp(...) (mass M)`` of each particle towards its two nodes (``e``: the exps of
    proposal_exponents' rows, flattened), and with the particle's drift ``b`` into ``kb`` unless it is empty."""
    n = len(mass)
    with_b = len(kb) > 0
    for q in range(2 * n):
        i = q - n if q >= n else q
        kernel[q] = (c0 * e[q]) * (mass[i] * n)
        if with_b:
            kernel_b = kernel[q] * b[i]
            kb[q] = kernel_b


@jit
def proposal_rows(nodes, mass, drift_sum, keys, kernel, track, n_particles, beta_p, deg, ptr):
    """Eq. 24-26 from each node's eq. 28 mass (``nodes``, sorted, and ``mass``: the kernel's sums): the nodes
    holding more than 1e-9 of the largest mass, and one row per incidence of each: its share
    ``mass / M / (2 deg) (1 - beta_p)``; the drift ``drift_sum / mass`` of the particles that gave it mass,
    as they gave it (unless ``drift_sum`` is empty); and with ``track`` the particle that gave its node the
    most mass (the first such particle, of the starts then the ends). Returns (rows, share, drift, parent)."""
    m = len(nodes)
    top = mass[0] if m else 0.0
    for k in range(m):
        if mass[k] > top or mass[k] != mass[k]:  # numpy's max: a NaN is the maximum
            top = mass[k]
    cut = 1e-9 * top
    with_b = len(drift_sum) > 0
    owner = np.empty(m if track else 0, dtype=np.int64)
    if track:
        n = len(kernel) // 2
        best = np.empty(m)
        for k in range(m):
            owner[k] = -1
        for q in range(len(keys)):
            lo, hi = 0, m  # keys[q]'s place among the sorted nodes (every key is one of them)
            while lo < hi:
                mid = (lo + hi) >> 1
                if nodes[mid] < keys[q]:
                    lo = mid + 1
                else:
                    hi = mid
            k = lo
            v = kernel[q]
            if owner[k] < 0 or v > best[k] or (best[k] != best[k] and v == v):  # lexsort's order: NaN last
                owner[k], best[k] = q - n if q >= n else q, v
    total = 0
    for k in range(m):
        if mass[k] > cut:
            total += deg[nodes[k]]
    rows, share = np.empty(total, dtype=np.int64), np.empty(total)
    drift = np.empty(total if with_b else 0)
    parent = np.empty(total if track else 0, dtype=np.int64)
    r = 0
    for k in range(m):
        if not mass[k] > cut:
            continue
        node = nodes[k]
        dg = deg[node]
        if dg == 0:
            continue
        mk = mass[k] / n_particles
        sh = (mk / (2 * dg)) * (1.0 - beta_p)
        bk = drift_sum[k] / mass[k] if with_b else 0.0
        for c in range(dg):
            rows[r] = ptr[node] + c
            share[r] = sh
            if with_b:
                drift[r] = bk
            if track:
                parent[r] = owner[k]
            r += 1
    return rows, share, drift, parent


@jit
def proposal_poses(rows, leave, share, alpha, back, mixture_weight, drift, parent, row_node, row_k, p_node, p_d,
                   p_w, p_b, p_parent):
    """Two proposals per row, at its node (eq. 24-26): arrived by the row and leaving by the turn kernel's exit
    ``leave``, weight ``share alpha``; and leaving by the row itself, weight ``share back``. Both times the
    mixture's weight, and the row's drift and parent (unless those are empty)."""
    P = len(rows)
    for r in range(P):
        node = row_node[rows[r]]
        p_node[r], p_node[P + r] = node, node
        p_d[r], p_d[P + r] = row_k[leave[r]], row_k[rows[r]]
        p_w[r] = (share[r] * alpha[r]) * mixture_weight
        p_w[P + r] = (share[r] * back) * mixture_weight
        if len(p_b):
            p_b[r], p_b[P + r] = drift[r], drift[r]
        if len(p_parent):
            p_parent[r], p_parent[P + r] = parent[r], parent[r]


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
    # take(a, ...) for the ancestors a, in order, each repeated by its count. A loop over each particle's
    # copies ends at a different pass from one particle to the next and mispredicts about once a particle;
    # instead the place where each particle's copies end is marked, and a slot's ancestor is the number of
    # marks up to it (the same ancestors, in the same order).
    count = np.empty(M, dtype=np.int64)
    for i in range(M):
        count[i] = c_passed if passed[i] > 0 else c_stayed
    for h in range(rest):
        count[hits[h]] += 1
    a = np.zeros(M, dtype=np.int64)
    end = 0
    for i in range(M):
        end += count[i]
        if end < M:
            a[end] += 1
    with_b = len(n_b) > 0
    i = 0
    for k in range(M):
        i += a[k]
        _copy(k, i, is_node, idx, x, d, node_too, n_is, n_idx, n_x, n_d)
        if with_b:
            n_b[k] = b[i]
    return tot, True
