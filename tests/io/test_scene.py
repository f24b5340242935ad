"""Fiducial and scene files: parsing, round trip through scene_to_json, and every rejection."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ripcli.errors import RipcliWarning, SceneError
from ripcli.io.scene import (
    MAX_SCENE_BYTES,
    Box,
    Scene,
    Sphere,
    parse_fiducials_mapping,
    parse_scene,
    read_fiducials,
    read_scene,
    scene_to_json,
)


def write(tmp_path: Path, document: object, name: str = "scene.json") -> Path:
    path = tmp_path / name
    path.write_text(document if isinstance(document, str) else json.dumps(document), encoding="utf-8")
    return path


def test_reads_scene_with_obstacles(tmp_path: Path) -> None:
    path = write(tmp_path, {"fiducials": {"start": [0, 0, 0.1], "cup": [0.3, 0.1, 0]},
                            "obstacles": [{"sphere": {"centre": [0.15, 0.05, 0], "radius": 0.02}},
                                          {"box": {"min": [0.2, -0.1, 0], "max": [0.25, 0.0, 0.1]}}]})
    scene = read_scene(path)
    assert scene.n_dims == 3
    assert list(scene.fiducials) == ["start", "cup"]
    assert scene.fiducials["cup"].tolist() == [0.3, 0.1, 0.0]
    assert scene.fiducials["cup"].dtype == np.float64 and not scene.fiducials["cup"].flags.writeable
    sphere, box = scene.obstacles
    assert isinstance(sphere, Sphere) and sphere.radius == 0.02 and sphere.centre.tolist() == [0.15, 0.05, 0]
    assert isinstance(box, Box) and box.min.tolist() == [0.2, -0.1, 0] and box.max.tolist() == [0.25, 0, 0.1]


def test_fiducial_file_2d_and_obstacles_ignored(tmp_path: Path) -> None:
    path = write(tmp_path, {"fiducials": {"a": [1, 2], "b": [3.5, -4]},
                            "obstacles": [{"box": {"min": [0, 0], "max": [1, 1]}}]})
    fiducials = read_fiducials(path)
    assert {k: v.tolist() for k, v in fiducials.items()} == {"a": [1.0, 2.0], "b": [3.5, -4.0]}
    assert read_scene(path).n_dims == 2


def test_zero_radius_and_flat_box_are_allowed() -> None:
    scene = parse_scene({"fiducials": {"a": [0, 0]}, "obstacles": [
        {"sphere": {"centre": [0, 0], "radius": 0}}, {"box": {"min": [1, 1], "max": [1, 2]}}]})
    assert len(scene.obstacles) == 2


def test_unknown_keys_warn_but_load() -> None:
    with pytest.warns(RipcliWarning, match="ignoring unknown key\\(s\\) 'obstacle'"):
        scene = parse_scene({"fiducials": {"a": [0, 0, 0]}, "obstacle": []}, source="s.json")
    assert scene.obstacles == ()


coordinate = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(st.dictionaries(st.text(min_size=1).filter(str.strip), st.lists(coordinate, min_size=3, max_size=3),
                       min_size=1, max_size=5),
       st.lists(st.tuples(st.lists(coordinate, min_size=3, max_size=3),
                          st.floats(0, 1e6, allow_nan=False)), max_size=3))
def test_scene_json_round_trip(fiducials: dict, spheres: list) -> None:
    scene = Scene(fiducials=fiducials, obstacles=tuple(Sphere(c, r) for c, r in spheres), n_dims=3)
    again = parse_scene(json.loads(scene_to_json(scene)))
    assert list(again.fiducials) == list(scene.fiducials)
    for name, value in scene.fiducials.items():
        assert again.fiducials[name].view(np.uint64).tolist() == value.view(np.uint64).tolist()
    assert [(o.centre.tolist(), o.radius) for o in again.obstacles] == [(c, float(r)) for c, r in spheres]


def test_box_round_trip_2d() -> None:
    scene = Scene(fiducials={"a": [0.1, 0.2]}, obstacles=(Box([0, 0], [0.5, 0.25]),), n_dims=2)
    again = parse_scene(json.loads(scene_to_json(scene)))
    assert again.n_dims == 2 and again.obstacles[0].max.tolist() == [0.5, 0.25]


def test_scene_value_checks_its_dimensions() -> None:
    with pytest.raises(ValueError, match="shape"):
        Scene(fiducials={"a": [0, 0]}, n_dims=3)
    with pytest.raises(ValueError, match="2-D or 3-D"):
        Scene(fiducials={"a": [0, 0, 0, 0]}, n_dims=4)


@pytest.mark.parametrize(("text", "message"), [
    ("{", "not JSON (Expecting property name"),
    ("[1, 2]", "must be a JSON object"),
    ('{"fiducial": {}}', 'missing "fiducials"'),
    ('{"fiducials": []}', "must be an object of name"),
    ('{"fiducials": {}}', "is empty"),
    ('{"fiducials": {"": [0, 0, 0]}}', "non-empty strings"),
    ('{"fiducials": {"  ": [0, 0, 0]}}', "non-empty strings"),
    ('{"fiducials": {"a": [0, 0, 0], "b": [0, 0]}}', "mix 2-D and 3-D"),
    ('{"fiducials": {"a": [0]}}', "2 or 3 coordinates, got 1"),
    ('{"fiducials": {"a": [0, 0, 0, 0]}}', "2 or 3 coordinates, got 4"),
    ('{"fiducials": {"a": "here"}}', "must be a list of 2 or 3 numbers"),
    ('{"fiducials": {"a": [0, true, 0]}}', "must be a list of 2 or 3 numbers"),
    ('{"fiducials": {"a": [0, NaN, 0]}}', "NaN is not a finite number"),
    ('{"fiducials": {"a": [0, Infinity, 0]}}', "Infinity is not a finite number"),
    ('{"fiducials": {"a": [0, 1e999, 0]}}', "non-finite coordinate"),
    ('{"fiducials": {"a": [0, 0, 0]}, "obstacles": {}}', '"obstacles" must be a list'),
    ('{"fiducials": {"a": [0, 0, 0]}, "obstacles": [{"cone": {}}]}', "obstacles[0] must be"),
    ('{"fiducials": {"a": [0, 0, 0]}, "obstacles": [{"sphere": {"centre": [0, 0, 0]}}]}',
     "needs exactly centre and radius"),
    ('{"fiducials": {"a": [0, 0, 0]}, "obstacles": [{"sphere": {"centre": [0, 0, 0], "radius": -1}}]}',
     "radius must be >= 0, got -1"),
    ('{"fiducials": {"a": [0, 0, 0]}, "obstacles": [{"sphere": {"centre": [0, 0, 0], "radius": "1"}}]}',
     "radius must be a finite number"),
    ('{"fiducials": {"a": [0, 0, 0]}, "obstacles": [{"sphere": {"centre": [0, 0], "radius": 1}}]}',
     "is not 3-D like the fiducials"),
    ('{"fiducials": {"a": [0, 0, 0]}, "obstacles": [{"box": {"min": [0, 2, 0], "max": [1, 1, 1]}}]}',
     "min [0.0, 2.0, 0.0] exceeds max"),
])
def test_rejections_name_the_file(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        read_scene(path)
    assert str(info.value).startswith(str(path))
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_size_limit_is_checked_before_reading(tmp_path: Path) -> None:
    path = tmp_path / "big.json"
    path.write_bytes(b" " * (MAX_SCENE_BYTES + 1))
    with pytest.raises(SceneError, match="over the 1048576-byte limit"):
        read_scene(path)


def test_missing_and_non_utf8_files(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="no such file"):
        read_fiducials(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\xff\xfe{}")
    with pytest.raises(SceneError, match="not UTF-8"):
        read_fiducials(bad)


def test_parse_fiducials_mapping_in_memory() -> None:
    fiducials = parse_fiducials_mapping({"start": [0, 0, 0]})
    assert fiducials["start"].shape == (3,)
    with pytest.raises(SceneError, match="^mem: fiducial names"):
        parse_fiducials_mapping({1: [0, 0]}, source="mem")
