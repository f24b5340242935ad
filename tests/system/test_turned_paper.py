"""The paper turned on the table, end to end (issue 12's "Done when"): six demonstrations with the sheet's
yaw over +-180 deg, a model with object-frame RIPs, reproduced in new scenes at unseen yaws, and
recognition of held-out logs against the line drawn in the sheet's other corner.

The default suite learns with 15 split/merge iterations instead of the paper's 45 (a third of the
time, the same RIPs); ``test_done_when_with_the_papers_settings`` (slow) repeats the figures with
every default, as ``bench/bench_oriented.py`` reports them."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli.cli import cli
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import OBJECT
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import save_model
from ripcli.model import BehaviourModel
from ripcli.reproduce import reproduce
from ripcli.simulate import scenarios

DEMO_SEEDS = range(300, 306)
SCENE_SEEDS = range(4000, 4012)
GEOMETRY = scenarios.LineDrawingGeometry()


def turned(seed: int, variant: str = "correct") -> Demonstration:
    return scenarios.synthesise(rng=np.random.default_rng(seed), rate=100.0, variant=variant, turn_objects=True)


def yaw_of(demo: Demonstration) -> float:
    return scenarios.paper_yaw({"paper": demo.fiducials["paper"].orientations[0]})


def points_only(demo: Demonstration) -> Demonstration:
    return replace(demo, fiducials={name: FiducialTrack(times=t.times, positions=t.positions)
                                    for name, t in demo.fiducials.items()})


@pytest.fixture(scope="module")
def demos() -> list[Demonstration]:
    return [turned(seed) for seed in DEMO_SEEDS]


FAST = pipeline.CharacteriseConfig(iterations=15)


@pytest.fixture(scope="module")
def model(demos: list[Demonstration]) -> BehaviourModel:
    return pipeline.characterise(demos, FAST, rng=np.random.default_rng(1), name="turned-paper").model


@pytest.fixture(scope="module")
def point_model(demos: list[Demonstration]) -> BehaviourModel:
    config = replace(FAST, calibrate=False)
    return pipeline.characterise([points_only(d) for d in demos], config, rng=np.random.default_rng(1)).model


def line_end_errors(model: BehaviourModel, seeds: range, oriented: bool) -> list[float]:
    """m: distance from each true line end to the nearest point of the path reproduced in each scene."""
    errors = []
    for seed in seeds:
        fiducials, yaw = scenarios.random_turned_scene(np.random.default_rng(seed))
        orientations = {"paper": scenarios.yaw_quaternion(yaw)} if oriented else None
        path = reproduce(model, fiducials, orientations=orientations).sample(1000.0)[1]
        errors += [nearest(path, end) for end in GEOMETRY.line_ends(fiducials["paper"], yaw=yaw)]
    return errors


def nearest(path: np.ndarray, point: np.ndarray) -> float:
    return float(np.linalg.norm(path - point, axis=1).min())


def test_demonstrations_turn_over_the_whole_circle(demos: list[Demonstration]) -> None:
    yaws = np.degrees([yaw_of(d) for d in demos])
    assert np.ptp(yaws) > 150 and np.all(np.abs(yaws) <= 180)
    for demo in demos:  # the line is fixed on the sheet: its ends are where the demonstrator paused
        start, end = GEOMETRY.line_ends(demo.fiducials["paper"].initial, yaw=yaw_of(demo))
        assert nearest(demo.positions, start) < 0.003 and nearest(demo.positions, end) < 0.003


def test_line_ends_are_object_frame_rips(model: BehaviourModel) -> None:
    framed = [rip for rip in model.rips if rip.frame == OBJECT]
    assert [rip.fiducials for rip in framed] == [("paper",), ("paper",)]
    np.testing.assert_allclose([rip.offset[:2] for rip in framed], [GEOMETRY.line_start, GEOMETRY.line_end],
                               atol=0.001)
    assert model.oriented_fiducials == ("paper",)
    last = model.segments[[s.start_rip for s in model.segments].index(model.rips.index(framed[0]))]
    assert model.segment_frame(last) == "paper"


def test_scene_yaws_are_unseen(demos: list[Demonstration]) -> None:
    seen = np.array([yaw_of(d) for d in demos])
    for seed in SCENE_SEEDS:
        _, yaw = scenarios.random_turned_scene(np.random.default_rng(seed))
        assert np.min(np.abs(np.angle(np.exp(1j * (seen - yaw))))) > math.radians(0.5)


def test_reproduced_line_ends_within_a_millimetre_at_unseen_yaws(model: BehaviourModel,
                                                                  point_model: BehaviourModel) -> None:
    assert max(line_end_errors(model, SCENE_SEEDS, oriented=True)) < 0.001
    # the paper's point fiducials (the same logs, orientations dropped) miss by centimetres
    assert min(line_end_errors(point_model, SCENE_SEEDS[:4], oriented=False)) > 0.02


def check_recognition(model: BehaviourModel, held_out: range, elsewhere: range) -> None:
    for seed in held_out:
        decision = recognition.recognise_log(turned(seed), [model])
        assert decision.winner == 0, decision.reason
    for seed in elsewhere:
        decision = recognition.recognise_log(turned(seed, "line-elsewhere"), [model])
        assert decision.winner is None
        assert any("paper [object frame]" in reason for reason in decision.results[0].score.diagnosis)


def test_turned_held_out_recognised_and_other_corner_rejected(model: BehaviourModel) -> None:
    check_recognition(model, range(500, 503), range(600, 603))


@pytest.mark.slow
def test_done_when_with_the_papers_settings(demos: list[Demonstration]) -> None:
    """Issue 12's figures with every default: 12 scenes for both models, 6 + 6 logs recognised."""
    model = pipeline.characterise(demos, rng=np.random.default_rng(1), name="turned-paper").model
    points = pipeline.characterise([points_only(d) for d in demos], pipeline.CharacteriseConfig(calibrate=False),
                                   rng=np.random.default_rng(1)).model
    assert max(line_end_errors(model, SCENE_SEEDS, oriented=True)) < 0.001
    assert np.median(line_end_errors(points, SCENE_SEEDS, oriented=False)) > 0.02
    check_recognition(model, range(500, 506), range(600, 606))


