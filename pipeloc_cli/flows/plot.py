"""Plot: a log or a sweep directory in, a figure out (the paper's Fig. 3 and Fig. 4)."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError
from ..logs.reader import open_log
from ..plots.figure import figure_format, save_figure
from ..plots.log import LogTracks, Track, make_figure
from ..scoring import BASELINE, DEFAULT_THRESHOLD, DeadReckoning


def read_tracks(source, max_steps: int | None = None, baseline: bool = True, name: str | None = None) -> LogTracks:
    """Read the truth and estimate positions of a log (a path, "-" or a binary stream).

    With ``baseline``, dead reckoning (scoring.DeadReckoning) is integrated
    from the start pose of the metadata, when it has one.
    """
    reader = open_log(source, name)
    meta = reader.metadata
    believed = reader.believed_map
    start_xy, dr = None, None
    sp = reader.start_pose()
    if sp is not None:
        gx, gy, th = believed.pose_at(sp.is_node, sp.index, sp.x, sp.d)
        start_xy = (gx, gy)
        if baseline:
            dr = DeadReckoning(gx, gy, th)
    truth = Track()
    estimates: dict[str, Track] = {}
    n, cut = 0, None
    steps = reader.steps()
    try:
        for st in steps:
            if max_steps is not None and n >= max_steps:
                cut = max_steps
                break
            t = st.step
            if st.truth is not None:
                truth.add(t, float(st.truth["gx"]), float(st.truth["gy"]))
            for f, e in st.estimates.items():
                tr = estimates.get(f)
                if tr is None:
                    tr = estimates[f] = Track()
                tr.add(t, float(e["gx"]), float(e["gy"]), e.get("confidence"))
            if dr is not None:
                m = st.measurement
                x, y = dr.step(float(m["dx"]), float(m.get("bend", 0.0)), m.get("turn"))
                estimates.setdefault(BASELINE, Track()).add(t, x, y)
            n += 1
    finally:
        steps.close()  # a generator left early still closes the file
    if n == 0:
        raise InputError("log has no steps: nothing to plot", reader.path)
    if not truth.step:
        raise InputError("log has no ground truth (/pipeloc/truth): the figure compares estimates with the truth, "
                         "so there is nothing to plot", reader.path)
    return LogTracks(reader.path, meta, reader.true_map, believed, n, truth, estimates, start_xy, cut)


def plot_log(log_path_or_stream, out_path, max_steps: int | None = None, *, force: bool = True,
             baseline: bool = True, threshold: float = DEFAULT_THRESHOLD, name: str | None = None) -> Path:
    """Draw the Fig. 3-like figure of one log to ``out_path`` (.png, .svg or .pdf) and return the path.

    ``max_steps`` reads only the first steps of a long log. ``force=False``
    refuses to replace an existing file (the command's default).
    """
    figure_format(out_path)  # a bad suffix is refused before the log is read
    if not force and Path(out_path).exists():
        raise InputError("exists; use --force to replace it", out_path)
    src = log_path_or_stream
    tracks = read_tracks(os.fspath(src) if isinstance(src, os.PathLike) else src, max_steps, baseline, name)
    return save_figure(make_figure(tracks, threshold), out_path, force)


def plot_sweep(sweep_dir, out_path, force: bool = True) -> Path:
    """Draw the Fig. 4 violins of a sweep directory to ``out_path`` (.png, .svg or .pdf) -> the path.

    Written atomically (the same bytes every time); an existing file is
    replaced only with ``force``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from ..plots.sweep import fig4_figure
    from .sweep.summary import load_sweep_dir

    figure_format(out_path)  # a bad suffix is refused before the sweep is read
    resolved, rows = load_sweep_dir(sweep_dir)
    fig = fig4_figure(resolved, rows)
    FigureCanvasAgg(fig)
    return save_figure(fig, out_path, force)
