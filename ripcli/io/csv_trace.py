"""Read a stylus trace from CSV: a header row naming t, x, y[, z], then one sample per row.

Boundary module. Rows are split by the stdlib ``csv`` module: quoted cells and headers
(``QUOTE_ALL``, ``"t","x","y"``), and the delimiter of the header row (comma, semicolon or tab:
the one that splits it into t, x, y; a leading ``#``, as numpy.savetxt writes it, is dropped).
``t`` is in seconds on any clock and is parsed as a decimal string into integer nanoseconds, so no
float rounding touches a timestamp; positions go through ``float()``, which is exact for the
shortest repr of a float64. Times before 0 (a relative clock that starts negative) are taken by
moving the clock origin to the first sample, with a warning; the shift is kept
(``CsvTrace.origin_ns``) so the log's metadata can say where 0 was. Columns other than t, x, y, z
are ignored, but a value beyond the header's columns is an error; the tool's orientation comes from
columns ``qx, qy, qz, qw`` (a unit quaternion, the scalar last, as ROS and scipy write it) or
``rx, ry, rz`` (a rotation vector: axis times angle in radians, as Universal Robots' TCP pose and
OpenCV's rvec write it), 3-D traces only; a zero, non-finite or non-unit quaternion is an error naming
its line (``ripcli.io.quaternions``, | |q| - 1 | <= 0.005), and a header naming only some of a set's
columns, or both sets, is an error; whitespace around cells (also
before a quoted one, or after it, as Python's csv reads ``"t" ,"x"``) is ignored; blank lines are
skipped; a quote that is never closed is an error naming the line it opened on. Every error is a TraceError naming the
file and the line.

Most files are plain (no quote, every row the header's width, finite numbers): those are parsed by
numpy.loadtxt in one call after the header, the t cells kept as bytes and turned into exact ns by the
same decimal rule (:func:`_parse_plain`, tested bit for bit against the row-by-row reader); any other
file, and every error, goes row by row as follows.
A file is streamed: one pass in 1 MiB blocks checks it is UTF-8, counts its line breaks (a bound on
its rows, so the arrays are allocated once) and finds the header row; a second parses it row by row,
a block of rows at a time into those float64 and int64 arrays. Memory does not grow with Python
objects per row (stdin is read whole, as it must be, within MAX_STDIN_BYTES).
"""

from __future__ import annotations

import codecs
import csv
import io
import math
import os
import re
import warnings
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ripcli.core.units import MAX_NS, NS_PER_S
from ripcli.errors import RipcliWarning, TraceError
from ripcli.io.files import MAX_STDIN_BYTES, read_errors, read_stdin_bounded
from ripcli.io.quaternions import UNIT_TOLERANCE, checked_orientations

# one way to match each number: "[0-9]+\.?[0-9]*" would backtrack quadratically on a long bad cell
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NS = Decimal(NS_PER_S)
DELIMITERS = ",;\t"


MAX_EXPONENT = 12  # decimal exponent of the seconds; 1e12 s is far past int64 ns, and 1e999990 s
                  # would otherwise be expanded into a million-digit integer (half a minute a cell)


@dataclass(frozen=True, eq=False)
class CsvTrace:
    """A CSV trace (boundary value).

    times_ns : ndarray (n,) int64    ns from the clock origin, >= 0, strictly increasing
    positions : ndarray (n, d)       the file's units, d = n_dims
    n_dims : 2 or 3
    origin_ns : the file's t (ns) that became 0; 0 unless the file's times went below 0
    orientations : ndarray (n, 4) x, y, z, w, unit, or None   the tool's orientation (qx..qw or rx..rz)
    """

    times_ns: NDArray[np.int64]
    positions: NDArray[np.float64]
    n_dims: int
    origin_ns: int = 0
    orientations: NDArray[np.float64] | None = None


QUATERNION_COLUMNS = ("qx", "qy", "qz", "qw")
ROTATION_VECTOR_COLUMNS = ("rx", "ry", "rz")


