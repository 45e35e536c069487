"""Safe output files: written beside the target and renamed when complete.

A crash or a kill never leaves a half-written file under the final name, and
an existing output is not replaced unless ``force``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .errors import InputError


def open_input(path, what: str = "file"):
    """Open a user's file for binary reading; a missing file or a folder is a one-line error."""
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except IsADirectoryError:
        raise InputError(f"is a directory, not a {what}", path) from None
    except OSError as e:
        raise InputError(e.strerror or str(e), path) from None


def read_yaml(path, what: str, error=InputError):
    """Load a YAML file with ``yaml.safe_load``; unreadable files and bad YAML raise ``error`` with the line."""
    import yaml

    where = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise error(f"cannot read the {what}: {e.strerror or e}", where) from None
    except UnicodeDecodeError:
        raise error("not a text (UTF-8) file", where) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise error(f"invalid YAML: {problem}", where, row=None if mark is None else mark.line + 1) from None


def make_output_dir(path) -> Path:
    """Create an output folder (and its parents) unless a file is in the way."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a directory", out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create the directory: {e.strerror or e}", out) from None
    return out


def check_output(path, force: bool) -> Path:
    """Refuse to overwrite an existing file without force; check the folder exists."""
    raw = os.fspath(path)
    if raw.endswith(("/", os.sep)):
        raise InputError("names a directory (ends with /), not a file", raw)
    path = Path(path)
    if path.exists() and not force:
        raise InputError("exists; use --force to replace it", path)
    if path.is_dir():
        raise InputError("is a directory", path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError("folder does not exist", parent)
    return path


@contextlib.contextmanager
def atomic_output(path, force: bool = False, mode: str = "wb"):
    """Open a temporary file beside ``path``; rename it over ``path`` only on success."""
    path = check_output(path, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    ok = False
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp made it 0600: give it the mode open() would
        os.replace(tmp, path)
        ok = True
    finally:
        if not ok:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes, force: bool = False) -> None:
    with atomic_output(path, force) as f:
        f.write(data)
