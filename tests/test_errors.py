"""The error contract (docs/errors.md): one line and exit 2, 141 for a closed pipe, nothing left behind.

Families of issue 16 that end at the command line: wrong options (NaN and
infinity included), outputs that cannot be written (an unwritable folder, a
full disk, a closed stdout, a trailing slash), YAML that repeats a key or
nests without end, the temporary files of killed writers, a plot with
nothing to compare.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeloc_cli.io import atomic_output, remove_stale_parts
from pipeloc_cli.logs.reader import open_log

from conftest import cli, ok, one_line_error

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "maps" / "tiny.map"
PIPELOC = [sys.executable, "-c", "from pipeloc_cli.cli import main; main()"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    ok("simulate", "--map", TINY, "--seed", 1, "--steps", 60, "-o", d / "run.mcap")
    ok("localize", d / "run.mcap", "-n", 30, "-o", d / "run.est.mcap")
    return d


def files_in(d: Path) -> dict:
    return {p.relative_to(d): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture
def unwritable(tmp_path):
    """A folder nobody may create files in: mode 0555, or /sys for root, who ignores modes."""
    if os.geteuid() == 0:
        if not os.path.isdir("/sys"):
            pytest.skip("root and no /sys: no folder is unwritable")
        yield Path("/sys")
        return
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    yield d
    d.chmod(0o755)


# ------------------------------------------------------------------ options
@pytest.mark.parametrize("args, option", [
    (["score", "{est}", "--threshold", "nan"], "--threshold"),
    (["score", "{est}", "--threshold", "inf"], "--threshold"),
    (["score", "{est}", "--threshold", "-1"], "--threshold"),
    (["score", "{est}", "--fail-above", "nan"], "--fail-above"),
    (["score", "{est}", "--fail-above", "1.5"], "--fail-above"),
    (["plot", "{est}", "--threshold", "-inf", "-o", "{tmp}/f.png"], "--threshold"),
    (["import-map", "maps/tiny/nodes.csv", "maps/tiny/links.csv", "--snap", "nan", "-o", "{tmp}/m.map"], "--snap"),
    (["import-map", "maps/tiny/nodes.csv", "maps/tiny/links.csv", "--corner-angle", "1e308", "-o", "{tmp}/m.map"], "--corner-angle"),
    (["localize", "{log}", "--particles", "1e20", "-o", "{tmp}/o.mcap"], "--particles"),
    (["localize", "{log}", "--particles", "100000000000000000000", "-o", "{tmp}/o.mcap"], "--particles"),
    (["localize", "{log}", "--particles", "0", "-o", "{tmp}/o.mcap"], "--particles"),
    (["simulate", "--steps", "100000000000", "-o", "{tmp}/o.mcap"], "--steps"),
    (["sweep", "scenarios/fig4.yaml", "--workers", "1000000", "-o", "{tmp}/sw"], "--workers"),
    (["frobnicate"], "frobnicate"),
    (["score"], "LOGS"),
])
def test_a_wrong_option_is_one_line_naming_it(logs, tmp_path, args, option):
    args = [a.format(est=logs / "run.est.mcap", log=logs / "run.mcap", tmp=tmp_path) for a in args]
    line = one_line_error(cli(*args))
    assert option in line
    assert list(tmp_path.iterdir()) == []


def test_a_particle_count_that_cannot_fit_says_the_memory_it_needs(logs, tmp_path):
    line = one_line_error(cli("localize", logs / "run.mcap", "-n", 10**12, "-o", tmp_path / "o.mcap"))
    assert "--particles" in line and "particles need about" in line and "of memory" in line
    line = one_line_error(cli("localize", logs / "run.mcap", "--set", "filters.hybrid.particles=1000000000000",
                              "-o", tmp_path / "o.mcap"))
    assert "filters.hybrid.particles" in line and "need about" in line
    assert list(tmp_path.iterdir()) == []


def test_particles_option_reaches_the_logs_metadata(logs, tmp_path):
    """--particles 400 is what the log says was used, not the scenario's 100."""
    ok("localize", logs / "run.mcap", "--filter", "hybrid", "--filter", "continuous", "--particles", 400,
       "-o", tmp_path / "o.mcap")
    meta = open_log(tmp_path / "o.mcap").metadata["localize"]
    for f in ("hybrid", "continuous"):
        assert meta[f]["particles"] == 400 and meta[f]["params"]["particles"] == 400


