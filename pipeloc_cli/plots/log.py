"""The figure of one log, like the paper's Fig. 3.

(a) The map the filters were given (the believed map; the true map too,
faint, when it differs), the true trajectory and each filter's estimated
trajectory, the start marked. (b) The error of each filter over time
(D8: Euclidean distance between the estimate, read in the believed map,
and the truth, in the true map) with the 25 m threshold line, each
filter's error rate in the legend.

The figure is drawn from :class:`LogTracks`, the per-step positions of the
truth and of each estimate (:mod:`pipeloc_cli.flows.plot` reads them from a
log once, in order).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..scoring import BASELINE, DEFAULT_THRESHOLD, score_errors, step_errors
from ..values import fmt_g

TRUTH_COLOR = "black"
FILTER_STYLE = {
    "hybrid": {"color": "#d62728", "linestyle": "-"},
    "continuous": {"color": "#1f77b4", "linestyle": "-"},
    BASELINE: {"color": "#7f7f7f", "linestyle": "--"},
}
_OTHER_COLORS = ("#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
LABEL = {BASELINE: "dead reckoning"}


@dataclass
class Track:
    """Positions of one series over the steps where it exists."""

    step: array = field(default_factory=lambda: array("q"))
    x: array = field(default_factory=lambda: array("d"))
    y: array = field(default_factory=lambda: array("d"))
    conf: array = field(default_factory=lambda: array("d"))  # the estimate's confidence, NaN where it has none

    def add(self, t: int, x: float, y: float, confidence=None) -> None:
        self.step.append(t)
        self.x.append(x)
        self.y.append(y)
        self.conf.append(math.nan if confidence is None else float(confidence))

    def arrays(self):
        return np.frombuffer(self.step, dtype=np.int64), np.frombuffer(self.x), np.frombuffer(self.y)


@dataclass
class LogTracks:
    """What a figure of one log needs, gathered in one pass over its steps."""

    name: str
    metadata: dict
    true_map: object
    believed_map: object
    steps: int
    truth: Track
    estimates: dict  # filter name -> Track (dead reckoning under BASELINE)
    start_xy: tuple | None  # start pose in the believed map
    truncated_at: int | None  # max_steps when the log went on beyond it


def track_errors(truth: Track, est: Track) -> tuple[np.ndarray, np.ndarray]:
    """Steps and errors (D8) of an estimate track at the steps that have truth."""
    ts, tx, ty = truth.arrays()
    es, ex, ey = est.arrays()
    common, ti, ei = np.intersect1d(ts, es, assume_unique=True, return_indices=True)
    return common, step_errors(ex[ei], ey[ei], tx[ti], ty[ti])


def _style(name: str, k: int) -> dict:
    return FILTER_STYLE.get(name) or {"color": _OTHER_COLORS[k % len(_OTHER_COLORS)], "linestyle": "-"}


def _map_lines(hmap) -> np.ndarray:
    """All link polylines as one (V + L, 2) array, links separated by NaN rows."""
    ptr = hmap.geom_ptr
    xy = np.asarray(hmap.geom_xy, dtype=np.float64)
    if len(xy) == 0:
        return np.zeros((0, 2))
    out = np.insert(xy, ptr[1:-1], np.nan, axis=0)  # a NaN row before every link but the first
    return out


def _broken(x: np.ndarray, y: np.ndarray, jump: float) -> tuple[np.ndarray, np.ndarray]:
    """Break a trajectory where it jumps further than ``jump`` in one step (a relocalisation)."""
    if len(x) < 2:
        return x, y
    cut = np.flatnonzero(np.hypot(np.diff(x), np.diff(y)) > jump) + 1
    return np.insert(x, cut, np.nan), np.insert(y, cut, np.nan)


def _view(tr: LogTracks, filters) -> tuple[float, float, float, float]:
    """The map panel's window: the whole network, or the part the trajectories cover when that is small.

    Dead reckoning is left out: it may leave the network altogether.
    """
    ext = np.array(tr.believed_map.extent, dtype=np.float64)
    if tr.true_map is not tr.believed_map:
        a = np.array(tr.true_map.extent)
        ext = np.array([min(ext[0], a[0]), min(ext[1], a[1]), max(ext[2], a[2]), max(ext[3], a[3])])
    pad = 0.03 * max(ext[2] - ext[0], ext[3] - ext[1], 1.0)
    full = ext + np.array([-pad, -pad, pad, pad])
    xs, ys = [], []
    for t in [tr.truth] + [tr.estimates[f] for f in filters if f != BASELINE]:
        if len(t.step):
            _, x, y = t.arrays()
            xs.append(x)
            ys.append(y)
    if not xs:
        return tuple(full)
    x, y = np.concatenate(xs), np.concatenate(ys)
    lo, hi = np.array([x.min(), y.min()]), np.array([x.max(), y.max()])
    margin = max(0.15 * float(np.max(hi - lo)), 0.08 * float(np.max(full[2:] - full[:2])))
    box = np.concatenate([np.maximum(lo - margin, full[:2]), np.minimum(hi + margin, full[2:])])
    if np.prod(box[2:] - box[:2]) > 0.4 * np.prod(full[2:] - full[:2]):
        return tuple(full)  # most of the network is visited: show all of it
    return tuple(box)


def _symlog_ticks(threshold: float, top: float) -> list[float]:
    """Ticks of the error axis: five even steps up to the threshold, then 1-2.5-5 decades."""
    ticks = [threshold * k / 5 for k in range(6)]
    decade = 10.0 ** math.floor(math.log10(threshold))
    while decade <= top:
        ticks += [m * decade for m in (1.0, 2.5, 5.0) if threshold * 1.5 < m * decade <= top]
        decade *= 10
    return ticks


def _subtitle(tr: LogTracks) -> str:
    meta = tr.metadata
    sc = meta.get("scenario") if isinstance(meta.get("scenario"), dict) else {}
    robot = sc.get("robot", {}) if isinstance(sc.get("robot"), dict) else {}
    mapd = sc.get("map", {}) if isinstance(sc.get("map"), dict) else {}
    parts = []
    if "seed" in meta:
        run = f"seed {meta['seed']}"
        if "trajectory" in meta:
            run += f", trajectory {meta['trajectory']}"
        parts.append(run)
    if robot:
        noise = robot.get("motion_noise", "gaussian")
        if noise == "uniform":
            motion = f"uniform motion $u_x$={fmt_g(robot.get('u_x', 0))}, $k_v$={fmt_g(robot.get('k_v', 0))}"
        else:
            motion = f"Gaussian motion $\\sigma_x$={fmt_g(robot.get('sigma_x', 0))}"
        parts.append(
            f"$\\Delta x$={fmt_g(robot.get('dx', 0))} m, {motion}, $\\sigma_\\theta$={fmt_g(robot.get('sigma_theta', 0))}, "
            f"$\\beta_p$={fmt_g(robot.get('beta_p', 0))}, $\\beta_n$={fmt_g(robot.get('beta_n', 0))}"
        )
    if mapd:
        dxm = float(mapd.get("dx_M", 0.0))
        parts.append(f"map error $\\Delta x_M$={fmt_g(dxm)} m" + (f", $k_M$={fmt_g(mapd.get('k_M', 0))}" if dxm else ""))
    m = tr.believed_map
    parts.append(f"{m.n_nodes} node{'s' * (m.n_nodes != 1)}, {m.n_links} link{'s' * (m.n_links != 1)}, "
                 f"{m.total_length / 1000:.1f} km")
    return "  ·  ".join(parts)


def _particles(tr: LogTracks, name: str) -> str:
    loc = tr.metadata.get("localize")
    if isinstance(loc, dict) and isinstance(loc.get(name), dict) and "particles" in loc[name]:
        return f", M={loc[name]['particles']}"
    return ""


def make_figure(tr: LogTracks, threshold: float = DEFAULT_THRESHOLD):
    """Build the two-panel figure of a log (not yet saved)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, NullLocator

    true_map, believed = tr.true_map, tr.believed_map
    same_map = true_map is believed
    has_truth = len(tr.truth.step) > 0
    filters = [f for f in tr.estimates if f != BASELINE] + ([BASELINE] if BASELINE in tr.estimates else [])
    styles = {f: _style(f, k) for k, f in enumerate(f for f in filters if f not in FILTER_STYLE)}
    styles.update({f: FILTER_STYLE[f] for f in filters if f in FILTER_STYLE})

    xmin, ymin, xmax, ymax = _view(tr, filters)
    w, h = max(xmax - xmin, 1.0), max(ymax - ymin, 1.0)
    aspect = min(max(w / h, 0.5), 2.0)

    with_conf = has_truth and any(np.isfinite(np.frombuffer(tr.estimates[f].conf)).any() for f in filters)
    map_w = min(max(5.0 * aspect, 4.0), 9.5)  # inches: the map panel about as tall as the error panel
    fig = Figure(figsize=(map_w + 6.8, 9.4 if with_conf else 6.6), layout="constrained")
    FigureCanvasAgg(fig)
    if with_conf:  # (c) confidence over time and (d) its reliability under the error panel
        gs = fig.add_gridspec(2, 3, width_ratios=[map_w, 3.4, 3.4], height_ratios=[1.25, 1.0])
        ax_map = fig.add_subplot(gs[:, 0])
        ax_err = fig.add_subplot(gs[0, 1:])
        ax_conf, ax_rel = fig.add_subplot(gs[1, 1]), fig.add_subplot(gs[1, 2])
    else:
        gs = fig.add_gridspec(1, 2, width_ratios=[map_w, 6.8])
        ax_map = fig.add_subplot(gs[0, 0])
        ax_err = fig.add_subplot(gs[0, 1])

    # ---------------------------------------------------------------- (a) map
    handles = []
    if not same_map:
        lines = _map_lines(true_map)
        ax_map.plot(lines[:, 0], lines[:, 1], color="#9ecae1", lw=0.6, zorder=1)
        handles.append(Line2D([], [], color="#9ecae1", lw=1.2, label="true map"))
    lines = _map_lines(believed)
    ax_map.plot(lines[:, 0], lines[:, 1], color="#bdbdbd", lw=0.7, zorder=2)
    handles.append(Line2D([], [], color="#bdbdbd", lw=1.2, label="map given to the filters" if not same_map else "map"))

    dx = 5.0
    sc = tr.metadata.get("scenario")
    if isinstance(sc, dict) and isinstance(sc.get("robot"), dict):
        dx = float(sc["robot"].get("dx", dx))
    jump = max(10.0 * dx, 2.0 * threshold)  # a step never moves this far: the estimate jumped (relocalised)
    if has_truth:
        _, x, y = tr.truth.arrays()
        bx, by = _broken(x, y, jump)
        ax_map.plot(bx, by, color=TRUTH_COLOR, lw=0.9, solid_capstyle="round", zorder=6)
        handles.append(Line2D([], [], color=TRUTH_COLOR, lw=1.2, label="true trajectory"))
    start = tr.start_xy
    if start is None and has_truth:
        start = (tr.truth.x[0], tr.truth.y[0])
    if start is not None:
        ax_map.plot([start[0]], [start[1]], marker="o", ms=9, mfc="#2ca02c", mec="white", mew=1.5, ls="none", zorder=8)
        handles.append(Line2D([], [], marker="o", ms=8, mfc="#2ca02c", mec="white", ls="none", label="start"))
    if has_truth:
        ax_map.plot([tr.truth.x[-1]], [tr.truth.y[-1]], marker="s", ms=7, mfc="black", mec="white", mew=1.2, ls="none", zorder=8)
        handles.append(Line2D([], [], marker="s", ms=7, mfc="black", mec="white", ls="none", label="true end"))
    # Estimates go under the truth, the last filter first and widest: where an estimate follows the truth it
    # shows as a coloured border around the black line, where it strays it shows on its own.
    later = len([f for f in filters if f != BASELINE])
    for k, f in enumerate(reversed(filters)):
        _, x, y = tr.estimates[f].arrays()
        st = styles[f]
        if f == BASELINE:
            ax_map.plot(x, y, color=st["color"], ls=st["linestyle"], lw=1.1, zorder=3)
        else:
            later -= 1  # filters drawn over this one: each gets a wider line so all their borders show
            bx, by = _broken(x, y, jump)
            ax_map.plot(bx, by, color=st["color"], ls=st["linestyle"], lw=1.6 + 1.4 * min(later, 3),
                        solid_capstyle="round", zorder=4 + 0.1 * k)
    ax_map.set_xlim(xmin, xmax)
    ax_map.set_ylim(ymin, ymax)
    ax_map.set_aspect("equal", adjustable="box")
    ax_map.set_anchor("N")
    ax_map.set_xlabel("x (m)")
    ax_map.set_ylabel("y (m)")
    ax_map.set_title("(a) trajectories", loc="left", fontsize=11)
    ax_map.tick_params(labelsize=8)

    # -------------------------------------------------------------- (b) error
    ax_err.set_title("(b) error over time", loc="left", fontsize=11)
    ax_err.set_xlabel("time step")
    ax_err.set_ylabel("error (m)")
    ax_err.tick_params(labelsize=8)
    series = []
    if has_truth:
        for f in filters:
            steps, err = track_errors(tr.truth, tr.estimates[f])
            if len(err):
                series.append((f, steps, err, score_errors(err, steps, threshold)))
    if series:
        emax = max(float(e.max()) for _, _, e, _ in series)
        for f, steps, err, s in series:
            st = styles[f]
            label = f"{LABEL.get(f, f)}{_particles(tr, f)}: error rate {100 * s.error_rate:.1f}%"
            ax_err.plot(steps, err, color=st["color"], ls=st["linestyle"], lw=1.0, alpha=0.9,
                        zorder=3 if f != BASELINE else 2)
            handles.append(Line2D([], [], color=st["color"], ls=st["linestyle"], lw=1.5, label=label))
        ax_err.axhline(threshold, color="black", ls=":", lw=1.2, zorder=4)
        handles.append(Line2D([], [], color="black", ls=":", lw=1.2, label=f"threshold {threshold:g} m"))
        if emax > 8.0 * threshold:
            # Linear up to the threshold, where the accurate filters live; logarithmic above, where the lost ones do.
            ax_err.set_yscale("symlog", linthresh=threshold, linscale=1.6)
            ax_err.set_ylim(0, emax * 1.5)
            ax_err.set_yticks(_symlog_ticks(threshold, emax * 1.5))
            ax_err.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax_err.yaxis.set_minor_locator(NullLocator())
        else:
            ax_err.set_ylim(0, max(emax, threshold) * 1.08)
        first = min(int(s[0]) for _, s, _, _ in series)
        last = max(int(s[-1]) for _, s, _, _ in series)
        ax_err.set_xlim(first - 0.5 if first == last else first, last + 0.5 if first == last else last)
        ax_err.grid(True, which="major", color="#e6e6e6", lw=0.7)
    else:
        why = "no ground truth in this log" if not has_truth else "no estimates in this log: run pipeloc localize on it"
        ax_err.text(0.5, 0.5, why, ha="center", va="center", transform=ax_err.transAxes, fontsize=10, color="#555555")
        ax_err.set_xticks([])
        ax_err.set_yticks([])
        for f in filters:
            st = styles[f]
            handles.append(Line2D([], [], color=st["color"], ls=st["linestyle"], lw=1.5, label=LABEL.get(f, f) + " estimate"))
    if with_conf:
        _confidence_panels(ax_conf, ax_rel, tr, [f for f in filters if f != BASELINE], styles, threshold)
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 5), fontsize=8.5, frameon=False)

    shown = "stdin" if tr.name in ("-", "<stdin>") else Path(tr.name).name
    title = f"{shown}: {'the first ' if tr.truncated_at is not None else ''}{tr.steps} steps"
    if not [f for f in filters if f != BASELINE]:
        title += ", no filter estimates"
    if not has_truth:
        title += ", no ground truth"
    fig.suptitle(title + "\n" + _subtitle(tr), fontsize=10.5)
    return fig


