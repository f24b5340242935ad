"""``ripcli plot``: every kind in 2-D and 3-D writes a real PNG / SVG, the same bytes twice, and every
bad combination of inputs is one line on stderr."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from hypothesis import given
from hypothesis import strategies as st

from ripcli import characterise as pipeline
from ripcli.cli import cli
from ripcli.cli.plot import is_log
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.normalisation import FULL, normalisation_between
from ripcli.io import figures as plotting
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model, save_model
from ripcli.recognise import match_rips

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FAST = pipeline.CharacteriseConfig(calibrate=False)  # calibration is for recognition, not figures


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) in pixels from the IHDR chunk, which the PNG standard puts first."""
    assert data[:8] == PNG_MAGIC and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def one_line_error(result: Result, code: int, message: str) -> None:
    assert result.exit_code == code, result.output
    lines = result.stderr.strip().splitlines()
    assert lines == [f"ripcli: error: {message}"], result.stderr
    assert "Traceback" not in result.stderr


# --------------------------------------------------------------------------------------- inputs

def sine_demonstrations(rng: np.random.Generator, n: int = 3) -> list[Demonstration]:
    """2-D: a 3 cm approach to a `start` fiducial, then to a `goal` fiducial along one period of a sine,
    with pauses at both ends, each in its own scene, with 0.3 mm of noise."""
    demos = []
    t = np.arange(0.0, 2.5, 0.01)  # s, 100 Hz
    s = np.clip((t - 0.3) / 1.8, 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    for _ in range(n):
        start = rng.uniform(-0.05, 0.05, 2)
        goal = start + np.array([0.25, 0.05]) + rng.uniform(-0.03, 0.03, 2)
        along = goal - start
        normal = np.array([-along[1], along[0]]) / np.linalg.norm(along)
        lead = np.clip(1.0 - t / 0.2, 0.0, 1.0) ** 3  # the approach, at rest from 0.2 s
        positions = (start + s[:, None] * along + (0.03 * np.sin(2 * np.pi * s))[:, None] * normal
                     + lead[:, None] * np.array([-0.03, 0.01]) + rng.normal(0.0, 3e-4, (len(t), 2)))
        demos.append(Demonstration(times=t, positions=positions,
                                   fiducials={"start": FiducialTrack.fixed(start),
                                              "goal": FiducialTrack.fixed(goal)}))
    return demos


class Data:
    """One dimension's inputs: logs, a model characterised from them, a scene with obstacles."""

    def __init__(self, folder: Path, logs: list[Path], model: Path, scene: Path) -> None:
        self.folder, self.logs, self.model, self.scene = folder, logs, model, scene

    def args(self, kind: str) -> list[object]:
        return {"demos": [*self.logs], "rips": [self.model, *self.logs],
                "segments": [self.model, *self.logs, "--segment", 1],
                "reproduction": [self.model, "--fiducials", self.scene]}[kind]


@pytest.fixture(scope="module")
def data3(tmp_path_factory: pytest.TempPathFactory) -> Data:
    folder = tmp_path_factory.mktemp("plot3")
    result = run("-q", "record", "synth", "--demos", 3, "--seed", 1, "--rate", 100, "-o", folder / "logs")
    assert result.exit_code == 0, result.output
    logs = sorted((folder / "logs").glob("*.mcap"))
    demos = [mcap_io.read_demonstration(path) for path in logs]
    model = pipeline.characterise(demos, FAST, rng=np.random.default_rng(0), name="line").model
    save_model(folder / "line.json", model)
    scene = {"fiducials": {name: track.initial.tolist() for name, track in demos[0].fiducials.items()},
             "obstacles": [{"sphere": {"centre": [0.0, 0.12, 0.18], "radius": 0.01}},
                           {"box": {"min": [0.17, -0.13, 0.0], "max": [0.19, -0.11, 0.02]}}]}
    (folder / "scene.json").write_text(json.dumps(scene))
    return Data(folder, logs, folder / "line.json", folder / "scene.json")


@pytest.fixture(scope="module")
def data2(tmp_path_factory: pytest.TempPathFactory) -> Data:
    folder = tmp_path_factory.mktemp("plot2")
    demos = sine_demonstrations(np.random.default_rng(3))
    logs = [folder / f"sine-{k}.mcap" for k in range(len(demos))]
    for path, demo in zip(logs, demos, strict=True):
        mcap_io.write_demonstration(path, demo)
    model = pipeline.characterise(demos, FAST, rng=np.random.default_rng(0), name="sine").model
    save_model(folder / "sine.json", model)
    scene = {"fiducials": {"start": [0.0, 0.0], "goal": [0.3, 0.0]},
             "obstacles": [{"sphere": {"centre": [0.08, 0.07], "radius": 0.015}},
                           {"box": {"min": [0.2, -0.07], "max": [0.24, -0.05]}}]}
    (folder / "scene.json").write_text(json.dumps(scene))
    return Data(folder, logs, folder / "sine.json", folder / "scene.json")


@pytest.fixture(params=[2, 3], ids=["2d", "3d"])
def data(request: pytest.FixtureRequest) -> Data:
    return request.getfixturevalue(f"data{request.param}")


def test_the_fixtures_are_what_the_figures_need(data2: Data, data3: Data) -> None:
    for data, n_dims in ((data2, 2), (data3, 3)):
        model = load_model(data.model)
        assert model.n_dims == n_dims and len(model.rips) >= 2 and len(model.segments) >= 2
        assert model.segments[1].kind == FULL  # the figure of --segment 1 has a dimensionless x_n


# ---------------------------------------------------------------------------------------- files

# (columns, rows) of panels per kind: 2-D data is one column, 3-D two (top and side views; a
# segment's x_n-y_n and x_n-z_n); segments have two rows (demonstrations, generated path).
PANELS = {("demos", 2): (1, 1), ("rips", 2): (1, 1), ("segments", 2): (1, 2), ("reproduction", 2): (1, 1),
          ("demos", 3): (2, 1), ("rips", 3): (2, 1), ("segments", 3): (2, 2), ("reproduction", 3): (2, 1)}


@pytest.mark.parametrize("kind", ["demos", "rips", "segments", "reproduction"])
def test_png_of_every_kind(tmp_path: Path, data: Data, kind: str) -> None:
    import matplotlib.image

    n_dims = load_model(data.model).n_dims
    out = tmp_path / "figure.png"
    result = run("plot", *data.args(kind), "--kind", kind, "-o", out)
    assert result.exit_code == 0, result.output
    assert result.stdout == "" and f"wrote {out}" in result.stderr
    raw = out.read_bytes()
    columns, rows = PANELS[(kind, n_dims)]
    expected = (720 * columns, round((5.0 * rows + 0.8) * 120))  # PANEL (6 x 5 in) at 120 dpi + legend
    assert png_size(raw) == expected
    pixels = matplotlib.image.imread(out)
    assert pixels.shape == (expected[1], expected[0], 4)
    assert len(raw) > 20_000  # lines, markers and text, not a blank canvas (a blank one is ~5 kB)
    assert len(np.unique(pixels.reshape(-1, 4), axis=0)) > 50  # many colours: anti-aliased drawing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png"]  # no temporary left behind


@pytest.mark.parametrize("kind", ["demos", "rips", "segments", "reproduction"])
def test_svg_of_every_kind(tmp_path: Path, data2: Data, kind: str) -> None:
    """2-D here; a 3-D SVG is checked for identical bytes below (each figure costs ~0.5 s)."""
    out = tmp_path / "figure.svg"
    result = run("-q", "plot", *data2.args(kind), "--kind", kind, "-o", out)
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    root = ET.parse(out).getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    paths = root.findall(".//{http://www.w3.org/2000/svg}path")
    assert len(paths) > 50
    text = out.read_text()
    assert "<dc:date>" not in text and "Matplotlib v" not in text  # no date, no version


def test_same_inputs_same_bytes_whatever_the_rc(tmp_path: Path, data3: Data) -> None:
    """The second run has different matplotlib settings (as a user's matplotlibrc would give)."""
    import matplotlib

    for suffix, kind in ((".png", "reproduction"), (".svg", "segments")):
        first, second = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
        assert run("plot", *data3.args(kind), "--kind", kind, "-o", first).exit_code == 0
        with matplotlib.rc_context({"lines.linewidth": 7.0, "font.size": 30.0, "axes.grid": False}):
            assert run("plot", *data3.args(kind), "--kind", kind, "-o", second).exit_code == 0
        assert first.read_bytes() == second.read_bytes()
        assert len(ET.parse(first).getroot()) > 0 if suffix == ".svg" else png_size(first.read_bytes())


def test_png_has_no_software_or_date_chunk(tmp_path: Path, data2: Data) -> None:
    out = tmp_path / "demos.png"
    assert run("plot", *data2.args("demos"), "--kind", "demos", "-o", out).exit_code == 0
    raw = out.read_bytes()
    assert b"tEXt" not in raw and b"tIME" not in raw and b"Matplotlib" not in raw


def test_segments_without_a_path_still_draws_the_demonstrations(tmp_path: Path, data2: Data) -> None:
    scene = tmp_path / "blocked.json"  # a disc over the goal swallows RIP 1, so there is no path
    scene.write_text(json.dumps({"fiducials": {"start": [0.0, 0.0], "goal": [0.3, 0.0]},
                                 "obstacles": [{"sphere": {"centre": [0.3, 0.0], "radius": 0.01}}]}))
    out = tmp_path / "segment.png"
    result = run("plot", data2.model, *data2.logs, "--fiducials", scene, "--kind", "segments", "-o", out)
    assert result.exit_code == 0, result.output
    assert "ripcli: warning: no generated path for the lower panels:" in result.stderr
    assert "contains RIP 1 (goal)" in result.stderr
    assert png_size(out.read_bytes()) == (720, 1296)


# --------------------------------------------------------------------------- matplotlib optional

def test_nothing_imports_matplotlib_until_a_figure_is_drawn() -> None:
    code = ("import sys, ripcli.cli, ripcli.io.figures, ripcli.cli.plot\n"
            "print('matplotlib' in sys.modules)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


def test_without_matplotlib_one_line_says_how_to_install_it(tmp_path: Path, data2: Data) -> None:
    out = tmp_path / "demos.png"
    code = ("import sys\n"
            "sys.modules['matplotlib'] = None  # what an environment without the extra looks like\n"
            "from ripcli.cli import main\n"
            f"sys.argv = ['ripcli', 'plot', {str(data2.logs[0])!r}, '--kind', 'demos', '-o', {str(out)!r}]\n"
            "main()\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "ripcli: error: plotting needs matplotlib, which is not installed - install it with "
        "pip install 'ripcli[plot]'"]
    assert not out.exists()


# ---------------------------------------------------------------------------------------- errors

@pytest.mark.parametrize(("kind", "which", "message"), [
    ("demos", "model+logs", "--kind demos got MODEL.json {model}, which it does not take: it needs at least one "
                            "LOG (no MODEL.json, no --fiducials)"),
    ("demos", "nothing", "--kind demos got no LOG: it needs at least one LOG (no MODEL.json, no --fiducials)"),
    ("rips", "model", "--kind rips got no LOG: it needs MODEL.json and at least one LOG (no --fiducials)"),
    ("rips", "logs", "--kind rips got no MODEL.json: it needs MODEL.json and at least one LOG (no --fiducials)"),
    ("rips", "model+logs+scene", "--kind rips got --fiducials, which it does not take: it needs MODEL.json and "
                                 "at least one LOG (no --fiducials)"),
    ("segments", "model+scene", "--kind segments got no LOG: it needs MODEL.json and at least one LOG "
                                "(--fiducials optional)"),
    ("reproduction", "model", "--kind reproduction got no --fiducials: it needs MODEL.json and --fiducials "
                              "SCENE.json (no LOG)"),
    ("reproduction", "model+logs+scene", "--kind reproduction got LOGs, which it does not take: it needs "
                                         "MODEL.json and --fiducials SCENE.json (no LOG)"),
])
def test_wrong_inputs_for_a_kind_is_a_usage_error(tmp_path: Path, data2: Data, kind: str, which: str,
                                                  message: str) -> None:
    parts = {"model": [data2.model], "logs": data2.logs, "scene": ["--fiducials", data2.scene],
             "nothing": []}
    args = [arg for part in which.split("+") for arg in parts[part]]
    out = tmp_path / "figure.png"
    one_line_error(run("plot", *args, "--kind", kind, "-o", out), 2, message.format(model=data2.model))
    assert not out.exists()


def test_two_models_and_a_stray_segment_are_usage_errors(tmp_path: Path, data2: Data, data3: Data) -> None:
    out = tmp_path / "figure.png"
    one_line_error(run("plot", data2.model, data3.model, *data2.logs, "--kind", "rips", "-o", out), 2,
                   f"at most one MODEL.json, got {data2.model}, {data3.model} (logs are MCAP files)")
    one_line_error(run("plot", data2.model, *data2.logs, "--kind", "rips", "--segment", 1, "-o", out), 2,
                   "--segment is for --kind segments, not --kind rips")


def test_unsupported_extension(tmp_path: Path, data2: Data) -> None:
    out = tmp_path / "figure.pdf"
    one_line_error(run("plot", *data2.logs, "--kind", "demos", "-o", out), 1,
                   f"{out}: unsupported figure format (.pdf); use .png or .svg.")
    assert not out.exists()


def test_segment_out_of_range(tmp_path: Path, data2: Data) -> None:
    n = len(load_model(data2.model).segments)
    one_line_error(run("plot", data2.model, *data2.logs, "--kind", "segments", "--segment", n,
                       "-o", tmp_path / "s.png"), 1,
                   f"--segment {n}: model 'sine' has {n} segment(s), numbered 0 to {n - 1} "
                   "(ripcli inspect lists them).")


def test_invalid_files_are_one_line_errors(tmp_path: Path, data2: Data, data3: Data) -> None:
    out = tmp_path / "figure.png"
    junk_log, junk_model, junk_scene = tmp_path / "junk.mcap", tmp_path / "junk.json", tmp_path / "scene.json"
    junk_log.write_bytes(b"junk\n")
    junk_model.write_text("{not json")
    junk_scene.write_text('{"fiducials": {"start": [0, 0]}, "obstacles": 3}')
    one_line_error(run("plot", junk_log, "--kind", "demos", "-o", out), 1,
                   f"{junk_log}: not an MCAP file (starts with b'junk\\n', not the MCAP magic)")
    result = run("plot", junk_model, *data2.logs, "--kind", "rips", "-o", out)
    assert result.exit_code == 1 and result.stderr.startswith(f"ripcli: error: {junk_model}: not valid JSON")
    one_line_error(run("plot", data2.model, "--fiducials", junk_scene, "--kind", "reproduction", "-o", out),
                   1, f"{junk_scene}: \"obstacles\" must be a list, got int")
    result = run("plot", data3.model, data2.logs[0], "--kind", "rips", "-o", out)
    assert result.exit_code == 1
    assert result.stderr.startswith(f"ripcli: error: {data2.logs[0]}: log is 2-D but model 'line' is 3-D")
    one_line_error(run("plot", data2.logs[0], data3.logs[0], "--kind", "demos", "-o", out), 1,
                   f"cannot draw 2-D and 3-D data in one figure ({data2.logs[0].name}: 2-D, "
                   f"{data3.logs[0].name}: 3-D); plot them separately.")
    one_line_error(run("plot", data2.logs[0], "--kind", "demos", "-o", tmp_path / "missing" / "x.png"), 1,
                   f"{tmp_path}/missing/x.png: output directory {tmp_path}/missing does not exist "
                   "(create it first).")
    assert not out.exists()


def test_a_log_is_told_from_a_model_by_suffix_then_content(tmp_path: Path, data2: Data) -> None:
    renamed = tmp_path / "demo.log"
    renamed.write_bytes(data2.logs[0].read_bytes())
    other = tmp_path / "model.txt"
    other.write_text("{}")
    assert is_log(data2.logs[0]) and is_log(renamed) and is_log(tmp_path / "missing.mcap")
    assert not is_log(data2.model) and not is_log(other) and not is_log(tmp_path / "missing.json")


# ----------------------------------------------------------------------------------- the pieces

def test_normalised_pieces_are_the_log_cut_at_the_matched_rips(data2: Data) -> None:
    model = load_model(data2.model)
    demos = [mcap_io.read_demonstration(path) for path in data2.logs]
    segment = model.segments[1]
    for demo, rows in zip(demos, plotting.normalised_pieces(model, demos, 1), strict=True):
        matched = match_rips(model, demo)
        first, last = matched[segment.start_rip], matched[segment.end_rip]
        norm = normalisation_between(demo.positions[first], demo.positions[last])
        np.testing.assert_allclose(rows[:, 0], demo.times[first:last + 1] - demo.times[first], atol=1e-12)
        np.testing.assert_allclose(rows[:, 1:], norm.apply(demo.positions[first:last + 1]), atol=1e-12)
        np.testing.assert_allclose(rows[[0, -1], 1:], [[0.0, 0.0], [1.0, 0.0]], atol=1e-12)


def test_ellipse_of_a_diagonal_covariance() -> None:
    width, height, angle = plotting.ellipse_parameters(np.diag([9.0, 4.0]))
    assert (width, height) == pytest.approx((6.0, 4.0))
    assert abs(np.sin(np.radians(angle))) == pytest.approx(0.0, abs=1e-12)  # major axis along x
    width, height, angle = plotting.ellipse_parameters(np.diag([1.0, 25.0]))
    assert (width, height) == pytest.approx((10.0, 2.0)) and abs(np.cos(np.radians(angle))) < 1e-12


@given(st.floats(0.01, 100.0), st.floats(0.01, 100.0), st.floats(-np.pi, np.pi))
def test_ellipse_boundary_is_one_mahalanobis_unit_away(a: float, b: float, theta: float) -> None:
    rotation = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    covariance = rotation @ np.diag([a, b]) @ rotation.T
    width, height, angle = plotting.ellipse_parameters(covariance)
    phi = np.radians(angle)
    axes = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    u = np.linspace(0.0, 2 * np.pi, 16)
    boundary = (axes @ np.vstack([0.5 * width * np.cos(u), 0.5 * height * np.sin(u)])).T
    mahalanobis = np.einsum("ni,ij,nj->n", boundary, np.linalg.inv(covariance), boundary)
    np.testing.assert_allclose(mahalanobis, 1.0, rtol=1e-8)
    assert width >= height


def test_rips_at_one_place_share_a_label() -> None:
    points = np.array([[0.0, 0.0], [10.0, 0.0], [50.0, 50.0], [10.5, 0.2], [0.3, 0.0]])
    labels = ["start", "ink_cup", "paper", "ink_cup", "paper"]
    texts = [(tuple(point), text) for point, text in plotting.rip_labels(points, labels, 1.0)]
    assert texts == [((0.0, 0.0), "0: start\n4: paper"), ((10.0, 0.0), "1, 3: ink_cup"),
                     ((50.0, 50.0), "2: paper")]
    assert len(plotting.rip_labels(points, labels, 1e-6)) == 5


def test_figure_format() -> None:
    assert plotting.figure_format("a/b.PNG") == ".png" and plotting.figure_format("c.svg") == ".svg"
    with pytest.raises(Exception, match="no extension"):
        plotting.figure_format("figure")