# ------------------------------------------------------------------ outputs
@pytest.mark.parametrize("command", ["import-map", "simulate", "localize", "localize-many"])
def test_an_unwritable_folder_is_one_line(logs, unwritable, command):
    before = sorted(os.listdir(unwritable))
    args = {
        "import-map": ["import-map", "maps/tiny/nodes.csv", "maps/tiny/links.csv", "-o", unwritable / "m.map"],
        "simulate": ["simulate", "--map", TINY, "--steps", 5, "-o", unwritable / "s.mcap"],
        "localize": ["localize", logs / "run.mcap", "-o", unwritable / "l.mcap"],
        "localize-many": ["localize", logs / "run.mcap", logs / "run.est.mcap", "-j", 1, "-o", f"{unwritable}/"],
    }[command]
    line = one_line_error(cli(*args))
    assert str(unwritable) in line
    assert sorted(os.listdir(unwritable)) == before


def test_a_trailing_slash_means_a_folder(logs, tmp_path):
    line = one_line_error(cli("import-map", "maps/tiny/nodes.csv", "maps/tiny/links.csv", "-o", f"{tmp_path}/newdir/"))
    assert "newdir" in line and "directory" in line
    assert list(tmp_path.iterdir()) == []
    ok("localize", logs / "run.mcap", "-o", f"{tmp_path}/est/")
    assert (tmp_path / "est").is_dir() and [p.name for p in (tmp_path / "est").iterdir()] == ["run.mcap"]


def test_a_full_disk_is_one_line_and_leaves_no_file(logs, tmp_path, monkeypatch):
    """ENOSPC while writing a file: one line naming it, the temporary file removed, the target untouched."""
    import pipeloc_cli.io as pio

    real = os.fdopen

    class Full:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr(pio.os, "fdopen", lambda fd, mode: Full(real(fd, mode)))
    out = tmp_path / "s.mcap"
    line = one_line_error(cli("simulate", "--map", TINY, "--steps", 5, "-o", out))
    assert str(out) in line and "No space left on device" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_on_stdout_is_one_line():
    with open("/dev/full", "wb") as full:
        p = subprocess.run(PIPELOC + ["simulate", "--map", str(TINY), "--steps", "50", "-o", "-"], stdout=full,
                           stderr=subprocess.PIPE, timeout=120)
    err = p.stderr.decode()
    assert p.returncode == 2, err
    assert err.count("\n") == 1 and err.startswith("error: ") and "No space left on device" in err


def test_a_closed_stdout_is_one_line(logs):
    p = subprocess.run(PIPELOC + ["localize", str(logs / "run.mcap"), "-o", "-"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, preexec_fn=lambda: os.close(1), timeout=120)
    err = p.stderr.decode()
    assert p.returncode == 2 and err.count("\n") == 1 and "standard output is closed" in err, err


@pytest.mark.parametrize("command", [["localize", "{log}", "-o", "-"], ["simulate", "--steps", "3000", "-o", "-"]])
def test_a_reader_that_goes_away_ends_the_command_quietly_with_141(logs, tmp_path, command):
    big = tmp_path / "big.mcap"  # more than a pipe holds, so the writer must meet the closed end
    ok("simulate", "--seed", 3, "--steps", 400, "-o", big)
    args = [a.format(log=big) for a in command]
    p = subprocess.Popen(PIPELOC + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.read(10)
    p.stdout.close()  # like `| head -c 10`
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert p.returncode == 141 and err == "", (p.returncode, err)


def test_out_of_memory_is_one_line(logs, monkeypatch):
    import pipeloc_cli.flows.score as fs

    def boom(*a, **k):
        raise MemoryError

    monkeypatch.setattr(fs, "score_log", boom)
    assert "out of memory" in one_line_error(cli("score", logs / "run.est.mcap"))


# --------------------------------------------------------- killed writers
def test_a_killed_writers_temporary_file_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "long.mcap"
    p = subprocess.Popen(PIPELOC + ["simulate", "--map", str(TINY), "--steps", "100000000", "-o", str(out)],
                         stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".long.mcap.*.part")):
        assert p.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(30)
    (stale,) = tmp_path.glob(".long.mcap.*.part")
    assert f".{p.pid}." in stale.name
    # a live writer's file (this test's own process) and other files are never touched
    live = tmp_path / f".long.mcap.{os.getppid()}.abcd1234.part"
    other = tmp_path / f".other.mcap.{p.pid}.abcd1234.part"
    live.write_bytes(b"x")
    other.write_bytes(b"y")
    ok("simulate", "--map", TINY, "--steps", 5, "-o", out)
    assert not stale.exists() and live.exists() and other.exists() and out.exists()
    assert remove_stale_parts(tmp_path / "other.mcap") == [other]


def test_an_atomic_output_names_its_writer(tmp_path):
    with atomic_output(tmp_path / "a.bin") as f:
        (part,) = tmp_path.glob(".a.bin.*.part")
        assert part.name.startswith(f".a.bin.{os.getpid()}.")
        f.write(b"done")
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_a_leaving_worker_removes_no_temporary_file_of_its_parent(tmp_path):
    """A forked child's record of its parent's open temporary file is not its own: close_own_parts in the child
    leaves it, and the parent's output is put in place whole."""
    from pipeloc_cli.io import close_own_parts

    with atomic_output(tmp_path / "a.bin") as f:
        f.write(b"half")
        (part,) = tmp_path.glob(".a.bin.*.part")
        child = os.fork()
        if child == 0:  # pragma: no cover - the child's exit status says it
            os._exit(0 if close_own_parts() == [] and part.exists() else 1)
        assert os.waitstatus_to_exitcode(os.waitpid(child, 0)[1]) == 0
        f.write(b" and the rest")
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]
    assert (tmp_path / "a.bin").read_bytes() == b"half and the rest"


