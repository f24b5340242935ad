"""Units and sampling rules every stage and reader shares: one home each.

Core module: no imports beyond the standard library. Times are float seconds in the core and integer
nanoseconds at the MCAP boundary; a log time must fit numpy's int64 (MCAP stores uint64).
"""

from __future__ import annotations

import math

NS_PER_S = 1_000_000_000
MAX_NS = 2**63 - 1  # int64 ns: MCAP's uint64 log times, within numpy's int64


def fits_int64_ns(seconds: int, nanos: int = 0) -> bool:
    """True when ``seconds`` s + ``nanos`` ns, both non-negative, is a representable int64 ns time."""
    return seconds >= 0 and 0 <= nanos < NS_PER_S and seconds * NS_PER_S + nanos <= MAX_NS


def sample_count(duration: float, rate: float) -> int:
    """Samples at ``rate`` Hz from 0 to ``duration`` s inclusive: floor(duration rate) + 1, with 1e-9 of
    slack so that a duration that is a whole number of periods in decimal keeps its last sample."""
    return int(math.floor(duration * rate + 1e-9)) + 1
