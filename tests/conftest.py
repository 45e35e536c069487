"""Tests name bundled files relative to the repository root (maps/l-town.map): run them from there."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True, scope="session")
def _at_repository_root():
    old = os.getcwd()
    os.chdir(ROOT)
    yield
    os.chdir(old)