def _confidence_panels(ax_conf, ax_rel, tr: LogTracks, filters, styles, threshold: float) -> None:
    """(c) each filter's confidence over time; (d) reliability: per bin of confidence, the share of its steps
    whose error was within the threshold (on the diagonal when the confidence is calibrated)."""
    from ..scoring import calibration

    ax_conf.set_title("(c) confidence", loc="left", fontsize=11)
    ax_conf.set_xlabel("time step")
    ax_conf.set_ylabel(f"P(error <= {threshold:g} m)")
    ax_rel.set_title("(d) reliability", loc="left", fontsize=11)
    ax_rel.set_xlabel("confidence")
    ax_rel.set_ylabel("share within the threshold")
    ax_rel.plot([0, 1], [0, 1], color="#999999", ls=":", lw=1.0)
    for f in filters:
        steps, err = track_errors(tr.truth, tr.estimates[f])
        ts = np.frombuffer(tr.estimates[f].step, dtype=np.int64)
        conf = np.frombuffer(tr.estimates[f].conf)[np.isin(ts, steps)]
        if not np.isfinite(conf).any():
            continue
        st = styles[f]
        ax_conf.plot(steps, conf, color=st["color"], ls=st["linestyle"], lw=0.9, alpha=0.9)
        cal = calibration(conf, err, threshold)
        pts = [(b["confidence_mean"], b["within_share"]) for b in cal["reliability"] if b["steps"]]
        if pts:
            ax_rel.plot(*zip(*pts), color=st["color"], marker="o", ms=3.5, lw=1.0)
    for ax in (ax_conf, ax_rel):
        ax.set_ylim(-0.03, 1.03)
        ax.tick_params(labelsize=8)
        ax.grid(True, color="#e6e6e6", lw=0.7)
    ax_rel.set_xlim(-0.03, 1.03)
