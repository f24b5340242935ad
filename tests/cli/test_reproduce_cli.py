"""``ripcli reproduce`` through the real CLI: every format, --simulate, --json, and every bad input."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from mcap.reader import make_reader

from ripcli import reproduce as R
from ripcli.cli import cli
from ripcli.io.model_file import save_model
from tests.support.environment import RIPCLI
from tests.support.hand_models import SCENE, arc_model

ROOT = Path(__file__).resolve().parents[2]


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("reproduce")
    model, scene = folder / "arc.json", folder / "scene.json"
    save_model(model, arc_model())
    scene.write_text(json.dumps({"fiducials": {name: value.tolist() for name, value in SCENE.items()}}))
    return model, scene


def write_scene(path: Path, fiducials: dict, obstacles: list | None = None) -> Path:
    document: dict = {"fiducials": fiducials}
    if obstacles is not None:
        document["obstacles"] = obstacles
    path.write_text(json.dumps(document))
    return path


def one_line_error(result: Result, *fragments: str) -> None:
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ripcli: error: "), result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def evaluate(document: dict, t: np.ndarray) -> np.ndarray:
    """The JSON spline by its stated convention, independently of scipy."""
    breaks = np.array(document["spline"]["breakpoints"])
    coefficients = np.array(document["spline"]["coefficients"])  # (pieces, 4, d)
    piece = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(breaks) - 2)
    u = (t - breaks[piece])[:, None]
    c = coefficients[piece]
    return ((c[:, 0] * u + c[:, 1]) * u + c[:, 2]) * u + c[:, 3]


# --------------------------------------------------------------------------------------------------
# Formats
# --------------------------------------------------------------------------------------------------


def test_csv_is_the_path_sampled_at_the_rate(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, scene = files
    out = tmp_path / "path.csv"
    result = run("reproduce", model, "--fiducials", scene, "-o", out, "--rate", 50)
    assert result.exit_code == 0, result.output
    assert result.stdout == ""
    assert "wrote" in result.stderr and "segment 0" in result.stderr
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t", "x", "y", "z"]
    data = np.array(rows[1:], dtype=float)
    duration = 2.5  # the arc (2 s) and the lift (0.5 s)
    assert len(data) == int(duration * 50) + 1
    np.testing.assert_allclose(np.diff(data[:, 0]), 1 / 50, atol=1e-12)
    np.testing.assert_allclose(data[0, 1:], SCENE["a"], atol=1e-12)  # starts at RIP 0
    np.testing.assert_allclose(data[100, 1:], SCENE["b"], atol=1e-12)  # t = 2 s: RIP 1
    expected = R.reproduce(arc_model(), SCENE).spline(data[:, 0])
    np.testing.assert_array_equal(data[:, 1:], expected)  # shortest repr round-trips exactly


def test_json_spline_evaluates_to_its_samples(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, scene = files
    out = tmp_path / "path.json"
    assert run("reproduce", model, "--fiducials", scene, "-o", out).exit_code == 0
    document = json.loads(out.read_text())
    assert document["format"] == "ripcli-path" and document["version"] == "1.0"
    samples = document["samples"]
    t = np.array(samples["t"])
    np.testing.assert_allclose(evaluate(document, t), np.array(samples["positions"]), atol=1e-12)
    knots = document["knots"]
    np.testing.assert_allclose(evaluate(document, np.array(knots["t"])), knots["positions"], atol=1e-12)
    summary = document["summary"]
    assert [s["skipped"] for s in summary["segments"]] == [0, 0]
    assert summary["rips"][1]["position_m"] == SCENE["b"].tolist()
    assert summary["tracking_error"] is None and "executed" not in document


def test_mcap_has_the_canonical_topics(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, scene = files
    out = tmp_path / "path.mcap"
    assert run("reproduce", model, "--fiducials", scene, "-o", out, "--simulate").exit_code == 0
    with out.open("rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        counts = {channel.topic: summary.statistics.channel_message_counts[channel.id]
                  for channel in summary.channels.values()}
        schemas = {channel.topic: summary.schemas[channel.schema_id].name
                   for channel in summary.channels.values()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        path = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/reproduce/path"])]
        tf = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/tf"])]
    assert schemas == {"/reproduce/path": "foxglove.PosesInFrame", "/tf": "foxglove.FrameTransforms",
                       "/scene/objects": "foxglove.SceneUpdate", "/stylus/pose": "foxglove.PoseInFrame"}
    assert counts["/reproduce/path"] == 1 and counts["/stylus/pose"] == 2501  # 2.5 s at 1 kHz
    assert len(path[0]["poses"]) == 251  # --rate 100
    children = {t["child_frame_id"]: t["translation"] for t in tf[0]["transforms"]}
    assert children["object/b"] == dict(zip("xyz", SCENE["b"].tolist(), strict=True))
    tracking = json.loads(metadata["ripcli.reproduction"]["tracking_error"])
    assert tracking["max_m"] < 0.005


def test_json_summary_on_stdout(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, scene = files
    result = run("reproduce", model, "--fiducials", scene, "-o", tmp_path / "p.csv", "--simulate", "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["variant"] == "robust" and report["duration_s"] == pytest.approx(2.5)
    assert [(s["accepted"], s["skipped"]) for s in report["segments"]] == [(98, 0), (99, 0)]
    np.testing.assert_allclose([r["position_m"] for r in report["rips"]], [SCENE["a"], SCENE["b"]])
    assert report["tracking_error"]["rms_m"] < report["tracking_error"]["max_m"] < 0.005
    assert set(report["timings_s"]) == {"reproduce", "simulate", "write"}


@pytest.mark.parametrize("suffix", [".csv", ".json", ".mcap"])
def test_same_inputs_same_bytes(tmp_path: Path, files: tuple[Path, Path], suffix: str) -> None:
    model, scene = files
    first, second = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
    for out in (first, second):
        result = run("reproduce", model, "--fiducials", scene, "-o", out, "--simulate", "--seed", 3)
        assert result.exit_code == 0
    assert first.read_bytes() == second.read_bytes()


def test_variant_and_min_radius_reach_the_library(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, scene = files
    literal = json.loads(run("reproduce", model, "--fiducials", scene, "-o", tmp_path / "l.csv",
                             "--variant", "literal", "--json").stdout)
    assert literal["variant"] == "literal"
    written = json.loads(run("reproduce", model, "--fiducials", scene, "-o", tmp_path / "w.csv",
                             "--variant", "literal", "--as-written", "--json").stdout)
    assert written["segments"][0]["log_threshold"] == pytest.approx(np.log(1e-16))
    assert literal["segments"][0]["log_threshold"] > np.log(1e-16) + 10  # the reading's relative L
    rounded = json.loads(run("reproduce", model, "--fiducials", scene, "-o", tmp_path / "r.csv",
                             "--min-radius", 0.003, "--json").stdout)
    assert rounded["min_radius_requested_m"] == 0.003
    assert rounded["min_radius_m"] >= 0.003  # held, so written; the summary gives the path's own radius


def circumradii(path: Path, speed: float) -> np.ndarray:
    """Circumradius of every three consecutive samples of a written CSV path whose chord speed exceeds
    ``speed`` (independent of the spline's derivatives)."""
    rows = np.loadtxt(path, delimiter=",", skiprows=1)
    t, x = rows[:, 0], rows[:, 1:]
    a, b, c = x[:-2], x[1:-1], x[2:]
    ab, bc, ca = np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)
    area2 = np.linalg.norm(np.cross(b - a, c - b), axis=1)
    fast = (np.minimum(ab / (t[1:-1] - t[:-2]), bc / (t[2:] - t[1:-1])) > speed) & (area2 > 0)
    return ab[fast] * bc[fast] * ca[fast] / (2.0 * area2[fast])


