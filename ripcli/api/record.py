"""Recording demonstrations: replay a foreign trace into a canonical log, or synthesise a set.

Boundary module (files, units, validation); the command ``ripcli record`` is a thin shell over
``replay`` and ``synthesise_set``.

Replay reads one trace -- a CSV (``csv_io``, from a file or stdin), a ROS 2 bag (directory, .mcap,
.db3, compressed or not), or a Foxglove-style MCAP (``mcap_io.read_pose_log``) -- and makes one
Demonstration: times and positions exactly as recorded (ns and float64) unless ``rate`` resamples
them by linear interpolation onto a uniform grid; positions divided by 1000 when the trace is in
mm; fiducials from the log's /tf, then from the fiducial file (``--fiducials``, or the sidecar
``<trace stem>.fiducials.json``), whose entries replace the log's of the same name. Orientations
come along: the log's /tf rotations (for a ripcli log, those of the fiducials it lists as oriented)
and a file entry's "orientation"; a file entry given as a point is a point. The tool's
orientation comes along when the source has it (CSV qx..qw or rx..rz, a log's pose orientations:
``mcap_io.tool_orientations``), slerped with ``rate``. A trace without
a ``start`` fiducial gets its first sample's position as ``start``. One trace makes one log: a bag
holding several demonstrations must be cut first.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ripcli import __version__
from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import LARGE_EXTENT, Demonstration, FiducialTrack
from ripcli.core.units import NS_PER_S
from ripcli.errors import InputError, LogError, RipcliWarning, SceneError
from ripcli.io import csv_trace as csv_io
from ripcli.io import mcap as mcap_io
from ripcli.io import ros2 as ros2_io
from ripcli.io import scene
from ripcli.io.compression import ZSTD_MAGIC
from ripcli.io.files import read_errors

UNITS = {"m": 1.0, "mm": 1000.0}  # units per metre: positions are divided by this
# Drivers known to publish millimetres: the Geomagic Touch / OpenHaptics ROS driver.
MM_TOPICS = frozenset({"/Geomagic/pose"})
START = "start"
MAX_LOG_SAMPLES = 10_000_000  # one log: 2.8 h at 1 kHz, ~0.6 GB; resampling checks it before allocating


@dataclass(frozen=True, eq=False)
class Trace:
    """A recorded stylus trace before it becomes a Demonstration (boundary value).

    times_ns : ndarray (n,) int64     ns, absolute, strictly increasing
    positions : ndarray (n, d)        source units
    fiducials : name -> (times_ns (m,) int64, positions (m, d)) from the log itself, source units
    kind : "csv", "ros2" or "foxglove"
    details : what the metadata should say about where it came from (topic, time source, ...)
    fiducial_rotations : name -> quaternions (m, 4) (x, y, z, w) aligned with that fiducial's times,
                   for the fiducials whose rotation the log stands for (``mcap_io.log_orientations``)
    orientations : the tool's orientation (n, 4) unit quaternions, x, y, z, w, or None: the CSV's
                   qx..qw / rx..rz columns, a log's pose orientations (``mcap_io.tool_orientations``)
    """

    times_ns: np.ndarray
    positions: FloatArray
    fiducials: Mapping[str, tuple[np.ndarray, FloatArray]]
    kind: str
    details: Mapping[str, Any]
    fiducial_rotations: Mapping[str, FloatArray] = field(default_factory=dict)  # name -> (m, 4) x, y, z, w
    orientations: FloatArray | None = None  # (n, 4) x, y, z, w: the tool's, when the source has it


BINARY_MAGICS = (mcap_io.MCAP_MAGIC, mcap_io.SQLITE_MAGIC, ZSTD_MAGIC)


def trace_kind(path: Path) -> str:
    """"log" for an MCAP, a rosbag2 directory, a .db3 or a zstd-compressed storage file (by
    content), else "csv"; a .mcap/.db3/.bag name on other content is refused."""
    if ros2_io.is_bag_directory(path):
        return "log"
    with read_errors(path, InputError, expected=_not_a_trace(path)), path.open("rb") as handle:
        head = handle.read(len(mcap_io.MCAP_MAGIC) + len(mcap_io.SQLITE_MAGIC))
    if any(head.startswith(magic) for magic in BINARY_MAGICS):
        return "log"
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        raise LogError(f"{path}: not an MCAP file (starts with {head[:8]!r}, not the MCAP magic)")
    if suffix == ".db3":
        raise LogError(f"{path}: not a sqlite3 bag (starts with {head[:8]!r}, not the SQLite header)")
    if suffix == ".bag":
        raise LogError(f"{path}: ROS 1 bags are not supported - convert to a ROS 2 bag first "
                       f"(rosbags-convert)")
    return "csv"


def _not_a_trace(path: Path) -> str:
    """What a directory that is no bag directory is not; rosbag2 writes metadata.yaml only as recording
    ends, so a directory holding storage files may be a bag whose recorder was killed."""
    hint = ros2_io.salvage_hint(path) if path.is_dir() else ""
    hint = f"; for a bag a killed recorder left without it, {hint}" if hint else ""
    return f"a trace (a rosbag2 bag directory holds metadata.yaml{hint})"


def read_trace(path: str | os.PathLike[str], *, topic: str | None = None, tool_frame: str | None = None,
               text: str | None = None) -> Trace:
    """The trace in ``path`` (CSV, MCAP or ROS 2 bag), in its own units; ``text``: CSV already read
    (from stdin, ``path`` then only names it)."""
    path = Path(path)
    if text is not None or trace_kind(path) == "csv":
        if topic is not None or tool_frame is not None:
            option = "--topic" if topic is not None else "--tool-frame"
            raise InputError(f"{path}: {option} applies to MCAP logs and bags, not to a CSV trace")
        trace = csv_io.read_csv_trace(path, text=text)
        details: dict[str, Any] = {"input": path.name, "input_format": "csv"}
        if trace.origin_ns:
            details["clock_origin_ns"] = trace.origin_ns
        return Trace(trace.times_ns, trace.positions, {}, "csv", details, orientations=trace.orientations)
    log = mcap_io.read_pose_log(path, topic=topic, salvage=True, tool_frame=tool_frame)
    n_dims = log.metadata.get("n_dims", 3) if log.metadata else 3
    if n_dims not in (2, 3):
        raise LogError(f"{path}: metadata n_dims = {n_dims!r}; must be 2 or 3")
    if n_dims == 2 and np.any(log.positions[:, 2] != 0):
        raise LogError(f"{path}: metadata says 2-D but some z are non-zero")
    kind = "ros2" if log.profile == "ros2" or log.schema_name.startswith("geometry_msgs/") else "foxglove"
    details = {**log.metadata, "input": path.name, "input_format": kind, "topic": log.topic,
               "time_source": log.time_source}
    if log.truncated:
        details["salvaged"] = True
    fiducials = {name: (times, points[:, :n_dims]) for name, (times, points) in log.fiducials.items()}
    return Trace(log.times_ns, log.positions[:, :n_dims], fiducials, kind, details,
                 fiducial_rotations=mcap_io.log_orientations(log),
                 orientations=mcap_io.tool_orientations(path, log) if n_dims == 3 else None)


def resolve_units(trace: Trace, units: str | None, source: Path) -> str:
    """The unit of the trace: as given, else mm for a topic known to be in mm, else m (warned)."""
    if units is not None:
        if units not in UNITS:
            raise InputError(f"--units must be m or mm, got {units!r}")
        return units
    topic = trace.details.get("topic")
    if topic in MM_TOPICS:
        warnings.warn(f"{source}: assuming {topic} is in mm (the Geomagic driver publishes mm); "
                      f"pass --units m if it is not", RipcliWarning, stacklevel=2)
        return "mm"
    with np.errstate(over="ignore"):
        extent = float(np.max(np.max(trace.positions, axis=0) - np.min(trace.positions, axis=0)))
    if extent > LARGE_EXTENT:
        warnings.warn(f"{source}: the trace spans {extent:.4g} units - is it in mm? (pass --units mm)",
                      RipcliWarning, stacklevel=2)
    return "m"


def resample_uniform(times_ns: np.ndarray, positions: FloatArray,
                     rate: float) -> tuple[np.ndarray, FloatArray]:
    """Linear interpolation onto t0 + round(k * 1e9 / rate) ns, k = 0 .. while within the trace."""
    if not (np.isfinite(rate) and rate > 0):
        raise InputError(f"--rate must be a positive number of Hz, got {rate}")
    span = int(times_ns[-1] - times_ns[0])
    if span / NS_PER_S * rate >= MAX_LOG_SAMPLES:  # before np.arange: 1e9 Hz over 10 s is 80 GB
        highest = (MAX_LOG_SAMPLES - 1) * NS_PER_S / span
        raise InputError(f"--rate {rate:g} Hz over {span / NS_PER_S:.3f} s would give "
                         f"{span / NS_PER_S * rate:.3g} samples, over the limit of {MAX_LOG_SAMPLES:.0e} "
                         f"samples in one log (at most {highest:.6g} Hz for this trace)")
    # core.units.sample_count's rule, with the product taken before the division: kept so, for the same grids
    count = int(np.floor(span * rate / NS_PER_S + 1e-9)) + 1
    grid = times_ns[0] + np.rint(np.arange(count) * (NS_PER_S / rate)).astype(np.int64)
    grid = grid[grid <= times_ns[-1]]
    if len(grid) < 2 or np.any(np.diff(grid) <= 0):
        raise InputError(f"--rate {rate:g} Hz gives {len(grid)} distinct samples over "
                         f"{span / NS_PER_S:.3f} s; need at least 2 (raise the rate, at most 1e9 Hz)")
    relative = (times_ns - times_ns[0]).astype(np.float64)
    at = (grid - times_ns[0]).astype(np.float64)
    columns = [np.interp(at, relative, positions[:, k]) for k in range(positions.shape[1])]
    return grid, np.column_stack(columns)


def resample_orientations(times_ns: np.ndarray, orientations: FloatArray, grid: np.ndarray) -> FloatArray:
    """The tool's orientation (n, 4) slerped onto ``grid`` (ns within the trace): the geodesic between the
    samples either side, as ``resample_uniform`` interpolates positions linearly (q and -q alike)."""
    from scipy.spatial.transform import Rotation, Slerp  # deferred: position-only replays never need it

    relative = (times_ns - times_ns[0]).astype(np.float64)
    return Slerp(relative, Rotation.from_quat(orientations))((grid - times_ns[0]).astype(np.float64)).as_quat()


SLOW_SAMPLING_S = 1.0  # s: no stylus or tracker logs slower than one sample a second (t in ms or ns?)


def warn_slow_sampling(times_ns: np.ndarray, source: Path) -> None:
    """Warn when the median sample interval exceeds SLOW_SAMPLING_S: a trace whose t is in ms or ns
    reads as one sample every few seconds or years, and would otherwise become a model silently."""
    interval = float(np.median(np.diff(times_ns))) / NS_PER_S if len(times_ns) > 1 else 0.0
    if interval > SLOW_SAMPLING_S:
        warnings.warn(f"{source}: one sample every {interval:.4g} s (median) - t must be in seconds; is it in "
                      f"ms or ns?", RipcliWarning, stacklevel=3)


TOOL_FRAME_TRAVEL = 0.01   # m: a fiducial that travels less than this is a scene object, whatever else
TOOL_FRAME_SHARE = 0.05    # its offset from the tool varies by less than this share of its travel: carried


def warn_tool_frames(tracks: Mapping[str, FiducialTrack], times: np.ndarray, positions: FloatArray,
                     source: Path) -> None:
    """Warn about a fiducial that moves with the tool (a robot link on /tf, say): its offset from the tool
    barely changes while it travels, so it is part of the manipulator, not an object of the scene, and a
    RIP relative to it (found at once, spread 0) marks no moment of the task and needs it in every scene."""
    for name, track in tracks.items():
        if len(track.times) < 3:
            continue
        travel = float(np.ptp(track.positions, axis=0).max())
        after = np.clip(np.searchsorted(times, track.times), 1, len(times) - 1)
        at = np.where(track.times - times[after - 1] <= times[after] - track.times, after - 1, after)  # nearest
        offsets = positions[at] - track.positions
        if travel >= TOOL_FRAME_TRAVEL and float(np.ptp(offsets, axis=0).max()) < TOOL_FRAME_SHARE * travel:
            warnings.warn(f"{source}: fiducial {name!r} moves with the tool ({travel * 1000:.0f} mm of travel, "
                          f"its offset from the tool within {np.ptp(offsets, axis=0).max() * 1000:.1f} mm): a frame "
                          f"of the manipulator, not a scene object? RIPs relative to it would need it in every "
                          f"scene (record the bag without it).", RipcliWarning, stacklevel=3)


def sidecar_fiducials(trace_path: Path) -> Path:
    """``<trace stem>.fiducials.json`` beside the trace."""
    return trace_path.with_name(f"{trace_path.stem}.fiducials.json")


def fiducial_source(trace_path: str | os.PathLike[str],
                    fiducials_path: str | os.PathLike[str] | None) -> Path | None:
    """The fiducial file to use: the one given, else the sidecar if it exists, else None (stdin has none)."""
    if fiducials_path is not None:
        return Path(fiducials_path)
    if str(trace_path) == "-":
        return None
    sidecar = sidecar_fiducials(Path(trace_path))
    return sidecar if sidecar.is_file() else None


def _tracks(trace: Trace, divisor: float, start_ns: int, file_fiducials: Mapping[str, FloatArray],
            first: FloatArray, file_orientations: Mapping[str, FloatArray] | None = None) -> dict[str, FiducialTrack]:
    tracks = {name: FiducialTrack(times=(times - start_ns) / NS_PER_S, positions=points / divisor,
                                  orientations=trace.fiducial_rotations.get(name))
              for name, (times, points) in trace.fiducials.items()}
    for name, position in file_fiducials.items():
        tracks[name] = FiducialTrack.fixed(position, (file_orientations or {}).get(name))
    tracks.setdefault(START, FiducialTrack.fixed(first))
    return tracks


def replay(trace_path: str | os.PathLike[str], *, fiducials_path: str | os.PathLike[str] | None = None,
           topic: str | None = None, units: str | None = None, rate: float | None = None,
           tool_frame: str | None = None, text: str | None = None,
           fiducials_text: str | None = None) -> Demonstration:
    """One trace file -> one Demonstration in metres (see the module docstring for every rule).

    ``text`` is a CSV trace already read (stdin; no sidecar is looked for), ``fiducials_text`` the
    fiducial file's content (stdin), named by ``fiducials_path``.
    """
    trace_path = Path(trace_path)
    trace = read_trace(trace_path, topic=topic, tool_frame=tool_frame, text=text)
    unit = resolve_units(trace, units, trace_path)
    divisor = UNITS[unit]
    warn_slow_sampling(trace.times_ns, trace_path)  # the trace's own clock: --rate would hide a t in ms
    times_ns, positions = trace.times_ns, trace.positions / divisor if divisor != 1.0 else trace.positions
    orientations = trace.orientations  # a unit-free rotation: --units leaves it alone
    if rate is not None:
        try:
            times_ns, positions = resample_uniform(times_ns, positions, rate)
        except InputError as exc:
            raise InputError(f"{trace_path}: {exc}") from exc
        if orientations is not None:
            orientations = resample_orientations(trace.times_ns, orientations, times_ns)
    fid_path = fiducial_source(trace_path, fiducials_path)
    if fid_path is None and fiducials_text is None and not trace.fiducials and str(trace_path) != "-":
        warnings.warn(f"{trace_path}: no fiducial file (looked for {sidecar_fiducials(trace_path).name}, or pass "
                      f"--fiducials); the log's only fiducial is 'start', the trace's first point",
                      RipcliWarning, stacklevel=2)
    if fiducials_text is not None:
        fid_path = Path(fiducials_path or "-")
        file_scene: scene.Scene | None = scene.parse_scene_text(fiducials_text, str(fid_path))
    else:
        file_scene = scene.read_scene(fid_path) if fid_path is not None else None
    file_fiducials = dict(file_scene.fiducials) if file_scene is not None else {}
    file_orientations = dict(file_scene.orientations) if file_scene is not None else {}
    n_dims = positions.shape[1]
    for name, position in file_fiducials.items():
        if len(position) != n_dims:
            raise SceneError(f"{fid_path}: fiducial {name!r} is {len(position)}-D but the trace is "
                             f"{n_dims}-D")
    start_ns = int(times_ns[0])
    metadata = {key: value for key, value in trace.details.items()
                if key not in ("units", "n_dims", "ripcli_version", "frames")}
    metadata.update({"source": "replay", "input_units": unit})
    if rate is not None:
        metadata["rate"] = float(rate)
    if fid_path is not None:
        metadata["fiducials_file"] = fid_path.name
    tracks = _tracks(trace, divisor, start_ns, file_fiducials, positions[0], file_orientations)
    warn_tool_frames(tracks, (times_ns - start_ns) / NS_PER_S, positions, trace_path)
    try:
        return Demonstration(times=(times_ns - start_ns) / NS_PER_S, positions=positions, fiducials=tracks,
                             start_ns=start_ns, metadata=metadata, orientations=orientations)
    except ValueError as exc:
        raise InputError(f"{trace_path}: not a usable demonstration ({exc})") from exc


def demo_seeds(seed: int, n: int) -> list[np.random.SeedSequence]:
    """One child SeedSequence per demonstration: child i depends on (seed, i) only, not on n."""
    return np.random.SeedSequence(seed).spawn(n)


def synthesise_set(scenario: str, *, n: int, seed: int, variant: str = "correct",
                   rate: float | None = None, turn_objects: bool = False) -> Iterator[Demonstration]:
    """Demonstration i from ``default_rng(SeedSequence(seed).spawn(n)[i])``, metadata with seed and index."""
    from ripcli.simulate import scenarios  # deferred: the scenario stack (stylus, scipy.signal) loads on use

    if n < 1:
        raise InputError(f"--demos must be at least 1, got {n}")
    options: dict[str, Any] = {} if rate is None else {"rate": float(rate)}
    if turn_objects:  # only then: the default scenario's demonstrations keep their bytes
        options["turn_objects"] = True
    for index, child in enumerate(demo_seeds(seed, n)):
        if scenario in scenarios.DETOUR_SCENARIOS:  # its route depends on the demonstration's index
            options["index"] = index
        demo = scenarios.synthesise(scenario, rng=np.random.default_rng(child), variant=variant, **options)
        # no n in the metadata: adding demonstrations leaves the earlier files byte-identical
        metadata = {**demo.metadata, "seed": seed, "demo_index": index, "ripcli_version": __version__}
        yield replace(demo, metadata=metadata)


def demo_file_name(index: int) -> str:
    return f"demo-{index:03d}.mcap"