def parse_seconds_ns(text: str) -> int:
    """A decimal number of seconds -> integer ns, rounding half to even below 1 ns.

    ValueError if it is not a decimal number; OverflowError if it is 1e12 s or more in size.
    """
    if not _NUMBER.fullmatch(text):
        raise ValueError(text)
    seconds = Decimal(text)
    if seconds and seconds.adjusted() >= MAX_EXPONENT:
        raise OverflowError(text)
    return int((seconds * _NS).to_integral_value(rounding=ROUND_HALF_EVEN))


def _cut(text: str, limit: int = 60) -> str:
    """Enough of a cell or a row for an error message to stay one short line."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _columns(path: Path, line_no: int, cells: list[str]) -> tuple[int, list[int], list[int]]:
    """Indices of t, of x, y[, z] and of the orientation's columns (qx..qw, rx..rz or none) in the header."""
    names = [cell.strip().lower() for cell in cells]
    if names:
        names[0] = _uncommented(names[0]).strip()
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
    return names.index("t"), [names.index(name) for name in dims], _orientation_columns(path, line_no, names, dims)


def _orientation_columns(path: Path, line_no: int, names: list[str], dims: list[str]) -> list[int]:
    """Indices of qx, qy, qz, qw or of rx, ry, rz; [] when the header names neither set."""
    found = []
    for columns in (QUATERNION_COLUMNS, ROTATION_VECTOR_COLUMNS):
        present = [name for name in columns if name in names]
        if present and len(present) < len(columns):
            missing = ", ".join(name for name in columns if name not in names)
            raise TraceError(f"{path}:{line_no}: header names {', '.join(present)} but not {missing} - an "
                             f"orientation needs all of {','.join(columns)}")
        for name in present:
            if names.count(name) > 1:
                raise TraceError(f"{path}:{line_no}: header names column {name!r} twice")
        if present:
            found.append(columns)
    if len(found) > 1:
        raise TraceError(f"{path}:{line_no}: header names both a quaternion (qx,qy,qz,qw) and a rotation vector "
                         f"(rx,ry,rz) - keep one orientation")
    if found and "z" not in dims:
        raise TraceError(f"{path}:{line_no}: header names an orientation ({','.join(found[0])}) but no z - a "
                         f"tool orientation needs a 3-D trace")
    return [names.index(name) for name in found[0]] if found else []


def _uncommented(header: str) -> str:
    """A header without the "#" numpy.savetxt writes before it ("# t,x,y")."""
    return header.lstrip().lstrip("#")


class _Dialect(csv.excel):
    """The excel dialect, skipping the spaces after a delimiter (so ``"t", "x", "y"`` is three quoted
    cells) and, as Python's csv does, taking what follows a closing quote into the cell (``"t" ,"x"``
    is t and x once stripped). A quote never closed would make one cell of the rest of the file:
    read_csv_trace refuses any cell that holds a line break, naming the line where it opened."""

    skipinitialspace = True


def _dialect(text: str) -> type[csv.Dialect]:
    """The delimiter among , ; tab whose split of the header row names t, x and y (else comma).

    Tried in that order rather than guessed by csv.Sniffer, which a quoted cell holding another
    delimiter misleads.
    """
    header = _uncommented(next((line for line in text.splitlines() if line.strip()), ""))
    for delimiter in DELIMITERS:
        dialect = type("TraceDialect", (_Dialect,), {"delimiter": delimiter})
        try:
            names = {cell.strip().lower() for cell in next(csv.reader([header], dialect), [])}
        except csv.Error:
            continue
        if {"t", "x", "y"} <= names:
            return dialect
    return _Dialect


def read_text(path: Path) -> str:
    """The file as text (UTF-8, a BOM dropped); ``-`` is stdin. TraceError if it cannot be read."""
    try:
        with read_errors(path, TraceError, expected="a trace", action="read the trace"):
            data = _stdin() if str(path) == "-" else path.read_bytes()
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TraceError(f"{path}: cannot read the trace (not UTF-8 text)") from exc


def _stdin() -> bytes:
    data = read_stdin_bounded(MAX_STDIN_BYTES)
    if data is None:
        raise TraceError(f"-: stdin holds more than {MAX_STDIN_BYTES} bytes - not a trace")
    return data


