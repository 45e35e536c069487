"""Generated networks of other shapes than a town, for tests and benchmarks.

    python maps/generate.py                 # writes maps/rural.map and maps/grid.map (the same bytes every time)
    python maps/generate.py --check         # exit 1 if the files differ from what the generator makes

- ``rural``: long rural mains. Some 40 villages and junctions scattered over
  100 km x 70 km, joined by a minimum spanning tree plus a few loops; every
  main meanders gently (a vertex every 250 m, turns under 12 degrees, so the
  polyline stays one link), the longest ones bend at a corner, and a few
  short spurs end at farms. Links of 1 to 13 km, about 500 km of pipe:
  odometry drifts for hundreds of steps between two nodes.
- ``grid``: a dense, regular street grid. 12 x 12 intersections, blocks of
  100 m (within 1.5 m), and along every block three short dead-end laterals
  (service pipes of 8 to 12 m) at a quarter, a half and three quarters of
  it, on alternate sides: one block looks like the next, and a robot passes a
  junction every 25 m.

Both are built with :class:`pipeloc_cli.network.model.HybridMap` directly:
they are already simplified (no joints to merge), so ``pipeloc info`` shows
them as they are used.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from pipeloc_cli.network.mapfile import map_to_bytes  # noqa: E402
from pipeloc_cli.network.model import HybridMap  # noqa: E402


def _meander(a, b, rng, step=250.0, max_turn_deg=12.0):
    """A gently winding polyline from a to b: vertices every ``step`` m, each turn under ``max_turn_deg``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = float(np.hypot(*(b - a)))
    n = max(int(d // step), 1)
    t = np.linspace(0.0, 1.0, n + 1)
    direction = (b - a) / d
    normal = np.array([-direction[1], direction[0]])
    # A smooth lateral offset: a few low-frequency sines, zero at both ends.
    amp = min(0.04 * d, 400.0)
    k = rng.integers(1, 4, size=2)
    phase = rng.uniform(0, 2 * np.pi, size=2)
    off = amp * (np.sin(np.pi * k[0] * t) * np.cos(phase[0]) + 0.5 * np.sin(np.pi * k[1] * t) * np.sin(phase[1]))
    pts = a + np.outer(t, b - a) + np.outer(off, normal)
    seg = np.diff(pts, axis=0)
    h = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
    if len(turn) and turn.max() > np.radians(max_turn_deg):  # too wiggly for a short main: straighten it
        return np.array([a, b])
    return pts


def rural(seed: int = 7) -> HybridMap:
    rng = np.random.default_rng(seed)
    # Villages and junctions at least 2.5 km apart (dart throwing).
    pts = []
    while len(pts) < 40:
        p = rng.uniform([0, 0], [100_000, 70_000])
        if all(np.hypot(*(p - q)) > 2500 for q in pts):
            pts.append(p)
    pts = np.array(pts)
    n = len(pts)
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    # Prim's minimum spanning tree, then loops between near pairs not yet joined.
    inside, edges = {0}, []
    while len(inside) < n:
        best = min(((d[i, j], i, j) for i in inside for j in range(n) if j not in inside))
        edges.append((best[1], best[2]))
        inside.add(best[2])
    joined = {frozenset(e) for e in edges}
    near = sorted((d[i, j], i, j) for i in range(n) for j in range(i + 1, n) if frozenset((i, j)) not in joined)
    edges += [(i, j) for dist, i, j in near[:6] if dist < 20_000]
    # Mains longer than 13 km bend at a corner node part-way (a turn of 30-60 degrees).
    node_xy = [tuple(p) for p in pts]
    u, v, geoms = [], [], []
    for i, j in edges:
        a, b = pts[i], pts[j]
        if d[i, j] > 13_000:
            mid = a + (b - a) * rng.uniform(0.4, 0.6)
            side = np.array([-(b - a)[1], (b - a)[0]]) / d[i, j]
            corner = mid + side * d[i, j] * rng.choice([-1, 1]) * rng.uniform(0.15, 0.3)
            node_xy.append(tuple(corner))
            c = len(node_xy) - 1
            for s, t, ps, pt in ((i, c, a, corner), (c, j, corner, b)):
                u.append(s), v.append(t), geoms.append(_meander(ps, pt, rng))
        else:
            u.append(i), v.append(j), geoms.append(_meander(a, b, rng))
    # Short spurs to farms and pumping stations: dead ends of 1 to 2.5 km.
    for i in rng.choice(n, size=8, replace=False):
        h = rng.uniform(-np.pi, np.pi)
        end = pts[i] + rng.uniform(1000, 2500) * np.array([np.cos(h), np.sin(h)])
        node_xy.append(tuple(end))
        u.append(int(i)), v.append(len(node_xy) - 1), geoms.append(_meander(pts[i], end, rng))
    ids = [f"R{k}" for k in range(len(u))]
    return HybridMap.from_parts(np.array(node_xy), u, v, geometries=geoms, link_id=ids,
                                node_id=[f"N{k}" for k in range(len(node_xy))])


def grid(seed: int = 11, n: int = 12, block: float = 100.0, jitter: float = 1.5) -> HybridMap:
    rng = np.random.default_rng(seed)
    xs = np.cumsum(np.concatenate([[0.0], block + rng.uniform(-jitter, jitter, n - 1)]))
    ys = np.cumsum(np.concatenate([[0.0], block + rng.uniform(-jitter, jitter, n - 1)]))
    node_xy, u, v, ids = [], [], [], []
    index = {}
    for r in range(n):
        for c in range(n):
            index[r, c] = len(node_xy)
            node_xy.append((xs[c], ys[r]))

    def street(a: int, b: int, name: str, side0: int):
        """The block a-b with three laterals on alternate sides, split at their junctions."""
        pa, pb = np.array(node_xy[a]), np.array(node_xy[b])
        along = (pb - pa) / np.hypot(*(pb - pa))
        normal = np.array([-along[1], along[0]])
        prev = a
        for k, f in enumerate((0.25, 0.5, 0.75)):
            j = len(node_xy)
            node_xy.append(tuple(pa + (pb - pa) * f))
            u.append(prev), v.append(j), ids.append(f"{name}.{k}")
            end = len(node_xy)
            side = side0 if k % 2 == 0 else -side0
            node_xy.append(tuple(np.array(node_xy[j]) + normal * side * rng.uniform(8.0, 12.0)))
            u.append(j), v.append(end), ids.append(f"{name}.L{k}")
            prev = j
        u.append(prev), v.append(b), ids.append(f"{name}.3")

    for r in range(n):
        for c in range(n - 1):
            street(index[r, c], index[r, c + 1], f"E{r}-{c}", 1 if (r + c) % 2 else -1)
    for c in range(n):
        for r in range(n - 1):
            street(index[r, c], index[r + 1, c], f"N{c}-{r}", 1 if (r + c) % 2 else -1)
    return HybridMap.from_parts(np.array(node_xy), u, v, link_id=ids, node_id=[f"G{k}" for k in range(len(node_xy))])


GENERATED = {"rural": rural, "grid": grid}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the files instead of writing them")
    ap.add_argument("--out", type=Path, default=HERE)
    a = ap.parse_args(argv)
    status = 0
    for name, make in GENERATED.items():
        data = map_to_bytes(make(), {"generator": "maps/generate.py", "network": name})
        path = a.out / f"{name}.map"
        if a.check:
            same = path.is_file() and path.read_bytes() == data
            print(f"{path}: {'same' if same else 'DIFFERS'}")
            status |= not same
        else:
            path.write_bytes(data)
            m = make()
            print(f"{path}: {m.n_nodes} nodes, {m.n_links} links, {m.total_length / 1000:.1f} km, "
                  f"links {m.link_length.min():.0f} .. {m.link_length.max():.0f} m")
    return status


if __name__ == "__main__":
    sys.exit(main())