def test_a_leaving_worker_removes_its_temporary_files_and_can_make_no_more(tmp_path):
    """A worker about to leave by os._exit while its main thread may still run (close_own_parts): its open
    temporary file is removed and a later atomic_output creates nothing, so none can be left by the exit."""
    from pipeloc_cli.errors import OutputError
    from pipeloc_cli.io import close_own_parts

    child = os.fork()
    if child == 0:  # pragma: no cover - the child's exit status says it
        code = 1
        try:
            with atomic_output(tmp_path / "a.bin") as f:
                f.write(b"half")
                (part,) = tmp_path.glob(".a.bin.*.part")
                if close_own_parts() == [str(part)] and not part.exists():
                    try:
                        with atomic_output(tmp_path / "b.bin") as g:
                            g.write(b"next job")
                    except OutputError:
                        code = 0 if list(tmp_path.iterdir()) == [] else 1
        except OutputError:  # a.bin's temporary file is gone: it cannot be put in place
            pass
        os._exit(code)
    assert os.waitstatus_to_exitcode(os.waitpid(child, 0)[1]) == 0
    assert list(tmp_path.iterdir()) == []
    with atomic_output(tmp_path / "c.bin") as f:  # this process is not closed
        f.write(b"ok")
    assert [p.name for p in tmp_path.iterdir()] == ["c.bin"]


def test_a_termination_as_the_temporary_file_is_created_leaves_none(tmp_path, monkeypatch):
    """A SIGTERM's SystemExit that lands just after the temporary file is created, before its name is back in
    atomic_output, still finds it there to remove: nothing is left in the folder."""
    real_open = os.open

    def open_then_terminated(*args, **kw):
        real_open(*args, **kw)
        raise SystemExit(143)

    monkeypatch.setattr(os, "open", open_then_terminated)
    with pytest.raises(SystemExit):
        with atomic_output(tmp_path / "a.bin") as f:
            f.write(b"never")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------- YAML
@pytest.mark.parametrize("text, line, key", [
    ("robot:\n  dx: 5\n  dx: 6\n", 3, "dx"),
    ("robot: {sigma_x: 0.2, sigma_x: 0.3}\n", 1, "sigma_x"),
    ("seed: 1\nsteps: 10\nseed: 2\n", 3, "seed"),
])
def test_a_key_given_twice_is_one_line_naming_key_and_line(tmp_path, text, line, key):
    sc = tmp_path / "sc.yaml"
    sc.write_text(text)
    msg = one_line_error(cli("simulate", "--map", TINY, "--scenario", sc, "-o", tmp_path / "o.mcap"))
    assert msg.startswith(f"error: {sc}:{line}: ") and f"duplicate key '{key}'" in msg
    assert not (tmp_path / "o.mcap").exists()


