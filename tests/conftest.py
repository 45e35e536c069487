"""Shared helpers: the CLI runner, the one-line error contract, typed filter parameters.

Tests name bundled files relative to the repository root (maps/l-town.map):
the session runs from there. Test modules import the helpers with
``from conftest import cli, ok, one_line_error, params``.
"""

import dataclasses
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
MAX_WORKERS = 4  # pytest-xdist's -n auto at most: each worker compiles the kernels its files need (300 MB at a peak)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: a worker a core, at most MAX_WORKERS (on two cores two workers take two thirds to three quarters
    of one process's time: docs/benchmarks.md, "The test suite in parallel")."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_WORKERS))


@pytest.fixture(autouse=True, scope="session")
def _at_repository_root():
    old = os.getcwd()
    os.chdir(ROOT)
    yield
    os.chdir(old)


@pytest.fixture(autouse=True, scope="session")
def _subprocesses_run_this_tree():
    """Every process a test starts (the console script, ``python -c``) imports pipeloc_cli from the tree this
    session imports it from, whatever its working directory, where that is this repository (``python -m
    pytest`` puts it first): a subprocess then runs the code under test, and loads the kernels this session
    compiled instead of compiling them again for an installed copy (numba keys its cache by the source
    file's path). A session that imports an installed copy leaves the environment as it is."""
    import pipeloc_cli

    old = os.environ.get("PYTHONPATH")
    here = Path(pipeloc_cli.__file__).resolve().parent == ROOT / "pipeloc_cli"
    if here:
        os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([old] if old else []))
    yield
    if here:
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old


def cli(*args, input=None, catch: bool = True):
    """Run ``pipeloc ARGS`` in this process (arguments may be paths or numbers)."""
    from pipeloc_cli.cli import main

    return CliRunner().invoke(main, [str(a) for a in args], input=input, catch_exceptions=catch)


def ok(*args, input=None):
    """``cli`` that must exit 0."""
    r = cli(*args, input=input)
    assert r.exit_code == 0, r.output
    return r


def one_line_error(r) -> str:
    """The error contract: exit status 2, one line ``error: ...`` on stderr, no traceback. Returns the line."""
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "Traceback" not in r.output
    return lines[0]


def params(name: str, scenario: dict | None = None, **values):
    """Filter ``name``'s typed parameters from a scenario (default: Tables I and II), with fields replaced."""
    from pipeloc_cli.scenario import default_scenario, filter_params

    return dataclasses.replace(filter_params(scenario or default_scenario(), name), **values)
