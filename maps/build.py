"""Rebuild the bundled maps: EPANET networks -> shapefile-like CSVs -> map files.

Usage (from the repository root, with pipeloc installed with the epanet extra)::

    python maps/build.py --networks PATH/TO/NETWORKS

``PATH/TO/NETWORKS`` holds ``L-TOWN.inp`` and ``ky4.inp`` (see maps/README.md
for where they come from). The script

1. writes ``maps/<name>/nodes.csv`` (id, x, y, type) and ``maps/<name>/links.csv``
   (id, start_node, end_node, length, type, wkt) from each .inp, in the
   file's own units (L-Town metres, KY4 feet), keeping the file's order;
   pumps and valves get no length (the importer uses their polyline length);
2. runs ``pipeloc import-map`` on those CSVs (and on the hand-made
   ``maps/tiny`` CSVs) to write ``maps/<name>.map``;
3. copies ``maps/l-town.map`` into the package (``pipeloc_cli/data/``), so
   ``pipeloc demo`` finds it after a non-editable install.

The CSVs are what a GIS export of the network would look like; the map files
are made from them by the same command a user runs.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FOOT = 0.3048

# name, .inp file, units of the .inp, extra import-map options
NETWORKS = [
    ("l-town", "L-TOWN.inp", "m"),
    ("ky4", "ky4.inp", "ft"),
]


def _wkt(points) -> str:
    return "LINESTRING (" + ", ".join(f"{x!r} {y!r}" for x, y in points) + ")"


def inp_to_csv(inp: Path, out_dir: Path, units: str) -> None:
    import wntr

    wn = wntr.network.WaterNetworkModel(str(inp))
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "nodes.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["id", "x", "y", "type"])
        for name in wn.node_name_list:
            node = wn.get_node(name)
            x, y = node.coordinates
            w.writerow([name, repr(float(x)), repr(float(y)), node.node_type.lower()])
    with open(out_dir / "links.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["id", "start_node", "end_node", "length", "type", "wkt"])
        for name in wn.link_name_list:
            link = wn.get_link(name)
            a = wn.get_node(link.start_node_name).coordinates
            b = wn.get_node(link.end_node_name).coordinates
            pts = [tuple(map(float, a))] + [tuple(map(float, p)) for p in (link.vertices or [])] + [tuple(map(float, b))]
            length = ""
            if link.link_type == "Pipe":
                # wntr gives metres; write the length in the file's own units, as a GIS export would.
                value = link.length / FOOT if units == "ft" else link.length
                length = repr(round(value, 6))
            w.writerow([name, link.start_node_name, link.end_node_name, length, link.link_type.lower(), _wkt(pts)])


def import_map(args: list[str]) -> None:
    cmd = [sys.executable, "-c", "from pipeloc_cli.cli import main; main()", "import-map", *args, "--force"]
    print("+ pipeloc " + " ".join(cmd[3:]), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--networks", type=Path, help="folder with L-TOWN.inp and ky4.inp")
    ap.add_argument("--skip-csv", action="store_true", help="only re-import the CSVs already in maps/")
    a = ap.parse_args()
    if a.networks is None and not a.skip_csv:
        ap.error("--networks is needed unless --skip-csv")
    for name, inp, units in NETWORKS:
        if not a.skip_csv:
            inp_to_csv(a.networks / inp, HERE / name, units)
        import_map([f"maps/{name}/nodes.csv", f"maps/{name}/links.csv", "--units", units, "-o", f"maps/{name}.map"])
    import_map(["maps/tiny/nodes.csv", "maps/tiny/links.csv", "-o", "maps/tiny.map"])
    data = ROOT / "pipeloc_cli" / "data"
    data.mkdir(exist_ok=True)
    shutil.copyfile(HERE / "l-town.map", data / "l-town.map")
    print("+ cp maps/l-town.map pipeloc_cli/data/l-town.map")


if __name__ == "__main__":
    main()
