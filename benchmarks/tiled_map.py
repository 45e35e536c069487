"""A large map for benchmarks: the bundled L-Town map tiled nx x ny times, tiles joined into one network.

    python benchmarks/tiled_map.py -o /tmp/ltown-100k.map            # 15 x 14 tiles: 102 900 links
    python benchmarks/tiled_map.py --nx 4 --ny 4 -o /tmp/ltown-16.map
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeloc_cli.network.bundled import bundled_map  # noqa: E402
from pipeloc_cli.network.mapfile import read_map, write_map  # noqa: E402
from pipeloc_cli.network.model import HybridMap  # noqa: E402


def tile_map(m: HybridMap, nx: int, ny: int, gap: float = 50.0) -> HybridMap:
    """nx x ny shifted copies of m; each tile joined to its east and north neighbours by a straight link."""
    x0, y0, x1, y1 = m.extent
    w, h = x1 - x0 + gap, y1 - y0 + gap
    N, L = m.n_nodes, m.n_links
    east = int(np.argmax(m.node_xy[:, 0]))
    west = int(np.argmin(m.node_xy[:, 0]))
    north = int(np.argmax(m.node_xy[:, 1]))
    south = int(np.argmin(m.node_xy[:, 1]))
    xy, u, v, length, geoms = [], [], [], [], []
    for j in range(ny):
        for i in range(nx):
            t = j * nx + i
            shift = np.array([i * w, j * h])
            xy.append(m.node_xy + shift)
            u.append(m.link_u + t * N)
            v.append(m.link_v + t * N)
            length.append(m.link_length)
            geoms.extend(m.link_geometry(l) + shift for l in range(L))
    for j in range(ny):
        for i in range(nx):
            t = j * nx + i
            if i + 1 < nx:
                u.append(np.array([t * N + east]))
                v.append(np.array([(t + 1) * N + west]))
                length.append(np.array([np.nan]))
                geoms.append(None)
            if j + 1 < ny:
                u.append(np.array([t * N + north]))
                v.append(np.array([(t + nx) * N + south]))
                length.append(np.array([np.nan]))
                geoms.append(None)
    node_xy = np.concatenate(xy)
    lu, lv = np.concatenate(u), np.concatenate(v)
    ln = np.concatenate(length)
    straight = np.hypot(*(node_xy[lv] - node_xy[lu]).T)
    ln = np.where(np.isnan(ln), straight, ln)
    return HybridMap.from_parts(node_xy, lu, lv, ln, geoms)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nx", type=int, default=15)
    ap.add_argument("--ny", type=int, default=14)
    ap.add_argument("-o", "--out", required=True)
    a = ap.parse_args(argv)
    big = tile_map(read_map(bundled_map()), a.nx, a.ny)
    write_map(big, a.out, {"generator": f"benchmarks/tiled_map.py --nx {a.nx} --ny {a.ny}"}, force=True)
    print(f"{a.out}: {big.n_nodes} nodes, {big.n_links} links, {big.total_length / 1000:.0f} km, components {len(big.component_sizes())}")


if __name__ == "__main__":
    main()
