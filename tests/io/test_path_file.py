"""Reproduced paths on disk (ripcli.io.path_file): CSV and JSON read back to the reproduction's own
samples and spline exactly, the MCAP log read back with the mcap library, byte-stable outputs, and
every refusal's message."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from ripcli import reproduce as R
from ripcli.core.obstacles import Sphere
from ripcli.errors import OutputError
from ripcli.io.path_file import PATH_TOPIC, csv_text, output_format, path_text, write_path
from tests.support.hand_models import SCENE, arc_model

RATE = 50.0


@pytest.fixture(scope="module")
def reproduced() -> tuple[R.Reproduction, object]:
    model = arc_model()
    return R.reproduce(model, SCENE), model


def test_csv_holds_the_samples_exactly(reproduced, tmp_path: Path) -> None:
    reproduction, model = reproduced
    write_path(tmp_path / "path.csv", reproduction, model, rate=RATE)
    lines = (tmp_path / "path.csv").read_text().splitlines()
    assert lines[0] == "t,x,y,z"
    read = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    times, positions = reproduction.sample(RATE)
    np.testing.assert_array_equal(read[:, 0], times)  # shortest round-trip text: the same doubles
    np.testing.assert_array_equal(read[:, 1:], positions)
    assert times[0] == 0.0 and times[-1] == pytest.approx(reproduction.duration)


def test_a_2d_csv_has_no_z_column() -> None:
    assert csv_text(np.array([0.0, 0.5]), np.array([[0.1, 0.2], [0.3, 0.4]])) == "t,x,y\n0.0,0.1,0.2\n0.5,0.3,0.4\n"


def test_the_json_spline_is_the_reproductions_spline(reproduced, tmp_path: Path) -> None:
    reproduction, model = reproduced
    write_path(tmp_path / "path.json", reproduction, model, rate=RATE)
    document = json.loads((tmp_path / "path.json").read_text())
    assert (document["format"], document["version"]) == ("ripcli-path", "1.0")
    breakpoints = np.array(document["spline"]["breakpoints"])
    coefficients = np.array(document["spline"]["coefficients"])  # (n - 1, 4, d), piece-major
    assert coefficients.shape == (len(breakpoints) - 1, 4, 3)
    t = np.array(document["samples"]["t"])
    piece = np.clip(np.searchsorted(breakpoints, t, side="right") - 1, 0, len(breakpoints) - 2)
    u = (t - breakpoints[piece])[:, None]
    c = coefficients[piece]
    evaluated = ((c[:, 0] * u + c[:, 1]) * u + c[:, 2]) * u + c[:, 3]  # the documented convention
    np.testing.assert_allclose(evaluated, reproduction.spline(t), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(document["samples"]["positions"], reproduction.sample(RATE)[1])
    summary = document["summary"]
    assert summary["model"] == model.name and summary["knots"] == len(reproduction.times)
    assert [rip["position_m"] for rip in summary["rips"]] == [SCENE["a"].tolist(), SCENE["b"].tolist()]


def test_the_mcap_log_holds_the_path_the_scene_and_the_summary(reproduced, tmp_path: Path) -> None:
    reproduction, model = reproduced
    ball = Sphere(np.array([0.5, 0.5, 0.5]), 0.01, name="ball")
    write_path(tmp_path / "path.mcap", reproduction, model, rate=RATE, fiducials=SCENE, obstacles=[ball])
    with open(tmp_path / "path.mcap", "rb") as stream:
        reader = make_reader(stream)
        messages = [(channel.topic, json.loads(message.data)) for _, channel, message in reader.iter_messages()]
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    topics = [topic for topic, _ in messages]
    assert sorted(set(topics)) == sorted(["/scene/objects", "/tf", PATH_TOPIC]) and topics.count("/scene/objects") == 2
    (poses,) = [payload["poses"] for topic, payload in messages if topic == PATH_TOPIC]
    _, positions = reproduction.sample(RATE)
    np.testing.assert_array_equal([[p["position"][axis] for axis in "xyz"] for p in poses], positions)
    assert json.loads(metadata["ripcli.reproduction"]["model"]) == model.name
    assert "ball (sphere at" in json.dumps(messages)


def test_the_same_reproduction_gives_the_same_bytes(reproduced, tmp_path: Path) -> None:
    reproduction, model = reproduced
    for suffix in (".csv", ".json", ".mcap"):
        write_path(tmp_path / f"a{suffix}", reproduction, model, rate=RATE, fiducials=SCENE)
        write_path(tmp_path / f"b{suffix}", reproduction, model, rate=RATE, fiducials=SCENE)
        assert (tmp_path / f"a{suffix}").read_bytes() == (tmp_path / f"b{suffix}").read_bytes()
    assert path_text(".csv", reproduction, model, rate=RATE) == (tmp_path / "a.csv").read_text()
    assert path_text(".json", reproduction, model, rate=RATE) == (tmp_path / "a.json").read_text()


def test_the_suffix_picks_the_format() -> None:
    assert [output_format(name) for name in ("p.csv", "p.JSON", "dir/p.mcap")] == [".csv", ".json", ".mcap"]
    with pytest.raises(OutputError, match="p.txt") as refused:
        output_format("p.txt")
    assert ".csv" in str(refused.value) and ".mcap" in str(refused.value)


def test_a_bad_rate_or_a_binary_text_is_refused(reproduced, tmp_path: Path) -> None:
    reproduction, model = reproduced
    with pytest.raises(OutputError, match=r"path.csv: sample rate must be positive, got 0.0 Hz \(use --rate\)"):
        write_path(tmp_path / "path.csv", reproduction, model, rate=0.0)
    assert not (tmp_path / "path.csv").exists()
    with pytest.raises(OutputError, match=r"sample rate must be positive, got nan Hz"):
        path_text(".json", reproduction, model, rate=float("nan"))
    with pytest.raises(OutputError, match=r"^\.mcap is not a text format; use \.csv or \.json$"):
        path_text(".mcap", reproduction, model, rate=RATE)
