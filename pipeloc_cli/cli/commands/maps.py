"""``pipeloc import-map`` and ``pipeloc info``: make a map file, and say what is in a map or a log."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ...flows.info import describe
from ...errors import InputError
from ...io import binary_stdout, check_output, names_a_folder
from ...network.lengths import agreement_text
from ...network.simplify import LENGTH_SOURCES

WARN_SHARE = 0.05  # warn when more links than this share disagree with their polylines
from ...network.importers import import_network
from ...network.mapfile import map_to_bytes, write_map
from ...network.simplify import provenance
from .. import options
from ..render import console, log_summary_table, map_info_table, report_table, stderr_console


@click.command("import-map")
@click.argument("sources", nargs=-1, required=True, metavar="SOURCE...", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", required=True, type=click.Path(), help="Map file to write (- for stdout).")
@click.option("--units", type=click.Choice(["m", "ft"]), default=None, help="Units of coordinates (and CSV lengths). Default: m; for EPANET, ft when the flow units are US customary.")
@click.option("--snap", type=options.Real(0.0, 100.0), default=0.5, show_default=True, help="Pipe ends closer than this (metres) become one node (WKT pipe tables).")
@click.option("--corner-angle", type=options.Real(0.0, 180.0), default=20.0, show_default=True, help="Degree-2 nodes where the pipes turn less than this (degrees) are merged into one link.")
@click.option("--keep-all-components", is_flag=True, help="Keep every connected component, not only the largest.")
@click.option("--lengths", type=click.Choice(LENGTH_SOURCES), default="column", show_default=True,
              help="Link lengths from the source's length column (where it has one) or from the drawn geometry.")
@click.option("--force", is_flag=True, help="Replace an existing output file.")
@click.option("-q", "--quiet", is_flag=True, help="Do not print the summary table.")
def import_map(sources, output, units, snap, corner_angle, keep_all_components, lengths, force, quiet):
    """Import a pipe network into a map file.

    \b
    The input form is recognised from the files:
      NODES.csv LINKS.csv   node table (id, x, y) and link table (id, start_node, end_node, [length], [wkt])
      PIPES.csv             pipe geometries in a WKT column (LINESTRING / MULTILINESTRING)
      NETWORK.inp           EPANET input file (its geometry sections)

    \b
    Examples:
      pipeloc import-map maps/l-town/nodes.csv maps/l-town/links.csv -o town.map
      pipeloc import-map pipes.csv --snap 1.0 -o town.map
      pipeloc import-map ky4.inp --units ft -o ky4.map
    """
    to_stdout = output == "-"
    if not to_stdout:
        if names_a_folder(output):
            raise InputError("names a directory (ends with /); import-map writes one map file, e.g. -o DIR/town.map", output)
        check_output(output, force)  # refuse before the work, not after
    hmap, rep = import_network(
        sources, units=units, snap=snap, corner_angle_deg=corner_angle, keep_all_components=keep_all_components,
        lengths=lengths,
    )
    prov = provenance(rep)
    if to_stdout:
        out = binary_stdout("a map file")
        out.write(map_to_bytes(hmap, prov))
        out.flush()
    else:
        write_map(hmap, output, prov, force=force)
    if not quiet:
        stderr_console().print(report_table(rep))
    agree = rep.length_agreement
    if lengths == "column" and agree.get("disagree", 0) > WARN_SHARE * agree.get("links", 0):
        click.echo(f"warning: {agreement_text(agree)}: the continuous filter follows the polylines and the hybrid "
                   "filter the lengths; --lengths geometry makes them agree (docs/maps.md)", err=True)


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
    kind, d = describe(file)
    if as_json:
        click.echo(json.dumps(d, indent=2, default=str))
    elif kind == "log":
        console().print(log_summary_table(d))
    else:
        console().print(map_info_table(d, "-" if str(file) == "-" else str(file)))


COMMANDS = [import_map, info]