def test_cli_reproduces_with_an_oriented_scene_and_refuses_a_point(model: BehaviourModel, tmp_path: Path) -> None:
    model_path = tmp_path / "m.json"
    save_model(model_path, model)
    fiducials, yaw = scenarios.random_turned_scene(np.random.default_rng(4100))
    entries = {name: value.tolist() for name, value in fiducials.items()}
    oriented = dict(entries, paper={"position": entries["paper"],
                                    "orientation": scenarios.yaw_quaternion(yaw).tolist()})
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"fiducials": oriented}))
    out = tmp_path / "path.csv"
    runner = CliRunner()
    result = runner.invoke(cli, ["reproduce", str(model_path), "--fiducials", str(scene), "-o", str(out),
                                  "--rate", "1000"])
    assert result.exit_code == 0, result.output
    path = np.loadtxt(out, delimiter=",", skiprows=1)[:, 1:4]
    for end in GEOMETRY.line_ends(fiducials["paper"], yaw=yaw):
        assert nearest(path, end) < 0.001
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps({"fiducials": entries}))
    refused = runner.invoke(cli, ["reproduce", str(model_path), "--fiducials", str(flat), "-o",
                                   str(tmp_path / "no.csv")])
    assert refused.exit_code == 1 and not (tmp_path / "no.csv").exists()
    assert f"{flat}: fiducial(s) paper given as a point only" in refused.stderr
    shown = runner.invoke(cli, ["inspect", str(model_path), "--json"])
    document = json.loads(shown.stdout)
    assert document["oriented_fiducials"] == ["paper"]
    assert [r["frame"] for r in document["rips"]].count("object") == 2
    table = runner.invoke(cli, ["inspect", str(model_path)])
    assert "object" in table.stdout and "frame" in table.stdout


def test_record_synth_turn_objects_writes_oriented_logs(tmp_path: Path) -> None:
    runner = CliRunner()
    for out in ("a", "b"):
        result = runner.invoke(cli, ["-q", "record", "synth", "--demos", "2", "--seed", "7", "--rate", "100",
                                      "--turn-objects", "-o", str(tmp_path / out)])
        assert result.exit_code == 0, result.output
    first = tmp_path / "a" / "demo-001.mcap"
    assert first.read_bytes() == (tmp_path / "b" / "demo-001.mcap").read_bytes()
    demo = mcap_io.read_demonstration(first)
    assert demo.fiducials["paper"].oriented and not demo.fiducials["ink_cup"].oriented
    assert demo.metadata["turn_objects"] is True and demo.metadata["oriented_fiducials"] == ["paper"]
    default = Path(__file__).parents[2] / "fixtures" / "line-drawing" / "demo-001.mcap"
    assert first.read_bytes() != default.read_bytes()
