"""Diagnosis: why a log departs from a model, in words (paper sections 2.1.1, 2.1.2, 4).

The paper says the model "can also be used in behaviour recognition"; a verdict alone does not say
what to fix, so each score carries reasons, worst first: steps out of order, RIPs missed (section
2.1.1: RIPs "must be reproduced faithfully"), segments off their mixture, segments of a very
different duration (section 2.1.2's timing).
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration, median_speed
from ripcli.core.rips import TRANSIT_QUORUM, TRANSIT_SHARE
from ripcli.model import BehaviourModel
from ripcli.recognise.matching import MATCH_CAP_SPREADS, RipMatch, demonstration_count, rip_tolerances
from ripcli.recognise.scoring import (
    LOG_DENSITY_FLOOR,
    STRETCH_WINDOW,
    Score,
    rip_orientation_errors,
    rip_orientation_tolerances,
)

MISSED_SPREADS = 2.5        # a RIP matched further than this many tolerances away is reported as missed: a new
#                             demonstration with RMS distance (the tolerance) lies beyond 2.5 of it with
#                             probability 3e-4 in 3-D, 2e-3 in 2-D (chi-square), and the tolerance is an upper bound
ORDER_SLACK = 0.25          # normalised time a RIP may drift before "reached late/early" is reported
DURATION_RATIO = 2.0        # a piece this many times longer or shorter than trained is reported
OFF_MODEL_FRACTION = 0.9    # a segment with this share of samples at the density floor is reported
MAX_ORDER_REASONS = 3       # order inversions listed (a reversed log has one per pair of RIPs)


def rip_name(model: BehaviourModel, r: int) -> str:
    """``RIP 1 (ink_cup)``: the index users see in ``ripcli inspect`` plus the fiducial(s)."""
    return f"RIP {r} ({model.rips[r].label})"


def segment_name(model: BehaviourModel, s: int) -> str:
    segment = model.segments[s]
    start = "trace start" if segment.start_rip is None else f"RIP {segment.start_rip}"
    end = "trace end" if segment.end_rip is None else f"RIP {segment.end_rip}"
    return f"segment {s} ({start} -> {end})"


def millimetres(metres: float) -> str:
    """``0.85 mm``, ``2.1 mm``, ``15 mm``: two significant figures below 10 mm, whole millimetres above."""
    mm = metres * 1000.0
    return f"{mm:.0f} mm" if mm >= 9.95 else f"{mm:.1f} mm" if mm >= 0.995 else f"{mm:.2f} mm"


def _by(model: BehaviourModel, r: int, distance: float, tolerance: float) -> str:
    """``by 2.1 mm = 3.0 tolerances of 0.70 mm (spread 0.19 mm over 3 demonstrations)``: mm first."""
    ratio = distance / tolerance
    count = f"{ratio:.1f}" if ratio < 9.95 else f"{ratio:.0f}"
    return (f"by {millimetres(distance)} = {count} tolerances of {millimetres(tolerance)} "
            f"(spread {millimetres(model.rips[r].spread)} over {demonstration_count(model)} demonstrations)")


def _chance_hint(model: BehaviourModel, r: int, demo: Demonstration) -> str:
    """For a missed RIP that few demonstrations found in transit (characterise.culling.chance_alignment, with the log's
    own median speed standing in for theirs): say it may be a coincidence of those demonstrations."""
    n_demos = None if model.calibration is None else len(model.calibration.training_scores)
    speed = model.rips[r].speed
    if n_demos is None or n_demos >= TRANSIT_QUORUM or speed is None:
        return ""
    typical = _median_speed(demo)
    if not (typical > 0 and speed >= TRANSIT_SHARE * typical):
        return ""
    return (f"; the model's {n_demos} demonstrations passed it in transit, where paths often meet by chance "
            f"(characterise --transit-quorum {TRANSIT_QUORUM} drops such RIPs)")


def diagnose(model: BehaviourModel, demo: Demonstration, approach: tuple[np.ndarray, FloatArray],
             matches: Sequence[RipMatch],
             off_model: FloatArray, durations: FloatArray) -> tuple[str, ...]:
    """Human reasons a log departs from the model, worst first.

    approach: (the sample, the distance) where the trace comes closest to each RIP ignoring order
    (the first such sample; ``ripcli.recognise.fast.match_blocks``).
    Order of severity: steps out of order (the root cause of the misses that follow: a RIP missed in
    the model's order that the trace passes at another time); missed RIPs, most tolerances first
    (``matching.rip_tolerance``: distances in mm and in the RIP's tolerance);
    segments mostly off their mixture; segments of a very different duration.
    """
    reasons: list[str] = []
    n_rips = len(model.rips)
    spreads = rip_tolerances(model)  # Python floats: a few numbers, many uses
    # Where the trace comes closest to each RIP ignoring order. A RIP missed in the model's order but
    # passed closely out of order says "wrong order", not "never went there".
    nearest, closest = (np.asarray(values).tolist() for values in approach)
    off_model, durations = np.asarray(off_model).tolist(), np.asarray(durations).tolist()
    hit = [m.spreads <= MISSED_SPREADS for m in matches]
    # Out of order: the matcher gave up on the RIP in order (beyond its cap) though the trace does pass it.
    out_of_order = {r for r in range(n_rips)
                    if matches[r].spreads > MATCH_CAP_SPREADS and closest[r] / spreads[r] <= MISSED_SPREADS}
    visit = {r: (matches[r].sample if hit[r] else int(nearest[r])) for r in range(n_rips)
             if hit[r] or r in out_of_order}
    inversions = [(a, b) for a in visit for b in visit
                  if a < b and visit[a] > visit[b] and (a in out_of_order or b in out_of_order)]
    for a, b in inversions[:MAX_ORDER_REASONS]:
        reasons.append(f"steps out of order: passes {rip_name(model, b)} at {demo.times[visit[b]]:.2f} s "
                       f"before {rip_name(model, a)} at {demo.times[visit[a]]:.2f} s")
    for m in sorted((m for m in matches if not hit[m.rip]), key=lambda m: -m.spreads):
        near = f"{millimetres(closest[m.rip])} at {demo.times[nearest[m.rip]]:.2f} s"
        if closest[m.rip] / spreads[m.rip] > MISSED_SPREADS:
            reasons.append(f"missed {rip_name(model, m.rip)} {_by(model, m.rip, closest[m.rip], spreads[m.rip])}, "
                           "the trace's closest approach" + _chance_hint(model, m.rip, demo))
        else:
            in_order = (f"missed {rip_name(model, m.rip)} in the model's order "
                        f"{_by(model, m.rip, m.distance, spreads[m.rip])}")
            reasons.append(f"{in_order}; passes within {near}, out of order" if m.rip in out_of_order
                           else f"{in_order}; closest approach {near}")
    reasons.extend(orientation_reasons(model, demo, matches, hit))
    for m in matches:
        expected = model.rips[m.rip].normalised_time
        if m.spreads <= MISSED_SPREADS and abs(m.normalised_time - expected) > ORDER_SLACK:
            reasons.append(f"reached {rip_name(model, m.rip)} at {m.normalised_time:.0%} of the log; "
                           f"the model expects {expected:.0%}")
    for fraction, s in sorted(zip(off_model, range(len(off_model)), strict=True), reverse=True):
        if fraction >= OFF_MODEL_FRACTION:
            reasons.append(f"{segment_name(model, s)}: {fraction:.0%} of its samples lie off the mixture "
                           f"(density below {np.exp(LOG_DENSITY_FLOOR):.0e})")
    for s, (segment, duration) in enumerate(zip(model.segments, durations, strict=True)):
        if not segment.duration_mean / DURATION_RATIO <= duration <= segment.duration_mean * DURATION_RATIO:
            reasons.append(f"{segment_name(model, s)} lasted {duration:.2f} s; trained "
                           f"{segment.duration_mean:.2f} ± {segment.duration_std:.2f} s")
    return tuple(reasons)


def orientation_reasons(model: BehaviourModel, demo: Demonstration, matches: Sequence[RipMatch],
                        hit: Sequence[bool]) -> list[str]:
    """For each RIP reached in position but with the tool turned beyond MISSED_SPREADS of its orientation
    tolerance (recognise.scoring.rip_orientation_errors), most tolerances first: ``wrong orientation at
    RIP 1 (cup [object frame]) by 98 degrees = 27 tolerances of 3.6 degrees (spread 2.1 degrees over 6
    demonstrations)``."""
    if demo.orientations is None or not any(rip.orientation is not None for rip in model.rips):
        return []
    errors = rip_orientation_errors(model, demo, [m.sample for m in matches])
    tolerances = rip_orientation_tolerances(model)
    found = []
    for r, (error, tolerance) in enumerate(zip(errors, tolerances, strict=True)):
        if error is not None and tolerance is not None and hit[r] and error / tolerance > MISSED_SPREADS:
            found.append((error / tolerance, r, error, tolerance))
    return [f"wrong orientation at {rip_name(model, r)} by {np.degrees(error):.0f} degrees = {ratio:.0f} "
            f"tolerances of {np.degrees(tolerance):.1f} degrees (spread {model.rips[r].orientation_spread:.1f} "
            f"degrees over {demonstration_count(model)} demonstrations)"
            for ratio, r, error, tolerance in sorted(found, reverse=True)]


_MEDIAN_SPEEDS: weakref.WeakKeyDictionary[Demonstration, float] = weakref.WeakKeyDictionary()


def _median_speed(demo: Demonstration) -> float:
    """core.demonstration.median_speed of a log, once per log (every model's diagnosis of it may ask)."""
    known = _MEDIAN_SPEEDS.get(demo)
    if known is None:
        known = _MEDIAN_SPEEDS[demo] = median_speed(demo)
    return known


def stretch_reason(model: BehaviourModel, score: Score, threshold: float) -> str:
    """The worst-stretch rule's reason (``decision.stretch_fails``), naming the segment and the log's
    time where its worst stretch begins: "worst stretch: segment 2 (RIP 1 (post) -> end) from 1.85 s
    for 0.5 s at -14.20 nats/sample, below its threshold -6.31"."""
    s = score.worst_segment
    assert s is not None and score.segment_stretch_times is not None
    start = float(score.segment_stretch_times[s])
    span = min(STRETCH_WINDOW, float(score.segment_durations[s]))
    return (f"worst stretch: {segment_name(model, s)} from {start:.2f} s for {span:.2g} s at "
            f"{score.worst_stretch:.2f} nats/sample, below its threshold {threshold:.2f}")
