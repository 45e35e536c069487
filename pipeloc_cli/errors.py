"""User-facing errors and the exit statuses (docs/errors.md).

Every mistake a user can make (a missing file, a bad row, an unknown scenario
key, an output that cannot be written) raises a :class:`PipelocError`. The
CLI prints its one-line message as ``error: ...`` and exits with status 2,
without a traceback. Internal bugs raise ordinary exceptions.
"""

from __future__ import annotations

import os

#: Exit statuses of every command (docs/errors.md).
EXIT_OK = 0
EXIT_GATE = 1  # score --fail-above: a filter is above the rate
EXIT_ERROR = 2  # a PipelocError, a wrong option: one line on stderr
EXIT_PIPE = 141  # 128 + SIGPIPE: the reader of stdout went away (head, a closed pipe)


MESSAGE_LIMIT = 600  # characters of an error line: a value quoted from hostile input may be megabytes


def one_line(text: str) -> str:
    """``text`` with control and line-separating characters escaped (``\\n``), so it prints as one line, and
    at most about MESSAGE_LIMIT characters: the middle of a longer one (a value quoted from the input) is
    left out, saying how much, so its start (where) and end (what is wrong) stay."""
    if not text.isprintable():
        text = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)
    if len(text) > MESSAGE_LIMIT:
        head, tail = MESSAGE_LIMIT * 2 // 3, MESSAGE_LIMIT // 4
        text = f"{text[:head]} ... [{len(text) - head - tail} characters left out] ... {text[-tail:]}"
    return text


class PipelocError(Exception):
    """An error in the user's input, reported as one line.

    ``where`` is a file name (and optionally a row), a scenario key, or
    empty; the message reads ``WHERE: WHAT`` when it is set.
    """

    exit_code = 2

    def __init__(self, what: str, where: str | os.PathLike | None = None, row: int | None = None):
        self.what = what
        self.where = None if where is None else os.fspath(where)
        self.row = row
        super().__init__(self.message)

    @property
    def message(self) -> str:
        """``WHERE:ROW: WHAT`` on one line: a newline or other control character the user wrote is shown escaped."""
        if self.where is None:
            return one_line(self.what)
        loc = self.where if self.row is None else f"{self.where}:{self.row}"
        return one_line(f"{loc}: {self.what}")


class InputError(PipelocError):
    """A file that cannot be read or does not hold what it should."""


class ScenarioError(PipelocError):
    """A scenario key that is unknown, of the wrong type or out of range."""


class TruncatedLogError(InputError):
    """A log that ends before its last record (a copy cut short, a killed writer)."""

    def __init__(self, what: str, where=None, complete_steps: int = 0):
        self.complete_steps = complete_steps
        super().__init__(what, where)


class OutputError(PipelocError):
    """An output that cannot be written: an unwritable folder, a full disk, a closed stdout."""


def os_error_text(e: OSError) -> str:
    """An OSError in words, without the path (the caller names it): ``No space left on device``."""
    return e.strerror or str(e) or type(e).__name__
