"""The paper's Fig. 4 from a sweep directory: violin plots of the error rate per cell.

One panel per panel of the sweep ((a)-(e) for ``scenarios/fig4.yaml``); in
each, one group per condition, and in each group one violin per filter and
particle count side by side (hybrid red, continuous blue, darker with more
particles). A violin is the density of the error rate over the trajectories
of that cell (a Gaussian kernel, cut at the smallest and largest value, as
the paper's and matplotlib's violins are); the median is the white dot on a
black bar.

Drawn from a sweep's resolved description and its rows (:mod:`pipeloc_cli.flows.sweep`);
headless, as every figure (:mod:`pipeloc_cli.plots.figure`).
"""

from __future__ import annotations

import math

import numpy as np

from ..values import fmt_g, get_dotted

#: Filter colours of the paper's Fig. 4 (red: 1D, blue: 2D), light to dark with more particles.
COLOURS = {
    "hybrid": ("#f4a582", "#d6604d", "#b2182b", "#67001f"),
    "continuous": ("#92c5de", "#4393c3", "#2166ac", "#053061"),
}
PAPER_NAME = {"hybrid": "1D hybrid", "continuous": "2D continuous"}
#: Scenario keys as the paper writes them (mathtext).
SYMBOLS = {
    "robot.sigma_x": r"$\sigma_x$",
    "robot.sigma_theta": r"$\sigma_\theta$",
    "robot.u_x": r"$u_x$",
    "robot.k_v": r"$k_v$",
    "robot.beta_p": r"$\beta_p$",
    "robot.beta_n": r"$\beta_n$",
    "robot.dx": r"$\Delta x$",
    "map.dx_M": r"$\Delta x_\mathcal{M}$",
    "map.k_M": r"$k_\mathcal{M}$",
}


def _value(base: dict, cond: dict, key: str):
    """A scenario key's value in a condition: its override, else the base scenario's."""
    return cond["set"][key] if key in cond["set"] else get_dotted(base, key)


def _tick_labels(base: dict, conditions: list[dict]) -> list[str]:
    """Each condition by the keys that vary within its panel, e.g. "σx = 0.4"."""
    keys = []
    for c in conditions:
        for k in c["set"]:
            if k not in keys:
                keys.append(k)
    varying = [k for k in keys if len({repr(_value(base, c, k)) for c in conditions}) > 1]
    if not varying:
        return [c["label"] for c in conditions]
    out = []
    for c in conditions:
        vals = [(k, _value(base, c, k)) for k in varying]
        if len(varying) == 2 and vals[0][1] == vals[1][1]:  # (d): beta_p = beta_n = 0.1
            out.append(f"{SYMBOLS.get(vals[0][0], vals[0][0])} = {SYMBOLS.get(vals[1][0], vals[1][0])} = {fmt_g(vals[0][1])}")
        else:
            out.append("\n".join(f"{SYMBOLS.get(k, k.rsplit('.', 1)[-1])} = {'-' if v is None else fmt_g(v)}" for k, v in vals))
    return out


