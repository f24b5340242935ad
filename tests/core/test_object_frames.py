"""Oriented fiducials: quaternions, object-frame RIPs and segments, and their files (issue 12)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ripcli.api import record as recording
from ripcli.characterise import culling, rip_search
from ripcli.core import rips
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import (
    OBJECT,
    WORLD,
    in_object_frame,
    rotation_matrices,
    segment_object_frame,
    unit_quaternions,
    yaw_quaternion,
)
from ripcli.core.normalisation import FULL, TRANSLATE, normalisation_between, piece_in_object_frame
from ripcli.errors import DataError, ModelFileError, SceneError
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import VERSION, dumps_model, load_model, model_from_dict, model_to_dict, save_model
from ripcli.io.scene import parse_scene, read_scene, scene_to_json
from ripcli.model import BehaviourModel, ModelRip, SegmentModel
from ripcli.reproduce import check_scene_orientations, locate_rips
from tests.support.random_models import SCHEMA, random_mixture

quaternions = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)
points = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)


# --------------------------------------------------------------------------- quaternions and frames
def test_quaternions_are_normalised_and_bad_ones_refused() -> None:
    q = unit_quaternions([[0.0, 0.0, 2.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_allclose(q, [[0, 0, 1, 0], [0.5, 0.5, 0.5, 0.5]])
    with pytest.raises(ValueError, match="zero"):
        unit_quaternions([[0.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="non-finite"):
        unit_quaternions([[0.0, 0.0, math.nan, 1.0]])
    with pytest.raises(ValueError, match="4 numbers"):
        unit_quaternions([[0.0, 0.0, 1.0]])


@given(quaternions)
def test_rotation_matrices_follow_ros_order(q: list[float]) -> None:
    """x y z w as in ROS / Foxglove: scipy's default order; a yaw quaternion in 2-D is the planar turn."""
    matrix = rotation_matrices(np.array([q]), 3)[0]
    np.testing.assert_allclose(matrix, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    yaw = math.atan2(matrix[1, 0], matrix[0, 0])
    planar = rotation_matrices(yaw_quaternion(yaw)[None, :], 2)[0]
    np.testing.assert_allclose(planar, [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]],
                               atol=1e-12)


def test_yaw_quaternion_is_about_z() -> None:
    np.testing.assert_allclose(yaw_quaternion(math.pi / 2), [0, 0, math.sqrt(0.5), math.sqrt(0.5)])


@given(quaternions, points, points, points, st.sampled_from([FULL, TRANSLATE]))
def test_a_piece_turned_with_its_object_normalises_to_the_same_points(q, start, end, point, kind) -> None:
    """The property segments in an object's frame exist for: turn the object and the demonstration
    with it about the object's origin, and the normalised piece does not change."""
    if np.linalg.norm(end - start) < 1e-3:
        return
    turn = Rotation.from_quat(q).as_matrix()
    origin = np.array([0.3, -0.2, 0.05])
    moved = [origin + turn @ (p - origin) for p in (start, end, point)]
    still = piece_in_object_frame(kind, start, end, np.eye(3))
    turned = piece_in_object_frame(kind, moved[0], moved[1], turn)
    np.testing.assert_allclose(turned.apply(moved[2][None]), still.apply(point[None]), atol=1e-9)
    np.testing.assert_allclose(turned.invert(turned.apply(moved[2][None])), moved[2][None], atol=1e-9)


def test_identity_object_frame_is_the_world_normalisation() -> None:
    start, end = np.array([0.1, 0.2, 0.0]), np.array([0.3, 0.1, 0.05])
    world = normalisation_between(start, end)
    framed = in_object_frame(normalisation_between, start, end, np.eye(3))
    np.testing.assert_array_equal(framed.rotation, world.rotation)
    np.testing.assert_array_equal(framed.origin, world.origin)
    assert (framed.length, framed.kind) == (world.length, world.kind)


def test_segment_frame_needs_both_ends_in_one_object() -> None:
    frames = ["paper", "paper", None, "box"]
    assert segment_object_frame(frames, 0, 1) == "paper"
    assert segment_object_frame(frames, 1, 2) is None
    assert segment_object_frame(frames, 1, 3) is None
    assert segment_object_frame(frames, None, 0) is None