READ_BLOCK = 1 << 20  # bytes a read of the file asks for
ROW_BLOCK = 4096      # rows parsed into Python values before they are stored in the arrays (~1 MB)


def _scan_file(path: Path) -> tuple[int, str]:
    """(line breaks in the file, its text up to the end of the first non-blank line); TraceError if it
    cannot be read or is not UTF-8 -- before any row is parsed, as when the file was read whole."""
    decoder = codecs.getincrementaldecoder("utf-8-sig")()
    breaks, head, found = 0, [], False
    try:
        with read_errors(path, TraceError, expected="a trace", action="read the trace"), path.open("rb") as handle:
            for block in iter(lambda: handle.read(READ_BLOCK), b""):
                breaks += block.count(b"\n") + block.count(b"\r")
                text = decoder.decode(block)
                if not found:
                    head.append(text)
                    found = _has_header("".join(head))
            decoder.decode(b"", final=True)
    except UnicodeDecodeError as exc:
        raise TraceError(f"{path}: cannot read the trace (not UTF-8 text)") from exc
    return breaks, "".join(head)


def _has_header(text: str) -> bool:
    """True once ``text`` holds a complete non-blank line (the header row ``_dialect`` reads)."""
    lines = text.splitlines()
    return any(line.strip() for line in lines[:-1])


def read_csv_trace(path: str | os.PathLike[str], *, text: str | None = None, plain: bool = True) -> CsvTrace:
    """The trace in ``path`` (or in ``text``, which ``path`` then names: stdin).

    Errors: unreadable file, missing header, non-numeric or non-finite cell, short row, fewer than
    two samples, timestamps that repeat or go backwards, or span more than int64 ns.

    ``plain`` (default): a file of plain rows is parsed by numpy.loadtxt a block at a time
    (:func:`_parse_plain`), anything else row by row; False: always row by row (the reference the fast
    path is tested against: both give the same arrays, bit for bit).
    """
    path = Path(path)
    if text is None and str(path) == "-":
        text = read_text(path)
    if text is not None:
        text = text[1:] if text.startswith("\ufeff") else text
        trace = _parse_plain(path, io.StringIO(text, newline="")) if plain else None
        return trace or _parse(path, io.StringIO(text, newline=""), text.count("\n") + text.count("\r"), text)
    if plain:
        with read_errors(path, TraceError, expected="a trace", action="read the trace"), \
                path.open(encoding="utf-8-sig", newline="") as handle:
            trace = _parse_plain(path, handle)
        if trace is not None:
            return trace
    breaks, head = _scan_file(path)
    with read_errors(path, TraceError, expected="a trace", action="read the trace"), \
            path.open(encoding="utf-8-sig", newline="") as handle:
        return _parse(path, handle, breaks, head)


T_WIDTH = 32  # bytes of a t cell on the fast path (numpy.savetxt's %.18e: 24); one this long may be cut
DECIMAL_DIGITS = 28  # the decimal context's precision: parse_seconds_ns's product is exact up to it
TIME_BLOCK = 1 << 16  # t cells parsed at a time (bounds the string temporaries)


