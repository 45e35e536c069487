"""pipeloc sweep: sweep files, reproducible cells whatever the executor, resuming, the results table, Fig. 4."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeloc_cli.errors import PipelocError
from pipeloc_cli.flows.sweep import load_sweep, run_sweep
from pipeloc_cli.flows.sweep.results import RESULTS, RUN_COLUMNS, TIMING_COLUMNS, read_results
from pipeloc_cli.flows.sweep.summary import median_table

from conftest import cli

LTOWN = Path(__file__).resolve().parents[1] / "maps" / "l-town.map"

GRID = {
    "format": "pipeloc-sweep/1",
    "name": "tiny",
    "map": str(LTOWN),
    "seed": 3,
    "trajectories": 2,
    "steps": 50,
    "filters": ["hybrid", "continuous"],
    "particles": [20, 40],
    "panels": [
        {"name": "(a) motion", "conditions": [{"robot.sigma_x": 0.2}, {"robot.sigma_x": 1.0}]},
        {"name": "(d) detection", "conditions": [{}, {"robot.beta_p": 0.1, "robot.beta_n": 0.1}]},
    ],
}


def write_sweep(path, **changes):
    doc = {**GRID, **changes}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


invoke = cli


def stable(rows):
    """Rows without the timing column: what must not depend on the executor or the order."""
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny grid run in this process, one job after another."""
    d = tmp_path_factory.mktemp("ref")
    sw = load_sweep(write_sweep(d / "tiny.yaml"))
    run = run_sweep(sw, d / "out", workers=1)
    return sw, run


# ------------------------------------------------------------------ sweep files
BAD = [
    ({"trajectoires": 3}, "trajectoires: unknown key (did you mean 'trajectories'?)"),
    ({"filters": ["hybrid", "kalman"]}, "filters: unknown filter 'kalman'"),
    ({"filters": "hybrid"}, "filters: must be a list"),
    ({"particles": [100, 0]}, "particles: a particle count must be an integer >= 1, got 0"),
    ({"particles": [100, 100]}, "particles: a particle count is named twice"),
    ({"steps": 0}, "steps: must be an integer >= 1, got 0"),
    ({"seed": -1}, "seed: must be an integer >= 0, got -1"),
    ({"init": "somewhere"}, "init: must be one of known, global"),
    ({"map": "nowhere.map"}, "map: no such map file"),
    ({"format": "pipeloc-sweep/9"}, "format: unsupported sweep format"),
    ({"panels": []}, "panels: must be a list of panels"),
    ({"panels": [{"conditions": [{}]}]}, "panels[0].name: every panel needs a name"),
    ({"panels": [{"name": "a", "conditions": [{}], "sets": {}}]}, "panels[0].sets: unknown key (did you mean 'set'?)"),
    ({"panels": [{"name": "a", "conditions": []}]}, "panels[0].conditions: must be a list of scenario overrides"),
    ({"panels": [{"name": "a", "conditions": [{"robot.sigma_x": 1}]}, {"name": "a", "conditions": [{}]}]},
     "panels[1].name: panel 'a' is named twice"),
    ({"panels": [{"name": "a", "conditions": [{"robot.beta_p": 1.5}]}]},
     "panels[0].conditions[0]: robot.beta_p: must be in [0, 1], got 1.5"),
    ({"panels": [{"name": "a", "conditions": [{"robot.sigmax": 0.4}]}]},
     "panels[0].conditions[0]: robot.sigmax: unknown key (did you mean 'robot.sigma_x'?)"),
    ({"panels": [{"name": "a", "set": {"robot.motion_noise": "levy"}, "conditions": [{}]}]},
     "panels[0].set: robot.motion_noise: must be one of 'gaussian', 'uniform', got 'levy'"),
    ({"panels": [{"name": "a", "conditions": [{"steps": 10}]}]}, "panels[0].conditions[0]: steps: set by the sweep itself"),
    ({"panels": [{"name": "a", "conditions": [{"robot.sigma_x": 0.4}, {"robot.sigma_x": 0.4}]}]},
     "panels[0].conditions[1]: label 'sigma_x=0.4' is used twice"),
    ({"panels": [{"name": "a", "conditions": [[1, 2]]}]}, "panels[0].conditions[0]: must be a mapping of scenario overrides"),
]


