"""Import speed and memory on a ~100 000-link network made by tiling L-Town.

Usage (from the repository root)::

    python benchmarks/bench_import.py [--tiles 11x10] [--repeat 3]

The L-Town CSVs of ``maps/l-town`` (909 links, before simplification) are
copied onto a grid of tiles; neighbouring tiles are joined by one pipe
between the east-most (north-most) node of a tile and the west-most
(south-most) node of the next, so the network is connected. It is written
as a node table + link table (with WKT geometries) and as one WKT pipe table,
and each is imported by ``pipeloc import-map`` in a child process: wall time
and the child's own peak resident memory (``record.child``) are reported. One more
in-process run times the stages (read, simplify, write). Results go to
``benchmarks/results/import.json``.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
import time
from pathlib import Path

import record  # noqa: E402  (benchmarks/record.py)

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 20.0


def read_ltown():
    with open(ROOT / "maps/l-town/nodes.csv") as f:
        nodes = [(r["id"], float(r["x"]), float(r["y"])) for r in csv.DictReader(f)]
    with open(ROOT / "maps/l-town/links.csv") as f:
        links = [(r["id"], r["start_node"], r["end_node"], r["length"], r["wkt"]) for r in csv.DictReader(f)]
    return nodes, links


def _shift_wkt(text: str, dx: float, dy: float) -> str:
    body = text[text.index("(") + 1 : text.rindex(")")]
    pts = []
    for pair in body.split(","):
        x, y = pair.split()
        pts.append(f"{float(x) + dx!r} {float(y) + dy!r}")
    return "LINESTRING (" + ", ".join(pts) + ")"


def make_network(out: Path, nx_tiles: int, ny_tiles: int) -> dict:
    """Write nodes.csv, links.csv and pipes.csv for the tiled network; return its size."""
    nodes, links = read_ltown()
    xs = [x for _, x, _ in nodes]
    ys = [y for _, _, y in nodes]
    step_x = (max(xs) - min(xs)) * 1.1
    step_y = (max(ys) - min(ys)) * 1.15
    east = max(nodes, key=lambda n: n[1])
    west = min(nodes, key=lambda n: n[1])
    north = max(nodes, key=lambda n: n[2])
    south = min(nodes, key=lambda n: n[2])
    pos = {n[0]: (n[1], n[2]) for n in nodes}
    n_nodes = n_links = 0
    with open(out / "nodes.csv", "w", newline="") as fn, open(out / "links.csv", "w", newline="") as fl, open(
        out / "pipes.csv", "w", newline=""
    ) as fp:
        wn, wl, wp = (csv.writer(f, lineterminator="\n") for f in (fn, fl, fp))
        wn.writerow(["id", "x", "y"])
        wl.writerow(["id", "start_node", "end_node", "length", "wkt"])
        wp.writerow(["id", "length", "wkt"])

        def link(lid, a, b, length, wkt):
            wl.writerow([lid, a, b, length, wkt])
            wp.writerow([lid, length, wkt])

        for i in range(nx_tiles):
            for j in range(ny_tiles):
                dx, dy = i * step_x, j * step_y
                t = f"t{i}_{j}:"
                for nid, x, y in nodes:
                    wn.writerow([t + nid, repr(x + dx), repr(y + dy)])
                    n_nodes += 1
                for lid, a, b, length, wkt in links:
                    link(t + lid, t + a, t + b, length, _shift_wkt(wkt, dx, dy))
                    n_links += 1
                for (di, dj, here, there) in ((1, 0, east, west), (0, 1, north, south)):
                    if i + di < nx_tiles and j + dj < ny_tiles:
                        a = pos[here[0]]
                        b = pos[there[0]]
                        pa = (a[0] + dx, a[1] + dy)
                        pb = (b[0] + (i + di) * step_x, b[1] + (j + dj) * step_y)
                        wkt = f"LINESTRING ({pa[0]!r} {pa[1]!r}, {pb[0]!r} {pb[1]!r})"
                        link(f"{t}join{di}{dj}", t + here[0], f"t{i + di}_{j + dj}:{there[0]}", "", wkt)
                        n_links += 1
    return {"nodes": n_nodes, "links": n_links, "tiles": nx_tiles * ny_tiles}


def run_child(args: list[str]) -> dict:
    """Run pipeloc in a child process: wall time (s) and peak RSS (MiB) of that child alone (record.child: not
    the memory this process holds after the in-process stages of the case before)."""
    wall, rss_mb, _ = record.child([sys.executable, "-c", "from pipeloc_cli.cli import main; main()", *args])
    return {"wall_s": wall, "peak_rss_mib": rss_mb}


def stages(sources: list[Path], out: Path) -> dict:
    from pipeloc_cli.network.importers import read_network
    from pipeloc_cli.network.mapfile import write_map
    from pipeloc_cli.network.simplify import provenance, simplify

    t0 = time.perf_counter()
    raw = read_network(sources)
    t1 = time.perf_counter()
    hmap, rep = simplify(raw)
    t2 = time.perf_counter()
    write_map(hmap, out, provenance(rep), force=True)
    t3 = time.perf_counter()
    return {
        "read_s": t1 - t0,
        "simplify_s": t2 - t1,
        "write_s": t3 - t2,
        "nodes_after": rep.nodes_after,
        "links_after": rep.links_after,
        "joints_merged": rep.joints_merged,
        "components": rep.components,
        "total_length_km": rep.total_length_m / 1000,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles", default="11x10", help="tile grid, COLSxROWS (default 11x10: ~100 000 links)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/import.json")
    a = ap.parse_args()
    nx_tiles, ny_tiles = (int(s) for s in a.tiles.lower().split("x"))
    results = {
        "benchmark": "import-map of tiled L-Town",
        "machine": record.machine(),
        "target_s": TARGET_S,
        "cases": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        size = make_network(tmp, nx_tiles, ny_tiles)
        results["network"] = size | {"generate_s": time.perf_counter() - t0}
        print(f"network: {size['links']:,} links, {size['nodes']:,} nodes, {size['tiles']} tiles", flush=True)
        for case, srcs in (("node+link CSV", ["nodes.csv", "links.csv"]), ("WKT pipe table", ["pipes.csv"])):
            src = [str(tmp / s) for s in srcs]
            runs = [run_child(["import-map", *src, "-o", str(tmp / "out.map"), "--force", "-q"]) for _ in range(a.repeat)]
            walls = [r["wall_s"] for r in runs]
            st = stages([Path(s) for s in src], tmp / "stages.map")
            results["cases"][case] = {
                "wall_s": {"min": min(walls), "median": statistics.median(walls), "runs": walls},
                "peak_rss_mib": max(r["peak_rss_mib"] for r in runs),
                "map_file_mib": (tmp / "out.map").stat().st_size / 2**20,
                "stages_in_process": st,
                "within_target": max(walls) <= TARGET_S,
            }
            print(
                f"{case}: wall {min(walls):.2f} s (median {statistics.median(walls):.2f} s), "
                f"peak RSS {results['cases'][case]['peak_rss_mib']:.0f} MiB; stages read {st['read_s']:.2f} s, "
                f"simplify {st['simplify_s']:.2f} s, write {st['write_s']:.2f} s; "
                f"-> {st['nodes_after']:,} nodes, {st['links_after']:,} links",
                flush=True,
            )
    record.write(a.out, results)


if __name__ == "__main__":
    main()
