"""GrowingLog: a canonical log read record by record as it grows gives, at every prefix, the samples and
fiducials the offline reader gives for that prefix (``api.live.read_snapshot``), and falls back (says why)
wherever the offline reader would read the log differently."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from ripcli import recognise as recognition
from ripcli.api.live import LiveOptions, follow_recognise, read_snapshot
from ripcli.api.record import synthesise_set
from ripcli.errors import RipcliError
from ripcli.io import mcap as mcap_io
from ripcli.io.mcap.follow import McapFollower
from ripcli.io.mcap.growing import GrowingLog
from ripcli.io.mcap.schemas import POSE_TOPIC
from ripcli.io.mcap.writer import demonstration_bytes
from ripcli.io.model_file import load_model

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "fixtures" / "line-drawing" / "demo-001.mcap"
MODEL = ROOT / "fixtures" / "models" / "line-drawing-1.8.json"


def rewritten(data: bytes, *, chunked: bool, chunk_size: int = 4096, stamps_shift: int = 0) -> bytes:
    """``data``'s records re-written by the mcap writer (chunked or not, as a recorder would), optionally with
    the pose messages' log times moved off their stamps (``stamps_shift`` ns: no longer a canonical log)."""
    reader = make_reader(io.BytesIO(data))
    out = io.BytesIO()
    writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
                    use_chunking=chunked, enable_crcs=True)
    writer.start(profile=reader.get_header().profile, library="test")
    for record in reader.iter_metadata():
        writer.add_metadata(record.name, record.metadata)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    for schema, channel, message in reader.iter_messages(log_time_order=True):
        if schema.id not in schemas:
            schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
        if channel.id not in channels:
            channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                           schemas[schema.id], dict(channel.metadata))
        shift = stamps_shift if channel.topic == POSE_TOPIC else 0  # the log time moves, the stamp stays
        writer.add_message(channels[channel.id], message.log_time + shift, message.data, message.publish_time,
                           message.sequence)
    writer.finish()
    return out.getvalue()


def logs() -> dict[str, bytes]:
    """Canonical logs of every kind ripcli writes: 3-D with fiducials, 2-D, a turning oriented fiducial
    with the tool's orientation (pour), a brush on a turned canvas."""
    out = {"line-drawing fixture": FIXTURE.read_bytes()}
    for scenario in ("loop-2d-15", "pour", "brush"):
        demo = next(iter(synthesise_set(scenario, n=1, seed=3, rate=200.0)))
        out[scenario] = demonstration_bytes(demo)
    return out


LOGS = logs()


def grown(tmp_path: Path, data: bytes, cuts: list[int]) -> list[tuple[object, object]]:
    """Append ``data`` to a file up to each cut, follow it, and pair each GrowingLog take (accumulated) with
    read_snapshot of the follower's prefix then (None where the offline reader reads no demonstration)."""
    target = tmp_path / "growing.mcap"
    target.write_bytes(b"")
    pairs = []
    growing = GrowingLog(target)
    times, positions = [], []
    with McapFollower(target, idle=None, keep_new=True) as follower:
        for cut in [*cuts, len(data)]:
            with open(target, "ab") as handle:
                handle.write(data[target.stat().st_size:cut])
            while follower.poll_once().records:
                pass
            growing.feed(follower.take_new())
            samples = growing.take()
            if samples is not None:
                times.append(samples.times)
                positions.append(samples.positions)
            try:
                offline = read_snapshot(follower.prefix_path, str(target), LiveOptions())
            except RipcliError:
                offline = None
            if samples is None or not sum(len(t) for t in times):
                pairs.append((None, offline))
            else:
                pairs.append(((np.concatenate(times), np.vstack(positions), samples), offline))
    return pairs


def assert_same(mine: object, offline: object) -> None:
    if mine is None:
        assert offline is None or offline.n_samples < 2
        return
    times, positions, samples = mine
    assert offline is not None
    np.testing.assert_array_equal(times, offline.times)
    np.testing.assert_array_equal(positions, offline.positions)
    assert samples.start_ns == offline.start_ns and samples.n_dims == offline.n_dims
    assert samples.metadata == offline.metadata
    assert sorted(samples.fiducials) == sorted(offline.fiducials)
    for name, track in offline.fiducials.items():
        mine_track = samples.fiducials[name]
        np.testing.assert_array_equal(mine_track.times, track.times)
        np.testing.assert_array_equal(mine_track.positions, track.positions)
        if track.orientations is None:
            assert mine_track.orientations is None
        else:
            np.testing.assert_array_equal(mine_track.orientations, track.orientations)


@pytest.mark.parametrize("name", sorted(LOGS))
@pytest.mark.parametrize("chunked", [True, False], ids=["chunked", "unchunked"])
def test_every_prefix_reads_as_the_offline_reader_reads_it(tmp_path: Path, name: str, chunked: bool) -> None:
    data = rewritten(LOGS[name], chunked=chunked, chunk_size=2048)
    cuts = list(np.linspace(0, len(data), 23, dtype=int)[1:-1])
    pairs = grown(tmp_path, data, cuts)
    assert sum(mine is not None for mine, _ in pairs) >= 10  # the log was read as it grew, not only at its end
    for mine, offline in pairs:
        assert_same(mine, offline)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=10**6), min_size=1, max_size=12), st.booleans())
