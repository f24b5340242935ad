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


# epoch-scale times (issue 28, goal 5): the fast path parses the t cells' digits itself; every way of
# writing a decimal number of seconds must give parse_seconds_ns's ns, bit for bit

def _render(value: Decimal, kind: str, places: int, plus: bool) -> str:
    """``value`` s written as a program would: fixed with ``places`` decimals (Python's format rounds
    half to even), an exponent with ``places`` mantissa decimals (``e+9`` as Decimal writes it, ``E+09``
    as C's printf), or the shortest str."""
    if kind == "fixed":
        text = f"{value:.{places}f}"
    elif kind == "exponent":
        text = f"{value:.{places}e}"
    elif kind == "printf":
        mantissa, exponent = f"{value:.{places}E}".split("E")
        text = f"{mantissa}E{exponent[0]}{int(exponent[1:]):02d}"
    else:
        text = str(value)
    return "+" + text if plus and not text.startswith("-") else text


_epochs = st.one_of(st.integers(1_600_000_000, 1_800_000_000), st.integers(0, 9_000_000_000),
                    st.integers(-4_000_000_000, 0), st.integers(-100, 100))


@settings(max_examples=200, deadline=None)
@given(epoch=_epochs, fractions=st.lists(st.integers(0, 10**13 - 1), min_size=2, max_size=40, unique=True),
       digits=st.integers(0, 13), kind=st.sampled_from(["fixed", "exponent", "printf", "str"]),
       extra=st.integers(0, 4), mixed=st.booleans(), plus=st.booleans(),
       ties=st.lists(st.integers(0, 10**9 - 1), max_size=4), spaces=st.booleans())
def test_epoch_times_read_as_row_by_row(tmp_path_factory, epoch, fractions, digits, kind, extra, mixed, plus,
                                        ties, spaces) -> None:
    """Epoch seconds (and |t| up to 9e9 s, negative ones) with 0-17 decimals, signs, exponents (1.7e+9,
    E+09), half-ns ties (x.yyyyyyyyy5: exactly half, and just past it), one format for the whole file
    (the fixed-point columns) or one per cell: the fast path's ns are the row-by-row reader's."""
    values = {Decimal(epoch) + Decimal(f % 10**digits) / 10**digits for f in fractions}
    values |= {Decimal(epoch) + Decimal(f"0.{tie:09d}5") for tie in ties}          # exactly half a ns
    values |= {Decimal(epoch) + Decimal(f"0.{tie:09d}5001") for tie in ties[:2]}   # just past half
    decimals = max(digits, 10 if ties else 0, 13 if ties[:2] else 0) + extra
    rng = np.random.default_rng(len(values))
    lines = ["t,x,y"]
    for k, value in enumerate(sorted(values)):
        cell_kind = ["fixed", "exponent", "str", kind][int(rng.integers(4))] if mixed else kind
        places = max(decimals + (len(str(abs(int(value)))) - 1 if cell_kind in ("exponent", "printf") else 0), 0)
        cell = _render(value, cell_kind, places, plus)
        lines.append(f"{' ' + cell + ' ' if spaces and k % 3 == 0 else cell},{k},{-k}")
    path = tmp_path_factory.mktemp("epoch") / "trace.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    _same(path)


@pytest.mark.parametrize("cells", [
    ["1700000000.000", "1700000000.001", "1700000000.002"],                 # the benchmark's format
    ["1700000000.0000000005", "1700000000.0000000015", "1700000000.0000000025"],  # ties: 0, 2, 2 -> repeats
    ["1700000000.0000000015", "1700000000.0000000025", "1700000000.0000000035"],  # ties: 2, 2: a repeat
    ["1.700000000000000000e+09", "1.700000000001000000e+09", "1.700000000002000000e+09"],  # savetxt's %.18e
    ["1.7e9", "1.7000000001E9", "+1.7000000002e+9"],
    ["-1.5", "-.5", "0.25"],                                                 # negative: the origin moves
    ["9223372036.854775806", "9223372036.854775807", "9223372036.8547758075"],  # int64's end
    ["0", "1e-3", "12345678.9e-5"],
    ["8999999999.999999999", "9000000000.000000000", "9000000000.000000001"],  # the fixed path's edge
    ["-9000000000", "0", "1"],                                               # span past int64 from origin
    ["1700000000.12345678901234567", "1700000000.123456789012345679", "1700000001"],  # long cells
    ["1700000000.0\x00", "1700000000.1", "1700000000.2"],                   # a NUL after a number
    ["1700000000.1234567885000000001", "1700000000.1234567895000000001", "1700000001"],  # 29 digits:
    ["1700000000.12345678850000000010", "1700000000.5", "1700000000.6"],   # Decimal's 28 round twice
    ["1.700000000123456717e+09", "1.700000000124456717e+09", "1.700000000125456717e+09"],  # %.18e
    ["1700000000.1", "1700000000.2 ", "\t1700000000.3"],                     # whitespace
    ["1700000000.1", "1700000000.2", "1_700000000.3"],                       # not a number
    ["1700000000.1", "1700000000.2", "1e12"],                                # past MAX_EXPONENT
])
def test_epoch_cells_read_as_row_by_row(tmp_path: Path, cells: list[str]) -> None:
    path = tmp_path / "trace.csv"
    path.write_text("t,x,y\n" + "".join(f"{c},{k},{k}\n" for k, c in enumerate(cells)), encoding="utf-8")
    _same(path)


def test_epoch_seconds_take_the_fast_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The benchmark's file (epoch seconds, 3 places) and numpy.savetxt's %.18e are read by the fast path
    (the row-by-row reader is not called) to the exact ns: 1.7e9 s is past float64's ns (2^-22 s apart)."""
    from ripcli.io import csv_trace

    def row_by_row(*args, **kwargs):
        raise AssertionError("read row by row")

    n = 3000
    fixed = tmp_path / "fixed.csv"
    fixed.write_text("t,x,y,z\n" + "".join(f"{1_700_000_000 + k // 1000}.{k % 1000:03d},{k},0.5,-1\n"
                                            for k in range(n)))
    saved = tmp_path / "saved.csv"
    saved.write_text("t,x,y\n" + "".join(f"{Decimal(1_700_000_000) + Decimal(k) / 1000 + Decimal('1e-9'):.18e},"
                                         f"{k},{k}\n" for k in range(n)))
    expected = {fixed: [1_700_000_000_000_000_000 + 1_000_000 * k for k in range(n)],
                saved: [1_700_000_000_000_000_001 + 1_000_000 * k for k in range(n)]}
    reference = {path: read_csv_trace(path, plain=False).times_ns.tolist() for path in expected}
    monkeypatch.setattr(csv_trace, "_parse", row_by_row)
    for path, times in expected.items():
        trace = read_csv_trace(path)
        assert trace.times_ns.tolist() == times == reference[path]
        assert trace.positions[:, 0].tolist() == list(range(n))
