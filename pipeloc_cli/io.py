"""A user's files in and out: one-line errors, strict YAML, atomic outputs, output folders, locks.

- Inputs: :func:`open_input` and :func:`read_yaml` turn every way a file can
  fail into one :class:`~pipeloc_cli.errors.InputError` naming it. YAML is
  read by one strict safe loader: a key given twice and nesting deeper than
  :data:`YAML_MAX_DEPTH` are refused with the line, like a syntax error.
- Outputs: :func:`atomic_output` writes beside the target and renames when
  complete, so a crash or a kill never leaves a half file under the final
  name; an existing output is not replaced unless ``force``. Its temporary
  file is ``.NAME.PID.XXXXXXXX.part``; a later run for the same output removes
  those whose writer (PID) is gone. A folder that cannot be written, a full
  disk or a closed stdout is an :class:`~pipeloc_cli.errors.OutputError`.
- :func:`exclusive_lock` holds a lock file for one writer at a time; worker
  processes forked meanwhile never hold it, and it dies with its process.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
import threading
from pathlib import Path

from .errors import InputError, OutputError, os_error_text

#: Deepest nesting of mappings and lists a YAML file may have (a scenario needs 3, a sweep 5).
YAML_MAX_DEPTH = 50

#: errno values that mean "this output cannot be written", whatever the file.
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS}


# --------------------------------------------------------------------- inputs
def open_input(path, what: str = "file"):
    """Open a user's file for binary reading; a missing file or a folder is a one-line error."""
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except IsADirectoryError:
        raise InputError(f"is a directory, not a {what}", path) from None
    except OSError as e:
        raise InputError(os_error_text(e), path) from None


def _strict_loader():
    import yaml

    class StrictLoader(yaml.SafeLoader):
        """``yaml.SafeLoader`` that refuses duplicate keys and deep nesting (both as YAML errors, with a line)."""

        _depth = 0

        def compose_node(self, parent, index):
            self._depth += 1
            try:
                if self._depth > YAML_MAX_DEPTH:
                    raise yaml.composer.ComposerError(
                        None, None, f"nested more than {YAML_MAX_DEPTH} levels deep", self.peek_event().start_mark
                    )
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                seen = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue  # "<<: *base" then an explicit key overrides by design
                    key = self.construct_object(key_node, deep=True)
                    try:
                        first = seen.get(key)
                    except TypeError:
                        continue  # an unhashable key: the base constructor reports it
                    if first is not None:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {key!r} (first on line {first})", key_node.start_mark
                        )
                    seen[key] = key_node.start_mark.line + 1
            return super().construct_mapping(node, deep)

    return StrictLoader


_LOADER = []


def load_yaml_text(text: str, where, error=InputError, what: str = "invalid YAML"):
    """Parse YAML text with the strict safe loader; a mistake raises ``error`` naming ``where`` and the line."""
    import yaml

    if not _LOADER:
        _LOADER.append(_strict_loader())
    try:
        return yaml.load(text, Loader=_LOADER[0])  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise error(f"{what}: {problem}", where, row=None if mark is None else mark.line + 1) from None
    except RecursionError:  # deeper than the composer's guard, inside a scalar-heavy flow collection
        raise error(f"{what}: nested too deeply", where) from None


def read_yaml(path, what: str, error=InputError):
    """Load a YAML file with the strict safe loader; unreadable files and bad YAML raise ``error`` with the line."""
    where = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise error(f"cannot read the {what}: {os_error_text(e)}", where) from None
    except UnicodeDecodeError:
        raise error("not a text (UTF-8) file", where) from None
    return load_yaml_text(text, where, error)


# -------------------------------------------------------------------- outputs
def new_output_dir(path) -> tuple[Path, bool]:
    """Create an output folder (and its parents) unless a file is in the way -> (folder, created now)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a directory", out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the directory: {os_error_text(e)}", out) from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputError("cannot write in this directory: permission denied", out)
    return out, created


def make_output_dir(path) -> Path:
    """Create an output folder (and its parents) unless a file is in the way."""
    return new_output_dir(path)[0]


def names_a_folder(path) -> bool:
    """``DIR/`` (a trailing slash) names a folder, whether or not it exists."""
    return os.fspath(path).endswith(("/", os.sep))


def check_output(path, force: bool) -> Path:
    """Refuse to overwrite an existing file without force; check the folder exists and can be written."""
    raw = os.fspath(path)
    if names_a_folder(raw):
        raise InputError("names a directory (ends with /), not a file", raw)
    path = Path(path)
    if path.exists() and not force:
        raise InputError("exists; use --force to replace it", path)
    if path.is_dir():
        raise InputError("is a directory", path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError("folder does not exist", parent)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write in the folder {os.fspath(parent)!r}: permission denied", path)
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: someone else's process
        return True
    return True


def remove_stale_parts(path) -> list[Path]:
    """Remove the temporary files of earlier writers of ``path`` that are gone -> the files removed.

    Only names of :func:`atomic_output`'s own pattern, ``.NAME.PID.XXXXXXXX.part``,
    whose PID is not a running process; a running writer's file is left alone.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    prefix, removed = f".{path.name}.", []
    try:
        names = [e.name for e in os.scandir(folder)]
    except OSError:
        return removed
    for name in names:
        if not (name.startswith(prefix) and name.endswith(".part")):
            continue
        pid, _, rand = name[len(prefix) : -len(".part")].partition(".")
        if not pid.isdigit() or not rand or not rand.replace("_", "").isalnum():
            continue
        if int(pid) == os.getpid() or _alive(int(pid)):
            continue
        with contextlib.suppress(OSError):
            os.unlink(folder / name)
            removed.append(folder / name)
    return removed