@pytest.mark.parametrize("radius", [0.001, 0.003])
def test_min_radius_held_is_measured_from_the_samples(tmp_path: Path, files: tuple[Path, Path], radius: float) -> None:
    model, scene = files
    out = tmp_path / "p.csv"
    result = run("reproduce", model, "--fiducials", scene, "-o", out, "--min-radius", radius, "--rate", 1000,
                 "--json")
    assert result.exit_code == 0, result.output
    assert circumradii(out, R.RADIUS_SPEED).min() >= radius * 0.99


@pytest.mark.parametrize("radius", [0.05, 0.2])
def test_min_radius_not_held_is_refused_with_where_and_how_much(tmp_path: Path, files: tuple[Path, Path],
                                                                  radius: float) -> None:
    """Base 4043288 wrote such a path (exit 0) and echoed the requested radius as min_radius_m."""
    model, scene = files
    out = tmp_path / "p.csv"
    refused = run("reproduce", model, "--fiducials", scene, "-o", out, "--min-radius", radius)
    one_line_error(refused, f"--min-radius {radius:g} m not held", "mm tighter) at t = ", "--allow-tighter")
    assert not out.exists()
    allowed = run("reproduce", model, "--fiducials", scene, "-o", out, "--min-radius", radius, "--rate", 1000,
                  "--allow-tighter", "--json")
    assert allowed.exit_code == 0, allowed.output
    summary = json.loads(allowed.stdout)
    measured = circumradii(out, R.RADIUS_SPEED).min()
    assert summary["min_radius_m"] < radius
    assert summary["min_radius_m"] == pytest.approx(measured, rel=0.05)


