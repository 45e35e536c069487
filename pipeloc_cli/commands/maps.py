"""``pipeloc import-map`` and ``pipeloc info``: make a map file, and say what is in a map or a log."""

from __future__ import annotations

import contextlib
import io
import json
import sys
from pathlib import Path

import click
import numpy as np

from ..errors import InputError
from ..io import open_input

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _stderr_console():
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def _fmt_len(m: float) -> str:
    return f"{m / 1000:,.2f} km" if m >= 1000 else f"{m:,.1f} m"


def report_table(rep):
    """A rich table of what the import did."""
    from rich.table import Table

    t = Table(title="import-map", show_header=True, header_style="bold")
    t.add_column("")
    t.add_column("before", justify="right")
    t.add_column("after", justify="right")
    before_nodes = f"{rep.nodes_before:,}" + (" ends" if rep.form == "wkt" else "")
    t.add_row("nodes", before_nodes, f"{rep.nodes_after:,}")
    t.add_row("links", f"{rep.links_before:,}", f"{rep.links_after:,}")
    t.add_row("total length", "", _fmt_len(rep.total_length_m))
    t.add_section()
    if rep.form == "wkt":
        t.add_row(f"pipe ends snapped (within {rep.snap_m:g} m)", "", f"{rep.ends_snapped:,}")
        t.add_row("pipe ends on another pipe's middle (not joined)", "", f"{rep.ends_on_pipe_middle:,}")
    t.add_row("zero-length links collapsed", "", f"{rep.zero_length_collapsed:,}")
    t.add_row(f"joints merged (turn < {rep.corner_angle_deg:g}°)", "", f"{rep.joints_merged:,}")
    t.add_row("corners kept (degree 2)", "", f"{rep.corners_kept:,}")
    t.add_row("nodes without links dropped", "", f"{rep.isolated_nodes_dropped:,}")
    dropped = rep.components_dropped
    if dropped:
        sizes = ", ".join(f"{c['nodes']}n/{c['links']}l" for c in dropped[:5]) + (" ..." if len(dropped) > 5 else "")
        lost = sum(c["length_m"] for c in dropped)
        t.add_row("components dropped", "", f"{len(dropped):,} ({sizes}; {_fmt_len(lost)})")
    else:
        t.add_row("components dropped", "", "0")
    t.caption = "; ".join([f"{rep.form} input, units {rep.units}"] + rep.notes)
    return t


