"""Timing verdicts outside the noise: the one rule every timing section uses.

A timing goal is measured over at least :data:`MIN_REPEATS` interleaved repeats (every method timed
once per repeat, in turn, so a shared machine's drifting load hits them alike); the figure is the
median over the repeats, shown with its min and max; and the verdict is

* ``True`` ("met") when the whole min-max range is on the right side of the bar,
* ``False`` ("not met") when the whole range is on the wrong side,
* :data:`NOISE` ("within noise") when the range straddles the bar: run-to-run spread alone could
  turn the verdict, so the report does not claim it either way,
* ``None`` (no verdict) when fewer than :data:`MIN_REPEATS` repeats were made (quick runs).

A ratio between two methods is taken repeat by repeat (:func:`paired_ratio`), so the load of one
repeat divides out. No run is designated for the report: the verdict is on every repeat.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

MIN_REPEATS = 5
NOISE = "within noise"

Verdict = bool | str | None


@dataclass(frozen=True)
class Spread:
    """Repeated measurements of one quantity: the median decides, min and max show the noise."""

    values: tuple[float, ...]

    @classmethod
    def of(cls, values: Iterable[float]) -> Spread:
        values = tuple(float(v) for v in values)
        if not values:
            raise ValueError("a spread needs at least one value")
        return cls(values)

    @property
    def median(self) -> float:
        return float(statistics.median(self.values))

    @property
    def min(self) -> float:
        return min(self.values)

    @property
    def max(self) -> float:
        return max(self.values)

    @property
    def n(self) -> int:
        return len(self.values)

    def scaled(self, factor: float) -> Spread:
        return Spread(tuple(v * factor for v in self.values))

    def text(self, spec: str = ".2f") -> str:
        """``median [min, max]`` in the given format (the report's one way to show a timing)."""
        return f"{self.median:{spec}} [{self.min:{spec}}, {self.max:{spec}}]"

    def as_dict(self) -> dict[str, Any]:
        return {"median": self.median, "min": self.min, "max": self.max, "n": self.n}


def interleaved(calls: dict[str, Callable[[], Any]], repeats: int,
                clock: Callable[[], float] = time.process_time) -> tuple[dict[str, Spread], dict[str, Any]]:
    """Seconds (by ``clock``) of every call over ``repeats`` rounds, each round calling each in turn;
    and the last value of each call."""
    seconds: dict[str, list[float]] = {name: [] for name in calls}
    last: dict[str, Any] = {}
    for _ in range(repeats):
        for name, call in calls.items():
            started = clock()
            last[name] = call()
            seconds[name].append(clock() - started)
    return {name: Spread.of(values) for name, values in seconds.items()}, last


def paired_ratio(numerator: Spread | Sequence[float], denominator: Spread | Sequence[float]) -> Spread:
    """The ratio repeat by repeat (both measured in the same interleaved rounds)."""
    a = numerator.values if isinstance(numerator, Spread) else tuple(numerator)
    b = denominator.values if isinstance(denominator, Spread) else tuple(denominator)
    if len(a) != len(b):
        raise ValueError(f"paired ratio of {len(a)} and {len(b)} repeats")
    return Spread.of(x / y for x, y in zip(a, b, strict=True))


def at_most(spread: Spread, bar: float) -> Verdict:
    """The goal ``value <= bar``: met, not met, within noise, or no verdict (too few repeats)."""
    if spread.n < MIN_REPEATS:
        return None
    if spread.max <= bar:
        return True
    if spread.min > bar:
        return False
    return NOISE


def at_least(spread: Spread, bar: float) -> Verdict:
    """The goal ``value >= bar`` (the mirror of :func:`at_most`)."""
    if spread.n < MIN_REPEATS:
        return None
    if spread.min >= bar:
        return True
    if spread.max < bar:
        return False
    return NOISE


def both(*verdicts: Verdict) -> Verdict:
    """A goal of several clauses: not met if any clause is not met; else no verdict if any clause has
    none; else within noise if any clause is; else met."""
    verdicts = tuple(None if v is None else v if v == NOISE else bool(v) for v in verdicts)
    if any(v is False for v in verdicts):
        return False
    if any(v is None for v in verdicts):
        return None
    if any(v == NOISE for v in verdicts):
        return NOISE
    return True


def word(verdict: Verdict) -> str:
    """The report's word for a verdict (True, False, numpy's bools, None or NOISE)."""
    if verdict is None:
        return "see below"
    if isinstance(verdict, str):
        if verdict != NOISE:
            raise ValueError(f"a verdict is True, False, None or {NOISE!r}, got {verdict!r}")
        return NOISE
    return "met" if bool(verdict) else "not met"


def claim(spread: Spread, bar: float, *, at: str = "<=", spec: str = ".2f", unit: str = "") -> str:
    """The goal's figure as the report shows it: median [min, max] over n repeats, against the bar."""
    return f"median {spread.text(spec)}{unit} over {spread.n} repeats, bar {at} {bar:{spec}}{unit}"
