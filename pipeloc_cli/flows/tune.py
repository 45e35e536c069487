r"""Tune: the robot's noise from logs without their truth, so that the filters' parameters follow it.

Nobody knows a robot's ``sigma_x`` in advance. Every filter's defaults are
expressions of the robot's noise (D17, D18: ``sigma_psi: matched``,
``sigma_rho: 2 * sigma_theta``, eq. 20-21's ``beta_p``, ``beta_n``), so
tuning estimates the *robot's* parameters and writes them into the robot
section of a scenario that ``localize --scenario`` takes.

The method is Viterbi training, a classification EM on the exact filter of
the hybrid model: with the current parameters the grid filter finds each
log's most likely path (:class:`~pipeloc_cli.filters.smoothing.GridSmoother`),
and the parameters are set to their maximum-likelihood values along it:

- ``sigma_x`` (eq. 3): between two detected nodes the path travelled one link
  of length ``D`` while the odometry summed ``sum dx``; the residual ``D - sum
  dx`` is Gaussian with variance ``sum s_t^2``, ``s_t`` eq. 3's std of step t
  (``sigma_x dx_t`` under the std reading, ``sqrt(sigma_x dx_t)`` under the
  variance reading), whose maximum-likelihood ``sigma_x`` is closed-form;
- ``u_x`` (eq. 4): the same residuals, whose variance under eq. 4's drift
  is ``u_x^2 / 3`` times the AR(1) sum's gain over the link's steps (about
  one per step on long links, D17; ``k_v`` is kept);
- ``sigma_theta`` (eq. 5): at each detected node the measured turn against
  the map's turn between the path's arrival and exit (``tau``), Gaussian with
  std ``sigma_theta |tau|`` (or variance ``sigma_theta |tau|``); turns
  straighter than 0.05 rad carry no information on the scale and are left out;
- ``beta_p``, ``beta_n`` (II-C): the share of the path's link steps with a
  detection, and of its node passages without one.

Each round reports the log-likelihood of its paths' odometry, turns and
detections under the parameters it ran with: the complete-data objective
that the alternation of path and parameters climbs. Training stops when no
parameter moves by more than 2 % or after ``iterations`` rounds. Estimates
along the most likely path are biased where paths are ambiguous (a false
positive read as a longer stay at a node, left out as ``ambiguous``); the
tests bound what that costs on simulated logs.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from .. import noise
from ..errors import InputError
from ..filters import run as filtering
from ..filters.grid import GridFilter
from ..logs.reader import open_log
from ..network.model import wrap_angle
from ..scenario import filter_params, validate
from .localize import step_measurement
from .parallel import run_parallel

#: What tune can estimate (robot keys), and the filter parameters that follow each.
TUNABLE = {"sigma_x": ("sigma_psi",), "u_x": ("u_psi",), "sigma_theta": ("sigma_rho", "sigma_omega"),
           "beta_p": (), "beta_n": ()}
ALIASES = {v: k for k, vs in TUNABLE.items() for v in vs}
MIN_TURN = 0.05  # rad: straighter turns say nothing of the gyro's scale


def tunable(names) -> tuple[str, ...]:
    """Robot keys for ``--params`` names (a robot key, or a filter parameter that follows one)."""
    out = []
    for n in names:
        key = ALIASES.get(n, n)
        if key not in TUNABLE:
            known = ", ".join(sorted(set(TUNABLE) | set(ALIASES)))
            raise InputError(f"--params: cannot tune {n!r}; tunable: {known}")
        if key not in out:
            out.append(key)
    return tuple(out)


@dataclass
class Residuals:
    """What one log's most likely path says of the noise (sums and lists, so logs add up)."""

    odo: list = field(default_factory=list)  # (D - sum dx, sum of eq. 3's scale terms, steps) per link travelled
    turns: list = field(default_factory=list)  # (measured turn - tau, |tau|) per clean node passage
    link_steps: int = 0  # steps the path spends on links (beta_p's denominator)
    false_pos: int = 0
    passages: int = 0  # node passages (beta_n's denominator)
    missed: int = 0
    ambiguous: int = 0  # node passages with extra detections, left out of the odometry and turn terms
    def add(self, o: Residuals) -> None:
        self.odo += o.odo
        self.turns += o.turns
        self.link_steps += o.link_steps
        self.false_pos += o.false_pos
        self.passages += o.passages
        self.missed += o.missed
        self.ambiguous += o.ambiguous


