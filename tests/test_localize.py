"""pipeloc localize end to end: the filters see only what a robot has; outputs are reproducible."""

import io

import pytest

from pipeloc_cli.flows.localize import LocalizeSpec, localize_log
from pipeloc_cli.logs.reader import open_log
from pipeloc_cli.logs.writer import LogWriter

from conftest import cli, ok

TINY = "maps/tiny.map"
LTOWN = "maps/l-town.map"


run_cli = ok


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    p = tmp_path_factory.mktemp("loc") / "run.mcap"
    run_cli("simulate", "--map", LTOWN, "--seed", 5, "--steps", 300, "--set", "robot.beta_p=0.05", "--set", "robot.beta_n=0.05", "-o", p)
    return p


def strip_truth(src, dst):
    r = open_log(src)
    with open(dst, "wb") as f, LogWriter(f, r.metadata, r.true_map_bytes, r.believed_map_bytes) as w:
        for s in r.steps():
            w.write_step(s.measurement, None)


def estimates(path):
    return [(s.step, s.estimates) for s in open_log(path).steps()]


def test_filters_never_read_ground_truth(log, tmp_path):
    """A log with the ground-truth topic removed gives identical estimates."""
    bare = tmp_path / "bare.mcap"
    strip_truth(log, bare)
    assert all(s.truth is None for s in open_log(bare).steps())
    spec = LocalizeSpec(filters=("hybrid", "continuous"), overrides=("filters.hybrid.particles=200",))
    outs = []
    for src in (log, bare):
        buf = io.BytesIO()
        localize_log(str(src), buf, spec)
        outs.append(estimates(io.BytesIO(buf.getvalue())))
    assert outs[0] == outs[1]
    assert len(outs[0]) == 300 and all(set(e) == {"hybrid", "continuous"} for _, e in outs[0])


def test_same_seed_gives_byte_identical_output(log, tmp_path):
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    run_cli("localize", log, "--filter", "hybrid", "--seed", 3, "-o", a)
    run_cli("localize", log, "--filter", "hybrid", "--seed", 3, "-o", b)
    run_cli("localize", log, "--filter", "hybrid", "--seed", 4, "-o", c)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_output_keeps_the_input_and_adds_estimates(log, tmp_path):
    out = tmp_path / "est.mcap"
    run_cli("localize", log, "--filter", "hybrid", "--particles-topic", 50, "-o", out)
    src, dst = list(open_log(log).steps()), list(open_log(out).steps())
    assert [s.measurement for s in src] == [s.measurement for s in dst]
    assert [s.truth for s in src] == [s.truth for s in dst]
    topics = {r.topic for r in dst[0].raw}
    assert {"/pipeloc/estimate/hybrid", "/estimate/hybrid/pose", "/estimate/hybrid/particles"} <= topics
    meta = open_log(out).metadata
    assert meta["localize"]["hybrid"]["particles"] == 100  # Table II default from the log's scenario
    # Localizing the output again replaces the hybrid estimates rather than doubling them.
    again = tmp_path / "again.mcap"
    run_cli("localize", out, "--filter", "hybrid", "-o", again)
    assert sum(r.topic == "/pipeloc/estimate/hybrid" for r in list(open_log(again).steps())[0].raw) == 1


def test_existing_output_is_kept_without_force(log, tmp_path):
    out = tmp_path / "est.mcap"
    out.write_bytes(b"keep me")
    r = cli("localize", log, "-o", out)
    assert r.exit_code == 2
    assert out.read_bytes() == b"keep me"
    assert r.output.strip().startswith("error: ") and "--force" in r.output


def test_several_logs_go_to_a_directory_in_parallel(tmp_path):
    runs = tmp_path / "runs"
    run_cli("simulate", "--map", TINY, "--seed", 2, "--steps", 50, "--trajectories", 3, "-o", runs)
    out = tmp_path / "est"
    run_cli("localize", *sorted(runs.glob("*.mcap")), "--filter", "hybrid", "-j", 2, "-o", out)
    names = sorted(p.name for p in out.glob("*.mcap"))
    assert names == ["traj-0000.mcap", "traj-0001.mcap", "traj-0002.mcap"]
    # Each output equals the single-log run: the result does not depend on the pool.
    single = tmp_path / "one.mcap"
    run_cli("localize", runs / "traj-0001.mcap", "--filter", "hybrid", "-o", single)
    assert single.read_bytes() == (out / "traj-0001.mcap").read_bytes()


