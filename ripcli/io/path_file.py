"""Reproduced paths on disk: CSV samples, the JSON spline, or a canonical MCAP log.

Boundary module. The output's extension picks the format; every file is written atomically
(ripcli.io.files) and is byte for byte the same for the same reproduction (no clock, no random):

- ``.csv``: header ``t,x,y,z`` (``t,x,y`` in 2-D), the spline sampled at ``rate`` Hz from t = 0
  (the last knot appended when the duration is not a whole number of periods), s and m, shortest
  round-trip float text;
- ``.json``: ``{"format": "ripcli-path", "version": "1.0", "spline": ..., "samples": ..., "summary": ...}``.
  The spline is exact: ``breakpoints`` (n,) s and ``coefficients`` (n - 1, 4, d); on piece i
  (breakpoints[i] <= t <= breakpoints[i + 1]) p(t) = sum_k coefficients[i][k] u^(3 - k) with
  u = t - breakpoints[i] (scipy's PPoly convention, transposed to piece-major);
- ``.mcap``: the canonical layout of ripcli.io.mcap -- ``/reproduce/path`` one foxglove.PosesInFrame
  (the samples), ``/tf`` foxglove.FrameTransforms world -> object/<fiducial>, ``/scene/objects``
  foxglove.SceneUpdate (fiducials, and obstacles in the world frame), with ``--simulate`` the
  executed trajectory (the stylus reading at the servo rate) on ``/stylus/pose``, and a metadata
  record ``ripcli.reproduction`` holding the summary.

A reproduction with the tool's orientation (``Reproduction.orientations``, issue 30) makes a pose path:
the CSV gains ``qx,qy,qz,qw`` (``t,x,y,z,qx,qy,qz,qw``); the JSON (version 1.1) gains ``orientation``,
the exact curve ``Reproduction.orientation_at`` evaluates (scipy's RotationSpline: on piece i,
R(t) = R_i exp(r(u)) with R_i the knot's rotation ``knots[i]`` (x, y, z, w), u = t - breakpoints[i], and
r(u) = sum_k coefficients[i][k] u^(3 - k) a rotation vector in rad, exp its rotation; r(0) = 0, so the
curve passes every knot), and the samples' ``orientations``; the MCAP's path poses and the executed
``/stylus/pose`` carry the orientation (the identity otherwise). Sampled quaternions are made
hemisphere-continuous (q and -q are one rotation). A position-only reproduction's files keep their bytes.
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import hemisphere_continuous
from ripcli.core.obstacles import Obstacle, as_obstacles
from ripcli.core.units import NS_PER_S
from ripcli.errors import OutputError
from ripcli.io import mcap as mcap_io
from ripcli.io.files import check_output_path, output_suffix, write_bytes_atomic, write_text_atomic
from ripcli.model import BehaviourModel, SegmentModel
from ripcli.reproduce import Reproduction
from ripcli.reproduce.cost import RADIUS_SPEED, least_radius
from ripcli.simulate.stylus import StylusRun, tracking_error

FORMAT = "ripcli-path"
VERSION = "1.0"
ORIENTED_VERSION = "1.1"  # a pose path: the orientation curve and samples (issue 30)
FORMATS = (".csv", ".json", ".mcap")
PATH_TOPIC = "/reproduce/path"
POSES_IN_FRAME = "foxglove.PosesInFrame"
METADATA_NAME = "ripcli.reproduction"
ORIENTATION_CONVENTION = ("R(t) = R_i * exp(r_i(u)), u = t - breakpoints[i], breakpoints[i] <= t <= "
                          "breakpoints[i + 1]; R_i the rotation of knots[i] (quaternion x, y, z, w, tool -> "
                          "world); r_i(u) = sum_k coefficients[i][k] * u**(3 - k) a rotation vector in rad "
                          "(axis * angle), exp(r) its rotation; r_i(0) = 0")
SPLINE_CONVENTION = ("p(t) = sum_k coefficients[i][k] * (t - breakpoints[i])**(3 - k) for "
                     "breakpoints[i] <= t <= breakpoints[i + 1]; t in s, p in m")


def output_format(path: str | os.PathLike[str]) -> str:
    """The format an output path asks for (its lower-case suffix); OutputError if unsupported."""
    return output_suffix(path, FORMATS, "output")


# ------------------------------------------------------------------------------------------- summary

def _floats(values: Any) -> list:
    return np.asarray(values, dtype=np.float64).tolist()


def _achieved_radius(reproduction: Reproduction) -> float | None:
    """m, the path's least radius of curvature where it moves faster than RADIUS_SPEED (None: never)."""
    radius, _ = least_radius(reproduction.spline, reproduction.duration)
    return radius if math.isfinite(radius) else None


