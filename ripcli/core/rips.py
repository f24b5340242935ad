"""The RIP templates (eq. 1-3) as geometry, and the speed rule at a RIP.

Core module: numpy only. What a model needs to place a RIP in a scene (section 2.2.1) and what
culling and recognition share about how the manipulator passes a RIP; the search for RIPs and their
culling are ripcli.characterise's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.demonstration import Demonstration
from ripcli.core.frames import (
    FRAMES,
    OBJECT,
    UP,
    WORLD,
    from_object_frame,
    is_unit_vector,
    roll_reference,
    rotation_matrix,
    rotation_onto_x,
)

DISPLACEMENT = "displacement"  # eq. 2-3: x_rip = x_fid,j + x_a
PAIR = "pair"                  # eq. 1: x_rip = (x_ref1 - x_ref2)(1 + K) + x_ref2
KINDS = (DISPLACEMENT, PAIR)

STOP_SHARE = 0.25              # a RIP the manipulator passes slower than this share of its median speed stops
TRANSIT_SHARE = 1.0            # ... and one it passes at least at its median speed is on its way somewhere
DIRECTION_BLOCK = 16_384      # samples at a time in pair_reference (its working memory's bound)
TRANSIT_QUORUM = 4             # demonstrations a RIP passed in transit needs to be told from a chance alignment


def check_pair_reference(kind: str, offset: FloatArray, reference: object) -> FloatArray | None:
    """The roll reference as a read-only unit 3-vector (None stays None); ValueError unless it belongs
    to a 3-D pair RIP and has unit length."""
    if reference is None:
        return None
    if kind != PAIR or len(offset) != 3:
        raise ValueError("only a 3-D pair RIP has a roll reference.")
    vector = frozen_array(reference, ndim=1, name="reference")
    if vector.shape != (3,) or not is_unit_vector(vector):
        raise ValueError(f"a roll reference must be a unit 3-vector, got {vector.tolist()}.")
    return vector


def pair_reference(demos: Sequence[Demonstration], ref1: str, ref2: str) -> FloatArray | None:
    """The roll reference of a 3-D pair template: ripcli.core.frames.roll_reference of every sample's
    direction x_ref1 - x_ref2 (world up unless the pair stands within 15 degrees of vertical, where up's
    perpendicular part is ill-conditioned: then world +x), the rule segments follow (section 2.1.3).
    None (world up, the pre-1.4 rule) for 2-D demonstrations and where the rule gives world up."""
    if demos[0].positions.shape[1] != 3:
        return None
    # the rule reads only the sum of the unit directions: summed a block of samples at a time, it is
    # one chord whose direction is the sum's (memory: one block, not every sample of every demo)
    total = np.zeros(3)
    for demo in demos:
        for start in range(0, demo.n_samples, DIRECTION_BLOCK):
            times = demo.times[start:start + DIRECTION_BLOCK]
            directions = demo.fiducial_at(ref1, times) - demo.fiducial_at(ref2, times)
            norms = np.linalg.norm(directions, axis=1)
            total += (directions[norms > 0] / norms[norms > 0, None]).sum(axis=0)
    reference = roll_reference(total)
    return None if np.array_equal(reference, UP) else reference


def check_rip_kind(kind: str, names: Sequence[str], K: float | None, frame: str = WORLD) -> None:
    """ValueError unless the kind is known, names its number of fiducials, and has K exactly for pairs;
    an object frame is for displacement RIPs only (a pair's frame is its two fiducials')."""
    expected = {DISPLACEMENT: 1, PAIR: 2}.get(kind)
    if expected is None:
        raise ValueError(f"RIP kind must be {DISPLACEMENT!r} or {PAIR!r}, got {kind!r}.")
    if len(names) != expected:
        raise ValueError(f"a {kind} RIP names {expected} fiducial(s), got {len(names)}.")
    if (K is None) != (kind == DISPLACEMENT):
        raise ValueError(f"K is required for a pair RIP and absent for a displacement RIP ({kind}).")
    if frame not in FRAMES or (frame == OBJECT and kind != DISPLACEMENT):
        raise ValueError(f"RIP frame must be {WORLD!r} or (displacement only) {OBJECT!r}, got {frame!r} "
                         f"for a {kind} RIP.")


def rip_label(kind: str, names: Sequence[str], K: float | None, frame: str = WORLD) -> str:
    """A short human name of a RIP: ``ink_cup``, ``paper [object frame]`` or ``paper<-start (K=0.25)``."""
    if kind == DISPLACEMENT:
        return names[0] if frame == WORLD else f"{names[0]} [object frame]"
    return f"{names[0]}<-{names[1]} (K={K:.3g})"


def locate_rip(kind: str, names: Sequence[str], offset: FloatArray, K: float | None,
               fiducials: Mapping[str, FloatArray], *, frame: str = WORLD,
               orientations: Mapping[str, FloatArray] | None = None,
               reference: FloatArray | None = None) -> FloatArray:
    """Section 2.2.1: a RIP's most likely position in a scene, shape (d,).

    Displacement (eq. 2): x_j + offset; in the object frame x_j + R_j offset, R_j from the fiducial's
    quaternion in ``orientations`` (KeyError if the scene has none for it). Pair (eq. 1): x_ref2 +
    (x_ref1 - x_ref2)(1 + K) + the lateral offset offset[1:] (m) in the pair's frame, rotated back
    with ripcli.core.frames' roll convention about ``reference`` (None: world up).
    """
    if kind == DISPLACEMENT:
        origin = np.asarray(fiducials[names[0]], dtype=np.float64)
        if frame == OBJECT:
            quaternion = (orientations or {})[names[0]]
            return from_object_frame(offset, origin, rotation_matrix(quaternion, len(origin)))
        return origin + offset
    ref1 = np.asarray(fiducials[names[0]], dtype=np.float64)
    ref2 = np.asarray(fiducials[names[1]], dtype=np.float64)
    direction = ref1 - ref2
    lateral = np.concatenate([[0.0], offset[1:]]) @ rotation_onto_x(direction, reference)
    return ref2 + direction * (1.0 + float(K)) + lateral