_OWN_PARTS: dict[str, int] = {}  # atomic_output's temporary files while they are open: path -> the writer's pid
# Held while a temporary file is created and while a leaving process removes its own: once it has removed them
# (close_own_parts), none can appear after, whatever its main thread is still doing.
_PARTS_LOCK = threading.Lock()
_CLOSED = [False]  # close_own_parts ran in this process: no atomic_output may create a file any more


def _after_fork():
    global _PARTS_LOCK
    _PARTS_LOCK = threading.Lock()  # a thread of the parent may have held it at the fork
    _CLOSED[0] = False


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork)


def close_own_parts() -> list[str]:
    """Remove this process's open atomic_output temporary files -> their paths, and let no atomic_output of
    this process create a file after: for a worker about to leave by os._exit without unwinding (its main
    thread stuck past the grace period, or cut short where a termination could not unwind, or going on
    after a termination it swallowed, raised inside a finalizer). A forked child's copy of its parent's
    entries is not its own, and left alone."""
    me, removed = os.getpid(), []
    with _PARTS_LOCK:
        _CLOSED[0] = True
        for tmp, pid in list(_OWN_PARTS.items()):
            if pid == me:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
                    removed.append(tmp)
                _OWN_PARTS.pop(tmp, None)
    return removed


@contextlib.contextmanager
def atomic_output(path, force: bool = False, mode: str = "wb"):
    """Open a temporary file beside ``path``; rename it over ``path`` only on success.

    A disk that fills up, a folder that cannot be written: an OutputError
    naming ``path``, and no file left behind.
    """
    path = check_output(path, force)
    remove_stale_parts(path)
    made: list[str] = []  # the temporary file's name, known before the file exists
    ok = False
    try:
        fd = _create_part(path, made)
        tmp = made[-1]
        try:
            with os.fdopen(fd, mode) as f:
                yield f
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o666 & ~_umask())  # created 0600: give it the mode open() would
            os.replace(tmp, path)
        except OSError as e:
            if e.errno in _WRITE_ERRNOS or e.filename in (tmp, os.fspath(path)):
                raise OutputError(f"cannot write: {os_error_text(e)}", path) from None
            raise
        ok = True
    finally:
        for tmp in made:
            if not ok:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
            _OWN_PARTS.pop(tmp, None)


_PART_FLAGS = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


def _create_part(path: Path, made: list) -> int:
    """Create atomic_output's temporary file beside ``path`` (``.NAME.PID.RANDOM.part``) -> its descriptor.

    Its name goes into ``made`` and _OWN_PARTS before the file exists: a termination that lands as the file
    is being created (mkstemp's few steps after the open) still finds it there to remove."""
    me, folder = os.getpid(), os.path.abspath(path.parent)
    for _ in range(100):
        tmp = os.path.join(folder, f".{path.name}.{me}.{os.urandom(5).hex()}.part")
        with _PARTS_LOCK:
            if _CLOSED[0]:
                raise OutputError("the process is stopping", path)
            made.append(tmp)
            _OWN_PARTS[tmp] = me
            try:
                return os.open(tmp, _PART_FLAGS, 0o600)
            except FileExistsError:  # not ours: leave it
                made.pop()
                _OWN_PARTS.pop(tmp, None)
            except OSError as e:
                raise OutputError(f"cannot write in this folder: {os_error_text(e)}", path) from None
    raise OutputError("cannot write in this folder: no free temporary name", path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes, force: bool = False) -> None:
    with atomic_output(path, force) as f:
        f.write(data)


def binary_stdout(what: str = "a binary log"):
    """stdout for binary output (``-o -``): refused when it is closed or a terminal."""
    out = getattr(sys.stdout, "buffer", None) if sys.stdout is not None else None
    if out is None or out.closed:
        raise OutputError("standard output is closed", "-o -")
    if out.isatty():
        raise InputError(f"refusing to write {what} to a terminal; redirect stdout or give a file", "-o -")
    return out


# ---------------------------------------------------------------------- locks
_PARENT_ONLY: set[int] = set()  # descriptors a forked child closes at once (lock files)


def _close_parent_only_fds() -> None:
    for fd in list(_PARENT_ONLY):
        with contextlib.suppress(OSError):
            os.close(fd)
    _PARENT_ONLY.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_parent_only_fds)


@contextlib.contextmanager
def exclusive_lock(path, busy: str, where=None):
    """Hold an exclusive lock on the file ``path`` (created if need be) for the block.

    Another holder: ``InputError(busy, where)``. The lock is a POSIX record
    lock (``fcntl.lockf``): it belongs to this process alone, so worker
    processes forked inside the block never hold it (they also close the
    descriptor), and the kernel releases it when the process ends, however it
    ends (SIGKILL included). The lock file stays: removing it would race with
    the next holder. Without ``fcntl`` (not POSIX) there is no lock.
    """
    try:
        import fcntl
    except ImportError:
        yield
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
    except OSError as e:
        raise OutputError(f"cannot create the lock file: {os_error_text(e)}", path) from None
    _PARENT_ONLY.add(fd)
    try:
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(busy, path if where is None else where) from None
        yield
    finally:
        _PARENT_ONLY.discard(fd)
        os.close(fd)
