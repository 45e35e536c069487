"""What every benchmark writes beside its figures: the machine they were measured on, and the JSON file itself."""

from __future__ import annotations

import json
import os
import platform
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