def _kde(values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Gaussian kernel density with Scott's bandwidth, floored so identical values still draw."""
    n = len(values)
    bw = max(float(np.std(values)) * n ** (-1 / 5), 0.005)
    z = (grid[:, None] - values[None, :]) / bw
    return np.exp(-0.5 * z * z).sum(axis=1)


def _violin(ax, x: float, values: np.ndarray, half_width: float, colour: str):
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-9:
        ax.plot([x - half_width, x + half_width], [lo, lo], color=colour, lw=2.5, solid_capstyle="butt", zorder=2)
    else:
        grid = np.linspace(lo, hi, 200)
        dens = _kde(values, grid)
        w = dens / dens.max() * half_width
        ax.fill_betweenx(grid, x - w, x + w, facecolor=colour, edgecolor="black", lw=0.4, alpha=0.85, zorder=2)
    med = float(np.median(values))
    ax.plot([x, x], [lo, hi], color="black", lw=0.6, zorder=3)
    ax.plot([x - half_width * 0.6, x + half_width * 0.6], [med, med], color="black", lw=1.6, zorder=4)
    ax.plot([x], [med], marker="o", ms=3.2, mfc="white", mec="black", mew=0.6, zorder=5, gid="median")
    return med


def fig4_figure(resolved: dict, rows: list[dict]):
    """The Figure (matplotlib.figure.Figure) of a sweep: one axes per panel, plus the legend."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    filters, particles = list(resolved["filters"]), list(resolved["particles"])
    panels = resolved["panels"]
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["panel"], r["condition"], r["filter"], r["particles"]), []).append(r["error_rate"])
    n_traj = sorted({len(v) for v in cells.values()})

    n_axes = len(panels) + 1  # the last slot holds the legend
    ncols = min(3, n_axes)
    nrows = math.ceil(n_axes / ncols)
    max_conds = max(len(p["conditions"]) for p in panels)
    fig = Figure(figsize=(max(4.2, 1.3 * max_conds + 0.5 * len(filters) * len(particles)) * ncols, 3.9 * nrows + 0.6),
                 layout="constrained")
    slots = len(filters) * len(particles)
    group = 0.84  # width of a condition's group of violins
    slot_w = group / slots
    fig.set_layout_engine("constrained", h_pad=0.12, w_pad=0.1)
    axes = []
    for i, p in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        axes.append(ax)
        conds = p["conditions"]
        for ci, c in enumerate(conds):
            for fi, f in enumerate(filters):
                for mi, m in enumerate(particles):
                    v = cells.get((p["name"], c["label"], f, m))
                    if not v:
                        continue
                    s = fi * len(particles) + mi
                    x = ci - group / 2 + (s + 0.5) * slot_w
                    shades = COLOURS.get(f, ("#bbbbbb", "#888888", "#555555", "#222222"))
                    colour = shades[min(len(shades) - 1, mi + max(0, 3 - len(particles)))]
                    _violin(ax, x, np.asarray(v, dtype=float), slot_w * 0.46, colour)
            if ci:
                ax.axvline(ci - 0.5, color="0.85", lw=0.8, zorder=0)
        ax.set_xticks(range(len(conds)), _tick_labels(resolved.get("scenario", {}), conds))
        ax.set_xlim(-0.5, len(conds) - 0.5)
        ax.set_ylim(-0.03, 1.03)
        ax.set_yticks(np.linspace(0, 1, 6))
        ax.set_yticklabels([f"{int(round(100 * t))}%" for t in np.linspace(0, 1, 6)])
        ax.grid(axis="y", color="0.9", lw=0.6, zorder=0)
        ax.set_axisbelow(True)
        ax.set_title(p["name"], loc="left", fontsize=11)
        if i % ncols == 0:
            ax.set_ylabel(f"error rate (error > {float(resolved.get('threshold_m', 25)):g} m)")
    leg_ax = fig.add_subplot(nrows, ncols, len(panels) + 1)
    leg_ax.axis("off")
    handles = []
    for f in filters:
        shades = COLOURS.get(f, ("#bbbbbb", "#888888", "#555555", "#222222"))
        for mi, m in enumerate(particles):
            colour = shades[min(len(shades) - 1, mi + max(0, 3 - len(particles)))]
            handles.append(Patch(facecolor=colour, edgecolor="black", lw=0.4, label=f"{PAPER_NAME.get(f, f)}, {m} particles"))
    from matplotlib.lines import Line2D

    handles.append(Line2D([], [], marker="o", ls="-", color="black", mfc="white", ms=4, lw=1.6, label="median"))
    leg_ax.legend(handles=handles, loc="center", frameon=False, fontsize=10, title="left to right in each group",
                  title_fontsize=10)
    n_text = "no runs yet" if not n_traj else (f"{n_traj[0]}" if len(n_traj) == 1 else f"{n_traj[0]}-{n_traj[-1]}")
    reading = resolved.get("scenario", {}).get("noise_reading")
    fig.suptitle(
        f"{resolved.get('name', 'sweep')}: error rate per trajectory, {n_text} trajectories of {resolved['steps']} steps per cell"
        + (f"; noise parameters read as {'variances' if reading == 'variance' else 'standard deviations'}" if reading else ""),
        fontsize=12,
    )
    fig.pipeloc_axes = axes  # the panels' axes, in order (for tests and callers)
    return fig
