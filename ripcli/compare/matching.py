r"""RIPs and segments paired between two behaviour models (``ripcli diff``).

Two RIPs can be the same point of a behaviour only when they have the same kind (eq. 1 pair or eq. 2
displacement), the same fiducial(s) and the same frame; among such RIPs the pairing is the
Hungarian assignment (``scipy.optimize.linear_sum_assignment``) minimising the summed offset
distances, one group at a time, so a model with two RIPs on one fiducial (the line's start and
end on the paper) pairs each with its nearest counterpart as a whole, not greedily. A pair RIP's
offset counts its lateral part and its K (times the offset scale of 1 m: K is a fraction of the
line between the fiducials). The temporal order is not imposed; a pairing that crosses it is
reported (``crossed``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ripcli.model import PAIR, BehaviourModel, ModelRip

__all__ = ["RipPairing", "match_model_rips", "match_segments", "offset_distance"]


def offset_distance(a: ModelRip, b: ModelRip) -> float:
    """m: how far two RIPs of one kind and fiducials are apart in their offsets (a pair: the lateral
    part, and the along-line K as a fraction of a metre)."""
    if a.kind == PAIR:
        lateral = float(np.linalg.norm(a.offset[1:] - b.offset[1:]))
        return float(np.hypot(lateral, (a.K or 0.0) - (b.K or 0.0)))
    return float(np.linalg.norm(a.offset - b.offset))


@dataclass(frozen=True)
class RipPairing:
    """RIPs paired between models A and B.

    pairs : tuple of (i, j)  RIP i of A with RIP j of B, in A's order
    removed : tuple of int   A's RIPs without a counterpart in B
    added : tuple of int     B's RIPs without a counterpart in A
    crossed : bool           the pairs are not in the same temporal order in both models
    """

    pairs: tuple[tuple[int, int], ...]
    removed: tuple[int, ...]
    added: tuple[int, ...]
    crossed: bool

    def partner(self, i: int | None) -> int | None:
        """B's RIP paired with A's RIP i (None for the trace's ends, -1 when i has none)."""
        if i is None:
            return None
        return next((j for a, j in self.pairs if a == i), -1)


def _group(rip: ModelRip) -> tuple:
    return (rip.kind, rip.fiducials, rip.frame)


def match_model_rips(a: BehaviourModel, b: BehaviourModel) -> RipPairing:
    """Pair the RIPs of ``a`` and ``b``: same kind, fiducials and frame, then the least summed offset
    distance (Hungarian assignment per group)."""
    pairs: list[tuple[int, int]] = []
    for key in sorted({_group(r) for r in a.rips} & {_group(r) for r in b.rips}, key=repr):
        left = [i for i, r in enumerate(a.rips) if _group(r) == key]
        right = [j for j, r in enumerate(b.rips) if _group(r) == key]
        cost = np.array([[offset_distance(a.rips[i], b.rips[j]) for j in right] for i in left])
        rows, cols = linear_sum_assignment(cost)
        pairs.extend((left[r], right[c]) for r, c in zip(rows, cols, strict=True))
    pairs.sort()
    paired_a, paired_b = {i for i, _ in pairs}, {j for _, j in pairs}
    order_b = [j for _, j in pairs]
    return RipPairing(pairs=tuple(pairs), removed=tuple(i for i in range(len(a.rips)) if i not in paired_a),
                      added=tuple(j for j in range(len(b.rips)) if j not in paired_b),
                      crossed=order_b != sorted(order_b))


def match_segments(a: BehaviourModel, b: BehaviourModel, pairing: RipPairing) -> list[tuple[int, int]]:
    """Segments (index in A, index in B) whose start and end anchors are paired RIPs (or the trace's
    start and end), in A's order."""
    found = []
    for s, segment in enumerate(a.segments):
        start, end = pairing.partner(segment.start_rip), pairing.partner(segment.end_rip)
        if start == -1 or end == -1:
            continue
        for t, other in enumerate(b.segments):
            if other.start_rip == start and other.end_rip == end:
                found.append((s, t))
                break
    return found
