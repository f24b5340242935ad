"""``-`` on the command line: stdin for an input, stdout for a text output.

Shell module. Inputs read from stdin are read once, bounded, and decoded as UTF-8; only one
argument of a command may be stdin. Text written to stdout goes there whole at the end (the
command has succeeded by then), so a failed run prints nothing that a pipeline could take for output.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from pathlib import Path

from ripcli.cli.common import EXIT_USAGE, fail
from ripcli.errors import InputError
from ripcli.io.files import MAX_STDIN_BYTES, read_stdin_bounded

STDIO = "-"
_BINARY_MAGICS = (b"\x89MCAP", b"SQLite format 3\x00", b"\x28\xb5\x2f\xfd")


def is_stdio(path: str | os.PathLike[str] | None) -> bool:
    return path is not None and str(path) == STDIO


def one_stdin(*paths: str | os.PathLike[str] | None) -> None:
    """A usage error when more than one of ``paths`` is ``-`` (stdin can be read only once)."""
    if sum(is_stdio(p) for p in paths) > 1:
        fail("only one input can be - (stdin)", EXIT_USAGE)


def read_stdin(what: str, limit: int = MAX_STDIN_BYTES, *, text_only: bool = True) -> str:
    """All of stdin as text; InputError ("-: ...") when it is binary, too large, or not UTF-8."""
    data = read_stdin_bounded(limit)
    if data is None:
        raise InputError(f"-: stdin holds more than {limit} bytes - not {what}")
    if text_only and data.startswith(_BINARY_MAGICS):
        raise InputError(f"-: stdin holds a binary log (MCAP, sqlite3 or zstd); only text ({what}) is read "
                         f"from stdin - pass the log as a file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"-: stdin is not UTF-8 text - not {what}") from exc


def write_stdout(text: str) -> None:
    """Write ``text`` to stdout as is (no console markup or wrapping) and flush it."""
    stream = sys.stdout
    stream.write(text)
    stream.flush()


def not_stdio(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """The paths that are real files (for checks such as 'output would overwrite an input')."""
    return [Path(p) for p in paths if not is_stdio(p)]
