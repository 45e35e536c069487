"""The hybrid filter's step as compiled loops (:mod:`pipeloc_cli.jit`): eq. 18's move, the passage through
nodes (eq. 19's transition), eq. 21's weights without a detection and eq. 22-23's turn kernel.

Each loop does numpy's operations in numpy's order, so the filter's seeded numbers are the numpy
code's; ``exp`` and the random numbers stay in numpy, in :mod:`.hybrid`, which calls these.
"""

from __future__ import annotations

import numpy as np

from ..jit import jit, pairwise_sum
from ..network.model import TWO_PI


@jit
def advance(u, scale, dx, x, d, idx, L, over, beyond):
    """Eq. 18's move ``s = max(dx + scale u, 0)`` (D5: no turning round in a pipe) along each particle's
    direction; ``over`` gets the distance beyond the end ahead, ``beyond`` the particles with some. Returns
    how many there are."""
    n_over = 0
    for i in range(len(x)):
        s = u[i] * scale + dx
        if s < 0.0:
            s = 0.0
        x[i] += s * d[i]
        o = d[i] * x[i] - (L[idx[i]] if d[i] > 0 else 0.0)
        over[i] = o
        if o > 0:
            beyond[n_over] = i
            n_over += 1
    return n_over


@jit
def missed_nodes(passed, w_passed, w_stayed, prev, share, w_reg, w):
    """Eq. 21 without a detection: ``w_reg`` is w_passed for a particle past a node, w_stayed otherwise; ``w``
    that times the particle's share (``prev``, or ``share`` each when empty). Returns sum(w), as numpy's."""
    for i in range(len(passed)):
        w_reg[i] = w_passed if passed[i] > 0 else w_stayed
        w[i] = w_reg[i] * (prev[i] if len(prev) else share)
    return pairwise_sum(w)


@jit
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


@jit
def pass_nodes(j, u, idx, d, x, over, passed, arr_row, rows, slot, u_node, v_node, deg, ptr, alink, aend, L):
    """Particles ``j`` beyond the end ahead take another link at that node (by the uniforms ``u``) and carry
    the rest of their move into it; ``j`` is compacted in place to those beyond its far end too, and their
    number returned. ``arr_row`` gets each one's arrival incidence when ``rows``."""
    k = 0
    for q in range(len(j)):
        i = j[q]
        l = idx[i]
        fwd = d[i] > 0
        a = slot[l, 1 if fwd else 0]  # incidence by which the particle arrives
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