def _parse_plain(path: Path, lines: io.TextIOBase) -> CsvTrace | None:
    """The fast path for the common file: no quote, every row exactly the header's cells, every cell a
    finite number, t strictly increasing, unit quaternions. numpy.loadtxt parses the rows after the
    header in one call: positions as float64 (correctly rounded, as float() is), the t cells as bytes,
    which :func:`_plain_times` turns into exact ns by the decimal rule of :func:`parse_seconds_ns`. None
    for any other file (not UTF-8 either), which :func:`_parse` then reads row by row and, if it is
    wrong, names the line and the fault."""
    line_no, header = 0, ""
    try:
        while not header.strip():
            header = lines.readline()
            line_no += 1
            if not header:
                return None
        if '"' in header:
            return None
        delimiter = _dialect(header).delimiter
        cells = header.rstrip("\r\n").split(delimiter)
        t_col, dim_cols, turn_cols = _columns(path, line_no, cells)
        if _holds_nul(path, lines):  # numpy's bytes drop a trailing NUL the row-by-row reader refuses
            return None
        layout = np.dtype([(f"c{i}", f"S{T_WIDTH}" if i == t_col else np.float64) for i in range(len(cells))])
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # numpy warns when no row follows the header: not plain
            rows = np.loadtxt(lines, delimiter=delimiter, comments=None, ndmin=1, dtype=layout)
    except (TraceError, ValueError, Warning):  # a bad header, a cell, a row's width, UnicodeDecodeError
        return None
    if len(rows) < 2:
        return None
    values = np.column_stack([rows[f"c{col}"] for col in (*dim_cols, *turn_cols)])
    if not np.all(np.isfinite(values)):
        return None
    times = _plain_times(rows[f"c{t_col}"])
    del rows
    if times is None:
        return None
    return _plain_trace(path, times, values, len(dim_cols), len(turn_cols))


def _holds_nul(path: Path, lines: io.TextIOBase) -> bool:
    """True if the file (or stdin's text) has a NUL character anywhere (one pass in 1 MiB blocks)."""
    if isinstance(lines, io.StringIO):
        return "\x00" in lines.getvalue()
    with path.open("rb") as raw:
        return any(b"\x00" in block for block in iter(lambda: raw.read(1 << 20), b""))


def _plain_times(cells: NDArray[np.bytes_]) -> NDArray[np.int64] | None:
    """The t cells (bytes, as numpy.loadtxt keeps them) -> int64 ns, each equal to
    ``parse_seconds_ns(cell.strip())``; None where the row-by-row reader must decide (a cell that is no
    decimal number, is past +-9.2e9 s, or may have been cut at T_WIDTH). :func:`_decimal_ns` parses the
    usual cells a block at a time; any cell it cannot prove goes through parse_seconds_ns itself."""
    times = np.empty(len(cells), dtype=np.int64)
    for start in range(0, len(cells), TIME_BLOCK):
        block = np.ascontiguousarray(cells[start:start + TIME_BLOCK])
        if np.any(np.strings.str_len(block) >= T_WIDTH):
            return None
        ns = _fixed_point_ns(block)
        if ns is not None:
            times[start:start + len(block)] = ns
            continue
        ns, proven = _decimal_ns(np.strings.strip(block))
        for i in np.flatnonzero(~proven):
            raw = bytes(block[i])
            if not raw.isascii():
                return None
            try:
                ns[i] = parse_seconds_ns(raw.decode("ascii").strip())
            except (ValueError, ArithmeticError):  # not a number, or 1e12 s or more
                return None
            if not -MAX_NS <= int(ns[i]) <= MAX_NS:
                return None
        times[start:start + len(block)] = ns
    return times


def _fixed_point_ns(cells: NDArray[np.bytes_]) -> NDArray[np.int64] | None:
    """The ns of cells a fixed format wrote (``%.3f``: every cell the same length, digits and one point
    in the same column, < 9e9 s), column by column; None for any other block (:func:`_decimal_ns`).
    The same decimal rule: digits down to the ns exactly, the next digit and any later non-zero one
    round half to even."""
    width = int(np.strings.str_len(cells[:1])[0])
    if not 0 < width < cells.itemsize:
        return None
    matrix = cells.view(np.uint8).reshape(len(cells), cells.itemsize)
    head = bytes(cells[0])
    point = head.find(b".")
    point = width if point < 0 else point
    if point > 10 or np.any(matrix[:, width] != 0) or (point < width and np.any(matrix[:, point] != ord("."))):
        return None
    digits = [j for j in range(width) if j != point]
    if not 0 < len(digits) <= DECIMAL_DIGITS or (point == 10 and np.any(matrix[:, 0] > ord("8"))):  # >= 9e9 s
        return None
    values = matrix[:, digits] - np.uint8(ord("0"))  # a byte below '0' wraps past 9
    if np.any(values > 9):
        return None
    ns = np.zeros(len(cells), dtype=np.int64)
    up = np.zeros(len(cells), dtype=bool)
    for k, j in enumerate(digits):
        power = (point - 1 - j if j < point else point - j) + 9
        if power >= 0:
            ns += values[:, k].astype(np.int64) * np.int64(10 ** power)
        elif power == -1:
            first = values[:, k]
            later = np.any(values[:, k + 1:] != 0, axis=1)
            up = (first > 5) | ((first == 5) & (later | (ns % 2 == 1)))
    return ns + up


