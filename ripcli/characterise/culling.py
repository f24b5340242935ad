r"""Culling of RIPs for temporal consistency (section 2.1.2).

Stage module: numpy only. Candidates from
ripcli.characterise.rip_search are kept in order of the paper's metric; a weaker candidate that contradicts
the order of a kept one, or duplicates it (the same moment), is dropped with its reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ripcli.characterise.rip_search import DEFAULT_WINDOW, OBJECT_FRAME_TIE, SAME_PLACE_SPREADS, RelationalInterestPoint
from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.core.frames import OBJECT
from ripcli.core.rips import DISPLACEMENT, STOP_SHARE, TRANSIT_QUORUM, TRANSIT_SHARE
from ripcli.errors import DataError


@dataclass(frozen=True, eq=False)
class RipVerdict:
    """What culling decided about one candidate: kept, or why not ("contradicts order of candidate
    #3", "duplicate of candidate #0 (same moment via fiducial ink_cup)"); #n is the n-th candidate
    (from 0), the # column of ``characterise --report``."""

    rip: RelationalInterestPoint
    kept: bool
    reason: str


@dataclass(frozen=True, eq=False)
class CullResult:
    """kept : the surviving RIPs in temporal order (the same order in every demonstration)
    verdicts : one per candidate, in the candidates' order"""

    kept: tuple[RelationalInterestPoint, ...]
    verdicts: tuple[RipVerdict, ...]


def same_moment(a: RelationalInterestPoint, b: RelationalInterestPoint,
                window: float = DEFAULT_WINDOW, radius: float = math.inf) -> bool:
    """True when, in every demonstration, the two RIPs are one visit: their times within ``window``
    (normalised time), or one RIP's time within the other's span (widened by ``window``) -- a long
    dwell, where each template may pick different samples of it -- unless the RIP inside the span
    stops (:func:`stops`) farther than ``radius`` (m) from the other. A span is the run of tuples a RIP
    represents, so along a path every demonstration shares it can cover a whole movement; a stop at
    another place within it is a milestone of its own (an insertion at the end of a shared descent,
    a grasp below a hover), a point passed in motion is not (positions or speeds unknown: times only).
    A span found by the tool's orientation (``orientation_spread`` set on either RIP) is one hold of an
    orientation the demonstrations agree on: a RIP whose span overlaps it (widened by ``window``) in
    every demonstration is the same visit, stop or not (the position RIP is preferred and carries the
    orientation; a pour's jug faces the cup from the end of the carry through the tilt, docs/design.md
    "Orientation-only RIPs")."""
    def inside(t: FloatArray, spans: FloatArray) -> NDArray[np.bool_]:
        return (spans[:, 0] - window <= t) & (t <= spans[:, 1] + window)

    close = np.abs(a.normalised_times - b.normalised_times) <= window
    apart = np.zeros(len(close), dtype=bool) if a.positions is None or b.positions is None \
        else np.linalg.norm(a.positions - b.positions, axis=1) > radius
    if a.orientation_spread is not None or b.orientation_spread is not None:  # a hold: spans overlap
        overlap = (a.normalised_spans[:, 0] - window <= b.normalised_spans[:, 1]) & \
                  (b.normalised_spans[:, 0] - window <= a.normalised_spans[:, 1])
        return bool(np.all(close | overlap))
    a_in_b = inside(a.normalised_times, b.normalised_spans) & ~(apart & stops(a))
    b_in_a = inside(b.normalised_times, a.normalised_spans) & ~(apart & stops(b))
    return bool(np.all(close | a_in_b | b_in_a))


def stops(rip: RelationalInterestPoint) -> bool:
    """The manipulator all but rests at this RIP: slower than STOP_SHARE of each demonstration's
    median speed there, on average over the demonstrations (False when the speeds are unknown)."""
    return rip.mean_relative_speed is not None and rip.mean_relative_speed < STOP_SHARE


def in_transit(rip: RelationalInterestPoint) -> bool:
    """The manipulator passes this RIP at TRANSIT_SHARE or more of each demonstration's median speed, on
    average over the demonstrations: a point on its way, not a place it slows down for (False when the
    speeds are unknown)."""
    return rip.mean_relative_speed is not None and rip.mean_relative_speed >= TRANSIT_SHARE


def chance_alignment(rip: RelationalInterestPoint, quorum: int = TRANSIT_QUORUM) -> bool:
    """True for a RIP passed in transit (:func:`in_transit`) by fewer than ``quorum`` demonstrations.

    Where the manipulator moves, each demonstration's sample can slide along its path, so the tuple
    search has one free time per demonstration to bring the paths together; at a stop it has none.
    Three paths through one region pass within a few mm of one another somewhere often enough that
    such a "milestone" is a coincidence more often than a via point: of 24 synthesised line-drawing
    sets of 3 demonstrations, 9 kept one, relative to the paper or the cup in mid-transit (1.2-4.9x
    the median speed, spreads 0.7-2.5 mm); new correct drawings missed it by 25-53 mm and 15 of 144
    were rejected (0 without it). A real via point looks the same to so few demonstrations: a
    3-demonstration task through a point 10 cm above an obstacle lost it when such RIPs were dropped
    (reproductions in new scenes 27 mm from it at the median, up to 110 mm; 1.6 mm kept), and LASA
    shapes from 3 demonstrations reproduced worse without them (median Frechet 4.47 vs 4.12 mm). So culling
    drops them only when asked (``cull_rips(transit_quorum=...)``, ``characterise --transit-quorum``)
    and characterise warns (docs/design.md, Culling)."""
    return rip.n_demos < quorum and in_transit(rip)



def moved_fiducials(demos: Sequence[Demonstration], kept: Sequence[RelationalInterestPoint],
                    radius: float) -> dict[str, tuple[list[int], float]]:
    """Fiducials some kept RIP is relative to that had moved farther than ``radius`` (m) from where they
    started by the RIP's sample in some demonstration: name -> (those RIPs' indices in ``kept``, the
    largest move, m). A scene gives one position per fiducial (where it stands before the behaviour),
    so reproduction places such a RIP relative to that, not to where a carried object would be."""
    moved: dict[str, tuple[list[int], float]] = {}
    for r, rip in enumerate(kept):
        for name in rip.fiducials:
            shift = max(float(np.linalg.norm(demo.fiducial_at(name, demo.times[[i]])[0] - demo.fiducials[name].initial))
                        for demo, i in zip(demos, rip.sample_indices, strict=True))
            if shift > radius:
                indices, largest = moved.get(name, ([], 0.0))
                moved[name] = ([*indices, r], max(largest, shift))
    return moved


def same_place_radius(threshold: float) -> float:
    """m: how far apart two samples of one dwell may lie, SAME_PLACE_SPREADS x sqrt(tau) (eq. 5's
    tolerance as a distance: every RIP's demonstrations agree to within it)."""
    return SAME_PLACE_SPREADS * math.sqrt(threshold)


def contradicts(a: RelationalInterestPoint, b: RelationalInterestPoint) -> bool:
    """True when a and b are not in one strict order in every demonstration (an equal sample counts)."""
    step = np.sign(a.sample_indices - b.sample_indices)
    return bool(np.any(step == 0) or (np.any(step > 0) and np.any(step < 0)))


def _template(rip: RelationalInterestPoint) -> tuple[str, tuple[str, ...], str, bool]:
    return rip.kind, rip.fiducials, rip.frame, rip.orientation_spread is not None  # orientation: its own template


def _via(rip: RelationalInterestPoint) -> str:
    if rip.orientation_spread is not None:
        return f"the tool's orientation relative to {rip.fiducials[0]}"
    if rip.kind == DISPLACEMENT:
        return f"fiducial {rip.fiducials[0]}" + (" in its own frame" if rip.frame == OBJECT else "")
    return f"fiducials {rip.fiducials[0]}, {rip.fiducials[1]}"


def _chance_reason(rip: RelationalInterestPoint, quorum: int) -> str:
    return (f"passed in transit ({rip.mean_relative_speed:.1f}x the median speed) by only {rip.n_demos} "
            f"demonstrations: likely a chance alignment ({quorum} or more keep it)")


def _spread_key(rip: RelationalInterestPoint) -> float:
    return rip.spread * (1.0 + OBJECT_FRAME_TIE) if rip.frame == OBJECT else rip.spread


def cull_rips(rips: Sequence[RelationalInterestPoint], *, window: float = DEFAULT_WINDOW,
              radius: float = math.inf, transit_quorum: int = 0) -> CullResult:
    """Temporal consistency (section 2.1.2).

    0. (Departure, on request.) With ``transit_quorum`` > 0 (``characterise --transit-quorum``; the
       default 0 is the paper's culling), a candidate passed in transit by fewer demonstrations is
       dropped as a likely chance alignment (:func:`chance_alignment`) before the steps below, so it
       absorbs nothing.
    1. Duplicates: candidates in preference order (displacement before pair, then lower spread, then
       lower time variance, then input order); each one that is the same moment (``same_moment``,
       ``radius`` m: :func:`same_place_radius`) as
       an earlier-preferred survivor of another template is a duplicate of it. (One template's RIPs
       are distinct visits or pieces by construction; if they overlap, step 2 decides.) A
       fiducial's object-frame and world-frame candidates for one moment are two templates, so the
       one the demonstrations agree on better (lower spread; ties, within OBJECT_FRAME_TIE, to
       the world frame) is kept and the other reported as its duplicate.
    2. Order: the survivors in ascending time variance (the paper's metric, ties by preference); each
       is accepted unless it ``contradicts`` one already accepted.

    Candidates found by the tool's orientation (``orientation_spread`` set; characterise.orientation.
    extract_orientation_rips) come after every position candidate in both steps: they only add RIPs,
    and never take a position candidate's place, so the position RIPs are the paper's whatever the
    orientations say (docs/design.md "Orientation-only RIPs").
    """
    rips = list(rips)
    if len({rip.n_demos for rip in rips}) > 1:
        raise DataError("cull_rips - every RIP must span the same demonstrations - got differing counts.")
    preference = sorted(range(len(rips)), key=lambda i: (rips[i].orientation_spread is not None,
                                                         rips[i].kind != DISPLACEMENT, _spread_key(rips[i]),
                                                         rips[i].time_variance, i))
    reasons = {i: _chance_reason(rips[i], transit_quorum) for i in preference
               if chance_alignment(rips[i], transit_quorum)}
    leaders: list[int] = []
    for i in (i for i in preference if i not in reasons):  # one template's RIPs are distinct by construction
        twin = next((j for j in leaders if _template(rips[j]) != _template(rips[i])
                     and same_moment(rips[i], rips[j], window, radius)), None)
        if twin is None:
            leaders.append(i)
        else:
            reasons[i] = f"duplicate of candidate #{twin} (same moment via {_via(rips[twin])})"
    rank = {i: r for r, i in enumerate(preference)}
    accepted: list[int] = []
    for i in sorted(leaders, key=lambda i: (rips[i].orientation_spread is not None, rips[i].time_variance, rank[i])):
        rival = next((j for j in accepted if contradicts(rips[i], rips[j])), None)
        if rival is None:
            accepted.append(i)
            reasons[i] = "kept"
        else:
            reasons[i] = f"contradicts order of candidate #{rival}"
    kept = sorted(accepted, key=lambda i: int(rips[i].sample_indices[0]))
    verdicts = tuple(RipVerdict(rip, reasons[i] == "kept", reasons[i]) for i, rip in enumerate(rips))
    return CullResult(kept=tuple(rips[i] for i in kept), verdicts=verdicts)