def test_a_sweep_key_given_twice_is_one_line(tmp_path):
    sw = tmp_path / "s.yaml"
    sw.write_text("steps: 10\npanels:\n  - name: a\n    conditions: [{robot.sigma_x: 0.2}]\nsteps: 20\n")
    msg = one_line_error(cli("sweep", sw, "-o", tmp_path / "out"))
    assert msg.startswith(f"error: {sw}:5: ") and "duplicate key 'steps'" in msg
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("style", ["block", "flow", "list"])
@pytest.mark.parametrize("command", ["simulate", "sweep"])
def test_yaml_nested_a_thousand_levels_is_one_line(tmp_path, style, command):
    text = {
        "block": "robot:" + "".join("\n" + "  " * i + f"k{i}:" for i in range(1, 1000)) + " 1\n",
        "flow": "robot: " + "{a: " * 1000 + "1" + "}" * 1000 + "\n",
        "list": "panels: " + "[" * 1000 + "]" * 1000 + "\n",
    }[style]
    f = tmp_path / "deep.yaml"
    f.write_text(text)
    args = ["simulate", "--scenario", f, "-o", tmp_path / "o.mcap"] if command == "simulate" else ["sweep", f, "-o", tmp_path / "o"]
    msg = one_line_error(cli(*args))
    assert str(f) in msg and "nested more than" in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.yaml"]


def test_a_set_value_with_a_key_twice_is_refused(tmp_path):
    msg = one_line_error(cli("simulate", "--set", "start={link: a, link: b}", "-o", tmp_path / "o.mcap"))
    assert msg.startswith("error: --set: start: ") and "duplicate key 'link'" in msg


# --------------------------------------------------------------------- plot
def test_plot_of_a_log_without_truth_is_refused(logs, tmp_path):
    from pipeloc_cli.logs.writer import LogWriter

    bare = tmp_path / "bare.mcap"
    r = open_log(logs / "run.est.mcap")
    with open(bare, "wb") as f, LogWriter(f, r.metadata, r.true_map_bytes, r.believed_map_bytes) as w:
        for s in r.steps():
            w.write_step(s.measurement, None)
            w.copy_raw(s.raw)
    msg = one_line_error(cli("plot", bare, "-o", tmp_path / "f.png"))
    assert str(bare) in msg and "no ground truth" in msg
    assert not (tmp_path / "f.png").exists()


def test_an_error_quoting_a_huge_value_stays_a_readable_line(logs, tmp_path):
    """A log whose measurement holds a megabyte string where z should be: the error line names the file,
    the step and the key at its start and what is wrong at its end, with the value's middle left out,
    not a megabyte of stderr."""
    from pipeloc_cli.errors import MESSAGE_LIMIT
    from pipeloc_cli.logs.writer import LogWriter

    src = open_log(logs / "run.mcap")
    meta = {k: v for k, v in src.metadata.items() if k not in ("format", "format_version", "maps")}
    bad = tmp_path / "bad.mcap"
    with open(bad, "wb") as f, LogWriter(f, meta, src.true_map_bytes, src.believed_map_bytes) as w:
        for st in src.steps():
            m = st.encoded[0]
            if st.step == 3:
                m = m.replace(b'"z":', b'"z":"' + b"q" * 2**20 + b'","was_z":', 1)
            w.write_step(st.measurement, st.truth, st.time_ns, (m, st.encoded[1], st.encoded[2]))
    line = one_line_error(cli("localize", bad, "-o", tmp_path / "out.mcap"))
    assert len(line) <= len("error: ") + MESSAGE_LIMIT
    assert line.startswith(f"error: {bad}: corrupt log: step 3: /pipeloc/measurement: z = 'qqq")
    assert line.endswith("qqq' is not valid") and "characters left out" in line
    assert not (tmp_path / "out.mcap").exists()


def test_an_error_line_keeps_its_start_and_end_and_says_what_it_left_out():
    from pipeloc_cli.errors import MESSAGE_LIMIT, InputError

    short = InputError("x = 3 is not valid", "f.csv", 7)
    assert short.message == "f.csv:7: x = 3 is not valid"
    for n in (MESSAGE_LIMIT, MESSAGE_LIMIT + 1, 10 * MESSAGE_LIMIT, 10**6):
        what = "key = " + "v" * n + " is not valid\nsecond line"
        msg = InputError(what, "f.csv", 7).message
        whole = "f.csv:7: " + what.replace("\n", "\\n")
        if len(whole) <= MESSAGE_LIMIT:
            assert msg == whole
            continue
        assert len(msg) <= MESSAGE_LIMIT + 40 and "\n" not in msg
        head, rest = msg.split(" ... [", 1)
        count, tail = rest.split(" characters left out] ... ", 1)
        assert whole.startswith(head) and whole.endswith(tail)
        assert len(head) + int(count) + len(tail) == len(whole)