def path_residuals(c, meas, path, std_reading: bool) -> Residuals:
    """Residuals of one log's most likely path (module docstring); ``c`` the grid filter's cells.

    The path passes a node where the directed link it is on changes (or it
    enters a node state). The hybrid model weighs a detection by the distance
    to the nearest node (eq. 20-21, ``sigma_n``), so the path may cross a
    node a step before or after the detection that marks it: a detection is
    matched to a crossing at most one step away. Unmatched detections are
    false positives, unmatched crossings missed nodes. A crossing with two
    detections in reach is ambiguous (which one was the node is unknown):
    the links and the turn next to it are left out.
    """
    res = Residuals()
    n = len(path)
    is_row = [k == "row" for k, _ in path]
    seg = [int(c.row_dl[i]) if r else -1 for r, (_, i) in zip(is_row, path)]  # the directed link, or the exit one
    cells = [t for t in range(n) if not is_row[t]]
    if cells:
        for t, d in zip(cells, c.dl_of(np.array([path[t][1] for t in cells], dtype=np.int64))):
            seg[t] = int(d)
    # crossings: t where the path reached a node between steps t - 1 and t
    cross = [t for t in range(1, n) if (is_row[t] and not is_row[t - 1]) or (seg[t] != seg[t - 1] and not is_row[t])
             or (is_row[t] and is_row[t - 1] and path[t] != path[t - 1])]
    hits = [t for t, m in enumerate(meas) if m.z_node]
    # greedy matching, nearest first (ties: the earlier detection)
    pairs = sorted(((abs(s - t), s, t) for t in cross for s in hits if abs(s - t) <= 1))
    det_of, cross_of, near = {}, {}, {}
    for _, s, t in pairs:
        near[t] = near.get(t, 0) + 1
        if s not in cross_of and t not in det_of:
            det_of[t], cross_of[s] = s, t
    res.passages = len(cross)
    res.missed = len(cross) - len(det_of)
    res.false_pos = len(hits) - len(det_of)
    res.link_steps = n - len(det_of)
    clean = {t for t in det_of if near[t] == 1}
    res.ambiguous = len(det_of) - len(clean)
    dxs = np.array([m.dx for m in meas])
    scale = np.square(dxs) if std_reading else dxs  # eq. 3's variance of step t over sigma_x^2 (or over sigma_x)
    for j, t in enumerate(cross):
        if t not in clean:
            continue
        s = det_of[t]
        came, left = seg[t - 1], seg[t]
        exit_row = path[t][1] if is_row[t] else int(c.start_row[left])
        if is_row[t - 1] or c.row_node[c.end_row[came]] != c.row_node[exit_row]:
            continue  # from another node state, or past two nodes in a step: no one arrival and exit
        m = meas[s]
        if m.turn is not None:  # eq. 5: the gyro against the map's turn tau from arrival to exit
            r = int(c.end_row[came])
            tau = math.pi if exit_row == r else float(wrap_angle(c.hout[exit_row] - (c.hout[r] + math.pi)))
            if abs(tau) >= MIN_TURN:
                res.turns.append((float(wrap_angle(m.turn - tau)), abs(tau)))
        if j and cross[j - 1] in clean and seg[cross[j - 1]] == came:  # eq. 3 over the one link between
            s0 = det_of[cross[j - 1]]
            if s0 < s:
                res.odo.append((float(c.dl_len[came]) - float(dxs[s0 + 1:s + 1].sum()),
                                float(scale[s0 + 1:s + 1].sum()), s - s0))
    return res


@dataclass(frozen=True)
class _Job:
    path: str
    scenario: dict
    init: str


def _one_log(_ctx, job: _Job) -> Residuals:
    reader = open_log(job.path)
    hmap = reader.believed_map
    pose = reader.start_pose() if job.init == "known" else None
    steps = list(reader.steps())
    if not steps:
        raise InputError("log has no steps", job.path)
    meas = [step_measurement(s) for s in steps]
    f = GridFilter(hmap, filter_params(job.scenario, "grid"), np.random.default_rng(0))
    filtering.start(f, "known" if pose is not None else "global", pose)
    sm = f.smoother(None, viterbi=True)
    for t, m in enumerate(meas):
        f.step(m)
        sm.record(t, m)
    sm.finish()
    return path_residuals(f.cells, meas, sm.path, noise.is_std(job.scenario["noise_reading"]))


def _drift_gain(n: np.ndarray, k: float) -> np.ndarray:
    """Var(v_1 + ... + v_n) / (u_x^2 / 3) for eq. 4's stationary drift: ``n - 2k (1 - k^n) / ((1 + k)(1 - k))``
    (the AR(1) sum; n u_x^2 / 3 over long links, D17, less over links shorter than 1 / (1 - k) steps)."""
    if k <= 0.0:
        return (1.0 - k) / (1.0 + k) * n if k < 0 else n.astype(float)
    return np.maximum(n - 2.0 * k * (1.0 - k**n) / ((1.0 + k) * (1.0 - k)), 1e-9)