@pytest.mark.parametrize("change, message", BAD)
def test_bad_sweep_file_is_one_line_naming_the_key(tmp_path, change, message):
    path = write_sweep(tmp_path / "bad.yaml", **change)
    with pytest.raises(PipelocError) as e:
        load_sweep(path)
    assert e.value.message.startswith(f"{path}: ")
    assert message in e.value.message
    r = invoke("sweep", path, "-o", tmp_path / "out")
    assert r.exit_code == 2
    assert r.output.count("\n") == 1 and r.output.startswith(f"error: {path}: ") and message in r.output
    assert not (tmp_path / "out").exists()  # nothing written for a bad sweep


def test_yaml_syntax_error_names_the_row(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("seed: 1\npanels: [\n  {name: a\n")
    r = invoke("sweep", p, "-o", tmp_path / "out")
    assert r.exit_code == 2 and r.output.startswith(f"error: {p}:") and "invalid YAML" in r.output


def test_the_fig4_sweep_is_the_papers_grid():
    full = load_sweep(Path("scenarios") / "fig4.yaml")
    assert full.filters == ("hybrid", "continuous") and full.particles == (100, 200, 400)
    assert [p[:3] for p, _ in full.panels] == ["(a)", "(b)", "(c)", "(d)", "(e)"]
    assert all(len(conds) == 3 for _, conds in full.panels)
    assert (full.trajectories, full.steps) == (100, 1000)
    varied = [[c.overrides for c in conds] for _, conds in full.panels]
    assert [sorted({k for o in v for k in o}) for v in varied] == [
        ["robot.sigma_x"], ["robot.sigma_theta"], ["robot.motion_noise", "robot.u_x"],
        ["robot.beta_n", "robot.beta_p"], ["map.dx_M"]]
    assert all(o["robot.beta_p"] == o["robot.beta_n"] for o in varied[3])
    quick = load_sweep(Path("scenarios") / "fig4.yaml", trajectories=2, steps=100)
    assert (quick.trajectories, quick.steps, len(quick.jobs())) == (2, 100, 2 * 12)
    # Each panel's first condition is Table I (the uniform panel: Table I's u_x under eq. 4).
    from pipeloc_cli.scenario import default_scenario

    firsts = [conds[0].scenario for _, conds in full.panels]
    default = {k: default_scenario()[k] for k in ("robot", "map")}
    for p, sc in zip("abcde", firsts):
        robot = dict(sc["robot"])
        if p == "c":
            assert robot.pop("motion_noise") == "uniform"
            robot["motion_noise"] = "gaussian"
        assert {"robot": robot, "map": sc["map"]} == default


# ------------------------------------------------------------ reproducibility
def test_rows_do_not_depend_on_workers_or_order(reference, tmp_path):
    sw, ref = reference
    two = run_sweep(sw, tmp_path / "two", workers=2)
    assert stable(two.rows) == stable(ref.rows)
    # The same conditions listed in another order, in other panels' company: the same rows per cell.
    panels = [dict(p, conditions=list(reversed(p["conditions"]))) for p in reversed(GRID["panels"])]
    sw_rev = load_sweep(write_sweep(tmp_path / "rev.yaml", panels=panels))
    rev = run_sweep(sw_rev, tmp_path / "rev", workers=2)
    assert stable(rev.rows) == stable(ref.rows)


def test_rows_on_a_dask_cluster_are_the_same(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    sw, ref = reference
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            run = run_sweep(sw, tmp_path / "dask", dask=client)
    assert stable(run.rows) == stable(ref.rows)


def test_missing_dask_is_a_clear_error(reference, tmp_path, monkeypatch):
    sw, _ = reference
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as when not installed
    with pytest.raises(PipelocError, match=r"pipeloc\[dask\]"):
        run_sweep(sw, tmp_path / "d", dask="tcp://127.0.0.1:1")


def test_each_row_is_its_documented_seeds_alone(reference):
    """A row is recomputed from the seed scheme (docs/sweeps.md "Seeds"), outside the sweep machinery:
    the trajectory from seeds.sweep_trajectory, the filter from seeds.sweep_filter, whose stream depends on
    the particle count, run through the one filtering loop. Every filter and particle count is checked."""
    import dataclasses

    from pipeloc_cli import seeds
    from pipeloc_cli.filters import run as filtering
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.network.model import HybridPose
    from pipeloc_cli.scenario import filter_params
    from pipeloc_cli.scoring import score_errors, step_errors

    sw, run = reference
    cond = sw.conditions[1]  # (a) sigma_x = 1.0
    j = 1
    m = read_map(sw.map_path)
    start, meas, truth = simulate_in_memory(m, cond.scenario, seeds.rng(seeds.sweep_trajectory(sw.seed, cond.world_crc, j)),
                                            sw.steps)
    pose = HybridPose(start.is_node, start.index, start.x, start.d)  # no map error: the believed map is the true one
    rows = {(r["filter"], r["particles"]): r for r in run.rows
            if (r["panel"], r["condition"], r["trajectory"]) == (cond.panel, cond.label, j)}
    assert len(rows) == len(sw.filters) * len(sw.particles)
    rates = set()
    for name in sw.filters:
        for n in sw.particles:
            params = dataclasses.replace(filter_params(cond.scenario, name), particles=n)
            f = filtering.start(filtering.make(name, m, params, seeds.rng(seeds.sweep_filter(sw.seed, cond.world_crc, j, name, n))),
                                "known", pose)
            est = np.array([[e[name].gx, e[name].gy] for _, e in filtering.track({name: f}, meas, lambda x: x)])
            s = score_errors(step_errors(est[:, 0], est[:, 1], truth[:, 0], truth[:, 1]), np.arange(1, len(meas) + 1), sw.threshold_m)
            assert rows[(name, n)]["error_rate"] == s.error_rate and rows[(name, n)]["rmse_m"] == s.rmse_m
            rates.add(s.rmse_m)
    assert len(rates) == len(sw.filters) * len(sw.particles)  # every run its own result


def test_a_cell_is_its_conditions_alone(reference, tmp_path):
    """The Table I baseline in two panels is one job: identical rows; trajectories differ from one another."""
    sw, ref = reference
    by = {}
    for r in stable(ref.rows):
        by.setdefault((r["panel"], r["condition"]), []).append({k: v for k, v in r.items() if k not in ("panel", "condition")})
    assert by[("(a) motion", "sigma_x=0.2")] == by[("(d) detection", "default")]
    assert len(sw.jobs()) == 3 * sw.trajectories  # 4 conditions, 3 distinct scenarios
    assert by[("(a) motion", "sigma_x=0.2")] != by[("(a) motion", "sigma_x=1")]
    rmse = {(r["trajectory"], r["particles"]): r["rmse_m"] for r in ref.rows if r["condition"] == "sigma_x=1"}
    assert rmse[(0, 20)] != rmse[(1, 20)]


def test_more_trajectories_extend_a_sweep(reference, tmp_path):
    """Trajectory j does not depend on how many there are: extending keeps what was done."""
    sw, ref = reference
    small = load_sweep(write_sweep(tmp_path / "s.yaml"), trajectories=1)
    first = run_sweep(small, tmp_path / "out", workers=1)
    assert stable(first.rows) == [r for r in stable(ref.rows) if r["trajectory"] == 0]
    full = run_sweep(load_sweep(write_sweep(tmp_path / "s.yaml")), tmp_path / "out", workers=1)
    assert full.jobs_skipped == len(small.jobs()) and stable(full.rows) == stable(ref.rows)


# ---------------------------------------------------------------- the table
def test_results_table_has_the_documented_columns(reference):
    sw, run = reference
    with open(run.out_dir / RESULTS, newline="") as f:
        table = list(csv.reader(f))
    assert tuple(table[0]) == ("panel", "condition", "robot.sigma_x", "robot.beta_p", "robot.beta_n") + RUN_COLUMNS
    assert len(table) - 1 == 4 * len(sw.filters) * len(sw.particles) * sw.trajectories
    for r in run.rows:
        assert r["steps"] == sw.steps
        # the error rate is a share of the steps
        assert 0.0 <= r["error_rate"] <= 1.0 and r["error_rate"] * sw.steps == pytest.approx(round(r["error_rate"] * sw.steps))
        assert r["median_m"] <= r["rmse_m"] * np.sqrt(2) + 1e-9  # half the squared errors are >= median^2
        assert r["run_time_s"] > 0
    # axis columns hold each condition's resolved value, not only its overrides
    base = [r for r in run.rows if r["condition"] == "default"]
    assert {(r["robot.sigma_x"], r["robot.beta_p"], r["robot.beta_n"]) for r in base} == {(0.2, 0.0, 0.0)}


def test_medians_are_the_medians_of_the_rows(reference):
    sw, run = reference
    for e in median_table(sw, run.rows):
        v = [r["error_rate"] for r in run.rows if (r["panel"], r["condition"], r["filter"], r["particles"])
             == (e["panel"], e["condition"], e["filter"], e["particles"])]
        assert e["n"] == len(v) == sw.trajectories and e["median"] == float(np.median(v))


# ------------------------------------------------------------------- resume
def test_interrupted_sweep_resumes_without_losing_or_repeating_runs(reference, tmp_path):
    sw, ref = reference
    out = tmp_path / "out"
    seen = []

    def stop_after_two(done, total):
        seen.append(done)
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(sw, out, workers=1, progress=stop_after_two)
    partial = read_results(out)
    assert seen == [0, 1, 2]
    assert len(partial) == sum(len(sw.runs_of(*job)) for job in sw.jobs()[:2])  # the two finished jobs, all their rows
    # a line half written when the process died
    with open(out / RESULTS, "a") as f:
        f.write("(a) motion,sigma_x=1,1.0,0.0,0.0,hyb")
    again = run_sweep(sw, out, workers=2)
    assert again.jobs_skipped == 2
    assert stable(again.rows) == stable(ref.rows)
    with open(out / RESULTS, newline="") as f:
        lines = list(csv.reader(f))
    assert len(lines) - 1 == len(ref.rows)  # no duplicate, no half line


def test_killed_sweep_process_resumes(reference, tmp_path):
    sw, ref = reference
    path = write_sweep(tmp_path / "long.yaml", steps=300, filters=["hybrid"])
    out = tmp_path / "out"
    exe = [sys.executable, "-c", "from pipeloc_cli.cli import main; main()"]
    proc = subprocess.Popen([*exe, "sweep", str(path), "-o", str(out), "-j", "1"], stderr=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / RESULTS).exists() and (out / RESULTS).read_text().count("\n") >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    n_partial = len(read_results(out))
    assert 0 < n_partial < 4 * 2 * len(sw.particles)
    r = invoke("sweep", path, "-o", out, "-j", "1")
    assert r.exit_code == 0, r.output
    uninterrupted = run_sweep(load_sweep(path), tmp_path / "clean", workers=2)
    assert stable(read_results(out)) == stable(uninterrupted.rows)


def test_a_different_sweep_into_the_same_directory_is_refused(reference, tmp_path):
    sw, ref = reference
    path = write_sweep(tmp_path / "s.yaml")
    assert invoke("sweep", path, "-o", tmp_path / "out", "-j", "1").exit_code == 0
    before = (tmp_path / "out" / RESULTS).read_bytes()
    r = invoke("sweep", path, "-o", tmp_path / "out", "--steps", 60)
    assert r.exit_code == 2 and "holds a different sweep (they differ at 'steps')" in r.output
    write_sweep(path, seed=4)
    r = invoke("sweep", path, "-o", tmp_path / "out")
    assert r.exit_code == 2 and "differ at 'seed'" in r.output
    assert (tmp_path / "out" / RESULTS).read_bytes() == before
    r = invoke("sweep", path, "-o", tmp_path / "out", "--force", "-j", "1")
    assert r.exit_code == 0, r.output
    assert {x["trajectory"] for x in read_results(tmp_path / "out")} == {0, 1}
    assert stable(read_results(tmp_path / "out")) != stable(ref.rows)  # seed 4 now


def test_set_changes_the_base_scenario_and_is_part_of_the_sweep(tmp_path):
    path = write_sweep(tmp_path / "s.yaml", trajectories=1)
    sw = load_sweep(path, overrides=["noise_reading=variance"])
    assert all(c.scenario["noise_reading"] == "variance" for c in sw.conditions)
    assert invoke("sweep", path, "-o", tmp_path / "out", "-j", "1", "--set", "noise_reading=variance").exit_code == 0
    r = invoke("sweep", path, "-o", tmp_path / "out", "-j", "1")
    assert r.exit_code == 2 and "differ at 'scenario.noise_reading'" in r.output
    r = invoke("sweep", path, "-o", tmp_path / "bad", "--set", "robot.beta_p=2")
    assert r.exit_code == 2 and r.output == "error: --set: robot.beta_p: must be in [0, 1], got 2\n"


def test_cli_prints_the_median_table(reference, tmp_path):
    path = write_sweep(tmp_path / "s.yaml")
    r = invoke("sweep", path, "-o", tmp_path / "out", "-j", "1", "--trajectories", 1)
    assert r.exit_code == 0, r.output
    assert "median error rate" in r.output and "hybrid 20" in r.output and "beta_p=0.1, beta_n=0.1" in r.output


# ------------------------------------------------------------------ Fig. 4
def test_fig4_draws_one_violin_per_cell_with_its_median(reference, tmp_path):
    from pipeloc_cli.flows.plot import plot_sweep as plot_fig4
    from pipeloc_cli.flows.sweep.summary import load_sweep_dir
    from pipeloc_cli.plots.sweep import fig4_figure

    sw, run = reference
    resolved, rows = load_sweep_dir(run.out_dir)
    fig = fig4_figure(resolved, rows)
    medians = {(e["panel"], e["condition"]): [] for e in median_table(sw, rows)}
    for e in median_table(sw, rows):
        medians[(e["panel"], e["condition"])].append(e["median"])
    for ax, (pname, conds) in zip(fig.pipeloc_axes, sw.panels):
        got = [line.get_ydata()[0] for line in ax.get_lines() if line.get_gid() == "median"]
        want = [m for c in conds for m in medians[(pname, c.label)]]
        assert got == want  # condition by condition, filters and particle counts side by side
        assert ax.get_title(loc="left") == pname
    out = plot_fig4(run.out_dir, tmp_path / "fig4.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_filter_without_particles_runs_a_job_once_on_the_same_trajectory(reference):
    """Particle count 0 runs the filter's own parameters (the grid filter's ceiling, benchmarks/fig4_grid_ceiling.py):
    on the job's trajectory, the one the sweep's particle filters ran, as a run from its seeds outside the sweep shows."""
    from pipeloc_cli import seeds
    from pipeloc_cli.filters import run as filtering
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.flows.sweep.job import JobContext, run_job
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.network.model import HybridPose
    from pipeloc_cli.scenario import filter_params
    from pipeloc_cli.scoring import score_errors, step_errors

    sw, _ = reference
    cond, j = sw.conditions[0], 1
    ctx = JobContext(map_bytes=Path(sw.map_path).read_bytes(), map_hash=sw.map_hash,
                     scenarios={cond.job_key: cond.scenario}, world_crcs={cond.job_key: cond.world_crc}, seed=sw.seed,
                     steps=sw.steps, filters=("grid",), particles=(0,), init=sw.init, threshold_m=sw.threshold_m)
    job = next(jb for jb in sw.jobs() if jb.key == cond.job_key and jb.trajectory == j)
    (row,) = run_job(ctx, job)
    assert (row["filter"], row["particles"]) == ("grid", 0)
    m = read_map(sw.map_path)
    start, meas, truth = simulate_in_memory(m, cond.scenario, seeds.rng(seeds.sweep_trajectory(sw.seed, cond.world_crc, j)),
                                            sw.steps)
    f = filtering.start(filtering.make("grid", m, filter_params(cond.scenario, "grid"),
                                       seeds.rng(seeds.sweep_filter(sw.seed, cond.world_crc, j, "grid", 0))),
                        "known", HybridPose(start.is_node, start.index, start.x, start.d))
    est = np.array([[e["grid"].gx, e["grid"].gy] for _, e in filtering.track({"grid": f}, meas, lambda x: x)])
    s = score_errors(step_errors(est[:, 0], est[:, 1], truth[:, 0], truth[:, 1]), np.arange(1, len(meas) + 1), sw.threshold_m)
    assert row["error_rate"] == s.error_rate and row["rmse_m"] == s.rmse_m
