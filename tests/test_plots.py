"""pipeloc plot: figures written whole and valid, from files and pipes; bad input is one line and exit 2."""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from pipeloc_cli.flows.plot import read_tracks
from pipeloc_cli.plots.log import FILTER_STYLE, track_errors
from pipeloc_cli.flows.score import score_log

from conftest import cli, ok, one_line_error

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "maps" / "tiny.map"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    run, est = d / "run.mcap", d / "est.mcap"
    ok("simulate", "--map", TINY, "--steps", 100, "-o", run)
    ok("localize", run, "--filter", "hybrid", "-o", est)
    return run, est


def png_pixels(path):
    from matplotlib.image import imread

    return imread(path)[..., :3]


def has_colour(rgb, hex_colour, tol=0.04):
    want = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    return bool(np.any(np.all(np.abs(rgb - want) < tol, axis=-1)))


def no_leftovers(folder: Path, name: str):
    return not [p for p in folder.iterdir() if p.name.startswith(f".{name}.")]


# ------------------------------------------------------------------ figures
def test_png_of_a_log_with_hybrid_estimates(logs, tmp_path):
    _, est = logs
    out = tmp_path / "fig.png"
    ok("plot", est, "-o", out)
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC) and data[12:16] == b"IHDR"
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert w > 500 and h > 300
    # The hybrid estimate is drawn in its colour; the figure is not blank.
    rgb = png_pixels(out)
    assert has_colour(rgb, FILTER_STYLE["hybrid"]["color"])
    assert rgb.std() > 0.05
    assert no_leftovers(tmp_path, "fig.png")


def test_svg_is_valid_xml_and_repeats_byte_for_byte(logs, tmp_path):
    _, est = logs
    a, b = tmp_path / "a.svg", tmp_path / "b.svg"
    ok("plot", est, "-o", a, "--no-baseline")
    ok("plot", est, "-o", b, "--no-baseline")
    data = a.read_bytes()
    assert data.startswith(b"<?xml")
    root = ET.fromstring(data)
    assert root.tag.endswith("svg")
    assert data == b.read_bytes()  # no date, fixed ids: same log, same bytes


def test_log_without_estimates_still_plots_the_truth(logs, tmp_path):
    run, _ = logs
    out = tmp_path / "truth.png"
    ok("plot", run, "-o", out, "--no-baseline")
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert not has_colour(png_pixels(out), FILTER_STYLE["hybrid"]["color"])


def test_plot_reads_a_pipe(logs, tmp_path):
    _, est = logs
    out = tmp_path / "pipe.png"
    ok("plot", "-", "-o", out, "--max-steps", 40, input=est.read_bytes())
    assert out.read_bytes().startswith(PNG_MAGIC)


def test_tracks_agree_with_the_score(logs):
    """The error the figure draws is the error pipeloc score counts (D8)."""
    _, est = logs
    tr = read_tracks(est, baseline=True)
    sc = score_log(str(est), baseline=True)
    assert tr.steps == sc["steps"] == 100
    for name, s in sc["filters"].items():
        steps, err = track_errors(tr.truth, tr.estimates[name])
        assert len(err) == s.steps
        assert np.mean(err > 25.0) == s.error_rate
        assert np.isclose(err.max(), s.max_m, rtol=0, atol=1e-9)
    assert read_tracks(est, max_steps=30).steps == 30


def test_refuses_to_overwrite_without_force(logs, tmp_path):
    _, est = logs
    out = tmp_path / "fig.png"
    out.write_bytes(b"keep me")
    assert "exists" in one_line_error(cli("plot", est, "-o", out))
    assert out.read_bytes() == b"keep me"
    ok("plot", est, "-o", out, "--force", "--max-steps", 20)
    assert out.read_bytes().startswith(PNG_MAGIC)


# --------------------------------------------------------------- bad input
def test_bad_inputs_are_one_line_exit_2(logs, tmp_path):
    _, est = logs
    text = tmp_path / "notes.txt"
    text.write_text("not a log\n")
    cases = [
        (("plot", tmp_path / "missing.mcap", "-o", tmp_path / "x.png"), "no such file"),
        (("plot", text, "-o", tmp_path / "x.png"), "not an MCAP file"),
        (("plot", TINY, "-o", tmp_path / "x.png"), "not an MCAP file"),
        (("plot", est, "-o", tmp_path / "x.jpg"), "png"),
        (("plot", est, "-o", tmp_path / "nofolder" / "x.png"), "folder does not exist"),
        (("plot", tmp_path, "-o", tmp_path / "x.png"), "results.csv"),
    ]
    for args, what in cases:
        assert what in one_line_error(cli(*args)), args
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.jpg").exists()
    assert no_leftovers(tmp_path, "x.png")


def test_truncated_log_leaves_no_figure(logs, tmp_path):
    _, est = logs
    data = est.read_bytes()
    out = tmp_path / "cut.png"
    assert "truncated" in one_line_error(cli("plot", "-", "-o", out, input=data[: len(data) // 2]))
    assert not out.exists() and no_leftovers(tmp_path, "cut.png")


# ------------------------------------------------------------- sweep dirs
def test_sweep_directory_draws_fig4_reproducibly(tmp_path):
    sweep = tmp_path / "sweep"
    ok("sweep", "scenarios/fig4.yaml", "--trajectories", "1", "--steps", "20", "-o", sweep)
    a, b = tmp_path / "a.svg", tmp_path / "b.svg"
    ok("plot", sweep, "-o", a)
    ok("plot", sweep, "-o", b)
    assert a.read_bytes() == b.read_bytes() and a.read_bytes().lstrip().startswith(b"<?xml")
    png = tmp_path / "fig4.png"
    ok("plot", sweep, "-o", png)
    assert png.read_bytes().startswith(PNG_MAGIC)
    one_line_error(cli("plot", sweep, "-o", png))  # exists, no --force
    assert no_leftovers(tmp_path, "fig4.png")

