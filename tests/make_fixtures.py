"""Write the small logs in fixtures/, byte for byte reproducibly: ``python -m tests.make_fixtures fixtures``.

- ``line-drawing/demo-000.mcap`` .. ``demo-002.mcap``: ``ripcli record synth --demos 3 --seed 7 --rate 100``
- ``trace.csv`` + ``trace.fiducials.json`` (its sidecar) and ``trace.mcap``, the CSV replayed
- ``geomagic-bag.mcap``: a ROS 2 bag (profile ros2, cdr) with geometry_msgs/msg/PoseStamped in mm on
  /Geomagic/pose and tf2_msgs/msg/TFMessage on /tf_static; ``geomagic.mcap``, it replayed

``write_ros2_bag`` is also what the tests use to make real ROS 2 bags.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

import numpy as np
from mcap.writer import CompressionType, Writer

from ripcli import cdr, mcap_io, recording, scenarios

BAG_LIBRARY = "ripcli-tests ros2 bag"  # fixed: the mcap library's default names its version
TRACE_START_NS = 1_712_345_678_000_000_000


def write_ros2_bag(stream: IO[bytes], *, topic: str, times_ns: Sequence[int], positions: np.ndarray,
                   message_type: str = cdr.POSE_STAMPED, frame_id: str = "world",
                   stamps_ns: Sequence[int] | None = None,
                   tf_static: Mapping[str, Sequence[float]] | None = None,
                   tf: Sequence[tuple[int, str, Sequence[float]]] = (),
                   extra_pose_topics: Sequence[str] = (), little_endian: bool = True,
                   compression: CompressionType = CompressionType.ZSTD, chunk_size: int = 1 << 20) -> None:
    """A ROS 2 bag in MCAP as rosbag2 writes it: profile ros2, ros2msg schemas, cdr messages.

    Poses go on ``topic`` (and on each of ``extra_pose_topics``); header stamps are ``stamps_ns``
    (default: the log times). ``tf_static`` children and ``tf`` entries (time, child, xyz) hang
    under ``frame_id``.
    """
    writer = Writer(stream, compression=compression, chunk_size=chunk_size)
    writer.start(profile="ros2", library=BAG_LIBRARY)
    schema_ids = {name: writer.register_schema(name, "ros2msg", text.encode())
                  for name, text in cdr.MESSAGE_DEFINITIONS.items()}
    pose_channels = [writer.register_channel(t, "cdr", schema_ids[message_type])
                     for t in (topic, *extra_pose_topics)]
    stamps = list(times_ns) if stamps_ns is None else list(stamps_ns)
    t0 = int(times_ns[0])
    if tf_static:
        channel = writer.register_channel("/tf_static", "cdr", schema_ids[cdr.TF_MESSAGE])
        transforms = [cdr.Transform(t0, frame_id, child, tuple(xyz), (0.0, 0.0, 0.0, 1.0))
                      for child, xyz in tf_static.items()]
        writer.add_message(channel, t0, cdr.encode_tf_message(transforms, little_endian=little_endian), t0, 0)
    tf_channel = writer.register_channel("/tf", "cdr", schema_ids[cdr.TF_MESSAGE]) if tf else None
    events = sorted(tf)
    for i, (t, stamp, xyz) in enumerate(zip(times_ns, stamps, np.asarray(positions).tolist(), strict=True)):
        while events and events[0][0] <= t and tf_channel is not None:
            when, child, where = events.pop(0)
            payload = cdr.encode_tf_message(
                [cdr.Transform(when, frame_id, child, tuple(where), (0.0, 0.0, 0.0, 1.0))],
                little_endian=little_endian)
            writer.add_message(tf_channel, when, payload, when, 0)
        if message_type == cdr.POSE_STAMPED:
            payload = cdr.encode_pose_stamped(int(stamp), frame_id, tuple(xyz), little_endian=little_endian)
        else:
            payload = cdr.encode_point_stamped(int(stamp), frame_id, tuple(xyz), little_endian=little_endian)
        for channel in pose_channels:
            writer.add_message(channel, int(t), payload, int(t), i)
    writer.finish()


def trace_samples(n: int = 150, rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 3-D stroke with a little deterministic wobble: times ns (n,), positions m (n, 3)."""
    k = np.arange(n)
    times_ns = TRACE_START_NS + (k * (1e9 / rate)).astype(np.int64) + (k % 3)  # a little jitter
    s = k / (n - 1)
    wobble = np.random.default_rng(7).normal(scale=2e-4, size=(n, 3))
    positions = np.column_stack([0.1 * s, 0.05 * np.sin(np.pi * s), 0.02 + 0.01 * s]) + wobble
    return times_ns, positions


def write_trace_csv(path: Path, times_ns: np.ndarray, positions: np.ndarray) -> None:
    lines = ["t,x,y,z,button"]
    for t, (x, y, z) in zip(times_ns.tolist(), positions.tolist(), strict=True):
        sec, ns = divmod(t, 1_000_000_000)
        lines.append(f"{sec}.{ns:09d},{x!r},{y!r},{z!r},0")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


TRACE_FIDUCIALS = {"fiducials": {"start": [0.0, 0.0, 0.02], "target": [0.1, 0.0, 0.03]}}
BAG_TF = {"object/cup": (120.0, 40.0, 0.0), "object/paper": (-50.0, 10.0, 0.0)}  # mm


def build(out_dir: Path) -> list[Path]:
    """Write every fixture under ``out_dir``; the paths written, in order."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    synth_dir = out_dir / "line-drawing"
    synth_dir.mkdir(exist_ok=True)
    for index, demo in enumerate(recording.synthesise_set("line-drawing", n=3, seed=7, rate=100.0)):
        path = synth_dir / recording.demo_file_name(index)
        mcap_io.write_demonstration(path, demo)
        written.append(path)
    times_ns, positions = trace_samples()
    csv_path = out_dir / "trace.csv"
    write_trace_csv(csv_path, times_ns, positions)
    (out_dir / "trace.fiducials.json").write_text(json.dumps(TRACE_FIDUCIALS, indent=2) + "\n")
    mcap_io.write_demonstration(out_dir / "trace.mcap", recording.replay(csv_path))
    written += [csv_path, out_dir / "trace.fiducials.json", out_dir / "trace.mcap"]
    bag = out_dir / "geomagic-bag.mcap"
    with bag.open("wb") as handle:
        write_ros2_bag(handle, topic="/Geomagic/pose", times_ns=times_ns[:100],
                       positions=positions[:100] * 1000, tf_static=BAG_TF)
    replayed = recording.replay(bag, units="mm")
    mcap_io.write_demonstration(out_dir / "geomagic.mcap", replayed)
    written += [bag, out_dir / "geomagic.mcap"]
    written.append(write_new_scene(out_dir / "scenes" / "line-drawing-new.json"))
    return written


def write_new_scene(path: Path) -> Path:
    """A line-drawing scene none of the synthesised demonstrations used (make demo reproduces it)."""
    path.parent.mkdir(exist_ok=True)
    scene = scenarios.random_scene(np.random.default_rng(2026))
    fiducials = {name: [round(float(v), 4) for v in scene[name]] for name in sorted(scene)}
    path.write_text(json.dumps({"fiducials": fiducials}, indent=2) + "\n")
    return path


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m tests.make_fixtures OUT_DIR", file=sys.stderr)
        return 2
    for path in build(Path(argv[0])):
        print(f"{path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