def route_summary(segment: SegmentModel) -> dict[str, Any]:
    """The route a segment's path follows (``SegmentModel.majority_route``), the routes' shares, and why."""
    shares = segment.route_weights
    chosen = segment.majority_route
    tied = int(np.sum(shares >= shares.max() - 1e-9))
    why = (f"the majority route: {shares[chosen]:.0%} of the demonstrations" if tied == 1 else
           f"{tied} routes tie at {shares[chosen]:.0%} of the demonstrations: the lowest-numbered")
    return {"chosen": chosen, "n_routes": segment.n_routes, "shares": _floats(shares), "why": why}


_CHOICE_WHY = {
    "pin": "a RIP, pinned",
    "mean": "the GMR mean (likely, and not between two modes)",
    "mode-valley": "the paper's optimum, the best mode (the mean lies between two modes)",
    "mode-unlikely": "the paper's optimum, the best mode (the mean is below step 3's L)",
    "mode": "the paper's optimum, the best mode",
    "nelder-mead": "Nelder-Mead (literal: from the previous point; robust: near an obstacle or across a dip below L)",
    "rerouted": "rerouted: the route faded, the best supported point",
    "skipped": "skipped by step 3 (nothing above L)",
}


def choice_summary(path: Any) -> dict[str, Any] | None:
    """Per segment, why its points are what they are: how many T took each choice
    (ripcli.reproduce.values.CHOICES) and one sentence naming them, most first (None: a GMR path)."""
    counts = path.choice_counts()
    if not counts:
        return None
    ranked = sorted(counts.items(), key=lambda item: (-item[1], item[0]))
    why = "; ".join(f"{_CHOICE_WHY[name]} at {count} of {len(path.grid)} T" for name, count in ranked)
    return {"counts": counts, "why": why}


def summary(reproduction: Reproduction, model: BehaviourModel, *,
            run: StylusRun | None = None) -> dict[str, Any]:
    """What a person or a script wants to know about a reproduction (JSON-compatible, deterministic)."""
    segments = []
    for path, segment in zip(reproduction.segments, model.segments, strict=True):
        segments.append({
            "index": path.index, "start_rip": segment.start_rip, "end_rip": segment.end_rip,
            "normalisation": segment.kind, "start_s": path.start_time, "duration_s": path.duration,
            "points": len(path.grid), "accepted": path.n_accepted, "skipped": path.n_skipped,
            "pinned": int(path.pinned.sum()), "rerouted": int(path.rerouted.sum()),
            "constrained": int(path.constrained.sum()), "evaluations": path.total_evaluations,
            "not_converged": int((~path.converged).sum()), "log_threshold": path.log_threshold,
            "min_log_density": float(path.log_densities[path.accepted].min()),
            "choice": choice_summary(path),
        })
        if segment.n_routes > 1:  # model format 1.5: the route the path committed to, and why
            segments[-1]["route"] = route_summary(segment)
    document: dict[str, Any] = {
        "model": model.name, "variant": reproduction.variant, "n_dims": reproduction.n_dims,
        "duration_s": reproduction.duration, "knots": len(reproduction.times),
        "points_per_segment": reproduction.config.points, "evaluations": reproduction.total_evaluations,
        "rips": [{"index": i, "label": rip.label, "position_m": _floats(reproduction.rip_positions[i]),
                  "time_s": float(reproduction.rip_times[i])} for i, rip in enumerate(model.rips)],
        "segments": segments,
        "min_radius_m": _achieved_radius(reproduction),
        "min_radius_requested_m": reproduction.config.min_radius,
        "min_radius_speed_m_s": RADIUS_SPEED,
        "min_clearance_m": reproduction.min_clearance,
        "tracking_error": None,
    }
    if run is not None:
        error = tracking_error(run)
        document["tracking_error"] = {"rms_m": error.rms, "max_m": error.max,
                                      "saturated_ticks": run.n_saturated, "ticks": len(run.times)}
        if error.orientation_rms is not None:  # the gimbal's reading of the commanded orientation
            document["tracking_error"].update({"orientation_rms_deg": error.orientation_rms,
                                               "orientation_max_deg": error.orientation_max,
                                               "orientation_source": "commanded path (passive gimbal)"})
    return document


