"""``ripcli record``: replay and synth through the real CLI, every bad input, and the fixtures."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from ripcli.api import record as recording
from ripcli.cli import cli
from ripcli.io import mcap as mcap_io
from tests.support.environment import RIPCLI
from tests.support.make_fixtures import build, trace_samples, write_ros2_bag, write_trace_csv

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def trace(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    times_ns, positions = trace_samples(n=60)
    path = tmp_path / "stroke.csv"
    write_trace_csv(path, times_ns, positions)
    return path, times_ns, positions


def log_times(path: Path) -> list[int]:
    with path.open("rb") as handle:
        return [m.log_time for _, _, m in make_reader(handle).iter_messages(topics=["/stylus/pose"])]


# --------------------------------------------------------------------------- replay
def test_replay_csv_preserves_every_sample(tmp_path: Path, trace: tuple) -> None:
    path, times_ns, positions = trace
    out = tmp_path / "stroke.mcap"
    result = run("record", "replay", path, "-o", out)
    assert result.exit_code == 0, result.output
    assert result.stdout == ""
    assert "Recorded demonstrations" in result.stderr and "60" in result.stderr
    assert log_times(out) == times_ns.tolist()
    demo = mcap_io.read_demonstration(out)
    assert demo.start_ns == int(times_ns[0]) and demo.positions.tobytes() == positions.tobytes()
    assert list(demo.fiducials) == ["start"]  # none given: the first sample becomes `start`
    assert demo.fiducials["start"].positions.tobytes() == positions[:1].tobytes()
    assert demo.metadata["source"] == "replay" and demo.metadata["input"] == "stroke.csv"


@settings(max_examples=25)
@given(gaps=st.lists(st.integers(1, 10**10), min_size=1, max_size=30), data=st.data())
def test_property_csv_to_log_is_exact(tmp_path_factory: pytest.TempPathFactory, gaps: list[int],
                                      data: st.DataObject) -> None:
    times_ns = np.concatenate([[data.draw(st.integers(0, 2**60))], gaps]).cumsum()
    coordinate = st.floats(allow_nan=False, allow_infinity=False)
    positions = np.array(data.draw(st.lists(st.tuples(coordinate, coordinate), min_size=len(times_ns),
                                            max_size=len(times_ns))))
    folder = tmp_path_factory.mktemp("csv")
    write_trace_csv_2d = folder / "t.csv"
    lines = ["t,x,y"] + [f"{t // 10**9}.{t % 10**9:09d},{x!r},{y!r}" for t, (x, y) in zip(
        times_ns.tolist(), positions.tolist(), strict=True)]
    write_trace_csv_2d.write_text("\n".join(lines) + "\n")
    out = folder / "t.mcap"
    mcap_io.write_demonstration(out, recording.replay(write_trace_csv_2d, units="m"))
    assert log_times(out) == times_ns.tolist()
    demo = mcap_io.read_demonstration(out)
    assert demo.n_dims == 2
    assert demo.positions.view(np.uint64).tolist() == positions.view(np.uint64).tolist()


def test_sidecar_and_explicit_fiducials(tmp_path: Path, trace: tuple) -> None:
    path, _, _ = trace
    (tmp_path / "stroke.fiducials.json").write_text(json.dumps({"fiducials": {"cup": [0.1, 0.2, 0.0]}}))
    out = tmp_path / "a.mcap"
    assert run("record", "replay", path, "-o", out).exit_code == 0
    demo = mcap_io.read_demonstration(out)
    assert sorted(demo.fiducials) == ["cup", "start"]
    assert demo.metadata["fiducials_file"] == "stroke.fiducials.json"
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"fiducials": {"start": [1.0, 1.0, 1.0], "box": [0.0, 0.0, 0.5]}}))
    assert run("record", "replay", path, "-o", out, "--fiducials", other).exit_code == 0
    demo = mcap_io.read_demonstration(out)
    assert sorted(demo.fiducials) == ["box", "start"]
    assert demo.fiducials["start"].positions.tolist() == [[1.0, 1.0, 1.0]]  # given start is kept


def test_replay_warns_without_a_fiducial_file(tmp_path: Path, trace: tuple) -> None:
    path, _, _ = trace
    result = run("record", "replay", path, "-o", tmp_path / "a.mcap")
    assert result.exit_code == 0
    assert "ripcli: warning: " in result.stderr
    assert "no fiducial file (looked for stroke.fiducials.json" in result.stderr
    (tmp_path / "stroke.fiducials.json").write_text(json.dumps({"fiducials": {"cup": [0.1, 0.2, 0.0]}}))
    quiet = run("record", "replay", path, "-o", tmp_path / "b.mcap")
    assert quiet.exit_code == 0 and "warning" not in quiet.stderr


@pytest.mark.parametrize(("scale", "interval"), [(1000, "20 s"), (1_000_000_000, "2e+07 s")])
def test_replay_warns_when_t_reads_as_milliseconds_or_nanoseconds(tmp_path: Path, scale: int, interval: str) -> None:
    """t written in ms (or ns) at 50 Hz reads as one sample every 20 s (or 231 days): a warning says so."""
    path = tmp_path / "ms.csv"
    rows = "".join(f"{k * 20 * scale // 1000},{0.001 * k},0,0\n" for k in range(50))
    path.write_text("t,x,y,z\n" + rows)
    (tmp_path / "ms.fiducials.json").write_text(json.dumps({"fiducials": {"cup": [0.1, 0.2, 0.0]}}))
    result = run("record", "replay", path, "-o", tmp_path / "a.mcap")
    assert result.exit_code == 0
    assert f"one sample every {interval} (median) - t must be in seconds; is it in ms or ns?" in result.stderr
    if scale == 1000:  # resampling does not hide it: the trace's own clock is what is checked
        resampled = run("record", "replay", path, "-o", tmp_path / "r.mcap", "--rate", "100")
        assert resampled.exit_code == 0 and "one sample every 20 s (median)" in resampled.stderr
    fine = tmp_path / "s.csv"
    fine.write_text("t,x,y,z\n" + "".join(f"{k * 0.02:.2f},{0.001 * k},0,0\n" for k in range(50)))
    (tmp_path / "s.fiducials.json").write_text(json.dumps({"fiducials": {"cup": [0.1, 0.2, 0.0]}}))
    assert "warning" not in run("record", "replay", fine, "-o", tmp_path / "b.mcap").stderr


def test_units_mm_divide_by_1000(tmp_path: Path, trace: tuple) -> None:
    path, _, positions = trace
    out = tmp_path / "mm.mcap"
    assert run("record", "replay", path, "-o", out, "--units", "mm").exit_code == 0
    demo = mcap_io.read_demonstration(out)
    assert demo.positions.tobytes() == (positions / 1000).tobytes()
    assert demo.metadata["input_units"] == "mm"


def test_rate_resamples_linearly(tmp_path: Path, trace: tuple) -> None:
    path, times_ns, positions = trace
    out = tmp_path / "r.mcap"
    assert run("record", "replay", path, "-o", out, "--rate", "40").exit_code == 0
    grid = log_times(out)
    assert np.all(np.diff(grid) == 25_000_000) and grid[0] == times_ns[0] and grid[-1] <= times_ns[-1]
    demo = mcap_io.read_demonstration(out)
    relative = (times_ns - times_ns[0]).astype(float)
    at = (np.array(grid) - times_ns[0]).astype(float)
    expected = np.column_stack([np.interp(at, relative, positions[:, k])
                                for k in range(3)])
    assert demo.positions.tobytes() == expected.tobytes()
    assert demo.metadata["rate"] == 40.0


def test_replay_ros2_bag_in_mm(tmp_path: Path) -> None:
    times_ns, positions = trace_samples(n=40)
    bag = tmp_path / "touch.mcap"
    write_ros2_bag(bag, topic="/Geomagic/pose", times_ns=times_ns, positions=positions * 1000,
                   tf_static={"object/cup": (120.0, 40.0, 0.0), "object/paper": (-50.0, 10.0, 0.0)})
    out = tmp_path / "canonical.mcap"
    result = run("record", "replay", bag, "-o", out)
    assert result.exit_code == 0, result.output
    assert "ripcli: warning: " in result.stderr and "assuming /Geomagic/pose is in mm" in result.stderr
    demo = mcap_io.read_demonstration(out)
    assert demo.positions.tobytes() == (positions * 1000 / 1000).tobytes()
    np.testing.assert_allclose(demo.positions, positions, rtol=1e-15)
    assert {k: v.positions.tolist() for k, v in demo.fiducials.items()} == {
        "cup": [[0.12, 0.04, 0.0]], "paper": [[-0.05, 0.01, 0.0]], "start": [demo.positions[0].tolist()]}
    assert demo.metadata["topic"] == "/Geomagic/pose" and demo.metadata["time_source"] == "header.stamp"
    assert demo.metadata["input_format"] == "ros2" and log_times(out) == times_ns.tolist()
    quiet = run("-q", "record", "replay", bag, "-o", out, "--units", "m")
    assert quiet.exit_code == 0 and quiet.stderr == ""
    assert mcap_io.read_demonstration(out).positions.tobytes() == (positions * 1000).tobytes()


def test_replay_canonical_log_is_a_faithful_copy(tmp_path: Path) -> None:
    source = FIXTURES / "trace.mcap"
    out = tmp_path / "copy.mcap"
    assert run("record", "replay", source, "-o", out).exit_code == 0
    original, copy = mcap_io.read_demonstration(source), mcap_io.read_demonstration(out)
    assert copy.positions.tobytes() == original.positions.tobytes() and copy.start_ns == original.start_ns
    assert {k: v.positions.tolist() for k, v in copy.fiducials.items()} == {
        k: v.positions.tolist() for k, v in original.fiducials.items()}


def test_truncated_bag_is_salvaged_with_a_warning(tmp_path: Path) -> None:
    big = tmp_path / "big.mcap"
    mcap_io.write_demonstration(big, recording.replay(FIXTURES / "trace.mcap", rate=2000))
    data = big.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 4])
    out = tmp_path / "fixed.mcap"
    result = run("record", "replay", cut, "-o", out)
    assert result.exit_code == 0, result.output
    warning = [line for line in result.stderr.splitlines() if line.startswith("ripcli: warning:")]
    assert len(warning) == 1 and "truncated MCAP; recovered" in warning[0]
    assert warning[0].endswith(" s (the rest is lost)")
    recovered = mcap_io.read_demonstration(out)
    assert 0 < recovered.n_samples < 2981 and recovered.metadata["salvaged"] is True


# --------------------------------------------------------------------------- bad input
def bad_inputs(tmp_path: Path) -> dict[str, tuple[list, str]]:
    """name -> (arguments after `record replay`, text the one error line must contain)."""
    csv = tmp_path / "ok.csv"
    csv.write_text("t,x,y,z\n0,0,0,0\n1,1,1,1\n")
    cases: dict[str, tuple[list, str]] = {}

    def file(name: str, content: bytes | str) -> Path:
        path = tmp_path / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return path

    cases["missing"] = ([tmp_path / "nope.csv"], "nope.csv: no such file")
    cases["directory"] = ([tmp_path], "is a directory")
    cases["not mcap"] = ([file("junk.mcap", b"hello world, not a log")], "junk.mcap: not an MCAP file")
    cases["db3"] = ([file("old.db3", b"SQLite format 3\x00")], "old.db3: not a readable rosbag2 bag")
    log = tmp_path / "whole.mcap"
    mcap_io.write_demonstration(log, recording.replay(csv))
    cases["truncated to nothing"] = ([file("cut.mcap", log.read_bytes()[:200])], "cut.mcap: truncated MCAP")
    bag = tmp_path / "two.mcap"
    write_ros2_bag(bag, topic="/phantom/pose", times_ns=[1, 2, 3], positions=np.zeros((3, 3)),
                   extra_pose_topics=["/omni1_pose"], tf_static={"object/cup": (0.0, 0.0, 0.0)})
    cases["ambiguous topic"] = ([bag], "two.mcap: several pose topics: /omni1_pose")
    cases["unsupported type"] = ([bag, "--topic", "/tf_static"],
                                 "unsupported message type tf2_msgs/msg/TFMessage")
    cases["unknown topic"] = ([bag, "--topic", "/x"], "two.mcap: no topic /x; found /omni1_pose")
    cases["csv header"] = ([file("h.csv", "0,1,2\n1,2,3\n")], "h.csv:1: missing header row")
    cases["csv value"] = ([file("v.csv", "t,x,y\n0,1,2\n1,zz,3\n")],
                          "v.csv:3: column 2 = 'zz' is not a number")
    cases["csv backwards"] = ([file("b.csv", "t,x,y\n1,1,2\n0,2,3\n")], "b.csv:3: timestamp 0 goes backwards")
    cases["csv short"] = ([file("s.csv", "t,x,y\n1,1,2\n")], "s.csv: 1 sample(s)")
    cases["csv topic"] = ([csv, "--topic", "/p"], "--topic applies to MCAP logs")
    cases["fiducials json"] = ([csv, "--fiducials", file("f.json", "{oops")], "f.json: not JSON")
    cases["fiducials missing"] = ([csv, "--fiducials", tmp_path / "none.json"], "none.json: no such file")
    cases["fiducials dims"] = ([csv, "--fiducials", file("d.json", '{"fiducials": {"a": [0, 0]}}')],
                               "d.json: fiducial 'a' is 2-D but the trace is 3-D")
    file("bad.fiducials.json", "[]")
    cases["bad sidecar"] = ([file("bad.csv", "t,x,y,z\n0,0,0,0\n1,1,1,1\n")],
                            "bad.fiducials.json: must be a JSON")
    cases["rate"] = ([csv, "--rate", "0.5"], "--rate 0.5 Hz gives 1 distinct samples")
    return cases


BAD = ["missing", "directory", "not mcap", "db3", "truncated to nothing", "ambiguous topic",
       "unsupported type", "unknown topic", "csv header", "csv value", "csv backwards", "csv short",
       "csv topic", "fiducials json", "fiducials missing", "fiducials dims", "bad sidecar", "rate"]


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_line_naming_the_file(tmp_path: Path, case: str) -> None:
    args, text = bad_inputs(tmp_path)[case]
    inputs = [Path(a) for a in args if isinstance(a, Path) and Path(a).is_file()]
    before = {p: digest(p) for p in inputs}
    out = tmp_path / "out.mcap"
    result = run("record", "replay", *args, "-o", out)
    assert result.exit_code == 1, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("ripcli: error: "), result.stderr
    assert text in lines[0]
    assert "Traceback" not in result.output
    assert not out.exists() and not list(tmp_path.glob(".out.mcap.*"))
    assert {p: digest(p) for p in inputs} == before


def test_usage_errors_exit_2(tmp_path: Path) -> None:
    csv = tmp_path / "ok.csv"
    csv.write_text("t,x,y\n0,0,0\n1,1,1\n")
    result = run("record", "replay", csv, "-o", tmp_path / "o.mcap", "--units", "km")
    assert result.exit_code == 2 and "'km' is not one of 'm', 'mm'" in result.stderr
    assert run("record", "replay", csv, "-o", tmp_path / "o.mcap", "--rate", "-1").exit_code == 2
    assert run("record", "replay", csv).exit_code == 2
    assert not (tmp_path / "o.mcap").exists()


def test_output_problems(tmp_path: Path) -> None:
    csv = tmp_path / "ok.csv"
    csv.write_text("t,x,y\n0,0,0\n1,1,1\n")
    before = digest(csv)
    missing = run("record", "replay", csv, "-o", tmp_path / "no" / "o.mcap")
    assert missing.exit_code == 1 and "output directory" in missing.stderr
    assert "does not exist" in missing.stderr
    same = run("record", "replay", csv, "-o", csv)
    assert same.exit_code == 1 and "ok.csv: output would overwrite an input" in same.stderr
    sidecar = tmp_path / "ok.fiducials.json"
    sidecar.write_text('{"fiducials": {"a": [0, 0]}}')
    onto_sidecar = run("record", "replay", csv, "-o", sidecar)
    assert onto_sidecar.exit_code == 1 and "would overwrite an input" in onto_sidecar.stderr
    assert digest(csv) == before and sidecar.read_text() == '{"fiducials": {"a": [0, 0]}}'


# --------------------------------------------------------------------------- synth
def test_synth_same_seed_same_bytes_and_prefix_stability(tmp_path: Path) -> None:
    first = run("record", "synth", "--demos", "2", "--seed", "7", "--rate", "100", "-o", tmp_path / "a")
    assert first.exit_code == 0, first.output
    assert "demo-001.mcap" in first.stderr and "start, ink_cup, paper" in first.stderr
    quiet = run("-q", "record", "synth", "--demos", "1", "--seed", "7", "--rate", "100", "-o", tmp_path / "b")
    assert quiet.exit_code == 0 and quiet.stderr == ""
    for name in ("demo-000.mcap", "demo-001.mcap"):  # match the committed fixtures (3 demos, seed 7)
        assert (tmp_path / "a" / name).read_bytes() == (FIXTURES / "line-drawing" / name).read_bytes()
    assert (tmp_path / "b" / "demo-000.mcap").read_bytes() == (tmp_path / "a" / "demo-000.mcap").read_bytes()
    assert (tmp_path / "a" / "demo-000.mcap").read_bytes() != (tmp_path / "a" / "demo-001.mcap").read_bytes()
    meta = mcap_io.read_demonstration(tmp_path / "a" / "demo-001.mcap").metadata
    identity = (meta["seed"], meta["demo_index"], meta["scenario"], meta["variant"])
    assert identity == (7, 1, "line-drawing", "correct")
    assert meta["ripcli_version"] and meta["rate"] == 100.0


def test_synth_rejects_unknown_scenario_and_variant(tmp_path: Path) -> None:
    common = ["--demos", "1", "--seed", "1", "-o", tmp_path / "x"]
    bad = run("record", "synth", "--scenario", "juggling", *common)
    assert bad.exit_code == 2 and "juggling" in bad.stderr and "line-drawing" in bad.stderr
    bad = run("record", "synth", "--variant", "sloppy", *common)
    assert bad.exit_code == 2 and "skip-dip" in bad.stderr
    assert run("record", "synth", "--demos", "0", "--seed", "1", "-o", tmp_path / "x").exit_code == 2
    assert not (tmp_path / "x").exists()


# --------------------------------------------------------------------------- fixtures and subprocess
def test_fixtures_rebuild_byte_for_byte(tmp_path: Path) -> None:
    written = build(tmp_path)
    assert written
    for path in written:
        relative = path.relative_to(tmp_path)
        assert path.read_bytes() == (FIXTURES / relative).read_bytes(), f"{relative} differs: make fixtures"
    assert sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file()) < 300_000


def test_installed_ripcli_subprocess(tmp_path: Path) -> None:
    out = tmp_path / "trace.mcap"
    done = subprocess.run([*RIPCLI, "record", "replay", str(FIXTURES / "trace.csv"), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert out.read_bytes() == (FIXTURES / "trace.mcap").read_bytes()  # the sidecar was picked up
    bad = subprocess.run([*RIPCLI, "record", "replay", str(tmp_path / "missing.csv"), "-o", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and bad.stdout == ""
    assert bad.stderr.strip() == f"ripcli: error: {tmp_path / 'missing.csv'}: no such file"


def test_python_m_ripcli_runs_record_help() -> None:
    done = subprocess.run([sys.executable, "-m", "ripcli", "record", "--help"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0 and "replay" in done.stdout and "synth" in done.stdout
