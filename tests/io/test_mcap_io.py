"""Canonical logs checked with the mcap library itself, exact round trips, CRCs, truncation, foreign logs."""

from __future__ import annotations

import io
import json
import struct
import warnings
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ripcli import __version__
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.errors import LogError, RipcliWarning
from ripcli.io import mcap as mcap_io
from tests.support.make_fixtures import POINT_STAMPED, POSE_STAMPED, write_ros2_bag

START_NS = 1_700_000_000_123_456_789


def make_demo(rng: np.random.Generator, n: int = 500, d: int = 3, rate: float = 100.0,
              fiducials: dict | None = None, **metadata: object) -> Demonstration:
    positions = np.cumsum(rng.normal(scale=1e-3, size=(n, d)), axis=0)
    if fiducials is None:
        fiducials = {"cup": FiducialTrack.fixed(np.full(d, 0.1)),
                     "paper": FiducialTrack(times=[0.0, 1.5, 3.0], positions=rng.normal(size=(3, d)))}
    return Demonstration(times=np.arange(n) / rate, positions=positions, fiducials=fiducials,
                         start_ns=START_NS, metadata={"scenario": "test", "seed": 11, **metadata})


def mcap_view(path: Path) -> dict:
    """Everything the tests look at, read with the mcap library directly."""
    with path.open("rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        messages = {}
        for schema, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append((schema, channel, message))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return {"header": header, "summary": summary, "messages": messages, "metadata": metadata}


def test_layout_read_with_the_mcap_library(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = make_demo(rng)
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    view = mcap_view(path)
    assert view["header"].profile == "" and view["header"].library == f"ripcli {__version__}"
    summary = view["summary"]
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/stylus/pose", "/tf", "/scene/objects"}
    expected = {"/stylus/pose": "foxglove.PoseInFrame", "/tf": "foxglove.FrameTransforms",
                "/scene/objects": "foxglove.SceneUpdate"}
    for topic, name in expected.items():
        schema = summary.schemas[channels[topic].schema_id]
        encodings = (schema.encoding, channels[topic].message_encoding)
        assert (schema.name, *encodings) == (name, "jsonschema", "json")
        assert json.loads(schema.data)["title"] == name
    counts = summary.statistics.channel_message_counts
    assert counts[channels["/stylus/pose"].id] == 500
    assert counts[channels["/tf"].id] == 3  # start, and the paper's two moves
    assert counts[channels["/scene/objects"].id] == 1
    assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    assert [i.name for i in summary.metadata_indexes] == ["ripcli.demonstration"]
    poses = view["messages"]["/stylus/pose"]
    ns = START_NS + np.rint(demo.times * 1e9).astype(np.int64)
    assert [m.log_time for _, _, m in poses] == ns.tolist()
    assert all(m.publish_time == m.log_time for _, _, m in poses)
    assert [m.sequence for _, _, m in poses] == list(range(500))
    first = json.loads(poses[0][2].data)
    assert first["frame_id"] == "world" and first["pose"]["orientation"] == {"x": 0, "y": 0, "z": 0, "w": 1}
    assert first["timestamp"] == {"sec": START_NS // 10**9, "nsec": START_NS % 10**9}
    assert [first["pose"]["position"][k] for k in "xyz"] == demo.positions[0].tolist()


def test_footer_and_crcs_are_present(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, make_demo(rng, n=50))
    data = path.read_bytes()
    summary_start, summary_offset_start, summary_crc = struct.unpack_from("<QQI", data, len(data) - 8 - 20)
    assert summary_start and summary_offset_start and summary_crc
    opcode, length, data_crc = struct.unpack_from("<BQI", data, summary_start - 13)
    assert (opcode, length) == (0x0F, 4) and data_crc != 0


def test_every_message_matches_its_json_schema(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, make_demo(rng, n=20))
    for topic, items in mcap_view(path)["messages"].items():
        for schema, _, message in items:
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
        assert items, topic


def test_tf_and_scene_messages(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = make_demo(rng)
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    messages = mcap_view(path)["messages"]
    tf = [(m.log_time, json.loads(m.data)) for _, _, m in messages["/tf"]]
    assert [t for t, _ in tf] == [START_NS, START_NS + 1_500_000_000, START_NS + 3_000_000_000]
    assert [[x["child_frame_id"] for x in body["transforms"]] for _, body in tf] == [
        ["object/cup", "object/paper"], ["object/paper"], ["object/paper"]]
    assert all(x["parent_frame_id"] == "world" for _, body in tf for x in body["transforms"])
    moved = tf[2][1]["transforms"][0]["translation"]
    assert [moved[k] for k in "xyz"] == demo.fiducials["paper"].positions[2].tolist()
    scene = json.loads(messages["/scene/objects"][0][2].data)
    assert [(e["id"], e["frame_id"], e["frame_locked"]) for e in scene["entities"]] == [
        ("cup", "object/cup", True), ("paper", "object/paper", True)]
    assert scene["entities"][0]["texts"][0]["text"] == "cup" and len(scene["entities"][0]["spheres"]) == 1


def test_metadata_record(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, make_demo(rng, extra=[1, 2], seed=np.int64(11)))
    record = mcap_view(path)["metadata"]["ripcli.demonstration"]
    assert list(record) == sorted(record)
    values = {k: json.loads(v) for k, v in record.items()}
    assert values["scenario"] == "test" and values["seed"] == 11 and values["extra"] == [1, 2]
    assert values["units"] == "m" and values["n_dims"] == 3 and values["rate"] == 100.0
    assert values["ripcli_version"] == __version__ and values["source"] is None
    frames = {"positions": "world", "fiducials": {"cup": "object/cup", "paper": "object/paper"}}
    assert values["frames"] == frames


def test_round_trip_is_exact(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = make_demo(rng)
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    again = mcap_io.read_demonstration(path)
    assert again.start_ns == START_NS
    assert again.times.tobytes() == demo.times.tobytes()  # k / 100 survives the 1 ns quantisation
    assert again.positions.tobytes() == demo.positions.tobytes()
    assert list(again.fiducials) == ["cup", "paper"]
    paper = again.fiducials["paper"]
    assert paper.times.tolist() == [0.0, 1.5, 3.0]
    assert paper.positions.tobytes() == demo.fiducials["paper"].positions.tobytes()
    assert again.metadata["scenario"] == "test" and again.metadata["n_dims"] == 3


def test_bytes_are_deterministic_and_rewrite_is_idempotent(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = make_demo(rng)
    first = mcap_io.demonstration_bytes(demo)
    assert mcap_io.demonstration_bytes(demo) == first
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    assert path.read_bytes() == first
    assert mcap_io.demonstration_bytes(mcap_io.read_demonstration(path)) == first


def test_2d_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = make_demo(rng, n=100, d=2)
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    poses = mcap_view(path)["messages"]["/stylus/pose"]
    assert all(json.loads(m.data)["pose"]["position"]["z"] == 0.0 for _, _, m in poses)
    again = mcap_io.read_demonstration(path)
    assert again.n_dims == 2 and again.positions.shape == (100, 2)
    assert again.positions.tobytes() == demo.positions.tobytes()
    assert again.fiducials["cup"].positions.shape == (1, 2)


def test_no_fiducials_and_late_fiducial_updates(tmp_path: Path, rng: np.random.Generator) -> None:
    bare = make_demo(rng, n=10, fiducials={})
    path = tmp_path / "bare.mcap"
    mcap_io.write_demonstration(path, bare)
    assert mcap_io.read_demonstration(path).fiducials == {}
    track = FiducialTrack(times=[0.0, 50.0], positions=[[0, 0, 0], [1, 1, 1]])
    late = make_demo(rng, n=10, fiducials={"a": track})
    mcap_io.write_demonstration(path, late)
    assert mcap_io.read_demonstration(path).fiducials["a"].times.tolist() == [0.0, 50.0]


sample_gaps = st.lists(st.integers(1, 10**12), min_size=1, max_size=40)
coordinates = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=40)
@given(start=st.integers(0, 2**62), gaps=sample_gaps, data=st.data())
def test_property_ns_and_float_bits_survive(tmp_path_factory: pytest.TempPathFactory, start: int,
                                            gaps: list[int], data: st.DataObject) -> None:
    ns = start + np.concatenate([[0], np.cumsum(gaps)]).astype(np.int64)
    positions = np.array(data.draw(st.lists(st.tuples(coordinates, coordinates, coordinates),
                                            min_size=len(ns), max_size=len(ns))))
    demo = Demonstration(times=(ns - ns[0]) / 1e9, positions=positions, fiducials={}, start_ns=int(ns[0]))
    path = tmp_path_factory.mktemp("prop") / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    poses = mcap_view(path)["messages"]["/stylus/pose"]
    assert [m.log_time for _, _, m in poses] == ns.tolist()
    again = mcap_io.read_demonstration(path)
    assert again.start_ns == int(ns[0]) and again.times.tobytes() == demo.times.tobytes()
    assert again.positions.view(np.uint64).tolist() == positions.view(np.uint64).tolist()


def flip(path: Path, offset: int) -> Path:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x40
    out = path.with_name("flipped.mcap")
    out.write_bytes(bytes(data))
    return out


def test_flipped_byte_in_a_chunk_is_an_error(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, make_demo(rng))
    with path.open("rb") as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[0]
    bad = flip(path, chunk.chunk_start_offset + chunk.chunk_length // 2)
    with pytest.raises(LogError, match="flipped.mcap: data CRC mismatch"):
        mcap_io.read_demonstration(bad)


def test_chunk_crc_alone_catches_corruption(tmp_path: Path) -> None:
    """A file without a data-section CRC still has chunk CRCs; those catch a flipped byte."""
    buffer = io.BytesIO()
    writer = Writer(buffer, compression=CompressionType.NONE, enable_data_crcs=False)
    writer.start(profile="", library="test")
    schema = writer.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
    channel = writer.register_channel("/stylus/pose", "json", schema)
    for i in range(20):
        payload = json.dumps({"timestamp": {"sec": i, "nsec": 0}, "frame_id": "world",
                              "pose": {"position": {"x": 1.0, "y": 2.0, "z": 3.0},
                                       "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}).encode()
        writer.add_message(channel, i * 10**9, payload, i * 10**9, i)
    writer.finish()
    path = tmp_path / "plain.mcap"
    path.write_bytes(buffer.getvalue())
    assert mcap_io.read_demonstration(path).n_samples == 20
    with path.open("rb") as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[0]
    bad = flip(path, chunk.chunk_start_offset + chunk.chunk_length - 30)  # inside the last payload
    with pytest.raises(LogError, match="corrupt MCAP \\(crc validation failed"):
        mcap_io.read_demonstration(bad)


def test_flipped_byte_in_the_summary_is_an_error(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, make_demo(rng, n=50))
    data = path.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    with pytest.raises(LogError, match="summary CRC mismatch"):
        mcap_io.read_demonstration(flip(path, summary_start + 20))


def test_truncated_log_is_refused_by_the_strict_reader_and_salvaged_by_read_pose_log(
        tmp_path: Path, rng: np.random.Generator) -> None:
    demo = make_demo(rng, n=8000, rate=1000.0)  # several 256 KiB chunks
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(LogError, match=r"cut.mcap: truncated MCAP \(no footer\) - \d+ pose samples over "
                                       r"[0-9.]+ s are readable; salvage them with `ripcli record replay"):
        mcap_io.read_demonstration(cut)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = mcap_io.read_pose_log(cut)
    assert log.truncated and 0 < len(log.times_ns) < 8000
    n = len(log.times_ns)
    messages = [str(w.message) for w in caught if issubclass(w.category, RipcliWarning)]
    assert messages == [f"{cut}: truncated MCAP; recovered {n} samples on /stylus/pose spanning "
                        f"{(n - 1) / 1000:.3f} s (the rest is lost)"]
    assert log.positions.tobytes() == demo.positions[:n].tobytes()
    assert log.metadata["scenario"] == "test"  # the metadata record sits before the first chunk


def test_truncated_to_nothing(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, make_demo(rng, n=50))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:300])
    with pytest.raises(LogError, match="no complete chunk of pose samples - nothing can be recovered"):
        mcap_io.read_pose_log(cut)


@pytest.mark.parametrize(("content", "message"), [
    (b"t,x,y\n0,1,2\n", "not an MCAP file (starts with b't,x,y\\n0,'"),
    (b"", "not an MCAP file"),
])
def test_not_an_mcap(tmp_path: Path, content: bytes, message: str) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(LogError) as info:
        mcap_io.read_demonstration(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no such file"):
        mcap_io.read_demonstration(tmp_path / "none.mcap")
    with pytest.raises(LogError, match="is a directory"):
        mcap_io.read_demonstration(tmp_path)


# --------------------------------------------------------------------------- foreign logs
def bag(tmp_path: Path, name: str = "bag.mcap", **options: object) -> Path:
    path = tmp_path / name
    options.setdefault("topic", "/phantom/pose")
    options.setdefault("times_ns", [10**9 + 10**7 * k for k in range(30)])
    options.setdefault("positions", np.arange(90, dtype=np.float64).reshape(30, 3) / 7.0)
    return write_ros2_bag(path, **options)


def test_ros2_bag_pose_stamped_found_by_type(tmp_path: Path) -> None:
    positions = np.arange(90, dtype=np.float64).reshape(30, 3) / 7.0
    stamps = [5 * 10**9 + 10**7 * k + 3 for k in range(30)]
    path = bag(tmp_path, positions=positions, stamps_ns=stamps, tf_static={"object/cup": (1.0, 2.0, 3.0)},
               tf=[(10**9 + 10**8, "object/box", (4.0, 5.0, 6.0)),
                   (10**9 + 2 * 10**8, "object/box", (7.0, 8.0, 9.0))])
    log = mcap_io.read_pose_log(path)
    assert log.topic == "/phantom/pose" and log.schema_name == POSE_STAMPED and log.profile == "ros2"
    assert log.time_source == "header.stamp" and log.times_ns.tolist() == stamps
    assert log.positions.tobytes() == positions.tobytes() and log.frame_id == "world"
    assert log.fiducials["cup"][1].tolist() == [[1.0, 2.0, 3.0]]
    assert log.fiducials["cup"][0].tolist() == [stamps[0]]  # static: from the first sample
    box_times, box_points = log.fiducials["box"]
    # /tf stamps are log times here (10**9 + ...) before the first pose stamp: both collapse onto it
    assert box_times.tolist() == [stamps[0]] and box_points.tolist() == [[7.0, 8.0, 9.0]]


def test_zero_stamps_use_log_time_and_mixed_stamps_warn(tmp_path: Path) -> None:
    times = [10**9 + 10**7 * k for k in range(30)]
    log = mcap_io.read_pose_log(bag(tmp_path, stamps_ns=[0] * 30))
    assert log.time_source == "log_time" and log.times_ns.tolist() == times
    mixed = [0] + [7 * 10**9 + k for k in range(1, 30)]
    with pytest.warns(RipcliWarning, match="1 of 30 messages on /phantom/pose have a zero header stamp"):
        log = mcap_io.read_pose_log(bag(tmp_path, "mixed.mcap", stamps_ns=mixed))
    assert log.time_source == "log_time"


def test_a_first_stamp_of_zero_in_sim_time_keeps_the_stamps(tmp_path: Path) -> None:
    """Simulated time starts at 0: stamps 0, 10, 20 ms ... are header stamps, not unset ones (the bag's
    receive times, 1 s later here, were taken for every sample)."""
    sim = [10**7 * k for k in range(30)]
    log = mcap_io.read_pose_log(bag(tmp_path, "sim.mcap", stamps_ns=sim))
    assert log.time_source == "header.stamp" and log.times_ns.tolist() == sim
    late = [0] + [10**7 * k for k in range(100, 129)]  # the next stamp a second later: 0 was unset
    with pytest.warns(RipcliWarning, match="1 of 30 messages on /phantom/pose have a zero header stamp"):
        assert mcap_io.read_pose_log(bag(tmp_path, "late.mcap", stamps_ns=late)).time_source == "log_time"


def test_point_stamped_big_endian(tmp_path: Path) -> None:
    path = bag(tmp_path, topic="/omni1_pose", message_type=POINT_STAMPED, little_endian=False)
    log = mcap_io.read_pose_log(path)
    assert log.schema_name == POINT_STAMPED and log.positions[3].tolist() == [9 / 7, 10 / 7, 11 / 7]


def test_tf_children_of_other_frames_are_not_fiducials(tmp_path: Path) -> None:
    path = bag(tmp_path, frame_id="base", tf_static={"object/cup": (1.0, 2.0, 3.0), "tool": (0.0, 0.0, 1.0)})
    log = mcap_io.read_pose_log(path)
    assert sorted(log.fiducials) == ["cup", "tool"] and log.frame_id == "base"


def test_topic_choice_errors(tmp_path: Path) -> None:
    two = bag(tmp_path, "two.mcap", extra_pose_topics=["/Geomagic/pose"])
    with pytest.raises(LogError, match=r"two.mcap: several pose topics: /Geomagic/pose \(geometry_msgs/msg/"
                                       r"PoseStamped\), /phantom/pose \(.*\) \(choose one with --topic\)"):
        mcap_io.read_pose_log(two)
    assert mcap_io.read_pose_log(two, topic="/Geomagic/pose").topic == "/Geomagic/pose"
    with pytest.raises(LogError, match="no topic /nope; found /Geomagic/pose, /phantom/pose"):
        mcap_io.read_pose_log(two, topic="/nope")
    with_tf = bag(tmp_path, "tf.mcap", tf_static={"object/cup": (0.0, 0.0, 0.0)})
    with pytest.raises(LogError, match="/tf_static carries unsupported message type tf2_msgs/msg/TFMessage"):
        mcap_io.read_pose_log(with_tf, topic="/tf_static")


def test_no_pose_topic_lists_what_is_there(tmp_path: Path) -> None:
    buffer = io.BytesIO()
    writer = Writer(buffer)
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema("sensor_msgs/msg/Imu", "ros2msg", b"")
    channel = writer.register_channel("/imu", "cdr", schema)
    writer.add_message(channel, 1, b"\x00\x01\x00\x00", 1, 0)
    writer.finish()
    path = tmp_path / "imu.mcap"
    path.write_bytes(buffer.getvalue())
    with pytest.raises(LogError, match=r"imu.mcap: no pose topic; found /imu \(sensor_msgs/msg/Imu\) "
                                       r"\(use --topic"):
        mcap_io.read_pose_log(path)
    with pytest.raises(LogError, match="not a ripcli demonstration log - no /stylus/pose topic"):
        mcap_io.read_demonstration(path)


def test_corrupt_cdr_payload_names_the_message(tmp_path: Path) -> None:
    buffer = io.BytesIO()
    writer = Writer(buffer)
    writer.start(profile="ros2", library="test")
    source = bag(tmp_path, "good.mcap", times_ns=[10**9], positions=np.array([[1.0, 2.0, 3.0]]))
    with source.open("rb") as handle:
        reader = make_reader(handle)
        (ros_schema,) = [s for s in reader.get_summary().schemas.values() if s.name == POSE_STAMPED]
        good = next(m.data for _, _, m in reader.iter_messages())
    schema = writer.register_schema(POSE_STAMPED, "ros2msg", ros_schema.data)
    channel = writer.register_channel("/phantom/pose", "cdr", schema)
    writer.add_message(channel, 10**9, good, 10**9, 0)
    writer.add_message(channel, 2 * 10**9, good[:30], 2 * 10**9, 1)
    writer.finish()
    path = tmp_path / "bad.mcap"
    path.write_bytes(buffer.getvalue())
    with pytest.raises(LogError, match="message 1 on /phantom/pose is not a valid "
                                       "geometry_msgs/msg/PoseStamped"):
        mcap_io.read_pose_log(path)


def foxglove_log(path: Path, payloads: list[dict], log_times: list[int]) -> Path:
    """A Foxglove-style log from some other writer: no ripcli metadata, its own JSON layout."""
    buffer = io.BytesIO()
    writer = Writer(buffer)
    writer.start(profile="", library="other")
    schema = writer.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
    channel = writer.register_channel("/hand", "json", schema)
    for t, body in zip(log_times, payloads, strict=True):
        writer.add_message(channel, t, json.dumps(body, indent=1).encode(), t, 0)
    writer.finish()
    path.write_bytes(buffer.getvalue())
    return path


def test_foxglove_style_log_other_layout_uses_the_strict_decoder(tmp_path: Path) -> None:
    bodies = [{"pose": {"orientation": {"w": 1, "x": 0, "y": 0, "z": 0},
                        "position": {"z": 3, "y": 2.5, "x": -k}},
               "frame_id": "map", "timestamp": {"nsec": 5, "sec": 100 + k}} for k in range(5)]
    log_times = [7 + k for k in (4, 3, 2, 1, 0)]  # stamps decide the order
    log = mcap_io.read_pose_log(foxglove_log(tmp_path / "f.mcap", bodies, log_times))
    assert log.time_source == "header.stamp"
    assert log.times_ns.tolist() == [(100 + k) * 10**9 + 5 for k in range(5)]
    assert log.positions.tolist() == [[-k, 2.5, 3.0] for k in range(5)] and log.frame_id == "map"
    assert log.metadata == {}


def test_foxglove_style_bad_messages(tmp_path: Path) -> None:
    body = {"timestamp": {"sec": 1, "nsec": 0}, "frame_id": "w",
            "pose": {"position": {"x": 1, "y": True, "z": 0},
                     "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    path = foxglove_log(tmp_path / "b.mcap", [body, body], [1, 2])
    with pytest.raises(LogError, match="message 0 on /hand is not a foxglove.PoseInFrame "
                                       "\\(missing or invalid pose.position.y\\)"):
        mcap_io.read_pose_log(path)


def test_repeated_sample_times_are_an_error(tmp_path: Path) -> None:
    body = {"timestamp": {"sec": 1, "nsec": 0}, "frame_id": "w",
            "pose": {"position": {"x": 1, "y": 2, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    path = foxglove_log(tmp_path / "r.mcap", [body, body], [1, 2])
    with pytest.raises(LogError, match="two samples on /hand at 1000000000 ns \\(header.stamp\\)"):
        mcap_io.read_pose_log(path)


@pytest.mark.parametrize("payload", [
    b'{"timestamp":{"sec":1,"nsec":2},"frame_id":"world","pose":{"position":{"x":1.5,"y":-2e-05,"z":0},'
    b'"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}}',
    b'{"pose":{"position":{"x":1.5,"y":-2e-05,"z":0}},"timestamp":{"sec":1,"nsec":2},"frame_id":"world"}',
    b'{"timestamp":{"sec":1,"nsec":2},"pose":{"position":{"x":1.5,"y":-2E-5,"z":0.0}}}',
    b'{ "timestamp" : {"sec":1,"nsec":2}, "pose" : { "position" : {"x":1.5, "y":-0.00002, "z":-0.0} } }',
])
def test_fast_and_strict_json_decoders_agree(payload: bytes) -> None:
    path = Path("p.mcap")
    strict = mcap_io.strict_pose_json(path, "/t", [payload] * 3)
    decoded = mcap_io.decode_pose_json(path, "/t", [payload] * 3, want_stamps=True)
    assert decoded[0].tolist() == strict[0].tolist() == [[1.5, -2e-05, 0.0]] * 3
    assert decoded[1].tolist() == strict[1].tolist() == [10**9 + 2] * 3


def test_fast_decoder_declines_ambiguous_layouts() -> None:
    canonical = (b'{"timestamp":{"sec":1,"nsec":2},"frame_id":"world","pose":{"position":{"x":1,"y":2,"z":3},'
                 b'"orientation":{"x":0,"y":0,"z":0,"w":1}}}')
    assert mcap_io.fast_pose_json([canonical], want_stamps=True) is not None
    doubled = canonical[:-1] + b',"extra":{"pose":{"position":{"x":9,"y":9,"z":9}}}}'
    assert mcap_io.fast_pose_json([doubled, canonical], want_stamps=False) is None
    nan = canonical.replace(b'"x":1', b'"x":NaN')
    assert mcap_io.fast_pose_json([nan], want_stamps=False) is None


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
def test_chunk_walker_yields_what_the_mcap_library_yields(tmp_path: Path,
                                                          compression: CompressionType) -> None:
    """ripcli walks chunks itself for speed; it must see exactly the library's messages, in file order."""
    positions = np.random.default_rng(3).normal(size=(3000, 3))
    source = write_ros2_bag(tmp_path / "rosbags.mcap", topic="/phantom/pose",
                            times_ns=[10**9 + 10**6 * k for k in range(3000)],
                            positions=positions, tf_static={"object/cup": (1.0, 2.0, 3.0)})
    path = tmp_path / "many.mcap"
    with source.open("rb") as handle, path.open("wb") as out:  # re-chunked: rosbags writes zstd only
        reader = make_reader(handle)
        writer = Writer(out, compression=compression, chunk_size=64 * 1024)
        writer.start(profile="ros2", library="test")
        summary = reader.get_summary()
        schema_ids = {i: writer.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channel_ids = {i: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id])
                       for i, c in summary.channels.items()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)
        writer.finish()
    with mcap_io.load_content(path, salvage=False) as content:  # streamed: payloads read back chunk by chunk
        found = {channel_id: (list(payloads), list(log_times))
                 for channel_id, (payloads, log_times) in content.messages.items()}
    with path.open("rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        assert len(reader.get_summary().chunk_indexes) > 1
        expected: dict[int, tuple[list, list]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            expected.setdefault(channel.id, ([], []))
            expected[channel.id][0].append(message.data)
            expected[channel.id][1].append(message.log_time)
    assert found == expected


def test_unchunked_log_is_read_record_by_record(tmp_path: Path) -> None:
    buffer = io.BytesIO()
    writer = Writer(buffer, use_chunking=False)
    writer.start(profile="", library="other")
    schema = writer.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
    channel = writer.register_channel("/stylus/pose", "json", schema)
    for i in range(5):
        body = {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "world",
                "pose": {"position": {"x": i / 3, "y": 0.5, "z": -1.0}}}
        writer.add_message(channel, 100 + i, json.dumps(body).encode(), 100 + i, i)
    writer.finish()
    path = tmp_path / "flat.mcap"
    path.write_bytes(buffer.getvalue())
    demo = mcap_io.read_demonstration(path)
    assert demo.start_ns == 100 and demo.times.tolist() == [0, 1e-9, 2e-9, 3e-9, 4e-9]
    assert demo.positions[:, 0].tolist() == [i / 3 for i in range(5)]


def oriented_demo(rng: np.random.Generator, n: int = 300) -> Demonstration:
    """A 3-D trace turning through more than a half turn (so -q neighbours would appear unchecked)."""
    from scipy.spatial.transform import Rotation

    angles = np.linspace(0.0, 1.8 * np.pi, n)[:, None] * np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    quats = (Rotation.from_rotvec(angles) * Rotation.from_rotvec(rng.normal(0, 1e-3, (n, 3)))).as_quat()
    return Demonstration(
        times=np.arange(n) / 100.0, positions=np.cumsum(rng.normal(scale=1e-3, size=(n, 3)), axis=0),
        fiducials={"cup": FiducialTrack.fixed([0.1, 0.0, 0.0], [0.0, 0.0, 0.6, 0.8])}, start_ns=START_NS,
        metadata={"scenario": "test"}, orientations=quats)


def test_the_tool_orientation_is_on_stylus_pose_as_foxglove_reads_it(tmp_path: Path, rng: np.random.Generator) -> None:
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from google.protobuf import json_format

    demo = oriented_demo(rng)
    path = tmp_path / "o.mcap"
    mcap_io.write_demonstration(path, demo)
    view = mcap_view(path)
    poses = view["messages"]["/stylus/pose"]
    assert {(s.name, s.encoding, c.message_encoding) for s, c, _ in poses} == {
        ("foxglove.PoseInFrame", "jsonschema", "json")}
    written = []
    for schema, _, message in poses:
        document = json.loads(message.data)
        jsonschema.validate(document, json.loads(schema.data))
        # Foxglove's own message definition takes every field (a misspelt key would be refused)
        proto = json_format.ParseDict({k: v for k, v in document.items() if k != "timestamp"}, PoseInFrame())
        written.append([getattr(proto.pose.orientation, k) for k in "xyzw"])
    assert np.array_equal(np.array(written), demo.orientations)
    assert view["metadata"]["ripcli.demonstration"]["tool_orientation"] == "true"
    back = mcap_io.read_demonstration(path)
    assert np.array_equal(back.orientations, demo.orientations)  # exact, bit for bit
    assert mcap_io.demonstration_bytes(back) == path.read_bytes()  # a rewrite is idempotent
    assert np.all(np.einsum("ij,ij->i", back.orientations[1:], back.orientations[:-1]) > 0)


def test_a_position_only_log_stays_position_only(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = make_demo(rng)
    path = tmp_path / "p.mcap"
    mcap_io.write_demonstration(path, demo)
    assert "tool_orientation" not in mcap_view(path)["metadata"]["ripcli.demonstration"]
    assert mcap_io.read_demonstration(path).orientations is None
    # the identity poses are read and not held (issue 29: 32 B/sample of a long log), and stand for nothing
    assert mcap_io.read_pose_log(path).orientations is None
    assert mcap_io.tool_orientations(path, mcap_io.read_pose_log(path)) is None