def test_any_cut_points_give_the_offline_prefix(tmp_path_factory: pytest.TempPathFactory, cuts: list[int],
                                                 chunked: bool) -> None:
    data = rewritten(LOGS["line-drawing fixture"], chunked=chunked, chunk_size=1024)
    points = sorted({cut % len(data) for cut in cuts})
    for mine, offline in grown(tmp_path_factory.mktemp("cuts"), data, points):
        assert_same(mine, offline)


def test_the_written_bytes_are_taken_once_and_in_order(tmp_path: Path) -> None:
    data = LOGS["line-drawing fixture"]
    target = tmp_path / "log.mcap"
    target.write_bytes(data)
    with McapFollower(target, idle=None, keep_new=True) as follower:
        taken = b""
        while not follower.poll_once().ended:
            taken += follower.take_new()
        taken += follower.take_new()
        assert follower.take_new() == b""
    assert taken == data


def test_a_log_whose_stamps_are_not_its_log_times_falls_back(tmp_path: Path) -> None:
    data = rewritten(LOGS["line-drawing fixture"], chunked=True, stamps_shift=1000)
    growing = GrowingLog(tmp_path / "x.mcap")
    growing.feed(data)
    assert growing.take() is None
    assert growing.fallback == "a header stamp differs from its log time (not a canonical log)"


def test_a_foreign_log_falls_back_naming_why(tmp_path: Path) -> None:
    growing = GrowingLog(tmp_path / "bag.mcap")
    growing.feed((ROOT / "fixtures" / "geomagic-bag.mcap").read_bytes())
    assert growing.take() is None
    assert growing.fallback is not None and growing.fallback.startswith("not a canonical log (")


def record_starts(data: bytes) -> list[int]:
    at, starts = 8, []
    while at + 9 <= len(data):
        starts.append(at)
        at += 9 + int.from_bytes(data[at + 1:at + 9], "little")
    return starts


@pytest.mark.parametrize("damage", ["opcode", "log time"])
def test_a_damaged_record_ends_the_scan_where_the_salvage_reader_ends(tmp_path: Path, damage: str) -> None:
    """An unknown opcode ends both scans there; a log time past 2262 (a u64 the salvage scan parses) is the
    offline reader's one-line LogError (it was an OverflowError traceback) and GrowingLog's fallback."""
    data = bytearray(rewritten(LOGS["line-drawing fixture"], chunked=False))
    starts = [at for at in record_starts(bytes(data)) if data[at] == 0x05]
    at = starts[len(starts) // 2]
    if damage == "opcode":
        data[at] = 0x00
    else:
        data[at + 15:at + 23] = b"\xff" * 8  # opcode, length, channel id, sequence, then the log time
    target = tmp_path / "damaged.mcap"
    target.write_bytes(bytes(data[:-200]))  # and no footer
    growing = GrowingLog(target)
    growing.feed(bytes(data[:-200]))
    samples = growing.take()
    if damage == "opcode":
        offline = read_snapshot(target, str(target), LiveOptions())
        assert samples is not None and growing.stopped and growing.fallback is None
        assert len(samples.times) == offline.n_samples
        assert 0.45 * len(starts) <= len(samples.times) <= 0.55 * len(starts)  # cut at the damage, mid-way
        np.testing.assert_array_equal(samples.positions, offline.positions)
    else:
        with pytest.raises(RipcliError, match=r"damaged\.mcap: a log time on /stylus/pose is past \d+ ns"):
            read_snapshot(target, str(target), LiveOptions())
        assert samples is None and growing.fallback == "a header stamp differs from its log time (not a canonical log)"


def test_following_a_canonical_file_reads_it_offline_once_at_the_end(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The real follower on a finished canonical file: the provisional updates come from GrowingLog (the
    offline reader runs once, for the final verdict), and the final equals offline recognition."""
    import ripcli.api.live as live_api

    calls = []
    real = live_api.read_snapshot

    def counted(*args, **kwargs):  # the real reader, counted
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(live_api, "read_snapshot", counted)
    target = tmp_path / "demo.mcap"
    target.write_bytes(rewritten(LOGS["line-drawing fixture"], chunked=True, chunk_size=1024))
    events: list[dict] = []
    model = load_model(MODEL)
    outcome = follow_recognise(str(target), [model], ["line"], events.append, LiveOptions(idle=1.0))
    assert len(calls) == 1
    assert sum(event["event"] == "progress" for event in events) >= 1
    offline = recognition.score_demonstrations([model], mcap_io.read_demonstration(target))[0]
    assert outcome.results[0].score.log_likelihood == pytest.approx(offline.log_likelihood, abs=1e-9)
