"""CSV traces: exact ns timestamps, exact floats, and one-line errors naming file and line."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ripcli.errors import RipcliWarning, TraceError
from ripcli.io.csv_trace import parse_seconds_ns, read_csv_trace, read_trace_csv


def write(tmp_path: Path, text: str, name: str = "trace.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_reads_3d_with_extra_columns_and_whitespace(tmp_path: Path) -> None:
    path = write(tmp_path, " t , force, x , y , z\n"
                           "1700000000.000000001, 9, 0.1, -0.2, 0.3\n\n"
                           "1700000000.5 ,9,1e-3,2,  3 \n")
    times, positions, d = read_trace_csv(path)
    assert d == 3
    assert times.dtype == np.int64
    assert times.tolist() == [1_700_000_000_000_000_001, 1_700_000_000_500_000_000]
    assert positions.tolist() == [[0.1, -0.2, 0.3], [0.001, 2.0, 3.0]]


@pytest.mark.parametrize("header", ['"t", "x", "y"', "# t,x,y", "#t;x;y", '"t",  "x",   "y"'])
def test_reads_spaced_quoted_and_numpy_savetxt_headers(tmp_path: Path, header: str) -> None:
    """Spaces after a delimiter before a quoted name, and numpy.savetxt's '# ' before the names."""
    delimiter = ";" if ";" in header else ","
    path = write(tmp_path, f"{header}\n0{delimiter}1{delimiter}2\n0.5{delimiter}3{delimiter}4\n")
    times, positions, d = read_trace_csv(path)
    assert d == 2 and times.tolist() == [0, 500_000_000] and positions.tolist() == [[1.0, 2.0], [3.0, 4.0]]


def test_reads_2d_in_any_column_order_with_bom(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_bytes("\ufeffy,t,x\n2,0,1\n4,0.25,3\n".encode())
    times, positions, d = read_trace_csv(path)
    assert d == 2 and times.tolist() == [0, 250_000_000]
    assert positions.tolist() == [[1.0, 2.0], [3.0, 4.0]]


@pytest.mark.parametrize(("text", "ns"), [
    ("0", 0), ("1", 10**9), ("0.000000001", 1), ("12.3456789012", 12_345_678_901),
    ("0.0000000005", 0), ("0.0000000015", 2), ("1e-9", 1), ("1.5E3", 1_500_000_000_000),
    ("9223372036.854775807", 2**63 - 1), ("+2.", 2 * 10**9), (".5", 500_000_000),
])
def test_seconds_parse_exactly_to_ns(text: str, ns: int) -> None:
    assert parse_seconds_ns(text) == ns


@given(st.integers(0, 2**62), st.integers(0, 9))
def test_ns_decimal_round_trip(ns: int, extra_zeros: int) -> None:
    sec, frac = divmod(ns, 10**9)
    assert parse_seconds_ns(f"{sec}.{frac:09d}" + "0" * extra_zeros) == ns


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=6, max_size=6))
def test_positions_are_bit_exact(tmp_path_factory: pytest.TempPathFactory, values: list[float]) -> None:
    path = tmp_path_factory.mktemp("csv") / "t.csv"
    path.write_text("t,x,y,z\n" + f"0,{values[0]!r},{values[1]!r},{values[2]!r}\n"
                    f"1,{values[3]!r},{values[4]!r},{values[5]!r}\n")
    _, positions, _ = read_trace_csv(path)
    assert positions.ravel().view(np.uint64).tolist() == np.array(values).view(np.uint64).tolist()