# --------------------------------------------------------------------------- tracks and templates
def test_track_orientations_follow_the_piecewise_constant_track() -> None:
    track = FiducialTrack(times=np.array([0.0, 1.0]), positions=np.zeros((2, 3)),
                          orientations=[[0, 0, 0, 2.0], [0, 0, 1.0, 1.0]])
    assert track.oriented and not track.is_static
    half = math.sqrt(0.5)
    np.testing.assert_allclose(track.orientation_at(np.array([0.5, 1.0, 7.0])),
                               [[0, 0, 0, 1], [0, 0, half, half], [0, 0, half, half]])
    with pytest.raises(ValueError, match="one orientation per time"):
        FiducialTrack(times=np.array([0.0, 1.0]), positions=np.zeros((2, 3)), orientations=[[0, 0, 0, 1.0]])
    with pytest.raises(ValueError, match="point"):
        FiducialTrack.fixed([0.0, 0.0, 0.0]).orientation_at(np.zeros(1))


def test_relative_in_frame_matches_scipy_per_sample(rng: np.random.Generator) -> None:
    """A moving, turning fiducial: R_j(t)^T (x - x_j(t)) sample by sample, against Rotation.apply(inverse)."""
    times = np.linspace(0.0, 2.0, 41)
    q = Rotation.random(3, random_state=1).as_quat()
    track = FiducialTrack(times=np.array([0.0, 0.7, 1.3]), positions=rng.normal(size=(3, 3)), orientations=q)
    demo = Demonstration(times=times, positions=rng.normal(size=(41, 3)), fiducials={"box": track})
    expected = []
    for t, x in zip(times, demo.positions, strict=True):
        k = np.searchsorted(track.times, t, side="right") - 1
        expected.append(Rotation.from_quat(q[k]).apply(x - track.positions[k], inverse=True))
    np.testing.assert_allclose(demo.relative_in_frame("box"), expected, atol=1e-12)


def turning_demos(rng: np.random.Generator, n: int = 4, offset=(0.05, 0.02, 0.0)) -> list[Demonstration]:
    """A dwell at ``offset`` in the frame of a box that turns between demonstrations (and once within
    the last), reached from and left towards a world-fixed start."""
    demos = []
    for k in range(n):
        times = np.arange(300) / 100.0
        box = np.array([0.2, 0.1, 0.0]) + rng.normal(scale=0.02, size=3) * [1, 1, 0]
        yaw = -math.pi + 2 * math.pi * (k + 0.3) / n
        target = box + Rotation.from_euler("z", yaw).apply(offset) + rng.normal(scale=2e-4, size=3)
        start = np.array([-0.1, -0.1, 0.1])
        s = np.clip((times - 0.5) / 1.0, 0, 1)[:, None]
        back = np.clip((times - 2.0) / 0.8, 0, 1)[:, None]
        path = start + (target - start) * (s - back) + np.array([0.0, 0.0, 0.05]) * back
        track_times = np.array([0.0, 2.5]) if k == n - 1 else np.zeros(1)
        turns = [yaw_quaternion(yaw), yaw_quaternion(yaw + 1.0)][:len(track_times)]
        fiducials = {"start": FiducialTrack.fixed(start),
                     "box": FiducialTrack(times=track_times, positions=np.repeat(box[None], len(track_times), 0),
                                          orientations=turns)}
        demos.append(Demonstration(times=times, positions=path + rng.normal(scale=1e-5, size=path.shape),
                                   fiducials=fiducials))
    return demos


def test_object_frame_rip_found_where_the_world_frame_spreads(rng: np.random.Generator) -> None:
    demos = turning_demos(rng)
    assert rip_search.turning_fiducials(demos) == ["box"]
    candidates = rip_search.extract_rips(demos, kinds=(rips.DISPLACEMENT,))
    framed = [r for r in candidates if r.fiducials == ("box",) and r.frame == OBJECT]
    world = [r for r in candidates if r.fiducials == ("box",) and r.frame == WORLD]
    assert len(framed) == 1 and framed[0].spread < 1e-3
    np.testing.assert_allclose(framed[0].offset, [0.05, 0.02, 0.0], atol=1e-3)
    assert world == []  # the dwell's world offset turns over 360 deg: tens of mm of spread
    kept = culling.cull_rips(candidates).kept
    assert [(r.fiducials, r.frame) for r in kept if r.fiducials == ("box",)] == [(("box",), OBJECT)]