def _decimal_ns(cells: NDArray[np.bytes_]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """(ns, proven) for cells of fewer than T_WIDTH bytes, whitespace stripped: where ``proven``, ns is
    exactly ``parse_seconds_ns(cell)``. Proven: ``[+-]digits[.digits][(e|E)[+-]digits]`` (>= 1 mantissa
    digit, <= 4 exponent digits, <= 28 significant digits, so that the row-by-row reader's Decimal
    product, 28 digits, is exact too), |t| < 9.2e9 s. The rule is the decimal one: the digits are
    shifted by the exponent + 9 places (no arithmetic on them), the integer ns are the digits before the
    point, and the rest rounds them half to even (the first digit after the point, then any later
    non-zero digit)."""
    negative = np.strings.startswith(cells, b"-")
    body = np.strings.slice(cells, (negative | np.strings.startswith(cells, b"+")).astype(np.intp), None)
    mantissa, marker, exponent = np.strings.partition(np.strings.lower(body), b"e")
    exp_negative = np.strings.startswith(exponent, b"-")
    exp_digits = np.strings.slice(exponent, (exp_negative | np.strings.startswith(exponent, b"+")).astype(np.intp),
                                  None)
    has_exp = np.strings.str_len(marker) > 0
    exp_ok = ~has_exp | (np.strings.isdigit(exp_digits) & (np.strings.str_len(exp_digits) <= 4))
    shift = np.where(has_exp & exp_ok, exp_digits, b"0").astype(np.int64)
    shift = np.where(exp_negative, -shift, shift)
    head, _, fraction = np.strings.partition(mantissa, b".")
    head_len, fraction_len = np.strings.str_len(head), np.strings.str_len(fraction)
    proven = (exp_ok & (head_len + fraction_len > 0) & ((head_len == 0) | np.strings.isdigit(head))
              & ((fraction_len == 0) | np.strings.isdigit(fraction)))
    digits = np.strings.add(head, fraction)
    significant = np.strings.lstrip(digits, b"0")
    n_digits = np.strings.str_len(significant)
    point = head_len + shift + 9 - (np.strings.str_len(digits) - n_digits)  # digits before the ns point
    point = np.where(proven & (n_digits > 0), point, 0)
    proven &= (point <= 19) & (n_digits <= DECIMAL_DIGITS)  # past int64 ns; a product Decimal rounds
    point = np.where(proven, point, 0)
    whole = np.strings.ljust(np.strings.slice(significant, 0, np.maximum(point, 0)), np.maximum(point, 0), b"0")
    ns = np.where(point > 0, whole, b"0").astype(np.uint64)
    rest = np.strings.slice(significant, np.maximum(point, 0), None)
    first = np.strings.slice(rest, 0, 1).astype("S1").view(np.uint8).astype(np.int64) - ord("0")
    first = np.where((point < 0) | (first < 0), 0, first)  # below the first dropped place: a 0 there
    later = np.where(point < 0, n_digits > 0,
                     np.strings.str_len(np.strings.rstrip(np.strings.slice(rest, 1, None), b"0")) > 0)
    up = (first > 5) | ((first == 5) & (later | (ns % 2 == 1)))
    proven &= ns < np.uint64(MAX_NS)
    magnitude = np.where(proven, ns + up, 0).astype(np.int64)
    return np.where(negative, -magnitude, magnitude), proven


def _plain_trace(path: Path, times: NDArray[np.int64], values: NDArray[np.float64], n_dims: int,
                 n_turns: int) -> CsvTrace | None:
    """The trace of plain rows (exact ns; position, orientation columns), or None where the row-by-row
    reader must decide: times that do not increase or span more than int64 ns, a non-unit quaternion."""
    if np.any(np.diff(times) <= 0):
        return None
    turns = None
    if n_turns:
        turns = values[:, n_dims:]
        if n_turns == 4 and np.any(np.abs(np.linalg.norm(turns, axis=1) - 1.0) > UNIT_TOLERANCE):
            return None
        turns = _quaternions(np.ascontiguousarray(turns))
    origin = min(int(times[0]), 0)
    if origin < 0:
        if int(times[-1]) - origin > MAX_NS:
            return None
        warnings.warn(f"{path}: t starts at {_seconds(origin)} s, before 0; the clock origin is moved "
                      f"to the first sample (the log keeps the shift as clock_origin_ns)",
                      RipcliWarning, stacklevel=4)
        times -= np.int64(origin)
    return CsvTrace(times, values[:, :n_dims], n_dims, origin, turns)


def _parse(path: Path, lines: io.TextIOBase, breaks: int, head: str) -> CsvTrace:
    """The rows of ``lines`` (at most ``breaks + 1`` of them), the dialect found from ``head``."""
    capacity = breaks + 1  # np.empty: the pages past the last row are never touched, so never resident
    times = np.empty(capacity, dtype=np.int64)
    positions: NDArray[np.float64] | None = None
    block_times: list[int] = []
    block_rows: list[list[float]] = []
    count, last = 0, None
    t_col: int | None = None
    dim_cols: list[int] = []
    turn_cols: list[int] = []
    turns: NDArray[np.float64] | None = None
    block_turns: list[list[float]] = []
    reader = csv.reader(lines, _dialect(head))
    line_no = 0
    previous = ""
    row_start = 1  # the line the next row starts on: where an unclosed quote opened
    try:
        for cells in reader:
            line_no, opened, row_start = reader.line_num, row_start, reader.line_num + 1
            if any("\n" in cell or "\r" in cell for cell in cells):
                raise TraceError(f"{path}:{opened}: a quote opened on this line is never closed (its cell runs "
                                 f"on to line {line_no}); close it, or drop it")
            if not cells or not any(cell.strip() for cell in cells):
                continue
            if t_col is None:
                t_col, dim_cols, turn_cols = _columns(path, line_no, cells)
                width, named = max(t_col, *dim_cols, *turn_cols) + 1, len(cells)
                positions = np.empty((capacity, len(dim_cols)), dtype=np.float64)
                if turn_cols:
                    turns = np.empty((capacity, len(turn_cols)), dtype=np.float64)
                continue
            if len(cells) < width:
                raise TraceError(f"{path}:{line_no}: row has {len(cells)} cells, the header needs {width}")
            if len(cells) > named and any(cell.strip() for cell in cells[named:]):  # else silently dropped
                raise TraceError(f"{path}:{line_no}: row has {len(cells)} cells, the header names {named} "
                                 f"columns (a value under no column would be lost; name it in the header)")
            t = _cell_time(path, line_no, cells[t_col])
            block_rows.append([_cell_float(path, line_no, cells[col], col) for col in dim_cols])
            if turn_cols:  # only for a trace with an orientation: position-only rows pay nothing
                turn = [_cell_float(path, line_no, cells[col], col) for col in turn_cols]
                if len(turn) == 4 and not abs(math.sqrt(sum(v * v for v in turn)) - 1.0) <= UNIT_TOLERANCE:
                    where = f"{path}:{line_no}"
                    checked_orientations(np.array([turn]), lambda _, at=where: at, TraceError)
                block_turns.append(turn)
            if last is not None and t <= last:
                verb = "repeats" if t == last else "goes backwards"
                raise TraceError(f"{path}:{line_no}: timestamp {_cut(cells[t_col].strip())} {verb} - t must "
                                 f"strictly increase")
            if last is None:
                first = t
            block_times.append(t)
            last = t
            previous = cells[t_col]
            if len(block_times) == ROW_BLOCK:
                _store_turns(turns, count, block_turns)
                count = _store(times, positions, count, block_times, block_rows)
    except csv.Error as exc:
        raise TraceError(f"{path}:{reader.line_num}: not a CSV row ({str(exc)[:80]})") from exc
    if t_col is None:
        raise TraceError(f"{path}: empty file - expected a header row t,x,y[,z] and samples")
    _store_turns(turns, count, block_turns)
    count = _store(times, positions, count, block_times, block_rows)
    if count < 2:
        raise TraceError(f"{path}: {count} sample(s) - a trace needs at least 2")
    origin = min(first, 0)
    if origin < 0:
        if last - origin > MAX_NS:
            raise TraceError(f"{path}:{line_no}: t = {_cut(previous.strip())} s is more than 9.2e9 s after the "
                             f"first sample - the trace does not fit int64 ns")
        warnings.warn(f"{path}: t starts at {_seconds(origin)} s, before 0; the clock origin is moved "
                      f"to the first sample (the log keeps the shift as clock_origin_ns)",
                      RipcliWarning, stacklevel=3)
    times_ns = times[:count]
    if origin:
        times_ns -= np.int64(origin)
    return CsvTrace(times_ns, positions[:count], len(dim_cols), origin,
                    None if turns is None else _quaternions(turns[:count]))


def _store_turns(turns: NDArray[np.float64] | None, count: int, block: list[list[float]]) -> None:
    if turns is not None and block:
        turns[count:count + len(block)] = block
    block.clear()


def _quaternions(turns: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions (n, 4) x, y, z, w from the rows read: checked quaternions as they are (unit to
    rounding) or normalised, rotation vectors through scipy's Rotation (any finite one is a rotation)."""
    if turns.shape[1] == 4:
        return checked_orientations(turns, lambda i: f"row {i + 1}", TraceError)  # each row checked already
    from scipy.spatial.transform import Rotation  # deferred: position-only traces never need it

    return Rotation.from_rotvec(turns).as_quat()


def _store(times: NDArray[np.int64], positions: NDArray[np.float64], count: int, block_times: list[int],
           block_rows: list[list[float]]) -> int:
    """Move a block of parsed rows into the arrays (and empty the block); the new row count."""
    end = count + len(block_times)
    if block_times:
        times[count:end] = block_times
        positions[count:end] = block_rows
    block_times.clear()
    block_rows.clear()
    return end


def _seconds(ns: int) -> str:
    sign = "-" if ns < 0 else ""
    sec, frac = divmod(abs(ns), NS_PER_S)
    return f"{sign}{sec}.{frac:09d}".rstrip("0").rstrip(".")


def read_trace_csv(path: str | os.PathLike[str]) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
    """(times in ns, int64 (n,); positions (n, d) float64 in the file's units; d = 2 or 3)."""
    trace = read_csv_trace(path)
    return trace.times_ns, trace.positions, trace.n_dims


def _cell_time(path: Path, line_no: int, cell: str) -> int:
    text = cell.strip()
    try:
        ns = parse_seconds_ns(text)
    except OverflowError:
        ns = MAX_NS + 1
    except (ValueError, ArithmeticError):
        raise TraceError(f"{path}:{line_no}: t = {_cut(text)!r} is not a finite decimal number of "
                         f"seconds") from None
    if not -MAX_NS <= ns <= MAX_NS:
        raise TraceError(f"{path}:{line_no}: t = {_cut(text)} s is outside -9.2e9 .. 9.2e9 s (shift the clock "
                         f"origin)")
    return ns


def _cell_float(path: Path, line_no: int, cell: str, col: int) -> float:
    text = cell.strip()
    if not _NUMBER.fullmatch(text):
        if text.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise TraceError(f"{path}:{line_no}: column {col + 1} = {_cut(text)!r} is not finite") from None
        raise TraceError(f"{path}:{line_no}: column {col + 1} = {_cut(text)!r} is not a number") from None
    value = float(text)
    if value in (np.inf, -np.inf):
        raise TraceError(f"{path}:{line_no}: column {col + 1} = {_cut(text)!r} is not finite")
    return value