def test_obstacles_from_the_scene_file_are_avoided(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, _ = files
    plain = R.reproduce(arc_model(), SCENE)
    centre = plain.spline(1.0).tolist()  # on the demonstrated route, mid-segment
    scene = write_scene(tmp_path / "s.json", {k: v.tolist() for k, v in SCENE.items()},
                        [{"sphere": {"centre": centre, "radius": 0.015}}])
    result = run("reproduce", model, "--fiducials", scene, "-o", tmp_path / "p.json", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["min_clearance_m"] > 0.005


def test_a_path_through_an_obstacle_is_refused_and_not_written(tmp_path: Path, files: tuple[Path, Path]) -> None:
    """A wall across the whole route (RIPs a and b on either side): no path gets around it, and the plan
    that would cross it is an error naming the obstacle, not a file with a negative clearance."""
    model, _ = files
    wall = {"box": {"min": [0.14, -10.0, -10.0], "max": [0.16, 10.0, 10.0]}}
    scene = write_scene(tmp_path / "s.json", {k: v.tolist() for k, v in SCENE.items()}, [wall])
    out = tmp_path / "p.json"
    result = run("reproduce", model, "--fiducials", scene, "-o", out)
    one_line_error(result, "the path enters obstacles[0] (box from (0.14, -10, -10)", "mm deep at t = ",
                   "nothing written")
    assert not out.exists()


# --------------------------------------------------------------------------------------------------
# Bad input: one line, exit 1, nothing written
# --------------------------------------------------------------------------------------------------


def test_missing_fiducial_is_named(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, _ = files
    scene = write_scene(tmp_path / "s.json", {"a": [0, 0, 0]})
    out = tmp_path / "p.csv"
    one_line_error(run("reproduce", model, "--fiducials", scene, "-o", out),
                   "missing fiducial(s) b", "s.json")
    assert not out.exists()


def test_unknown_fiducial_is_a_warning(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, _ = files
    scene = write_scene(tmp_path / "s.json", {**{k: v.tolist() for k, v in SCENE.items()}, "lamp": [1, 1, 1]})
    result = run("reproduce", model, "--fiducials", scene, "-o", tmp_path / "p.csv")
    assert result.exit_code == 0
    assert "ripcli: warning:" in result.stderr and "lamp" in result.stderr


def test_a_scene_in_mm_is_warned_about(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, _ = files
    scene = write_scene(tmp_path / "mm.json", {k: (1000 * v).tolist() for k, v in SCENE.items()})
    result = run("reproduce", model, "--fiducials", scene, "-o", tmp_path / "p.csv")
    warned = [line for line in result.stderr.splitlines() if "is the scene in mm?" in line]
    assert warned == [f"ripcli: warning: {scene}: the fiducials span 300 m - is the scene in mm? "
                      "(scenes are in metres)"], result.stderr
    quiet = run("reproduce", model, "--fiducials", files[1], "-o", tmp_path / "q.csv")
    assert quiet.exit_code == 0 and "in mm?" not in quiet.stderr


@pytest.mark.parametrize(("fiducials", "fragment"), [
    ({"a": [0, 0], "b": [0.3, 0.1]}, "has 2 coordinate(s); the model is 3-D"),
    ({"a": [0, 0, 1e999], "b": [0.3, 0.1, 0.1]}, "non-finite"),
])
def test_bad_scene_values(tmp_path: Path, files: tuple[Path, Path], fiducials: dict, fragment: str) -> None:
    model, _ = files
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps({"fiducials": fiducials}).replace("Infinity", "1e999"))
    out = tmp_path / "p.csv"
    one_line_error(run("reproduce", model, "--fiducials", scene, "-o", out), fragment)
    assert not out.exists()


def test_a_scene_the_model_cannot_be_placed_in_names_both_files(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, _ = files
    scene = write_scene(tmp_path / "together.json", {"a": [0.2, 0.1, 0.1], "b": [0.2, 0.1, 0.1]})
    out = tmp_path / "p.csv"
    one_line_error(run("reproduce", model, "--fiducials", scene, "-o", out),
                   f"{model} in {scene}: RIPs 0 and 1 coincide in this scene")
    assert not out.exists()


def test_unsupported_extension(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, scene = files
    out = tmp_path / "p.txt"
    one_line_error(run("reproduce", model, "--fiducials", scene, "-o", out),
                   "unsupported output format (.txt)")
    assert not out.exists()


def test_invalid_model_file(tmp_path: Path, files: tuple[Path, Path]) -> None:
    _, scene = files
    bad = tmp_path / "m.json"
    bad.write_text('{"format": "something-else"}')
    out = tmp_path / "p.csv"
    one_line_error(run("reproduce", bad, "--fiducials", scene, "-o", out), "m.json", "not a ripcli model")
    assert not out.exists()


def test_obstacle_swallowing_a_rip(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, _ = files
    scene = write_scene(tmp_path / "s.json", {k: v.tolist() for k, v in SCENE.items()},
                        [{"box": {"min": [0.29, 0.09, 0.09], "max": [0.31, 0.11, 0.11]}}])
    out = tmp_path / "p.mcap"
    one_line_error(run("reproduce", model, "--fiducials", scene, "-o", out), "obstacles[0]", "contains RIP 1")
    assert not out.exists()


def test_installed_command_runs(tmp_path: Path, files: tuple[Path, Path]) -> None:
    model, scene = files
    out = tmp_path / "path.json"
    done = subprocess.run([*RIPCLI, "reproduce", str(model), "--fiducials", str(scene), "-o", str(out),
                           "--simulate", "--json"], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["tracking_error"]["max_m"] < 0.005
    assert json.loads(out.read_text())["executed"]["positions"]