def test_a_fiducial_that_never_turns_gets_no_object_template(rng: np.random.Generator) -> None:
    """Constant orientation: R^T x_rel is x_rel up to one rotation, so the paper's world template says it all."""
    demos = turning_demos(rng)
    fixed = []
    for demo in demos:
        tracks = dict(demo.fiducials)
        tracks["box"] = FiducialTrack.fixed(tracks["box"].positions[0], yaw_quaternion(0.4))
        fixed.append(Demonstration(times=demo.times, positions=demo.positions, fiducials=tracks))
    assert rip_search.turning_fiducials(fixed) == []
    assert all(r.frame == WORLD for r in rip_search.extract_rips(fixed))


def _rip(frame: str, spread: float) -> rip_search.RelationalInterestPoint:
    return rip_search.RelationalInterestPoint(kind=rips.DISPLACEMENT, fiducials=("box",), sample_indices=[10, 12],
                                        times=[0.1, 0.12], normalised_times=[0.5, 0.5], offset=np.zeros(3), K=None,
                                        spread=spread, frame=frame)


@pytest.mark.parametrize(("world", "framed", "winner"), [(2e-3, 1e-3, OBJECT), (1e-3, 2e-3, WORLD),
                                                          (1e-3, 1e-3, WORLD)])
def test_culling_keeps_the_frame_the_demonstrations_agree_on(world: float, framed: float, winner: str) -> None:
    result = culling.cull_rips([_rip(WORLD, world), _rip(OBJECT, framed)])
    assert [r.frame for r in result.kept] == [winner]
    loser = next(v for v in result.verdicts if not v.kept)
    assert loser.reason.startswith("duplicate of candidate #")
    if winner == OBJECT:
        assert "in its own frame" in loser.reason


def test_object_frame_is_for_displacements_only() -> None:
    with pytest.raises(ValueError, match="displacement only"):
        ModelRip("pair", ("a", "b"), np.zeros(3), 0.1, 1e-3, 0.5, frame=OBJECT)
    with pytest.raises(ValueError, match="frame"):
        ModelRip("displacement", ("a",), np.zeros(3), None, 1e-3, 0.5, frame="sideways")


# --------------------------------------------------------------------------- model and scenes
def oriented_model(rng: np.random.Generator, n_dims: int = 3) -> BehaviourModel:
    offset = np.array([0.04, -0.03, 0.0][:n_dims])
    rips_ = (ModelRip("displacement", ("start",), np.zeros(n_dims), None, 1e-4, 0.0),
             ModelRip("displacement", ("paper",), -offset, None, 5e-4, 0.5, frame=OBJECT),
             ModelRip("displacement", ("paper",), offset, None, 5e-4, 0.8, frame=OBJECT))
    segments = (SegmentModel(0, 1, "full", 1.0, 0.1, random_mixture(rng, 2, n_dims + 1)),
                SegmentModel(1, 2, "full", 1.0, 0.1, random_mixture(rng, 2, n_dims + 1)))
    return BehaviourModel(name="turned", n_dims=n_dims, fiducials=("paper", "start"), rips=rips_,
                          segments=segments)


@pytest.mark.parametrize("n_dims", [2, 3])
def test_model_file_keeps_the_frame_and_validates(rng: np.random.Generator, tmp_path: Path, n_dims: int) -> None:
    model = oriented_model(rng, n_dims)
    path = tmp_path / "m.json"
    save_model(path, model)
    document = json.loads(path.read_text())
    assert document["version"] == "1.4" and VERSION >= (1, 1)  # written at the lowest version its fields need
    assert [r["frame"] for r in document["rips"]] == [WORLD, OBJECT, OBJECT]
    jsonschema.validate(document, SCHEMA)
    loaded = load_model(path)
    assert [r.frame for r in loaded.rips] == [WORLD, OBJECT, OBJECT]
    assert loaded.oriented_fiducials == ("paper",)
    assert loaded.segment_frame(loaded.segments[1]) == "paper" and loaded.segment_frame(loaded.segments[0]) is None
    assert dumps_model(loaded) == path.read_text()


