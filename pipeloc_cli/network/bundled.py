"""Maps shipped inside the package, so that ``pipeloc demo`` works after ``pip install .``.

The files in ``pipeloc_cli/data/`` are byte-identical copies of the maps in
the repository's ``maps/`` folder (``maps/build.py`` copies them; a test
checks they agree).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import InputError

DEFAULT_MAP = "l-town"


def bundled_map_names() -> list[str]:
    """Names of the maps shipped in the package (file names without ``.map``)."""
    data = resources.files("pipeloc_cli") / "data"
    return sorted(p.name[: -len(".map")] for p in data.iterdir() if p.name.endswith(".map"))


def bundled_map(name: str = DEFAULT_MAP) -> Path:
    """Path of a packaged map file, ``l-town`` (the default map) unless named."""
    p = Path(str(resources.files("pipeloc_cli") / "data" / f"{name}.map"))
    if not p.is_file():
        raise InputError(f"no bundled map named {name!r} (bundled: {', '.join(bundled_map_names()) or 'none'})")
    return p
