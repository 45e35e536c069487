"""A sweep directory under attack: --force beside a running sweep, an unreachable scheduler, a failing job,
a results.csv or sweep.yaml that is not ours. One line, exit 2, nothing of the user's touched."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pipeloc_cli.errors import InputError, PipelocError
from pipeloc_cli.flows.sweep import load_sweep, run_sweep
from pipeloc_cli.flows.sweep.results import RESULTS, SWEEP_COPY, TIMING_COLUMNS, read_results

from conftest import cli, ok, one_line_error

REPO = Path(__file__).resolve().parents[1]
PIPELOC = [sys.executable, "-c", "from pipeloc_cli.cli import main; main()"]

SWEEP = {
    "format": "pipeloc-sweep/1",
    "name": "hostile",
    "map": str(REPO / "maps" / "tiny.map"),
    "seed": 2,
    "trajectories": 2,
    "steps": 40,
    "filters": ["hybrid"],
    "particles": [20],
    "panels": [{"name": "(a)", "conditions": [{"robot.sigma_x": 0.2}, {"robot.sigma_x": 0.5}]}],
}


def write_sweep(path: Path, **changes) -> Path:
    path.write_text(yaml.safe_dump({**SWEEP, **changes}, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished sweep directory: (sweep file, directory)."""
    d = tmp_path_factory.mktemp("done")
    path = write_sweep(d / "s.yaml")
    run_sweep(load_sweep(path), d / "out", workers=1)
    return path, d / "out"


def copy_dir(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


def test_force_does_not_get_past_the_lock_of_a_running_sweep(tmp_path):
    path = write_sweep(tmp_path / "long.yaml", trajectories=40, steps=300)
    out = tmp_path / "out"
    first = subprocess.Popen(PIPELOC + ["sweep", str(path), "-o", str(out), "-j", "1"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 90
        while not ((out / RESULTS).exists() and (out / RESULTS).read_text().count("\n") >= 3):
            assert first.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        before = (out / RESULTS).read_bytes()
        msg = one_line_error(cli("sweep", path, "-o", out, "--force", "-j", "1"))
        assert "another pipeloc sweep is writing to this directory" in msg
        after = (out / RESULTS).read_bytes()
        assert after.startswith(before)  # not deleted, not restarted: the first sweep goes on
    finally:
        first.kill()
        first.wait(30)
        first.stderr.close()


def test_an_unreachable_scheduler_leaves_nothing_behind(tmp_path, monkeypatch):
    import pipeloc_cli.flows.sweep as flows_sweep

    def refuse(address, workers=None):
        raise PipelocError("cannot connect to the Dask scheduler: timed out", f"--dask {address}")

    monkeypatch.setattr(flows_sweep, "dask_client", refuse)
    path = write_sweep(tmp_path / "s.yaml")
    msg = one_line_error(cli("sweep", path, "-o", tmp_path / "out", "--dask", "tcp://127.0.0.1:1"))
    assert "--dask tcp://127.0.0.1:1" in msg
    assert not (tmp_path / "out").exists()


def test_a_run_that_fails_before_its_first_row_removes_what_it_made(tmp_path, monkeypatch):
    import pipeloc_cli.flows.sweep.executors as ex

    def fail(ctx, job):
        raise InputError("the job failed", "somewhere")

    monkeypatch.setattr(ex, "run_job", fail)
    path = write_sweep(tmp_path / "s.yaml")
    assert "the job failed" in one_line_error(cli("sweep", path, "-o", tmp_path / "out", "-j", "1"))
    assert not (tmp_path / "out").exists()
    existing = tmp_path / "mine"
    existing.mkdir()
    (existing / "notes.txt").write_text("mine")
    one_line_error(cli("sweep", path, "-o", existing, "-j", "1"))
    assert sorted(p.name for p in existing.iterdir()) == ["notes.txt"]


def test_a_failure_after_rows_keeps_them_for_the_resume(done, tmp_path, monkeypatch):
    path, src = done
    out = copy_dir(src, tmp_path / "out")
    more = write_sweep(path.parent / "more.yaml", trajectories=3)
    import pipeloc_cli.flows.sweep.executors as ex

    def fail(ctx, job):
        raise InputError("the job failed", "somewhere")

    monkeypatch.setattr(ex, "run_job", fail)
    before = (out / RESULTS).read_bytes()
    one_line_error(cli("sweep", more, "-o", out, "-j", "1"))
    assert (out / RESULTS).read_bytes() == before and (out / SWEEP_COPY).exists()


@pytest.mark.parametrize("junk, line", [
    (b"\xff\xfe not text\n", 6),
    (b"a,b\x00,c\n", None),
    (b"x" * 200_000 + b"\n", None),
    (b'"unterminated\n', None),
])
def test_a_results_table_that_is_not_ours_is_one_line_and_untouched(done, tmp_path, junk, line):
    path, src = done
    out = copy_dir(src, tmp_path / "out")
    data = (out / RESULTS).read_bytes() + junk
    (out / RESULTS).write_bytes(data)
    for args in (["sweep", path, "-o", out, "-j", "1"], ["plot", out, "-o", tmp_path / "f.png"]):
        msg = one_line_error(cli(*args))
        assert str(out / RESULTS) in msg
        if line is not None:
            assert f"{out / RESULTS}:{line}:" in msg
        assert (out / RESULTS).read_bytes() == data
    assert not (tmp_path / "f.png").exists()


@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n\x00\x00binary", b"name,value\nx,1\n", b"panel,condition\n"])
def test_a_foreign_results_csv_is_refused_by_sweep_and_plot(done, tmp_path, content):
    path, src = done
    out = copy_dir(src, tmp_path / "out")
    (out / RESULTS).write_bytes(content)
    for args in (["sweep", path, "-o", out, "-j", "1"], ["plot", out, "-o", tmp_path / "f.png"]):
        assert str(out / RESULTS) in one_line_error(cli(*args))
    assert (out / RESULTS).read_bytes() == content
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / RESULTS).write_bytes(content)
    one_line_error(cli("sweep", path, "-o", bare, "-j", "1"))
    one_line_error(cli("plot", bare, "-o", tmp_path / "f.png"))
    assert sorted(p.name for p in bare.iterdir()) == [RESULTS]
    assert (bare / RESULTS).read_bytes() == content


@pytest.mark.parametrize("copy", ["format: pipeloc-sweep/1\npanels: 3\n", "[1, 2]\n", "format: pipeloc-sweep/1\nfilters: [1]\n",
                                  "format: pipeloc-sweep/1\nsteps: 10\nfilters: [hybrid]\nparticles: [20]\npanels: [{name: a}]\n"])
def test_a_sweep_copy_that_is_not_ours_is_refused_by_plot(done, tmp_path, copy):
    path, src = done
    out = copy_dir(src, tmp_path / "out")
    (out / SWEEP_COPY).write_text(copy)
    assert str(out / SWEEP_COPY) in one_line_error(cli("plot", out, "-o", tmp_path / "f.png"))
    assert not (tmp_path / "f.png").exists()


def test_the_resume_after_all_that_is_the_same_sweep(done, tmp_path):
    path, src = done
    ref = read_results(src)
    out = copy_dir(src, tmp_path / "out")
    ok("sweep", path, "-o", out, "-j", "1")
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]  # noqa: E731
    assert strip(read_results(out)) == strip(ref)
