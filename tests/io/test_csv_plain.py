"""The CSV reader's fast path (numpy.loadtxt over plain rows) against the row-by-row reader: the same
arrays bit for bit, the same errors and warnings, on plain files and on every way a file is not plain."""

from __future__ import annotations

import warnings
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ripcli.errors import TraceError
from ripcli.io.csv_trace import read_csv_trace


def _read(path: Path, plain: bool):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            trace = read_csv_trace(path, plain=plain)
        except TraceError as exc:
            return ("error", str(exc)), [str(w.message) for w in caught]
    turns = None if trace.orientations is None else trace.orientations.tobytes()
    return (trace.times_ns.tobytes(), trace.positions.tobytes(), trace.positions.shape, trace.n_dims,
            trace.origin_ns, turns), [str(w.message) for w in caught]


def _same(path: Path) -> None:
    assert _read(path, plain=True) == _read(path, plain=False)


# decimals as people and programs write them: fixed, many digits, exponents, signs
_cells = st.one_of(
    st.floats(-1e6, 1e6, allow_nan=False).map(repr),
    st.decimals(-1000, 1000, places=12, allow_nan=False, allow_infinity=False).map(str),
    st.integers(-10**6, 10**6).map(str),
    st.floats(1e-300, 1e300).map(lambda v: f"{v:.6e}"),
)


@settings(max_examples=120, deadline=None)
@given(steps=st.lists(st.decimals(Decimal("0.000000001"), Decimal("2.5"), places=11), min_size=2, max_size=30),
       start=st.decimals(Decimal("-50"), Decimal("50000"), places=10),
       cells=st.lists(st.tuples(_cells, _cells, _cells), min_size=30, max_size=30),
       delimiter=st.sampled_from([",", ";", "\t"]), crlf=st.booleans(), extra=st.booleans(),
       spaces=st.booleans())
def test_plain_files_read_as_row_by_row(tmp_path_factory, steps, start, cells, delimiter, crlf, extra, spaces):
    """Times in decimal seconds (10-11 places: some need rounding to the ns, some lie far past the fast
    path's exact range and go row by row) give the same ns; positions the same floats."""
    t = start
    lines = [delimiter.join(["t", "force", "x", "y", "z"] if extra else ["t", "x", "y", "z"])]
    for step, (x, y, z) in zip(steps, cells[:len(steps)], strict=True):
        t += step
        row = [str(t), "9", x, y, z] if extra else [str(t), x, y, z]
        lines.append(delimiter.join(f" {c} " if spaces else c for c in row))
    text = ("\r\n" if crlf else "\n").join(lines) + "\n"
    path = tmp_path_factory.mktemp("plain") / "trace.csv"
    path.write_text(text, encoding="utf-8", newline="")
    _same(path)


HALF_NS = "t,x,y\n0.0000000015,0,0\n0.0000000045,1,1\n0.5000000005,2,2\n"


@pytest.mark.parametrize("text", [
    "t,x,y\n0,0,0\n0.001,1,1\n",                          # plain
    "t,x,y\n-0.5,0,0\n0.25,1,1\n",                        # negative start: the origin moved, a warning
    HALF_NS,                                              # half ns: rounded half to even
    "t,x,y\n0,0,0\n2050.0000000005,1,1\n",                 # half ns where float(t) * 1e9 is past it
    "t,x,y\n1700000000.000000001,0,0\n1700000000.5,1,1\n",  # epoch seconds: the decimal parse
    't,x,y\n"0",0,0\n0.1,1,1\n',                          # a quoted cell
    "t,x,y\n0,0,0\n0.1,1\n",                              # a short row
    "t,x,y\n0,0,0\n0.1,1,1,5\n",                          # a value under no column
    "t,x,y\n0,0,0\n0.1,1,1,\n",                           # an empty cell past the columns
    "t,x,y\n0,0,0\n0,1,1\n",                              # a repeated time
    "t,x,y\n0,0,0\n0.1,nan,1\n",                          # not finite
    "t,x,y\n0,0,0\n0.1,abc,1\n",                          # not a number
    "t,x,y\n0,0,0\n   \n0.1,1,1\n",                       # a line of spaces
    "t,x,y\n0,0,0\n,,\n0.1,1,1\n",                        # a line of empty cells
    "t,x,y\n0,0,0\n\n\n0.1,1,1\n\n",                      # blank lines
    "t,x,y\n0,0,0\r0.1,1,1\r",                            # old Mac line ends
    "t,x,y\n0,0,0\n",                                     # one sample
    "t,x,y\n",                                            # no sample
    "0,0,0\n0.1,1,1\n",                                   # no header
    "# t,x,y\n0,0,0\n0.1,1,1\n",                          # numpy.savetxt's header
    "t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n0.1,1,1,1,0,0,0.6,0.8\n",  # a quaternion
    "t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n0.1,1,1,1,0,0,0.6,0.9\n",  # not unit
    "t,x,y,z,rx,ry,rz\n0,0,0,0,0,0,0\n0.1,1,1,1,0,0,1.5\n",          # a rotation vector
])
def test_every_kind_of_file_reads_as_row_by_row(tmp_path: Path, text: str) -> None:
    path = tmp_path / "trace.csv"
    path.write_text(text, encoding="utf-8", newline="")
    _same(path)


def test_half_ns_rounds_to_even(tmp_path: Path) -> None:
    """1.5, 4.5 and 500000000.5 ns: half to even, as the decimal parse does (not float's nearest)."""
    path = tmp_path / "trace.csv"
    path.write_text(HALF_NS, encoding="utf-8")
    assert read_csv_trace(path).times_ns.tolist() == [2, 4, 500_000_000]


def test_not_utf8_is_named(tmp_path: Path) -> None:
    path = tmp_path / "trace.csv"
    path.write_bytes(b"t,x,y\n0,0,0\n0.1,\xff,1\n")
    with pytest.raises(TraceError, match="not UTF-8"):
        read_csv_trace(path)
    np.testing.assert_equal(path.read_bytes(), b"t,x,y\n0,0,0\n0.1,\xff,1\n")
