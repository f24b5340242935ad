"""The brush end to end through the CLI (issue 30, goal 2): record synth -> characterise --report (the
RIP found by the tool's orientation, its degrees and mm) -> inspect -> recognise (the wrong angle
rejected, the RIP and the degrees named)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from ripcli.cli import cli


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args], env={"COLUMNS": "250"})  # rich: one line a row


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("brush")
    for variant, n, seed, name in (("correct", 6, 3, "logs"), ("wrong-angle", 2, 9, "wrong")):
        result = run("-q", "record", "synth", "--scenario", "brush", "--variant", variant, "--demos", n,
                     "--seed", seed, "--rate", 100, "-o", root / name)
        assert result.exit_code == 0, result.output
    result = run("characterise", *sorted((root / "logs").glob("*.mcap")), "--seed", 0, "--name", "brush",
                 "-o", root / "brush.json", "--report")
    assert result.exit_code == 0, result.output
    (root / "report.txt").write_text(result.output)
    return root


def test_the_report_and_inspect_show_the_orientation_rip_in_degrees_and_mm(folder: Path) -> None:
    report = (folder / "report.txt").read_text()
    assert "tool orientation" in report and "(canvas)" in report  # its spread in degrees, in the canvas's frame
    assert "RIP 1 (canvas [tool orientation])" in report  # a segment ends at it
    shown = run("inspect", folder / "brush.json")
    assert shown.exit_code == 0 and "tool orientation" in shown.output
    summary = json.loads(run("inspect", folder / "brush.json", "--json").output)
    (rip,) = [rip for rip in summary["rips"] if rip.get("found_by") == "orientation"]
    assert rip["orientation_frame"] == "canvas" and rip["orientation_spread_degrees"] < 5
    assert rip["spread"] > 0.005  # m: loose in position
    assert json.loads((folder / "brush.json").read_text())["version"] == "1.8"


def test_characterise_json_names_the_orientation_rip(folder: Path) -> None:
    result = run("-q", "characterise", *sorted((folder / "logs").glob("*.mcap")), "--seed", 0, "--name", "brush",
                 "-o", folder / "again.json", "--json")
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    (rip,) = [rip for rip in document["rips"] if rip.get("found_by") == "orientation"]
    assert rip["fiducials"] == ["canvas"] and rip["frame"] == "object"
    (candidate,) = [c for c in document["candidates"] if c.get("found_by") == "orientation"]
    assert candidate["kept"] and 0 < candidate["orientation_spread_degrees"] < 5


def test_recognise_rejects_the_wrong_angle_naming_the_rip(folder: Path) -> None:
    result = run("recognise", "-m", folder / "brush.json", *sorted((folder / "wrong").glob("*.mcap")), "--json")
    document = json.loads(result.output)
    assert all(not decision["recognised"] for decision in document["decisions"])
    for entry in document["results"]:
        assert any("(canvas [tool orientation]) by" in reason for reason in entry["diagnosis"]), entry["diagnosis"]