def sampled_orientations(reproduction: Reproduction, times: FloatArray) -> FloatArray | None:
    """The tool's orientation (m, 4) at ``times``, hemisphere-continuous; None for a position-only path."""
    if not reproduction.oriented:
        return None
    return hemisphere_continuous(reproduction.orientation_at(times))


def sample_poses(reproduction: Reproduction, rate: float) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """(times, positions, orientations or None) at ``rate`` Hz (``Reproduction.sample``'s times)."""
    times, positions = reproduction.sample(rate)
    return times, positions, sampled_orientations(reproduction, times)


# ----------------------------------------------------------------------------------------------- CSV

def csv_text(times: FloatArray, positions: FloatArray, orientations: FloatArray | None = None) -> str:
    """``t,x,y[,z]`` rows (``t,x,y,z,qx,qy,qz,qw`` with orientations); shortest round-trip float text."""
    names = ("x", "y", "z")[: positions.shape[1]]
    if orientations is None:
        lines = [",".join(("t", *names))]
        for t, row in zip(times.tolist(), positions.tolist(), strict=True):
            lines.append(",".join(repr(v) for v in (t, *row)))
        return "\n".join(lines) + "\n"
    lines = [",".join(("t", *names, "qx", "qy", "qz", "qw"))]
    for t, row, q in zip(times.tolist(), positions.tolist(), orientations.tolist(), strict=True):
        lines.append(",".join(repr(v) for v in (t, *row, *q)))
    return "\n".join(lines) + "\n"


def orientation_curve(reproduction: Reproduction) -> dict[str, Any]:
    """The JSON ``orientation`` object: the exact curve ``Reproduction.orientation_at`` evaluates."""
    from scipy.spatial.transform import Rotation, RotationSpline

    knots = np.asarray(reproduction.orientations, dtype=np.float64)
    curve = RotationSpline(reproduction.times, Rotation.from_quat(knots))
    return {"kind": "rotation-vector cubic", "convention": ORIENTATION_CONVENTION,
            "breakpoints": _floats(reproduction.times), "knots": _floats(knots),
            "coefficients": _floats(np.transpose(curve.interpolator.c, (1, 0, 2)))}


# ---------------------------------------------------------------------------------------------- JSON

