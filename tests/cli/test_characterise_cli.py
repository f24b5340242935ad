"""`ripcli characterise` and `ripcli inspect` end to end on the real fixture logs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ripcli.cli import cli
from ripcli.core.demonstration import Demonstration
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model

FIXTURES = Path(__file__).parents[2] / "fixtures" / "line-drawing"
LOGS = sorted(str(p) for p in FIXTURES.glob("demo-*.mcap"))


def run(*args: str) -> object:
    return CliRunner().invoke(cli, list(args))


@pytest.fixture(scope="module")
def characterised(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("characterise")
    (root / "again").mkdir()
    first = run("characterise", *LOGS, "-o", str(root / "a.json"), "--seed", "3", "--json")
    second = run("characterise", *LOGS, "-o", str(root / "again" / "a.json"), "--seed", "3", "--report")
    return {"root": root, "first": first, "second": second}


def test_characterise_writes_a_model_and_a_json_summary(characterised: dict) -> None:
    result = characterised["first"]
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    model = load_model(characterised["root"] / "a.json")
    assert summary["n_doubles"] == model.n_doubles and summary["n_dims"] == 3
    assert [r["fiducials"] for r in summary["rips"]] == [list(r.fiducials) for r in model.rips]
    assert {c["kept"] for c in summary["candidates"]} == {True, False} or all(c["kept"] for c in summary["candidates"])
    assert len(summary["segments"]) == len(model.segments) >= 3


def test_the_scenario_milestones_are_the_rips(characterised: dict) -> None:
    model = load_model(characterised["root"] / "a.json")
    labels = [(rip.fiducials[0], round(float(rip.offset[2]) * 100)) for rip in model.rips]
    # start; hover over the cup (9.5 cm above its base); dip bottom (1.5 cm); hover; the line's two ends
    assert [name for name, _ in labels] == ["start", "ink_cup", "ink_cup", "ink_cup", "paper", "paper"]
    heights = [height for _, height in labels]
    assert heights[1] == heights[3] == 9 or heights[1] == heights[3] == 10
    assert heights[2] in (1, 2) and heights[4] == heights[5] == 0
    line = np.array([rip.offset for rip in model.rips[4:]])
    np.testing.assert_allclose(line[:, :2], [[-0.04, -0.03], [0.04, -0.03]], atol=0.002)


def test_same_logs_and_seed_give_the_same_bytes(characterised: dict) -> None:
    root = characterised["root"]
    assert characterised["second"].exit_code == 0
    assert (root / "a.json").read_bytes() == (root / "again" / "a.json").read_bytes()


def test_report_lists_every_candidate_with_its_verdict(characterised: dict) -> None:
    out = characterised["second"].stdout
    assert "Relational interest points" in out and "kept as RIP 0" in out
    assert "culled:" in out and "spread mm" in out


def test_inspect_shows_the_model_and_its_size(characterised: dict) -> None:
    path = str(characterised["root"] / "a.json")
    summary = json.loads(run("inspect", path, "--json").stdout)
    model = load_model(path)
    assert summary["n_doubles"] == model.n_doubles
    assert summary["n_components"] == [s.mixture.n_components for s in model.segments]
    assert len(summary["calibration"]["loo_scores"]) == 3
    # each RIP's tolerance: its spread's 99 % chi-square bound from the 3 demonstrations, at least 0.5 mm per axis
    from scipy.stats import chi2
    d = model.n_dims
    for rip, shown in zip(model.rips, summary["rips"], strict=True):
        expected = max(rip.spread * np.sqrt(d * 4 / chi2.ppf(0.01, 2 * d)), 5e-4 * np.sqrt(d))
        assert shown["spread"] == rip.spread and shown["tolerance"] == pytest.approx(expected, rel=1e-9)
    table = run("inspect", path).stdout
    assert "tolerance mm" in table and f"{summary['rips'][0]['tolerance'] * 1000:.2f}" in table
    verified = run("inspect", path, "--verify")
    assert verified.exit_code == 0 and "ok (sha256:" in verified.stdout


def test_inspect_verify_catches_a_corrupted_copy(characterised: dict, tmp_path: Path) -> None:
    text = (characterised["root"] / "a.json").read_text()
    document = json.loads(text)
    document["segments"][0]["duration"]["mean"] += 0.5
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(document))
    result = run("inspect", str(bad), "--verify")
    assert result.exit_code == 1 and "digest mismatch" in result.stderr and "Traceback" not in result.stderr


def test_one_log_is_not_enough(tmp_path: Path) -> None:
    result = run("characterise", LOGS[0], "-o", str(tmp_path / "m.json"))
    assert result.exit_code == 1
    assert "at least 2 demonstrations, got 1" in result.stderr
    assert not (tmp_path / "m.json").exists()


def test_fiducials_that_differ_are_listed(tmp_path: Path) -> None:
    demo = mcap_io.read_demonstration(LOGS[1])
    other = tmp_path / "no-paper.mcap"
    mcap_io.write_demonstration(other, Demonstration(
        times=demo.times, positions=demo.positions,
        fiducials={k: v for k, v in demo.fiducials.items() if k != "paper"}))
    result = run("characterise", LOGS[0], str(other), "-o", str(tmp_path / "m.json"))
    assert result.exit_code == 1 and "missing paper" in result.stderr and str(other) in result.stderr
    assert not (tmp_path / "m.json").exists()


def test_a_tiny_threshold_finds_no_rip_and_says_what_to_change(tmp_path: Path) -> None:
    result = run("characterise", *LOGS, "-o", str(tmp_path / "m.json"), "--rip-threshold", "1e-9")
    assert result.exit_code == 1
    assert "no relational interest point" in result.stderr or "too short" in result.stderr
    assert not (tmp_path / "m.json").exists()


def test_the_installed_command_runs(tmp_path: Path) -> None:
    ripcli = Path(sys.executable).with_name("ripcli")
    out = tmp_path / "m.json"
    done = subprocess.run([str(ripcli), "-q", "characterise", *LOGS, "-o", str(out), "--iterations", "10"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "" and load_model(out).n_dims == 3


def test_normalisation_option_shifts_a_world_fixed_shape_only_when_selecting(tmp_path: Path) -> None:
    # six 2-D loops that keep their world orientation while their ends move (tests/support/loops.py)
    from tests.support.loops import loop_demo, loop_paths
    from tests.support.seed import SEED

    logs = []
    for k, path in enumerate(loop_paths("world", np.random.default_rng([SEED, 163]))):
        logs.append(str(tmp_path / f"loop-{k}.mcap"))
        mcap_io.write_demonstration(logs[-1], loop_demo(path))
    kinds = {}
    for rule in ("select", "full"):
        out = tmp_path / f"{rule}.json"
        result = run("characterise", *logs, "-o", str(out), "--normalisation", rule)
        assert result.exit_code == 0, result.output
        model = load_model(out)
        assert model.provenance["parameters"]["normalisation"] == rule
        kinds[rule] = [s.kind for s in model.segments if s.start_rip is not None and s.end_rip is not None]
    assert "translate" in kinds["select"] and kinds["full"] and set(kinds["full"]) == {"full"}
    bad = run("characterise", *logs, "-o", str(tmp_path / "x.json"), "--normalisation", "chord")
    assert bad.exit_code == 2 and "'chord' is not one of 'select', 'full'" in bad.output


def test_two_demonstrations_warn_that_the_threshold_accepts_almost_anything(tmp_path: Path) -> None:
    result = run("characterise", *LOGS[:2], "-o", str(tmp_path / "two.json"), "--seed", "3")
    assert result.exit_code == 0, result.output
    warning = [line for line in result.stderr.splitlines() if "2 demonstrations give 2 leave-one-out" in line]
    assert len(warning) == 1 and "39 of their spreads below their mean" in warning[0], result.stderr
    calibration = load_model(tmp_path / "two.json").calibration
    assert len(calibration.loo_scores) == 2
    three = run("characterise", *LOGS[:3], "-o", str(tmp_path / "three.json"), "--seed", "3")
    assert three.exit_code == 0 and "leave-one-out scores, too few" not in three.stderr


def test_a_chance_alignment_in_transit_is_warned_about_and_dropped_on_request(tmp_path: Path) -> None:
    # three line drawings whose paths meet, relative to the paper, mid-way from the start to the cup: a
    # draw found by search (9 of 24 three-demonstration sets keep such a RIP; none with four)
    from ripcli.simulate import scenarios

    rng = np.random.default_rng([7, 3, 6])
    logs, new = [], []
    for k in range(5):
        (logs if k < 3 else new).append(str(tmp_path / f"demo-{k}.mcap"))
        mcap_io.write_demonstration((logs if k < 3 else new)[-1], scenarios.synthesise(rng=rng, rate=100.0))
    kept = run("characterise", *logs, "-o", str(tmp_path / "kept.json"))
    assert kept.exit_code == 0, kept.output
    warning = [line for line in kept.stderr.splitlines() if "passed in transit" in line]
    assert len(warning) == 1 and "RIP(s) 1 (paper, 4.9x the median speed)" in warning[0], kept.stderr
    assert "--transit-quorum 4" in warning[0]
    model = load_model(tmp_path / "kept.json")
    assert [r.fiducials[0] for r in model.rips] == ["start", "paper", "ink_cup", "ink_cup", "ink_cup", "paper",
                                                    "paper"]
    judged = run("recognise", *new, "-m", str(tmp_path / "kept.json"), "--json")
    assert judged.exit_code == 3, judged.output
    for result in json.loads(judged.stdout)["results"]:  # the diagnosis names the likely cause
        assert result["diagnosis"][0].startswith("missed RIP 1 (paper) by ")
        assert result["diagnosis"][0].endswith("; the model's 3 demonstrations passed it in transit, where paths "
                                               "often meet by chance (characterise --transit-quorum 4 drops "
                                               "such RIPs)")
    dropped = run("characterise", *logs, "-o", str(tmp_path / "dropped.json"), "--transit-quorum", "4", "--json")
    assert dropped.exit_code == 0 and "passed in transit" not in dropped.stderr, dropped.stderr
    reasons = [c["reason"] for c in json.loads(dropped.stdout)["candidates"]]
    assert "passed in transit (4.9x the median speed) by only 3 demonstrations: likely a chance alignment (4 or " \
           "more keep it)" in reasons
    model = load_model(tmp_path / "dropped.json")
    assert model.provenance["parameters"]["transit_quorum"] == 4
    assert [r.fiducials[0] for r in model.rips] == ["start", "ink_cup", "ink_cup", "ink_cup", "paper", "paper"]
    judged = run("recognise", *new, "-m", str(tmp_path / "dropped.json"))
    assert judged.exit_code == 0 and judged.output.count("recognised") == 2, judged.output
    bad = run("characterise", *logs, "-o", str(tmp_path / "x.json"), "--transit-quorum", "-1")
    assert bad.exit_code == 2 and "-1 is not in the range x>=0" in bad.output


def test_a_read_only_output_directory_is_refused_before_the_fit(tmp_path: Path) -> None:
    """The model used to be fitted (and --report printed) before the write failed."""
    from tests.support.read_only import read_only

    out = tmp_path / "ro"
    out.mkdir()
    logs = [str(FIXTURES / f"demo-00{i}.mcap") for i in range(3)]
    try:
        done = subprocess.run([*read_only(out), sys.executable, "-m", "ripcli", "characterise", *logs, "-o",
                               str(out / "m.json"), "--report"], capture_output=True, text=True, timeout=300)
    finally:
        out.chmod(0o755)
    assert done.returncode == 1, done.stderr
    reason = "Read-only file system" if os.geteuid() == 0 else "Permission denied"  # a mount, or the mode bits
    assert done.stderr == (f"ripcli: error: {out / 'm.json'}: cannot write in its directory {out} "
                           f"({reason}); choose another directory\n")
    assert list(out.iterdir()) == []