def test_a_1_0_model_without_frames_loads_in_the_world_frame(rng: np.random.Generator) -> None:
    document = model_to_dict(oriented_model(rng))
    document["version"] = "1.0"
    for rip in document["rips"]:
        del rip["frame"]
    document.pop("digest")
    jsonschema.validate(document, SCHEMA)
    model = model_from_dict(document, verify=False)
    assert [r.frame for r in model.rips] == [WORLD] * 3 and model.oriented_fiducials == ()


@pytest.mark.parametrize(("frame", "kind"), [("sideways", None), ("object", "pair")])
def test_bad_frames_are_refused_by_loader_and_schema(rng: np.random.Generator, frame: str, kind: str | None) -> None:
    document = model_to_dict(oriented_model(rng))
    document.pop("digest")
    document["rips"][1]["frame"] = frame
    if kind == "pair":
        document["rips"][1].update({"kind": "pair", "fiducials": ["paper", "start"], "K": 0.1})
    with pytest.raises(ModelFileError, match=r"rips\[1\]\.frame"):
        model_from_dict(document, verify=False)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(document, SCHEMA)


def test_scene_reads_both_fiducial_forms(tmp_path: Path) -> None:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"fiducials": {"start": [0, 0, 0.1],
                                              "paper": {"position": [0.1, 0.0, 0.0], "orientation": [0, 0, 2, 2]}}}))
    scene = read_scene(path)
    np.testing.assert_array_equal(scene.fiducials["paper"], [0.1, 0.0, 0.0])
    np.testing.assert_allclose(scene.orientations["paper"], [0, 0, math.sqrt(0.5), math.sqrt(0.5)])
    assert "start" not in scene.orientations
    again = parse_scene(json.loads(scene_to_json(scene)))
    np.testing.assert_array_equal(again.orientations["paper"], scene.orientations["paper"])


@pytest.mark.parametrize(("entry", "message"), [
    ({"position": [0, 0, 0], "orientation": [0, 0, 0, 0]}, "'paper'.orientation: orientation quaternion is zero"),
    ({"position": [0, 0, 0], "orientation": [0, 0, 1]}, "fiducial 'paper'.orientation must be a quaternion of 4"),
    ({"position": [0, 0, 0], "orientation": [0, 0, 1e400, 1]}, "fiducial 'paper'.orientation has a non-finite"),
    ({"position": [0, 0, 0], "orientation": [0, 0, "z", 1]}, "fiducial 'paper'.orientation must be a quaternion"),
    ({"orientation": [0, 0, 0, 1]}, "fiducial 'paper' must be [x, y(, z)] or {\"position\""),
    ({"position": [0, 0, 0], "turn": 1}, "got keys 'position', 'turn'"),
])
def test_bad_oriented_fiducials_name_the_fiducial(tmp_path: Path, entry: dict, message: str) -> None:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"fiducials": {"start": [0, 0, 0], "paper": entry}}).replace("Infinity", "1e400"))
    with pytest.raises(SceneError) as caught:
        read_scene(path)
    assert str(caught.value).startswith(f"{path}: ") and message in str(caught.value)


SCENE_SCHEMA = json.loads((Path(__file__).parents[2] / "docs" / "scene.schema.json").read_text())


def test_scene_schema_takes_points_oriented_fiducials_and_what_ripcli_writes() -> None:
    fixture = json.loads((Path(__file__).parents[2] / "fixtures" / "scenes" / "line-drawing-new.json").read_text())
    jsonschema.validate(fixture, SCENE_SCHEMA)
    scene = parse_scene({"fiducials": {"start": [0, 0, 0.1], "paper": {"position": [0.1, 0, 0],
                                                                       "orientation": [0, 0, 0.3, 0.9]}},
                         "obstacles": [{"sphere": {"centre": [0, 0, 0], "radius": 0.01}}]})
    jsonschema.validate(json.loads(scene_to_json(scene)), SCENE_SCHEMA)


@pytest.mark.parametrize("entry", [
    {"position": [0, 0, 0], "orientation": [0, 0, 0, 0]},
    {"position": [0, 0, 0], "orientation": [0, 0, 1]},
    {"position": [0, 0, 0], "orientation": [0, 0, "z", 1]},
    {"orientation": [0, 0, 0, 1]},
    {"position": [0, 0, 0], "turn": 1},
])
def test_scene_schema_refuses_what_the_reader_refuses(entry: dict) -> None:
    document = {"fiducials": {"start": [0, 0, 0], "paper": entry}}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(document, SCENE_SCHEMA)
    with pytest.raises(SceneError, match="'paper'"):
        parse_scene(document, source="s.json")