def test_bad_log_is_one_line_error(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log at all")
    r = cli("localize", bad, "-o", tmp_path / "o.mcap")
    assert r.exit_code == 2
    assert r.output.count("\n") == 1 and r.output.startswith("error: ") and str(bad) in r.output
    assert not (tmp_path / "o.mcap").exists()


def test_outputs_follow_the_umask(log, tmp_path):
    import os
    import stat

    out = tmp_path / "perm.mcap"
    old = os.umask(0o022)
    try:
        run_cli("localize", log, "-o", out)
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644


def test_continuous_filter_logs_its_particles(log, tmp_path):
    out = tmp_path / "c.mcap"
    run_cli("localize", log, "--filter", "continuous", "--particles-topic", 20, "-o", out)
    first = list(open_log(out).steps())[0]
    parts = [r for r in first.raw if r.topic == "/estimate/continuous/particles"]
    assert len(parts) == 1 and len(parts[0].decode()["poses"]) == 20


def test_trajectories_of_one_run_get_independent_filter_streams(tmp_path):
    """Two logs of one simulate run share the seed; their filters must not share the noise."""
    runs = tmp_path / "runs"
    run_cli("simulate", "--map", TINY, "--seed", 2, "--steps", 5, "--trajectories", 2, "-o", runs)
    out = tmp_path / "est"
    run_cli("localize", *sorted(runs.glob("*.mcap")), "--init", "global", "--particles-topic", 50, "-o", out)
    p = [[r.data for r in list(open_log(q).steps())[0].raw if r.topic.endswith("/particles")] for q in sorted(out.glob("*.mcap"))]
    assert p[0] != p[1]


def rewrite(src, dst, edit_meta=None, edit_meas=None):
    r = open_log(src)
    meta = dict(r.metadata)
    if edit_meta:
        edit_meta(meta)
    with open(dst, "wb") as f, LogWriter(f, meta, r.true_map_bytes, r.believed_map_bytes) as w:
        for s in r.steps():
            m = dict(s.measurement)
            if edit_meas and s.step == 3:
                edit_meas(m)
            w.write_step(m, s.truth)


@pytest.mark.parametrize(
    "edit_meta, edit_meas, what",
    [
        (None, lambda m: m.update(dx="abc"), "dx"),
        (None, lambda m: m.pop("z"), "z"),
        (None, lambda m: m.update(turn="left"), "turn"),
        (lambda md: md["start_pose"].update(index=99999), None, "start_pose"),
    ],
)
def test_corrupt_log_fields_are_one_line_errors(log, tmp_path, edit_meta, edit_meas, what):
    bad = tmp_path / "bad.mcap"
    rewrite(log, bad, edit_meta, edit_meas)
    for args in (["localize", str(bad), "-o", str(tmp_path / "o.mcap")], ["score", str(bad)], ["info", str(bad)]):
        if what == "start_pose" and args[0] != "localize":
            continue
        r = cli(*args)
        assert r.exit_code == 2, (args, r.output)
        assert r.output.startswith("error: ") and r.output.count("\n") == 1 and what in r.output
    assert not (tmp_path / "o.mcap").exists()


def test_output_with_a_trailing_slash_is_a_directory(log, tmp_path):
    out = tmp_path / "est"
    run_cli("localize", log, "-o", f"{out}/")
    assert (out / log.name).is_file()
    r = cli("simulate", "--map", TINY, "--steps", 5, "-o", f"{tmp_path / 'new'}/")
    assert r.exit_code == 2 and "directory" in r.output and not (tmp_path / "new").exists()


def test_localize_copies_each_steps_measurement_and_truth_as_the_log_holds_them(log, tmp_path):
    """Another writer's JSON (spaces, its own key order) of the measurement, the truth and the truth's Foxglove
    pose comes out of localize byte for byte, with the same estimates as the canonical log's."""
    import json

    from pipeloc_cli.logs.foxglove import pose_in_frame

    other = tmp_path / "other.mcap"
    r = open_log(log)
    with open(other, "wb") as f, LogWriter(f, r.metadata, r.true_map_bytes, r.believed_map_bytes) as w:
        for s in r.steps():
            pose = pose_in_frame(s.step, s.truth["gx"], s.truth["gy"], s.truth["theta"])
            enc = tuple(json.dumps(dict(reversed(list(d.items()))), indent=1).encode()
                        for d in (s.measurement, s.truth, pose))
            w.write_step(s.measurement, s.truth, encoded=enc)
    for src in (log, other):
        with open(src, "rb") as f, open(tmp_path / f"{src.stem}.est.mcap", "wb") as out:
            localize_log(f, out, LocalizeSpec(filters=("hybrid",)))
    src_steps = list(open_log(other).steps())
    out_steps = list(open_log(tmp_path / "other.est.mcap").steps())
    assert [s.encoded for s in out_steps] == [s.encoded for s in src_steps]
    assert all(b" " in e for e in out_steps[0].encoded)
    assert estimates(tmp_path / "other.est.mcap") == estimates(tmp_path / "run.est.mcap")


def test_blocks_of_steps_write_the_bytes_of_one_step_at_a_time(log, monkeypatch):
    """localize reads, filters and writes BLOCK_STEPS steps at a time; each step's particles and events are
    taken right after its own step, so the output is the same bytes as one step at a time."""
    import pipeloc_cli.flows.localize as L

    spec = LocalizeSpec(filters=("hybrid", "continuous"), init="global", particles_topic=20)
    outs = []
    for block in (1, 7, L.BLOCK_STEPS):
        monkeypatch.setattr(L, "BLOCK_STEPS", block)
        out = io.BytesIO()
        with open(log, "rb") as f:
            localize_log(f, out, spec)
        outs.append(out.getvalue())
    assert outs[0] == outs[1] == outs[2]
    topics = [r.topic for s in open_log(io.BytesIO(outs[0])).steps() for r in s.raw]
    assert "/pipeloc/events/hybrid" in topics and "/estimate/continuous/particles" in topics  # both are compared