@pytest.mark.parametrize(("text", "message"), [
    ("", "empty file"),
    ("\n\n", "empty file"),
    ("0,1,2\n1,2,3\n", ":1: missing header row"),
    ("t,x\n0,1\n1,2\n", ":1: header lacks column(s) y"),
    ("time,x,y\n0,1,2\n", "lacks column(s) t"),
    ("t,x,y,x\n0,1,2,3\n", "names column 'x' twice"),
    ("t,x,y\n0,1,2\n", "1 sample(s)"),
    ("t,x,y\n", "0 sample(s)"),
    ("t,x,y\n0,1,2\n1,abc,2\n", ":3: column 2 = 'abc' is not a number"),
    ("t,x,y\n0,1,2\n1,1_0,2\n", ":3: column 2 = '1_0' is not a number"),
    ("t,x,y\n0,1,2\n1,2,nan\n", ":3: column 3 = 'nan' is not finite"),
    ("t,x,y\n0,1,2\n1,-inf,2\n", ":3: column 2 = '-inf' is not finite"),
    ("t,x,y\n0,1,2\n1,1e999,2\n", ":3: column 2 = '1e999' is not finite"),
    ("t,x,y\n0,1,2\nnan,1,2\n", ":3: t = 'nan' is not a finite decimal"),
    ("t,x,y\n0,1,2\n,1,2\n", ":3: t = ''"),
    ("t,x,y\n0,1,2\n1,2\n", ":3: row has 2 cells, the header needs 3"),
    ("t,x,y\n0,1,2\n1,2,3,4\n", ":3: row has 4 cells, the header names 3 columns"),
    ("t,x,y\n1,1,2\n1.0,2,2\n", ":3: timestamp 1.0 repeats"),
    ("t,x,y\n1,1,2\n2,2,2\n1.5,2,2\n", ":4: timestamp 1.5 goes backwards"),
    ("t,x,y\n-1e10,1,2\n1,2,2\n", ":2: t = -1e10 s is outside"),
    ("t,x,y\n-9e9,1,2\n9e9,2,2\n", ":3: t = 9e9 s is more than 9.2e9 s after the first sample"),
    ('t,x,y\n0,1,2\n"1,2\n', ":3: a quote opened on this line is never closed"),
    ("t,x,y\n1e10,1,2\n2e10,2,2\n", ":2: t = 1e10 s is outside"),
])
def test_errors_name_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(TraceError) as info:
        read_trace_csv(path)
    assert str(info.value).startswith(str(path))
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(TraceError, match="no such file"):
        read_trace_csv(tmp_path / "missing.csv")
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\xff\xfe\x00junk")
    with pytest.raises(TraceError, match="not UTF-8"):
        read_trace_csv(binary)


def test_negative_times_shift_the_clock_origin_with_a_warning(tmp_path: Path) -> None:
    path = write(tmp_path, "t,x,y\n-1.5,0,0\n-0.000000001,1,1\n2,2,2\n")
    with pytest.warns(RipcliWarning, match=r"t starts at -1.5 s, before 0; the clock origin is moved"):
        trace = read_csv_trace(path)
    assert trace.origin_ns == -1_500_000_000
    assert trace.times_ns.tolist() == [0, 1_499_999_999, 3_500_000_000]  # exact: Decimal, then integers


def test_relative_times_from_zero_need_no_shift(tmp_path: Path) -> None:
    trace = read_csv_trace(write(tmp_path, "t,x,y\n0,0,0\n0.5,1,1\n"))
    assert trace.origin_ns == 0 and trace.times_ns.tolist() == [0, 500_000_000]


@pytest.mark.parametrize("quoting", [csv.QUOTE_ALL, csv.QUOTE_NONNUMERIC, csv.QUOTE_MINIMAL])
@pytest.mark.parametrize("delimiter", [",", ";", "\t"])
def test_stdlib_csv_dialects_quoting_and_delimiters(tmp_path: Path, quoting: int, delimiter: str) -> None:
    """Files written by the csv module itself, in any quoting and delimiter, read back exactly."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, quoting=quoting, delimiter=delimiter)
    writer.writerow(["t", "x", "y", "note, with comma"])
    rows = [("1700000000.123456789", 0.1, -2.5e-7, 'say "hi"'), ("1700000000.2", 1 / 3, 2.0, "")]
    for t, x, y, note in rows:
        writer.writerow([t, repr(x), repr(y), note])
    path = write(tmp_path, buffer.getvalue())
    trace = read_csv_trace(path)
    assert trace.times_ns.tolist() == [1_700_000_000_123_456_789, 1_700_000_000_200_000_000]
    assert trace.positions.tolist() == [[0.1, -2.5e-7], [1 / 3, 2.0]]
