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
