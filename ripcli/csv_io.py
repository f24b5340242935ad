"""Read a stylus trace from CSV: a header row naming t, x, y[, z], then one sample per row.

Boundary module. ``t`` is in seconds on any clock (>= 0) and is parsed as a decimal string into
integer nanoseconds, so no float rounding touches a timestamp; positions go through ``float()``,
which is exact for the shortest repr of a float64. Columns other than t, x, y, z are ignored, but
a value beyond the header's columns is an error; whitespace around cells is ignored; blank lines
are skipped. Every error is a TraceError naming the file and the line.
"""

from __future__ import annotations

import os
import re
from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ripcli.errors import TraceError

NS_PER_S = 1_000_000_000
MAX_TIME_NS = 2**63 - 1  # int64 ns (MCAP's uint64 log times, within numpy's int64)
# one way to match each number: "[0-9]+\.?[0-9]*" would backtrack quadratically on a long bad cell
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NS = Decimal(NS_PER_S)


MAX_EXPONENT = 12  # decimal exponent of the seconds; 1e12 s is far past int64 ns, and 1e999990 s
                  # would otherwise be expanded into a million-digit integer (half a minute a cell)


def parse_seconds_ns(text: str) -> int:
    """A decimal number of seconds -> integer ns, rounding half to even below 1 ns.

    ValueError if it is not a decimal number; OverflowError if it is 1e12 s or more.
    """
    if not _NUMBER.fullmatch(text):
        raise ValueError(text)
    seconds = Decimal(text)
    if seconds and seconds.adjusted() >= MAX_EXPONENT:
        raise OverflowError(text)
    return int((seconds * _NS).to_integral_value(rounding=ROUND_HALF_EVEN))


def _parse_float(text: str) -> float:
    if not _NUMBER.fullmatch(text):
        raise ValueError(text)
    return float(text)


def _cut(text: str, limit: int = 60) -> str:
    """Enough of a cell or a row for an error message to stay one short line."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _columns(path: Path, line_no: int, cells: list[str]) -> tuple[int, list[int]]:
    """Indices of t and of x, y[, z] in the header row."""
    names = [cell.strip().lower() for cell in cells]
    if all(_NUMBER.fullmatch(cell.strip()) for cell in cells if cell.strip()):
        raise TraceError(f"{path}:{line_no}: missing header row - expected column names t,x,y[,z], "
                         f"got numbers {_cut(','.join(c.strip() for c in cells))!r} (add a header line)")
    missing = [name for name in ("t", "x", "y") if name not in names]
    if missing:
        raise TraceError(f"{path}:{line_no}: header lacks column(s) {', '.join(missing)} - need t,x,y[,z]; "
                         f"got {_cut(','.join(names))!r}")
    dims = ["x", "y", "z"] if "z" in names else ["x", "y"]
    for name in ["t", *dims]:
        if names.count(name) > 1:
            raise TraceError(f"{path}:{line_no}: header names column {name!r} twice")
    return names.index("t"), [names.index(name) for name in dims]


def read_trace_csv(path: str | os.PathLike[str]) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
    """(times in ns, int64 (n,); positions (n, d) float64 in the file's units; d = 2 or 3).

    Errors: unreadable file, missing header, non-numeric or non-finite cell, short row, fewer than
    two samples, timestamps that repeat or go backwards, or fall outside MCAP's uint64 ns.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError as exc:
        raise TraceError(f"{path}: no such file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise TraceError(f"{path}: cannot read the trace ({reason})") from exc
    times: list[int] = []
    rows: list[list[float]] = []
    t_col: int | None = None
    dim_cols: list[int] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        cells = line.split(",")
        if t_col is None:
            t_col, dim_cols = _columns(path, line_no, cells)
            width, named = max(t_col, *dim_cols) + 1, len(cells)
            continue
        if len(cells) < width:
            raise TraceError(f"{path}:{line_no}: row has {len(cells)} cells, the header needs {width}")
        if len(cells) > named and any(cell.strip() for cell in cells[named:]):  # else silently dropped
            raise TraceError(f"{path}:{line_no}: row has {len(cells)} cells, the header names {named} "
                             f"columns (a value under no column would be lost; name it in the header)")
        times.append(_cell_time(path, line_no, cells[t_col]))
        rows.append([_cell_float(path, line_no, cells[col], col) for col in dim_cols])
        if len(times) > 1 and times[-1] <= times[-2]:
            verb = "repeats" if times[-1] == times[-2] else "goes backwards"
            raise TraceError(f"{path}:{line_no}: timestamp {_cut(cells[t_col].strip())} {verb} - t must "
                             f"strictly increase")
    if t_col is None:
        raise TraceError(f"{path}: empty file - expected a header row t,x,y[,z] and samples")
    if len(times) < 2:
        raise TraceError(f"{path}: {len(times)} sample(s) - a trace needs at least 2")
    return np.array(times, dtype=np.int64), np.array(rows, dtype=np.float64), len(dim_cols)


def _cell_time(path: Path, line_no: int, cell: str) -> int:
    text = cell.strip()
    try:
        ns = parse_seconds_ns(text)
    except OverflowError:
        ns = MAX_TIME_NS + 1
    except (ValueError, ArithmeticError):
        raise TraceError(f"{path}:{line_no}: t = {_cut(text)!r} is not a finite decimal number of "
                         f"seconds") from None
    if not 0 <= ns <= MAX_TIME_NS:
        raise TraceError(f"{path}:{line_no}: t = {_cut(text)} s is outside 0 .. 9.2e9 s (shift the clock "
                         f"origin)")
    return ns


def _cell_float(path: Path, line_no: int, cell: str, col: int) -> float:
    text = cell.strip()
    try:
        value = _parse_float(text)
    except ValueError:
        if text.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise TraceError(f"{path}:{line_no}: column {col + 1} = {_cut(text)!r} is not finite") from None
        raise TraceError(f"{path}:{line_no}: column {col + 1} = {_cut(text)!r} is not a number") from None
    if not np.isfinite(value):
        raise TraceError(f"{path}:{line_no}: column {col + 1} = {_cut(text)!r} is not finite")
    return value
