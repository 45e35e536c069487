r"""The grid filter's network of cells, and one step of its model as a linear operator (forward and adjoint).

Every link is cut into cells of length ``h`` (the last one shorter) in each
direction of travel: a *directed link* ``dl = 2 l`` runs from the link's start
node to its end (d = +1), ``dl = 2 l + 1`` back (d = -1), and its cell ``i``
holds the belief that the robot is between ``i h`` and ``(i + 1) h`` along its
travel, represented at the cell's centre. A *node state* is an incidence row
``e`` of the map: at the node, leaving by ``e`` (the hybrid filter's d = +k
after a node transition). A belief is sparse: the cells and rows it holds,
with their masses.

One step of the hybrid model (eq. 18-23) is linear in the belief. For a
measurement it is the composition of

1. *departure and motion* (eq. 18): mass at a node state enters its link at
   position 0; every mass moves ``s ~ N(dx, sigma^2)`` along its travel
   (``sigma`` the eq. 18 std under the reading, D1), clipped at 0 (D5). The
   motion is a convolution with a kernel of cell offsets within each directed
   link, over a window that holds the belief plus the kernel's reach: the cost
   follows the belief's support, not the link's length. The kernel's variance
   is ``sigma^2 - h^2 / 12``: representing each cell by its centre adds
   ``h^2 / 12`` per step, and this keeps the step's variance the model's;
2. *passage through nodes*: mass that runs past the end of its link crosses
   the node and goes on into each other incident link with equal shares
   (back only at a dead end), as often as the step requires; it is kept apart,
   with the row by which it arrived at the last node it crossed, because eq.
   21 penalises it and eq. 19 and 23 treat its transition back to that node as
   a forward arrival;
3. *the update*: z = L, eq. 21: ``1 - beta_n`` for mass that crossed no node,
   ``beta_n + epsilon_alpha`` for mass that did; z = N, eq. 19-20: mass at
   distance ``xi`` from its nearest node (eq. 9) moves there with probability
   ``exp(-xi^2 / 2 sigma_n^2)`` and weight ``1 - beta_p``, the rest stays with
   ``beta_p + epsilon_alpha``; a forward arrival by row ``r`` leaves by each
   other row ``e`` with ``k(r, e) / (D - 1)``, ``k`` eq. 23's kernel for the
   measured turn (D11: the expectation over the exits, the leaving row in
   proportion to it); a backward arrival (the node behind, not crossed in this
   step) gets 1/2 and leaves by the link it is in.

:class:`StepOperator` builds this operator for a belief's support and one
measurement, and applies it (``forward``), its transpose (``adjoint``, for
the backward pass of smoothing) and its max-product (``forward_max``, for
Viterbi). Mixture sampling (eq. 24-28) is a particle filter's device against
sample impoverishment; the exact filter has no samples to impoverish and
does without it.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError
from ..exact import kth_smallest
from ..jit import jit
from ..network.model import HybridMap, wrap_angle
from .groups import dense_unique, ragged_arange

_MAX_PASSES = 10_000  # cycles of zero-length links cannot trap mass forever
_MIN_SHARE = 1e-15  # shares of a passage below this are dropped (only a zero-length cycle makes them)
# Mass in flight through nodes branches at every junction: a kernel that spans many links (sigma_psi of
# tens of metres on a dense map) would follow millions of paths. Beyond these budgets the paths of the
# smallest shares are dropped, so a step's memory stays bounded; at the matched parameters of any robot
# Table I allows a step follows far fewer (docs/algorithms.md, "Grid filter").
_MAX_IN_FLIGHT = 250_000
# A step's kernel beyond this reach (mean + 6 std, metres) is refused: its passage through nodes would
# follow every path of the map many times over, and its belief is no longer localized by the step.
MAX_REACH_M = 1000.0
_MAX_LANDED = 2_000_000


@dataclass
class Belief:
    """A sparse belief: cells (sorted global ids) with masses ``p``, node-state rows with masses ``q``."""

    cells: np.ndarray
    p: np.ndarray
    rows: np.ndarray
    q: np.ndarray

    @property
    def total(self) -> float:
        return float(self.p.sum() + self.q.sum())

    @property
    def size(self) -> int:
        return len(self.cells) + len(self.rows)

    def scaled(self, c: float) -> "Belief":
        return Belief(self.cells, self.p * c, self.rows, self.q * c)

    @staticmethod
    def empty() -> "Belief":
        z = np.zeros(0, dtype=np.int64)
        return Belief(z, np.zeros(0), z.copy(), np.zeros(0))


class Cells:
    """The cells of a map at resolution ``h``, and what each directed link and row leads to (built once)."""

    def __init__(self, hmap: HybridMap, h: float):
        if not h > 0:
            raise ValueError("the cell length must be > 0")
        self.map, self.h = hmap, float(h)
        L = hmap.n_links
        self.dl_len = np.repeat(hmap.link_length, 2)
        self.ncell = np.maximum(1, np.ceil(self.dl_len / h).astype(np.int64))
        self.off = np.concatenate([[0], np.cumsum(self.ncell)])
        self.n_cells = int(self.off[-1])
        slot = hmap.link_end_slot
        self.start_row = np.empty(2 * L, dtype=np.int64)  # the row by which travel leaves its start node
        self.end_row = np.empty(2 * L, dtype=np.int64)  # the row by which it arrives at its end node
        self.start_row[0::2], self.start_row[1::2] = slot[:, 0], slot[:, 1]
        self.end_row[0::2], self.end_row[1::2] = slot[:, 1], slot[:, 0]
        self.row_dl = 2 * hmap.adj_link + hmap.adj_end  # leaving by a row: its link, away from that end
        self.row_node = np.repeat(np.arange(hmap.n_nodes), hmap.degree)
        self.row_k = np.arange(len(hmap.adj_link)) - hmap.adj_ptr[self.row_node] + 1
        self.ptr, self.deg, self.hout = hmap.adj_ptr, hmap.degree, hmap.adj_heading_out
        self._cell_dl = None
        self._tables = None
        self.ops_cache: dict = {}  # the whole map's layouts and update edges, by kernel size and measurement kind

    def full_layout(self, K: int) -> "_Layout":
        key = ("layout", K)
        if key not in self.ops_cache:
            dls = np.arange(len(self.ncell), dtype=np.int64)
            ends = np.concatenate([np.zeros(len(dls), dtype=np.int64), self.ncell - 1])  # every cell of every link
            self.ops_cache[key] = _layout(self, np.concatenate([dls, dls]), ends, K).tabulate(self)
        return self.ops_cache[key]

    def _table(self):
        """Per-cell tables, built on first use: distance along travel at the centre, eq. 9's xi, whether the
        nearest node is ahead, and the cell's hybrid pose (link, x from the start node, d) and position."""
        if self._tables is None:
            cells = np.arange(self.n_cells, dtype=np.int64)
            dl = self.dl_of(cells)
            y = self.centre(dl, cells - self.off[dl])
            L = self.dl_len[dl]
            back = (dl & 1).astype(bool)
            link = dl >> 1
            x = np.where(back, L - y, y)
            xy, h = self.map.point_on_link(link, x)
            self._tables = {"xi": np.minimum(y, L - y), "ahead": y > L - y, "link": link, "x": x,
                            "d": np.where(back, -1, 1).astype(np.int64), "xy": np.ascontiguousarray(xy)}
        return self._tables

    @property
    def xi(self) -> np.ndarray:
        return self._table()["xi"]

    @property
    def ahead(self) -> np.ndarray:
        return self._table()["ahead"]

    @property
    def cell_dl(self) -> np.ndarray:
        if self._cell_dl is None:
            self._cell_dl = np.repeat(np.arange(len(self.ncell), dtype=np.int32), self.ncell)
        return self._cell_dl

    def dl_of(self, cells: np.ndarray) -> np.ndarray:
        return self.cell_dl[cells].astype(np.int64)

    def centre(self, dl: np.ndarray, i: np.ndarray) -> np.ndarray:
        """Distance travelled along the directed link at the centre of its cell ``i`` (within the link)."""
        return np.minimum((i + 0.5) * self.h, self.dl_len[dl])

    def poses(self, cells: np.ndarray):
        """(link, x from the link's start node, d) of cells."""
        t = self._table()
        return t["link"][cells], t["x"][cells], t["d"][cells]

    def xy(self, cells: np.ndarray) -> np.ndarray:
        """Global positions of cells' centres."""
        return self._table()["xy"][cells]

    def cell_at(self, link: int, x: float, d: int) -> int:
        dl = 2 * int(link) + (1 if d < 0 else 0)
        y = float(x) if d > 0 else float(self.dl_len[dl]) - float(x)
        i = min(max(int(y // self.h), 0), int(self.ncell[dl]) - 1)
        return int(self.off[dl]) + i

    def exits(self, rows: np.ndarray):
        """For arrival rows: (arrival index, exit row) pairs, every other row of the node (the row itself at a
        dead end), and the number of exits of each arrival."""
        n = self.row_node[rows]
        deg = self.deg[n]
        all_rows = np.repeat(self.ptr[n], deg) + ragged_arange(deg)
        owner = np.repeat(np.arange(len(rows)), deg)
        keep = (all_rows != rows[owner]) | (deg[owner] == 1)
        return owner[keep], all_rows[keep], np.maximum(deg - 1, 1)


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def cells_of(hmap: HybridMap, h: float) -> Cells:
    """The Cells of a map at resolution h, built once per map object."""
    per_map = _CACHE.setdefault(hmap, {})
    if h not in per_map:
        per_map[h] = Cells(hmap, h)
    return per_map[h]


class ReachError(ScenarioError):
    """A step whose motion kernel reaches farther than the grid filter follows (:data:`MAX_REACH_M`)."""


def motion_kernels(mu: float, sigma: float, h: float):
    """Eq. 18 as cell offsets: (g, g0), the probabilities of moving k cells from a cell's centre (g) and from
    position 0, a node (g0); the move s ~ N(mu, sigma_eff^2) is clipped at 0 and sigma_eff^2 = sigma^2 - h^2/12."""
    s = math.sqrt(max(sigma * sigma - h * h / 12.0, 1e-18 * h * h))
    reach = max(mu, 0.0) + 6.0 * s
    if reach > MAX_REACH_M:
        raise ReachError(f"a step of {mu:g} m with a motion std of {sigma:g} m reaches {reach:,.0f} m; the grid "
                         f"filter follows steps that reach at most {MAX_REACH_M:,.0f} m (mean + 6 std): use the hybrid "
                         "filter, or a smaller sigma_psi", "filters.grid")
    from scipy.special import ndtr  # imported by the grid filter's first step, not with every command

    K = int(math.ceil(reach / h)) + 2
    k = np.arange(K + 1, dtype=np.float64)
    cdf_c = ndtr(((k + 0.5) * h - mu) / s)  # P(s < (k + 1/2) h): centre to centre, rounding to the nearest
    g = np.diff(np.concatenate([[0.0], cdf_c]))[:K]
    cdf_0 = ndtr(((k + 1.0) * h - mu) / s)  # P(s < (k + 1) h): from position 0, the cell it lands in
    g0 = np.diff(np.concatenate([[0.0], cdf_0]))[:K]
    g[-1] += 1.0 - g.sum()  # the far tail (below 1e-9) into the last offset: mass is conserved exactly
    g0[-1] += 1.0 - g0.sum()
    return g, g0


@dataclass
class _Layout:
    """Where each directed link's window sits in the motion buffer, and where overflow goes (no masses)."""

    n_buf: int
    seg: np.ndarray  # directed links with a window
    seg_start: np.ndarray
    lo: np.ndarray  # first cell of each window
    ins: np.ndarray  # buffer positions inside links
    in_cell: np.ndarray  # their global cell ids
    q_src: np.ndarray  # overflow: buffer position -> (row crossed by, cell landed in, share)
    q_row: np.ndarray
    q_cell: np.ndarray
    q_frac: np.ndarray

    _cell_pos: np.ndarray | None = None  # of every cell of the map (the whole map's layout: built once)
    _row_pos: np.ndarray | None = None

    def positions(self, c: "Cells", support: Belief) -> tuple[np.ndarray, np.ndarray]:
        """Buffer positions of the support's cells and of the links its node states leave by."""
        if self._cell_pos is not None:
            return self._cell_pos[support.cells], self._row_pos[support.rows]
        cdl = c.dl_of(support.cells)
        return self._pos(cdl, support.cells - c.off[cdl]), self._pos(c.row_dl[support.rows], 0)

    def _pos(self, dls, i):
        k = np.searchsorted(self.seg, dls)
        return self.seg_start[k] + i - self.lo[k]

    def tabulate(self, c: "Cells") -> "_Layout":
        """Every cell's and row's position, for a layout reused step after step (the whole map's)."""
        every = Belief(np.arange(c.n_cells, dtype=np.int64), np.zeros(0), np.arange(len(c.row_dl)), np.zeros(0))
        self._cell_pos, self._row_pos = self.positions(c, every)
        return self


def _layout(c: "Cells", dls: np.ndarray, lo_all: np.ndarray, K: int) -> _Layout:
    seg, inv = dense_unique(dls)
    lo = np.full(len(seg), np.iinfo(np.int64).max)
    np.minimum.at(lo, inv, lo_all)
    hi = np.zeros(len(seg), dtype=np.int64)
    np.maximum.at(hi, inv, lo_all)
    seg_len = hi + K - lo  # to the highest cell plus the kernel's reach
    start = np.concatenate([[0], np.cumsum(seg_len)])
    n_buf = int(start[-1])
    owner = np.repeat(np.arange(len(seg)), seg_len)
    bdl = seg[owner]
    bi = lo[owner] + np.arange(n_buf) - start[owner]
    inside = bi < c.ncell[bdl]
    ins = np.flatnonzero(inside)
    # passage: overflow positions cross the end node, on into each other link, as often as needed
    j = np.flatnonzero(~inside)
    o = (bi[j] + 0.5) * c.h - c.dl_len[bdl[j]]  # distance beyond the end node
    q_src, q_row, q_cell, q_frac = passage(j, o, c.end_row[bdl[j]], c.h, c.ptr, c.deg, c.row_node, c.row_dl,
                                           c.dl_len, c.end_row, c.off, c.ncell, _MAX_IN_FLIGHT, _MAX_LANDED)
    return _Layout(n_buf, seg, start[:-1], lo, ins, c.off[bdl[ins]] + bi[ins], q_src, q_row, q_cell, q_frac)


@jit
def passage(j, o, r, h, ptr, deg, row_node, row_dl, dl_len, end_row, off, ncell, max_in_flight, max_landed):
    """Mass run past the end of its link, at buffer positions ``j``, ``o`` beyond the node it arrives at by row
    ``r``: it crosses the node into each other link with an equal share (back at a dead end), and on through the
    next node while it runs past that link's end too, pass by pass. Returns, in pass order and within a pass in
    the order of the arrivals and their exits, where each share lands: (position j, the row it arrived by at the
    last node it crossed, the cell it lands in, the share). Shares below _MIN_SHARE stop (only a cycle of
    zero-length links makes them); beyond ``max_in_flight`` paths in flight the largest shares go on (equal shares
    by their order), and a step stops passing mass on once ``max_landed`` shares have landed (D20)."""
    n = len(j)
    share = np.ones(n)
    cap = max(16, 2 * n)
    q_src, q_row, q_cell = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
    q_frac = np.empty(cap)
    m = 0
    for _ in range(_MAX_PASSES):
        if n == 0:
            break
        total = 0
        for i in range(n):
            dg = deg[row_node[r[i]]]
            total += dg - 1 if dg > 1 else 1
        nj, no, nr, ns = np.empty(total, dtype=np.int64), np.empty(total), np.empty(total, dtype=np.int64), np.empty(total)
        if m + total > cap:  # room for every share of the pass to land (arrays rebound in the loop below would
            cap = max(2 * cap, m + total)  # cost a reference count at every share)
            q_src, q_row, q_cell, q_frac = _grown(q_src, cap), _grown(q_row, cap), _grown(q_cell, cap), _grown(q_frac, cap)
        k = 0
        for i in range(n):
            ri = r[i]
            node = row_node[ri]
            dg = deg[node]
            sh = share[i] / (dg - 1 if dg > 1 else 1)
            for e in range(ptr[node], ptr[node] + dg):
                if e == ri and dg > 1:
                    continue
                dl2 = row_dl[e]
                L2 = dl_len[dl2]
                if o[i] < L2:  # lands in this link
                    q_src[m], q_row[m] = j[i], ri
                    q_cell[m] = off[dl2] + min(np.int64(o[i] / h), ncell[dl2] - 1)
                    q_frac[m] = sh
                    m += 1
                elif sh > _MIN_SHARE:  # runs past its end too: on through the next node
                    nj[k], no[k], nr[k], ns[k] = j[i], o[i] - L2, end_row[dl2], sh
                    k += 1
        j, o, r, share, n = nj[:k], no[:k], nr[:k], ns[:k], k
        if m >= max_landed:
            break
        if n > max_in_flight:
            j, o, r, share = _largest(j, o, r, share, max_in_flight)
            n = max_in_flight
    return q_src[:m].copy(), q_row[:m].copy(), q_cell[:m].copy(), q_frac[:m].copy()


@jit
def _grown(a, cap):
    out = np.empty(cap, dtype=a.dtype)
    out[: len(a)] = a
    return out


@jit
def _largest(j, o, r, share, k):
    """The ``k`` paths of the largest shares, in their order; of shares equal to the k-th largest, the first."""
    thr = kth_smallest(-share, k - 1)  # minus the k-th largest share
    above = 0
    for i in range(len(share)):
        above += -share[i] < thr
    ties = k - above
    keep = np.empty(k, dtype=np.int64)
    n = 0
    for i in range(len(share)):
        if -share[i] < thr or (-share[i] == thr and ties > 0):
            if -share[i] == thr:
                ties -= 1
            keep[n] = i
            n += 1
    return j[keep], o[keep], r[keep], share[keep]


@dataclass
class _Edges:
    """The update as edges from buffer positions to [output cells | output rows | arrivals], then the turn."""

    cells_out: np.ndarray
    rows_out: np.ndarray
    e_src: np.ndarray
    e_dst: np.ndarray
    e_coef: np.ndarray
    n_mid: int
    arrivals: np.ndarray  # rows of forward arrivals (index n_out + k in the middle space)
    t_src: np.ndarray  # turn edges: middle index of an arrival -> output row index
    t_dst: np.ndarray
    t_exit: np.ndarray  # (arrival index, exit row) of each turn edge, for its coefficient
    t_arr: np.ndarray

    @property
    def n_out(self) -> int:
        return len(self.cells_out) + len(self.rows_out)


def _edges(c: "Cells", lay: _Layout, z_node: bool, turn_measured: bool, w: "Weights") -> _Edges:
    src = [lay.ins, lay.q_src]
    dst = [lay.in_cell, lay.q_cell]
    z = np.zeros(0, dtype=np.int64)
    if not z_node:  # eq. 21
        coef = np.concatenate([np.full(len(lay.ins), 1.0 - w.beta_n), lay.q_frac * (w.beta_n + w.epsilon_alpha)])
        cells_out, cinv = dense_unique(np.concatenate(dst))
        return _Edges(cells_out, z, np.concatenate(src), cinv, coef, len(cells_out), z, z, z, z, z)
    # eq. 9 and 19: every destination cell's nearest node and transition probability (tables per cell)
    pt_in, pt_q = w.pt[lay.in_cell], w.pt[lay.q_cell]
    ahead_in, ahead_q = c.ahead[lay.in_cell], c.ahead[lay.q_cell]
    stay, go = w.beta_p + w.epsilon_alpha, 1.0 - w.beta_p
    coef = [(1.0 - pt_in) * stay, lay.q_frac * (1.0 - pt_q) * stay]  # eq. 20, no transition
    # forward arrivals: ahead by the link's end row; crossed mass behind, by the row it crossed by
    dl_in, dl_q = c.dl_of(lay.in_cell), c.dl_of(lay.q_cell)
    f_src = np.concatenate([lay.ins[ahead_in], lay.q_src])
    f_row = np.concatenate([c.end_row[dl_in[ahead_in]], np.where(ahead_q, c.end_row[dl_q], lay.q_row)])
    f_coef = np.concatenate([pt_in[ahead_in] * go, lay.q_frac * pt_q * go])
    # backward arrivals (eq. 23, d > 0: 1/2 with a turn), leaving by the link they are in
    back = ~ahead_in
    b_src, b_row = lay.ins[back], c.start_row[dl_in[back]]
    b_coef = pt_in[back] * go * (0.5 if turn_measured else 1.0)
    arrivals, f_idx = dense_unique(f_row)
    t_arr, t_exit, _ = c.exits(arrivals)
    rows_out, rinv = dense_unique(np.concatenate([t_exit, b_row]))
    cells_out, cinv = dense_unique(np.concatenate(dst))
    nc, nr = len(cells_out), len(rows_out)
    e_src = np.concatenate(src + [b_src, f_src])
    e_dst = np.concatenate([cinv, nc + rinv[len(t_exit):], nc + nr + f_idx])
    e_coef = np.concatenate(coef + [b_coef, f_coef])
    return _Edges(cells_out, rows_out, e_src, e_dst, e_coef, nc + nr + len(arrivals), arrivals,
                  nc + nr + t_arr, nc + rinv[: len(t_exit)], t_exit, t_arr)


@dataclass(frozen=True, eq=False)
class Weights:
    """The update's parameters, and eq. 19's transition probability of every cell for sigma_n."""

    sigma_n: float
    beta_p: float
    beta_n: float
    epsilon_alpha: float
    pt: np.ndarray

    @classmethod
    def of(cls, c: Cells, sigma_n: float, beta_p: float, beta_n: float, epsilon_alpha: float) -> "Weights":
        return cls(float(sigma_n), float(beta_p), float(beta_n), float(epsilon_alpha),
                   np.exp(-0.5 * np.square(c.xi / float(sigma_n))))

    @property
    def key(self) -> tuple:
        return (self.sigma_n, self.beta_p, self.beta_n, self.epsilon_alpha)


class StepOperator:
    """The step's linear operator on a belief's support (module docstring).

    ``z_node``, ``turn`` and ``dx`` are the step's measurement; ``sigma`` the
    eq. 18 std, ``rho`` eq. 23's kernel std for the turn; ``weights`` the
    model's update parameters. A support that covers most of the map takes
    the layout of the whole map, built once and reused.
    """

    FULL = 0.25  # share of all cells above which the whole map's layout is used

    def __init__(self, cells: Cells, support: Belief, dx: float, sigma: float, z_node: bool, turn, rho: float,
                 weights: Weights):
        c = cells
        self.g, self.g0 = motion_kernels(dx, sigma, c.h)
        K = len(self.g)
        if len(support.cells) > self.FULL * c.n_cells:
            key = ("full", K, bool(z_node), turn is not None, weights.key)
            hit = c.ops_cache.get(key)
            if hit is None:
                lay = c.full_layout(K)
                hit = c.ops_cache[key] = (lay, _edges(c, lay, z_node, turn is not None, weights))
            lay, edges = hit
        else:
            cdl = c.dl_of(support.cells)
            ddl = c.row_dl[support.rows]
            lay = _layout(c, np.concatenate([cdl, ddl]),
                          np.concatenate([support.cells - c.off[cdl], np.zeros(len(ddl), dtype=np.int64)]), K)
            edges = _edges(c, lay, z_node, turn is not None, weights)
        self.n_buf = lay.n_buf
        self.pos_cells, self.pos_rows = lay.positions(c, support)
        e = edges
        self.cells_out, self.rows_out = e.cells_out, e.rows_out
        self.e_src, self.e_dst, self.e_coef, self.n_mid, self.n_out = e.e_src, e.e_dst, e.e_coef, e.n_mid, e.n_out
        self.t_src, self.t_dst = e.t_src, e.t_dst
        if len(e.t_exit) == 0:
            self.t_coef = np.zeros(0)
        elif turn is None:
            n_exits = np.maximum(c.deg[c.row_node[e.arrivals]] - 1, 1)
            self.t_coef = 1.0 / n_exits[e.t_arr]
        else:
            arr = e.arrivals[e.t_arr]
            n_exits = np.maximum(c.deg[c.row_node[arr]] - 1, 1)
            delta = wrap_angle(c.hout[e.t_exit] - (c.hout[arr] + math.pi + turn))  # eq. 22: arrival heading + turn
            self.t_coef = np.exp(-0.5 * np.square(delta / rho)) / n_exits  # eq. 23, D11

    # ------------------------------------------------------------- applying it
    def _motion(self, p, q, semiring="sum"):
        buf = np.zeros(self.n_buf)
        buf[self.pos_cells] = p
        if semiring == "sum":
            out = np.convolve(buf, self.g)[: self.n_buf]
            if len(q):
                # Mass leaving a node enters its link at position 0, the start of the link's window, which is at
                # least K long: the kernels of two rows never overlap, so each position receives at most one
                # row's term, and adding it there is the sum of convolving the rows' buffer (its other terms are
                # zeros), bit for bit, without a pass over a buffer that is nearly all zeros.
                out[self.pos_rows[:, None] + np.arange(len(self.g0))] += q[:, None] * self.g0
            return out
        buf0 = np.zeros(self.n_buf)
        buf0[self.pos_rows] = q
        out = np.zeros(self.n_buf)
        for k, (gk, g0k) in enumerate(zip(self.g, self.g0)):
            n = self.n_buf - k
            np.maximum(out[k:], gk * buf[:n], out=out[k:])
            np.maximum(out[k:], g0k * buf0[:n], out=out[k:])
        return out

    def forward(self, p: np.ndarray, q: np.ndarray) -> Belief:
        """The step applied to masses ``p`` (on the support's cells) and ``q`` (its rows): unnormalized."""
        mot = self._motion(p, q)
        mid = edge_sums(self.e_src, self.e_dst, self.e_coef, mot, self.n_mid)
        out = mid[: self.n_out]
        if len(self.t_src):
            out = out + np.bincount(self.t_dst, weights=self.t_coef * mid[self.t_src], minlength=self.n_out)
        nc = len(self.cells_out)
        return Belief(self.cells_out, out[:nc], self.rows_out, out[nc:])

    def forward_max(self, p: np.ndarray, q: np.ndarray) -> Belief:
        """The max-product step (Viterbi): every sum of the forward step replaced by a maximum."""
        mot = self._motion(p, q, "max")
        mid = np.zeros(self.n_mid)
        np.maximum.at(mid, self.e_dst, self.e_coef * mot[self.e_src])
        out = mid[: self.n_out].copy()
        if len(self.t_src):
            np.maximum.at(out, self.t_dst, self.t_coef * mid[self.t_src])
        nc = len(self.cells_out)
        return Belief(self.cells_out, out[:nc], self.rows_out, out[nc:])

    def adjoint(self, beta: Belief) -> tuple[np.ndarray, np.ndarray]:
        """The transposed step: ``beta`` on the output (any cells and rows; others count as 0) -> values on
        the support's cells and rows. ``beta_prev(x) = sum_x' A(x' | x) beta(x')``."""
        out = np.zeros(self.n_out)
        nc = len(self.cells_out)
        out[:nc] = _lookup(self.cells_out, beta.cells, beta.p)
        out[nc:] = _lookup(self.rows_out, beta.rows, beta.q)
        mid = np.zeros(self.n_mid)
        mid[: self.n_out] = out
        if len(self.t_src):
            mid += np.bincount(self.t_src, weights=self.t_coef * out[self.t_dst], minlength=self.n_mid)
        b_mot = edge_sums(self.e_dst, self.e_src, self.e_coef, mid, self.n_buf)
        K = len(self.g)
        corr = np.convolve(b_mot, self.g[::-1])[K - 1 : K - 1 + self.n_buf]
        # The rows' correlation with g0 only where the rows are (a position's window holds its K values, see
        # _motion): each the dot product the whole correlation takes there.
        corr0 = np.array([np.dot(b_mot[r : r + K], self.g0) for r in self.pos_rows.tolist()])
        return corr[self.pos_cells], corr0.reshape(len(self.pos_rows))


@jit
def edge_sums(src, dst, coef, x, n):
    """``np.bincount(dst, weights=coef * x[src], minlength=n)`` without its two temporaries: each edge's product
    added in edge order, as bincount adds its weights."""
    out = np.zeros(n)
    for i in range(len(src)):
        out[dst[i]] += coef[i] * x[src[i]]
    return out


def _lookup(keys: np.ndarray, have: np.ndarray, values: np.ndarray) -> np.ndarray:
    """values[have == key] for each key (0 where absent); ``have`` sorted."""
    if len(have) == 0 or len(keys) == 0:
        return np.zeros(len(keys))
    i = np.minimum(np.searchsorted(have, keys), len(have) - 1)
    return np.where(have[i] == keys, values[i], 0.0)
