"""The raw pipe network, as read from a file and before simplification, and the units it can come in."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FOOT = 0.3048  # metres
UNIT_SCALE = {"m": 1.0, "ft": FOOT}

# EPANET flow units that go with US customary lengths (feet).
US_FLOW_UNITS = ("CFS", "GPM", "MGD", "IMGD", "AFD")

# Accepted column names, in order of preference, after lower-casing and
# turning spaces and dashes into underscores.
COLUMN_ALIASES = {
    "node_id": ("id", "node_id", "nodeid", "node", "name", "fid", "objectid", "gid"),
    "link_id": ("id", "link_id", "linkid", "pipe_id", "pipeid", "name", "fid", "objectid", "gid"),
    "x": ("x", "easting", "xcoord", "x_coord", "xcoordinate", "x_coordinate", "point_x", "coord_x", "east"),
    "y": ("y", "northing", "ycoord", "y_coord", "ycoordinate", "y_coordinate", "point_y", "coord_y", "north"),
    "start": (
        "start_node", "startnode", "start", "from", "from_node", "fromnode", "node_from", "fnode", "fnode_",
        "node1", "us_node", "usnode", "us_node_id", "upstream", "source", "u",
    ),
    "end": (
        "end_node", "endnode", "end", "to", "to_node", "tonode", "node_to", "tnode", "tnode_",
        "node2", "ds_node", "dsnode", "ds_node_id", "downstream", "target", "v",
    ),
    "length": ("length", "len", "shape_length", "shape_leng", "length_m", "pipe_length", "lengthm"),
    "wkt": ("wkt", "geometry", "geom", "the_geom", "wkt_geom"),
}
GEOGRAPHIC = ("lon", "lng", "long", "longitude", "lat", "latitude")
#: The largest coordinate or length a source may hold (m, or ft): a million km, beyond any projected
#: coordinate system; larger values overflow the spatial index and the sums of lengths.
MAX_ABS = 1e9
DELIMITERS = (",", ";", "\t")


@dataclass
class RawNetwork:
    """A pipe network as read, before simplification; positions and lengths in metres.

    Link ``l``'s polyline is ``geom_xy[geom_ptr[l]:geom_ptr[l+1]]`` (at least two
    vertices, first and last at its end nodes). ``link_length`` is NaN where
    the source gives no length (the polyline length is used then). For the
    WKT form ``node_id`` is None and the nodes are the pipe ends, ``2l`` and
    ``2l+1`` for link ``l``, to be snapped.
    """

    form: str  # "csv-pair", "wkt" or "epanet"
    sources: list[str]
    node_xy: np.ndarray
    node_id: list[str] | None
    link_u: np.ndarray
    link_v: np.ndarray
    link_id: list[str]
    link_length: np.ndarray
    geom_ptr: np.ndarray
    geom_xy: np.ndarray
    units: str = "m"
    notes: list[str] = field(default_factory=list)

    @property
    def n_nodes(self) -> int:
        return len(self.node_xy)

    @property
    def n_links(self) -> int:
        return len(self.link_u)

    @property
    def needs_snapping(self) -> bool:
        return self.form == "wkt"

    def to_networkx(self):
        """A networkx MultiGraph: node attribute ``xy``, edge key the link index, attributes ``id``, ``length``."""
        import networkx as nx

        g = nx.MultiGraph()
        for n in range(self.n_nodes):
            g.add_node(n, xy=tuple(self.node_xy[n]))
        for l in range(self.n_links):
            g.add_edge(int(self.link_u[l]), int(self.link_v[l]), key=l, id=self.link_id[l], length=float(self.link_length[l]))
        return g


def _flatten_geometries(node_xy, u, v, geoms):
    """Row pointers and vertices of all links; a link without geometry is the straight segment u-v."""
    n = len(u)
    if geoms is None:
        ptr = np.arange(0, 2 * n + 1, 2, dtype=np.int64)
        gxy = np.empty((2 * n, 2))
        gxy[0::2], gxy[1::2] = node_xy[u], node_xy[v]
        return ptr, gxy
    parts = [np.array([node_xy[u[l]], node_xy[v[l]]]) if g is None else np.asarray(g, float).reshape(-1, 2) for l, g in enumerate(geoms)]
    counts = np.array([len(p) for p in parts], dtype=np.int64)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    gxy = np.concatenate(parts) if parts else np.zeros((0, 2))
    gxy[ptr[:-1]] = node_xy[u]
    gxy[ptr[1:] - 1] = node_xy[v]
    return ptr, gxy