@click.command("import-map")
@click.argument("sources", nargs=-1, required=True, metavar="SOURCE...", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", required=True, type=click.Path(path_type=Path), help="Map file to write (- for stdout).")
@click.option("--units", type=click.Choice(["m", "ft"]), default=None, help="Units of coordinates (and CSV lengths). Default: m; for EPANET, ft when the flow units are US customary.")
@click.option("--snap", type=click.FloatRange(min=0.0), default=0.5, show_default=True, help="Pipe ends closer than this (metres) become one node (WKT pipe tables).")
@click.option("--corner-angle", type=click.FloatRange(0.0, 180.0), default=20.0, show_default=True, help="Degree-2 nodes where the pipes turn less than this (degrees) are merged into one link.")
@click.option("--keep-all-components", is_flag=True, help="Keep every connected component, not only the largest.")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("-q", "--quiet", is_flag=True, help="Do not print the summary table.")
def import_map(sources, output, units, snap, corner_angle, keep_all_components, force, quiet):
    """Import a pipe network into a map file.

    \b
    The input form is recognised from the files:
      NODES.csv LINKS.csv   node table (id, x, y) and link table (id, start_node, end_node, [length], [wkt])
      PIPES.csv             pipe geometries in a WKT column (LINESTRING / MULTILINESTRING)
      NETWORK.inp           EPANET input file (needs: pip install 'pipeloc[epanet]')

    \b
    Examples:
      pipeloc import-map maps/l-town/nodes.csv maps/l-town/links.csv -o town.map
      pipeloc import-map pipes.csv --snap 1.0 -o town.map
      pipeloc import-map ky4.inp --units ft -o ky4.map
    """
    from ..io import check_output
    from ..network.mapfile import map_to_bytes, write_map
    from ..network.simplify import import_network, provenance

    to_stdout = str(output) == "-"
    if not to_stdout:
        check_output(output, force)  # refuse before the work, not after
    hmap, rep = import_network(
        sources, units=units, snap=snap, corner_angle_deg=corner_angle, keep_all_components=keep_all_components
    )
    prov = provenance(rep)
    if to_stdout:
        sys.stdout.buffer.write(map_to_bytes(hmap, prov))
        sys.stdout.buffer.flush()
    else:
        write_map(hmap, output, prov, force=force)
    if not quiet:
        _stderr_console().print(report_table(rep))


def map_summary(hmap) -> dict:
    """What ``pipeloc info --json`` prints for a map."""
    deg = np.bincount(hmap.degree) if hmap.n_nodes else np.zeros(0, int)
    xmin, ymin, xmax, ymax = hmap.extent
    sizes = hmap.component_sizes()
    return {
        "kind": "map",
        "nodes": hmap.n_nodes,
        "links": hmap.n_links,
        "total_length_m": hmap.total_length,
        "components": len(sizes),
        "component_sizes": sizes,
        "degree_histogram": {str(d): int(c) for d, c in enumerate(deg) if c},
        "extent": {"xmin": xmin, "ymin": ymin, "xmax": xmax, "ymax": ymax, "width_m": xmax - xmin, "height_m": ymax - ymin},
        "self_loops": int(np.sum(hmap.link_u == hmap.link_v)),
    }


def _map_info_table(d: dict, name: str):
    from rich.table import Table

    t = Table(title=name, show_header=False)
    t.add_column("", style="bold")
    t.add_column("")
    t.add_row("nodes", f"{d['nodes']:,}")
    t.add_row("links", f"{d['links']:,}")
    t.add_row("total length", _fmt_len(d["total_length_m"]))
    t.add_row("degree histogram", "  ".join(f"{k}: {v}" for k, v in d["degree_histogram"].items()))
    e = d["extent"]
    t.add_row("extent", f"x {e['xmin']:.1f} .. {e['xmax']:.1f}, y {e['ymin']:.1f} .. {e['ymax']:.1f} ({_fmt_len(e['width_m'])} x {_fmt_len(e['height_m'])})")
    sizes = d["component_sizes"]
    t.add_row("components", f"{d['components']}" + (f" (nodes: {', '.join(map(str, sizes[:10]))}{' ...' if len(sizes) > 10 else ''})" if d["components"] > 1 else ""))
    t.add_row("self-loops", str(d["self_loops"]))
    if "hash" in d:
        t.add_row("hash", d["hash"])
    return t


class _Prefixed(io.RawIOBase):
    """A stream that gives back bytes already read from it, then the rest."""

    def __init__(self, head: bytes, rest):
        self._head, self._rest = head, rest

    def readable(self):
        return True

    def readinto(self, b):
        if self._head:
            n = min(len(b), len(self._head))
            b[:n] = self._head[:n]
            self._head = self._head[n:]
            return n
        data = self._rest.read(len(b))
        b[: len(data)] = data
        return len(data)


@click.command("info")
@click.argument("file", type=click.Path(path_type=Path, allow_dash=True))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
def info(file, as_json):
    """Describe a map file or a log.

    \b
    For a map: nodes, links, total length, degree histogram, extent, components.
    For an MCAP log: what the log summary reports.

    \b
    Examples:
      pipeloc info maps/l-town.map
      pipeloc info town.map --json | jq .total_length_m
    """
    from rich.console import Console

    from ..network.mapfile import map_from_bytes, map_hash

    name = "-" if str(file) == "-" else str(file)
    # Only the first bytes tell a log from a map: a log is streamed, never read whole.
    if name == "-":
        stream = sys.stdin.buffer
        head = stream.read(len(MCAP_MAGIC))
    else:
        stream = open_input(file)
        head = stream.read(len(MCAP_MAGIC))
    if not head:
        raise InputError("is empty: neither a map file nor a log", name)
    if head == MCAP_MAGIC:
        from ..logs.summary import render_log_summary, summarize_log

        if name == "-":
            d = summarize_log(_Prefixed(head, stream))
        else:
            stream.close()
            d = summarize_log(file)
        if as_json:
            click.echo(json.dumps(d, indent=2, sort_keys=False, default=str))
        else:
            Console(highlight=False).print(render_log_summary(d))
        return
    with stream if name != "-" else contextlib.nullcontext(stream):
        data = head + stream.read()
    hmap = map_from_bytes(data, name)
    d = map_summary(hmap)
    d["hash"] = map_hash(data)
    if as_json:
        click.echo(json.dumps(d, indent=2))
    else:
        Console(highlight=False).print(_map_info_table(d, name))


COMMANDS = [import_map, info]