def test_a_model_that_needs_an_orientation_refuses_a_point(rng: np.random.Generator) -> None:
    model = oriented_model(rng)
    with pytest.raises(SceneError, match="fiducial\\(s\\) paper given as a point only"):
        check_scene_orientations(model, {}, source="s.json")
    turned = check_scene_orientations(model, {"paper": yaw_quaternion(math.pi / 2)})
    located = locate_rips(model, {"start": np.zeros(3), "paper": np.array([1.0, 0.0, 0.0])}, turned)
    np.testing.assert_allclose(located[2], [1.03, 0.04, 0.0], atol=1e-12)  # (0.04, -0.03) turned by 90 deg


# --------------------------------------------------------------------------- logs, sidecars and bags
def test_canonical_log_keeps_rotations_and_points(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = turning_demos(rng)[-1]  # the box turns once during the log
    path = tmp_path / "d.mcap"
    mcap_io.write_demonstration(path, demo)
    back = mcap_io.read_demonstration(path)
    assert back.fiducials["start"].orientations is None
    np.testing.assert_array_equal(back.fiducials["box"].orientations, demo.fiducials["box"].orientations)
    np.testing.assert_array_equal(back.fiducials["box"].times, demo.fiducials["box"].times)
    assert back.metadata["oriented_fiducials"] == ["box"]
    assert mcap_io.demonstration_bytes(back) == path.read_bytes()


def test_sidecar_orientation_reaches_the_log(tmp_path: Path) -> None:
    trace = tmp_path / "t.csv"
    trace.write_text("t,x,y,z\n0,0,0,0\n0.01,0.001,0,0\n0.02,0.002,0,0\n")
    (tmp_path / "t.fiducials.json").write_text(json.dumps(
        {"fiducials": {"cup": [0.1, 0, 0], "paper": {"position": [0.2, 0, 0], "orientation": [0, 0, 1, 1]}}}))
    demo = recording.replay(trace)
    assert demo.fiducials["cup"].orientations is None and demo.fiducials["start"].orientations is None
    np.testing.assert_allclose(demo.fiducials["paper"].orientations, [[0, 0, math.sqrt(0.5), math.sqrt(0.5)]])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_ros2_tf_static_rotations_replay_into_the_log(tmp_path: Path, storage: str) -> None:
    """A bag written by rosbags' own rosbag2 writer, objects on /tf_static with rotations."""
    from tests.support.make_fixtures import write_ros2_bag

    half = math.sqrt(0.5)
    times = [1_700_000_000_000_000_000 + 10_000_000 * i for i in range(20)]
    bag = write_ros2_bag(tmp_path / "bag", topic="/pose", times_ns=times, storage=storage, directory=True,
                         positions=np.column_stack([0.001 * np.arange(20), np.zeros(20), np.full(20, 0.05)]),
                         tf_static={"object/paper": (0.1, 0.2, 0.0), "object/cup": (0.0, 0.2, 0.0)},
                         rotations={"object/paper": (0.0, 0.0, half, half), "object/cup": (0.0, 0.0, 0.0, 2.0)})
    log = tmp_path / "log.mcap"
    mcap_io.write_demonstration(log, recording.replay(bag))
    demo = mcap_io.read_demonstration(log)
    np.testing.assert_allclose(demo.fiducials["paper"].orientations, [[0, 0, half, half]])
    np.testing.assert_allclose(demo.fiducials["cup"].orientations, [[0, 0, 0, 1]])  # normalised on read
    assert demo.fiducials["start"].orientations is None  # added by replay: a point
    np.testing.assert_allclose(demo.fiducials["paper"].rotation_at(np.zeros(1))[0],
                               Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-12)


def test_recognition_refuses_a_log_with_the_object_as_a_point(rng: np.random.Generator) -> None:
    from ripcli.recognise import check_log

    demo = Demonstration(times=np.arange(10) / 10, positions=rng.normal(size=(10, 3)),
                         fiducials={"start": FiducialTrack.fixed(np.zeros(3)),
                                    "paper": FiducialTrack.fixed(np.ones(3))})
    with pytest.raises(DataError, match="paper as a point only"):
        check_log(oriented_model(rng), demo)
