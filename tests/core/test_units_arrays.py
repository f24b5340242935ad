"""ripcli.core.units and ripcli.core.arrays against references that do not use them (exact fractions,
numpy's own flags): the boundaries mutation testing found unguarded (bench/mutation.py)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ripcli.core.arrays import frozen_array
from ripcli.core.units import MAX_NS, NS_PER_S, fits_int64_ns, sample_count

INT64_MAX = int(np.iinfo(np.int64).max)


def test_int64_bound_is_numpys() -> None:
    assert MAX_NS == INT64_MAX
    assert NS_PER_S == 10**9


@pytest.mark.parametrize(("seconds", "nanos", "fits"), [
    (0, 0, True), (-1, 0, False), (0, -1, False), (1, 0, True),
    (0, NS_PER_S - 1, True), (0, NS_PER_S, False), (5, NS_PER_S + 3, False),
    (INT64_MAX // NS_PER_S, INT64_MAX % NS_PER_S, True),          # exactly int64's largest value
    (INT64_MAX // NS_PER_S, INT64_MAX % NS_PER_S + 1, False),     # one ns past it
    (INT64_MAX // NS_PER_S + 1, 0, False),
])
def test_fits_int64_ns_at_its_boundaries(seconds: int, nanos: int, fits: bool) -> None:
    assert fits_int64_ns(seconds, nanos) is fits


def test_fits_int64_ns_defaults_to_whole_seconds() -> None:
    assert fits_int64_ns(INT64_MAX // NS_PER_S) is True
    assert fits_int64_ns(INT64_MAX // NS_PER_S + 1) is False


def brute_force_count(duration: str | Fraction, rate: int) -> int:
    """Samples k / rate <= duration, counted one by one in exact decimal arithmetic."""
    limit = Fraction(duration)
    return sum(1 for k in range(int(limit * rate) + 3) if Fraction(k, rate) <= limit)


@pytest.mark.parametrize(("duration", "rate"), [
    ("0", 100), ("1", 100), ("0.29", 100), ("0.3", 10), ("0.999", 1000), ("2.5", 4), ("0.01", 1000),
    ("3.7", 7),
])
def test_sample_count_is_the_exact_decimal_count(duration: str, rate: int) -> None:
    assert sample_count(float(duration), float(rate)) == brute_force_count(duration, rate)


@given(st.integers(0, 5000), st.sampled_from([1, 10, 100, 250, 1000]))
def test_sample_count_keeps_a_whole_number_of_periods(periods: int, rate: int) -> None:
    assert sample_count(periods / rate, float(rate)) == periods + 1 == brute_force_count(Fraction(periods, rate), rate)


def test_frozen_array_is_a_read_only_float64_copy() -> None:
    source = np.array([[1, 2], [3, 4]], dtype=np.int64)
    array = frozen_array(source, ndim=2, name="positions")
    assert array.dtype == np.float64
    assert array.flags.writeable is False
    with pytest.raises(ValueError, match="read-only"):
        array[0, 0] = 9.0
    source[0, 0] = 7
    assert array[0, 0] == 1.0  # a copy: the caller's array changes nothing
    floats = np.array([0.5, 1.5])
    copied = frozen_array(floats, ndim=1, name="times")
    assert not np.shares_memory(copied, floats)
    assert floats.flags.writeable  # the input is not frozen in place


def test_frozen_array_names_the_field_and_the_shape() -> None:
    with pytest.raises(ValueError) as caught:
        frozen_array([[1.0, 2.0]], ndim=1, name="times")
    assert str(caught.value) == "`times` must have 1 dimension(s), got shape (1, 2)."