def path_document(reproduction: Reproduction, model: BehaviourModel, rate: float, *,
                  run: StylusRun | None = None) -> dict:
    """The .json document: the exact spline, its samples at ``rate`` Hz, and the summary."""
    spline = reproduction.spline
    times, positions, orientations = sample_poses(reproduction, rate)
    document: dict[str, Any] = {
        "format": FORMAT, "version": VERSION if orientations is None else ORIENTED_VERSION,
        "units": {"t": "s", "position": "m"},
        "spline": {"kind": "cubic", "boundary": "clamped (zero velocity at both ends)",
                   "convention": SPLINE_CONVENTION, "breakpoints": _floats(spline.x),
                   "coefficients": _floats(np.transpose(spline.c, (1, 0, 2)))},
        "knots": {"t": _floats(reproduction.times), "positions": _floats(reproduction.positions)},
        "samples": {"rate_hz": float(rate), "t": _floats(times), "positions": _floats(positions)},
        "summary": summary(reproduction, model, run=run),
    }
    if orientations is not None:  # keys only then: a position-only document keeps its bytes
        document["units"]["orientation"] = "unit quaternion x, y, z, w (tool -> world)"
        document["orientation"] = orientation_curve(reproduction)
        document["knots"]["orientations"] = _floats(reproduction.orientations)
        document["samples"]["orientations"] = _floats(orientations)
    if run is not None:
        document["executed"] = {"rate_hz": 1.0 / float(run.times[1] - run.times[0]) if len(run.times) > 1
                                else None, "t": _floats(run.times - run.times[0]),
                                "positions": _floats(run.positions)}
        if run.orientations is not None:
            document["executed"]["orientations"] = _floats(run.orientations)
    return document


# ---------------------------------------------------------------------------------------------- MCAP

def _poses_in_frame_schema() -> dict:
    properties = {"timestamp": mcap_io.time_schema(), "frame_id": {"type": "string"},
                  "poses": mcap_io.array_schema(mcap_io.pose_schema())}
    return mcap_io.object_schema(POSES_IN_FRAME, properties,
                                 "An array of timestamped poses for an object or reference frame in 3D space")


def _ns(seconds: FloatArray) -> np.ndarray:
    return np.rint(np.asarray(seconds, dtype=np.float64) * NS_PER_S).astype(np.int64)


def _path_payload(positions: FloatArray, orientations: FloatArray | None = None) -> bytes:
    full = positions if positions.shape[1] == 3 else np.column_stack([positions, np.zeros(len(positions))])
    if orientations is None:
        poses = [f'{{"position":{{"x":{x!r},"y":{y!r},"z":{z!r}}},"orientation":{mcap_io.IDENTITY_JSON}}}'
                 for x, y, z in full.tolist()]
    else:
        poses = [f'{{"position":{{"x":{x!r},"y":{y!r},"z":{z!r}}},"orientation":'
                 f'{{"x":{qx!r},"y":{qy!r},"z":{qz!r},"w":{qw!r}}}}}'
                 for (x, y, z), (qx, qy, qz, qw) in zip(full.tolist(), orientations.tolist(), strict=True)]
    return (f'{{"timestamp":{mcap_io.stamp_json(0)},"frame_id":"{mcap_io.WORLD_FRAME}","poses":['
            + ",".join(poses) + "]}").encode()


def _obstacle_payload(obstacles: Sequence[Obstacle]) -> bytes:
    """The obstacles as translucent spheres and cubes in the world frame (ids ``obstacle/<i>``)."""
    identity = json.loads(mcap_io.IDENTITY_JSON)
    colour = {"r": 0.84, "g": 0.15, "b": 0.16, "a": 0.35}
    entities = []
    for i, obstacle in enumerate(obstacles):
        kind, centre, size = obstacle.scene_primitive()
        centre3 = (list(map(float, centre)) + [0.0])[:3]
        size3 = (list(map(float, size)) + [0.0])[:3]
        primitive = {"pose": {"position": dict(zip("xyz", centre3, strict=True)), "orientation": identity},
                     "size": dict(zip("xyz", size3, strict=True)), "color": colour}
        entity = {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": mcap_io.WORLD_FRAME, "id": f"obstacle/{i}",
                  "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
                  "metadata": [{"key": "obstacle", "value": obstacle.label}],
                  "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [],
                  "texts": [], "models": []}
        entity[kind] = [primitive]
        entities.append(entity)
    return json.dumps({"deletions": [], "entities": entities}, separators=(",", ":")).encode()


