"""What every benchmark writes beside its figures: the machine they were measured on, and the JSON file itself."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path


def machine(**extra) -> dict:
    """The machine a figure was measured on: CPUs, Python, platform, numpy and the load average at the call,
    and ``extra`` (a benchmark's own facts, e.g. an environment variable it depends on)."""
    import numpy as np

    return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
            "numpy": np.__version__, "load_average": os.getloadavg(), **extra}


def write(path, doc, indent: int = 2) -> Path:
    """``doc`` as JSON into ``path`` (its folder made), whole or not at all: a benchmark stopped while it writes
    leaves the results it had before. Prints where it went."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=indent) + "\n")
    tmp.replace(out)
    print(f"-> {out}")
    return out


# A fresh Python that runs the command as its only child and reports that child's wall time and peak memory.
_PARENT = """import json, resource, subprocess, sys, time
t = time.perf_counter()
rc = subprocess.run(sys.argv[2:]).returncode
wall = time.perf_counter() - t
kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
open(sys.argv[1], "w").write(json.dumps([rc, wall, kb]))
"""


def child(cmd, stdin=None, stdout=subprocess.DEVNULL, cwd=None, env=None) -> tuple[float, float, bytes]:
    """Run ``cmd``: (wall seconds, its peak resident MB, its stdout where ``stdout`` is subprocess.PIPE).

    A child's peak resident size (``ru_maxrss``) counts the memory it had before it started its program:
    the image of the process that forked it. Forked from a benchmark holding 50 MB, a reader that needs 35
    MB reads as 50. So the command runs as the only child of a fresh, small Python, which times it and
    reads its peak: the command's own, or the small Python's 12 MB where the command needs less (no
    pipeloc command does).
    """
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "child.json")
        p = subprocess.Popen([sys.executable, "-c", _PARENT, report, *map(str, cmd)], stdin=stdin, stdout=stdout,
                             cwd=cwd, env=env)
        out = p.stdout.read() if stdout == subprocess.PIPE else b""
        p.wait()
        if p.returncode != 0 or not os.path.exists(report):
            raise SystemExit(f"{' '.join(map(str, cmd))}: the measuring process failed ({p.returncode})")
        rc, wall, kb = json.loads(Path(report).read_text())
    if rc != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed with status {rc}")
    return wall, kb / 1024.0, out


def commit_of(root, rev: str) -> str | None:
    """The full hash of commit ``rev`` of the repository at ``root``, None where it names no commit."""
    r = subprocess.run(["git", "-C", str(root), "rev-parse", "--verify", rev + "^{commit}"], capture_output=True,
                       text=True)
    return r.stdout.strip() if r.returncode == 0 else None


@contextlib.contextmanager
def worktree(root, sha: str, parent):
    """A detached worktree of commit ``sha`` in ``parent``/before for the block, removed after it."""
    tree = Path(parent) / "before"
    subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(tree), sha], check=True,
                   capture_output=True)
    try:
        yield tree
    finally:
        subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], capture_output=True)