def _odometry_variances(res: Residuals, robot: dict, std_reading: bool) -> np.ndarray:
    """Each link residual's variance under ``robot``: eq. 3 (Gaussian) or eq. 4 (drift)."""
    sc = np.array([b for _, b, _ in res.odo])
    if robot["motion_noise"] == "gaussian":
        sx = float(robot["sigma_x"])
        return sx * sx * sc if std_reading else sx * sc
    n = np.array([c for _, _, c in res.odo], dtype=float)
    return float(robot["u_x"]) ** 2 / 3.0 * _drift_gain(n, float(robot["k_v"]))


def path_log_likelihood(res: Residuals, robot: dict, std_reading: bool) -> float:
    """log p(odometry, turns, detections | path, robot): what Viterbi training climbs (module docstring)."""
    ll = 0.0
    if res.odo:
        r = np.array([a for a, _, _ in res.odo])
        var = np.maximum(_odometry_variances(res, robot, std_reading), 1e-12)
        ll += float(np.sum(-0.5 * (r * r / var + np.log(2.0 * math.pi * var))))
    if res.turns:
        d = np.array([a for a, _ in res.turns])
        tau = np.array([b for _, b in res.turns])
        st = float(robot["sigma_theta"])
        var = np.maximum(st * st * tau * tau if std_reading else st * tau, 1e-12)
        ll += float(np.sum(-0.5 * (d * d / var + np.log(2.0 * math.pi * var))))
    for hits, of, beta in ((res.false_pos, res.link_steps, robot["beta_p"]), (res.missed, res.passages, robot["beta_n"])):
        beta = min(max(float(beta), 1e-12), 1.0 - 1e-12)
        ll += hits * math.log(beta) + (of - hits) * math.log1p(-beta)
    return ll


def estimate(res: Residuals, robot: dict, names, std_reading: bool) -> dict:
    """Maximum-likelihood robot parameters along the paths; a key with nothing to go on keeps its value."""
    out = {}
    if res.odo and ("sigma_x" in names or "u_x" in names):
        r2 = np.square(np.array([a for a, _, _ in res.odo]))
        sc = np.array([b for _, b, _ in res.odo])
        ok = sc > 0
        if "sigma_x" in names and ok.any():
            q = float(np.mean(r2[ok] / sc[ok]))  # r ~ N(0, sigma^2 S) (std reading) or N(0, sigma S)
            out["sigma_x"] = math.sqrt(q) if std_reading else q
        if "u_x" in names:  # r ~ N(0, u_x^2 / 3 g(n, k_v)), eq. 4
            g = _drift_gain(np.array([c for _, _, c in res.odo], dtype=float), float(robot["k_v"]))
            out["u_x"] = math.sqrt(3.0 * float(np.mean(r2 / g)))
    if "sigma_theta" in names and res.turns:
        d = np.array([a for a, _ in res.turns])
        tau = np.array([b for _, b in res.turns])
        out["sigma_theta"] = math.sqrt(float(np.mean(np.square(d / tau)))) if std_reading else float(np.mean(d * d / tau))
    if "beta_p" in names and res.link_steps:
        out["beta_p"] = res.false_pos / res.link_steps
    if "beta_n" in names and res.passages:
        out["beta_n"] = res.missed / res.passages
    return out


def default_names(scenario: dict) -> tuple[str, ...]:
    """What ``--params auto`` tunes: the robot's motion noise as it moves (eq. 3's sigma_x or eq. 4's u_x),
    the gyro's sigma_theta and the detector's rates."""
    motion = "sigma_x" if scenario["robot"]["motion_noise"] == "gaussian" else "u_x"
    return (motion, "sigma_theta", "beta_p", "beta_n")


def tune(logs, scenario: dict, names, init: str = "known", iterations: int = 5, workers=None, progress=None):
    """Viterbi training over LOGS from ``scenario`` -> (tuned scenario, history rows).

    Each round's row (also given to ``progress``): the parameters it ran with,
    the log-likelihood of its paths under them, what the paths held, and the
    largest relative move its estimate made.
    """
    sc = copy.deepcopy(scenario)
    std_reading = noise.is_std(sc["noise_reading"])
    history = []
    for it in range(1, iterations + 1):
        total = Residuals()
        for r in run_parallel(_one_log, [_Job(p, sc, init) for p in logs], workers):
            total.add(r)
        new = estimate(total, sc["robot"], names, std_reading)
        moved = max((abs(v - float(sc["robot"][k])) / max(abs(v), abs(float(sc["robot"][k])), 1e-6)
                     for k, v in new.items()), default=0.0)
        row = {"round": it, **{k: sc["robot"][k] for k in names},
               "path_log_likelihood": path_log_likelihood(total, sc["robot"], std_reading),
               "links": len(total.odo), "turns": len(total.turns), "passages": total.passages,
               "ambiguous": total.ambiguous, "moved": moved}
        history.append(row)
        if progress is not None:
            progress(row)
        sc = validate({**sc, "robot": dict(sc["robot"], **new)}, where="tune")
        if moved < 0.02:
            break
    return sc, history