def mcap_bytes(reproduction: Reproduction, model: BehaviourModel, fiducials: Mapping[str, FloatArray],
               obstacles: Sequence[Obstacle], rate: float, *, run: StylusRun | None = None) -> bytes:
    """The .mcap log in memory (deterministic bytes); log times are ns from the path's t = 0."""
    buffer = io.BytesIO()
    record = summary(reproduction, model, run=run)
    topics = [(PATH_TOPIC, POSES_IN_FRAME), (mcap_io.TF_TOPIC, mcap_io.FRAME_TRANSFORMS),
              (mcap_io.SCENE_TOPIC, mcap_io.SCENE_UPDATE)]
    if run is not None:
        topics.append((mcap_io.POSE_TOPIC, mcap_io.POSE_IN_FRAME))
    writer, channels = mcap_io.open_log(
        buffer, METADATA_NAME,
        {key: json.dumps(record[key], sort_keys=True, separators=(",", ":")) for key in sorted(record)},
        topics, {**mcap_io.SCHEMAS, POSES_IN_FRAME: _poses_in_frame_schema()})
    names = sorted(fiducials)
    writer.add_message(channels[mcap_io.TF_TOPIC], 0,
                       mcap_io.frame_transforms_payload(0, {name: fiducials[name] for name in names}), 0, 0)
    writer.add_message(channels[mcap_io.SCENE_TOPIC], 0, mcap_io.scene_update_payload(0, names), 0, 0)
    if obstacles:
        writer.add_message(channels[mcap_io.SCENE_TOPIC], 0, _obstacle_payload(obstacles), 0, 1)
    _, positions, orientations = sample_poses(reproduction, rate)
    writer.add_message(channels[PATH_TOPIC], 0, _path_payload(positions, orientations), 0, 0)
    if run is not None:
        ns = _ns(run.times - run.times[0])
        payloads = mcap_io.pose_payloads(ns, run.positions, run.orientations)
        for sequence, (t, payload) in enumerate(zip(ns.tolist(), payloads, strict=True)):
            writer.add_message(channels[mcap_io.POSE_TOPIC], t, payload, t, sequence)
    writer.finish()
    return buffer.getvalue()


# --------------------------------------------------------------------------------------------- write

def path_text(kind: str, reproduction: Reproduction, model: BehaviourModel, *, rate: float,
              run: StylusRun | None = None) -> str:
    """The text of a ``.csv`` or ``.json`` path file (what ``write_path`` writes; stdout takes it too)."""
    if not (rate > 0 and np.isfinite(rate)):
        raise OutputError(f"sample rate must be positive, got {rate} Hz (use --rate).")
    if kind == ".csv":
        return csv_text(*sample_poses(reproduction, rate))
    if kind == ".json":
        document = path_document(reproduction, model, rate, run=run)
        return json.dumps(document, separators=(",", ":"), allow_nan=False) + "\n"
    raise OutputError(f"{kind} is not a text format; use .csv or .json")


def write_path(target: str | os.PathLike[str], reproduction: Reproduction, model: BehaviourModel, *,
               rate: float, fiducials: Mapping[str, FloatArray] | None = None, obstacles: Sequence[Any] = (),
               run: StylusRun | None = None) -> None:
    """Write the reproduction in the format of ``target``'s extension, atomically.

    rate : Hz of the samples (CSV rows, JSON samples, MCAP path poses).
    """
    kind = output_format(target)
    check_output_path(target)
    if not (rate > 0 and np.isfinite(rate)):
        raise OutputError(f"{target}: sample rate must be positive, got {rate} Hz (use --rate).")
    if kind == ".csv":
        write_text_atomic(target, csv_text(*sample_poses(reproduction, rate)))
    elif kind == ".json":
        document = path_document(reproduction, model, rate, run=run)
        write_text_atomic(target, json.dumps(document, separators=(",", ":"), allow_nan=False) + "\n")
    else:
        shapes = as_obstacles(obstacles)
        write_bytes_atomic(target, mcap_bytes(reproduction, model, fiducials or {}, shapes, rate, run=run))

