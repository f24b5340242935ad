"""The pour end to end through the CLI (issue 30): record synth -> characterise (the report shows the
tool's spread) -> inspect (degrees) -> reproduce (a pose path that pours in a new scene) -> recognise
(held-out pours recognised, no-tilt ones not, the RIP and the degrees named)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from scipy.spatial.transform import Rotation

from ripcli.cli import cli
from ripcli.simulate.pour import pour_checks, random_pour_scene


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("pour")
    for variant, n, seed, name in (("correct", 6, 3, "logs"), ("correct", 2, 11, "held"), ("no-tilt", 2, 9, "wrong")):
        result = run("-q", "record", "synth", "--scenario", "pour", "--variant", variant, "--demos", n, "--seed", seed,
                     "--rate", 100, "-o", root / name)
        assert result.exit_code == 0, result.output
    result = run("characterise", *sorted((root / "logs").glob("*.mcap")), "--seed", 0, "--name", "pour",
                 "-o", root / "pour.json", "--report")
    assert result.exit_code == 0, result.output
    (root / "report.txt").write_text(result.output)
    return root


def test_the_report_and_inspect_show_the_tools_spread_in_degrees(folder: Path) -> None:
    assert "tool spread °" in (folder / "report.txt").read_text()
    shown = run("inspect", folder / "pour.json")
    assert shown.exit_code == 0 and "tool spread °" in shown.output and "(cup)" in shown.output
    summary = json.loads(run("inspect", folder / "pour.json", "--json").output)
    pour = next(rip for rip in summary["rips"] if rip["orientation_frame"] == "cup")
    assert 0 < pour["orientation_spread_degrees"] < 5
    tilt = Rotation.from_quat(pour["orientation"]).as_rotvec()
    np.testing.assert_allclose(np.degrees(tilt), [0, 100, 0], atol=3)  # R_y(100 deg) in the cup's frame
    assert json.loads((folder / "pour.json").read_text())["version"] == "1.6"


def test_the_reproduced_pose_path_pours_in_a_new_scene(folder: Path) -> None:
    scene, orientations = random_pour_scene(np.random.default_rng(42))
    (folder / "scene.json").write_text(json.dumps({"fiducials": {
        "start": scene["start"].tolist(), "cup": {"position": scene["cup"].tolist(),
                                                  "orientation": orientations["cup"].tolist()}}}))
    result = run("reproduce", folder / "pour.json", "--fiducials", folder / "scene.json", "-o", folder / "path.csv")
    assert result.exit_code == 0, result.output
    with open(folder / "path.csv", newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["t", "x", "y", "z", "qx", "qy", "qz", "qw"]
    values = np.array(rows[1:], dtype=np.float64)
    check = pour_checks(values[:, 1:4], values[:, 4:], scene, orientations)
    assert check.poured and check.orientation_error < 5.0 and check.position_error < 0.002


def test_recognise_tells_a_pour_from_the_jug_held_upright(folder: Path) -> None:
    result = run("recognise", "-m", folder / "pour.json", *sorted((folder / "held").glob("*.mcap")),
                 *sorted((folder / "wrong").glob("*.mcap")), "--json")
    assert result.exit_code == 3, result.output  # some logs unknown
    document = json.loads(result.output)
    diagnoses = {Path(entry["log"]).parent.name: entry["diagnosis"] for entry in document["results"]}
    for decision in document["decisions"]:
        held = Path(decision["log"]).parent.name == "held"
        assert decision["recognised"] == held and decision["label"] == ("pour" if held else "unknown"), decision
    assert any("wrong orientation at RIP 1 (cup [object frame]) by" in reason for reason in diagnoses["wrong"])
    assert not any(reason.startswith("missed") for reason in diagnoses["wrong"])  # every position was reached
