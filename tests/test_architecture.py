"""The layout of docs/architecture.md holds: data flows down, never back up.

Each module's imports of pipeloc_cli (at any depth: a lazy import inside a
function counts too) must come from the layers it is allowed to use. The
filters in particular never see the simulator, the logs or the scoring: a
filter gets measurements and nothing else.
"""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "pipeloc_cli"

BASE = {"errors", "values", "io", "noise", "seeds", "jit", "exact", "elementary", "draws", "_ziggurat", "jsonio",
        "__init__"}
# layer -> the top-level parts of pipeloc_cli it may import (besides itself)
ALLOWED = {
    "base": BASE,
    "network": BASE,
    "filters": BASE | {"network"},
    "sim": BASE | {"network"},
    "logs": BASE | {"network"},
    "scoring": BASE,
    "plots": BASE | {"scoring"},
    "scenario": BASE | {"filters"},
    "flows": BASE | {"network", "filters", "sim", "logs", "scoring", "plots", "scenario"},
    "cli": BASE | {"network", "filters", "sim", "logs", "scoring", "plots", "scenario", "flows"},
}


def layer_of(path: Path) -> str:
    top = path.relative_to(PKG).parts[0].removesuffix(".py")
    return "base" if top in BASE else top


def imported_parts(path: Path):
    """Top-level parts of pipeloc_cli (``filters``, ``errors``, ...) that a module imports."""
    package = list(path.relative_to(PKG).parts[:-1])  # the package a relative import starts from
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - (node.level - 1)]
            targets = [base + node.module.split(".")] if node.module else [base + [a.name] for a in node.names]
            for t in targets:
                yield t[0]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pipeloc_cli."):
            yield node.module.split(".")[1]
        elif isinstance(node, ast.ImportFrom) and node.module == "pipeloc_cli":
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.Import):
            yield from (a.name.split(".")[1] for a in node.names if a.name.startswith("pipeloc_cli."))


MODULES = sorted(p for p in PKG.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=[str(p.relative_to(PKG)) for p in MODULES])
def test_imports_follow_the_layers(path):
    layer = layer_of(path)
    own = path.relative_to(PKG).parts[0].removesuffix(".py")
    parts = {p if (PKG / p).is_dir() or (PKG / f"{p}.py").is_file() else "__init__" for p in imported_parts(path)}
    bad = {p for p in parts if p != own and p not in ALLOWED[layer]}
    assert not bad, f"{path.relative_to(PKG)} ({layer}) imports {sorted(bad)}"


def test_nothing_below_the_commands_prints():
    """Progress and results reach the user through the commands; libraries and flows return data."""
    for path in MODULES:
        if layer_of(path) == "cli":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print":
                pytest.fail(f"{path.relative_to(PKG)}:{node.lineno} prints")
            if isinstance(node, ast.Attribute) and node.attr == "echo" and getattr(node.value, "id", None) == "click":
                pytest.fail(f"{path.relative_to(PKG)}:{node.lineno} echoes")
