"""``ripcli recognise``: exit codes, the table, --json, --jobs, model directories, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli.cli import cli
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model, save_model
from ripcli.simulate import scenarios
from tests.support.line_drawing import calibrated_line_drawing
from tests.support.seed import SEED

VARIANTS = ("correct", "correct", "skip-dip", "line-elsewhere", "reversed")
WIDE = {"COLUMNS": "300"}  # rich wraps table cells at the terminal width


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A calibrated line-drawing model and logs of every variant (held out of the model)."""
    root = tmp_path_factory.mktemp("recognise")
    rng = np.random.default_rng(SEED)
    uncalibrated, calibrated = calibrated_line_drawing(rng)
    paths = {"model": root / "line.json", "uncalibrated": root / "uncalibrated.json"}
    save_model(paths["model"], calibrated)
    save_model(paths["uncalibrated"], uncalibrated)
    for i, variant in enumerate(VARIANTS):
        paths[f"log{i}"] = root / f"{i}-{variant}.mcap"
        demo = scenarios.synthesise(rng=rng, variant=variant, rate=100.0)
        mcap_io.write_demonstration(paths[f"log{i}"], demo)
    held_out = scenarios.synthesise(rng=rng, rate=100.0)
    paths["no_cup"] = root / "no-cup.mcap"
    mcap_io.write_demonstration(paths["no_cup"], Demonstration(
        times=held_out.times, positions=held_out.positions,
        fiducials={name: track for name, track in held_out.fiducials.items() if name != "ink_cup"}))
    paths["flat"] = root / "flat.mcap"
    mcap_io.write_demonstration(paths["flat"], Demonstration(
        times=held_out.times, positions=held_out.positions[:, :2],
        fiducials={name: FiducialTrack.fixed(track.initial[:2])
                   for name, track in held_out.fiducials.items()},
        metadata={"n_dims": 2}))
    paths["garbage"] = root / "garbage.mcap"
    paths["garbage"].write_bytes(b"not an mcap file at all")
    paths["not_a_model"] = root / "not-a-model.json"
    paths["not_a_model"].write_text("{}")
    paths["models"] = root / "models"
    paths["models"].mkdir()
    for name in ("a.json", "b.json"):
        (paths["models"] / name).write_bytes(paths["model"].read_bytes())
    paths["empty"] = root / "empty"
    paths["empty"].mkdir()
    return paths


def run(*args: object) -> object:
    return CliRunner().invoke(cli, ["recognise", *map(str, args)], env=WIDE)


def logs(files: dict[str, Path], *indices: int) -> list[Path]:
    return [files[f"log{i}"] for i in indices]


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("ripcli: error:")]


def test_correct_logs_are_recognised_exit_0(files) -> None:
    result = run(*logs(files, 0, 1), "--model", files["model"])
    assert result.exit_code == 0, result.output
    rows = [line for line in result.stdout.splitlines() if ".mcap" in line]
    assert len(rows) == 2 and all("recognised" in row and "line-drawing" in row for row in rows)
    assert result.stderr == ""


def test_wrong_logs_exit_3_with_the_reason_in_the_table(files) -> None:
    result = run(*logs(files, 0, 2, 3, 4), "--model", files["model"])
    assert result.exit_code == 3
    rows = {Path(line.split()[1]).name: line for line in result.stdout.splitlines() if ".mcap" in line}
    assert "recognised" in rows["0-correct.mcap"]
    assert "unknown" in rows["2-skip-dip.mcap"] and "missed RIP" in rows["2-skip-dip.mcap"]
    assert "ink_cup" in rows["2-skip-dip.mcap"]
    assert "missed RIP" in rows["3-line-elsewhere.mcap"] and "(paper)" in rows["3-line-elsewhere.mcap"]
    assert "steps out of order" in rows["4-reversed.mcap"]


def test_json_has_every_pair_and_a_decision_per_log(files) -> None:
    result = run(*logs(files, 0, 1, 2, 3, 4), "--model", files["model"], "--json")
    assert result.exit_code == 3
    document = json.loads(result.stdout)
    assert [r["log"] for r in document["results"]] == [str(p) for p in logs(files, 0, 1, 2, 3, 4)]
    for entry in document["results"]:
        assert {"log", "model", "log_likelihood", "threshold", "recognised", "diagnosis", "rips",
                "segments"} <= set(entry)
        assert entry["recognised"] == (entry["log_likelihood"] >= entry["threshold"])
    assert [d["recognised"] for d in document["decisions"]] == [v == "correct" for v in VARIANTS]
    assert [d["label"] for d in document["decisions"]] == ["line-drawing"] * 2 + ["unknown"] * 3
    assert document["decisions"][2]["reason"].startswith("no model clears its threshold; closest")
    assert document["errors"] == [] and document["exit_code"] == 3
    skip = document["results"][2]
    assert max(rip["spreads"] for rip in skip["rips"]) > recognition.MISSED_SPREADS
    calibration = load_model(files["model"]).calibration
    assert document["models"][0]["threshold"] == pytest.approx(recognition.default_threshold(calibration))
    assert document["models"][0]["threshold_source"] == "calibration"


def test_jobs_2_gives_the_same_output_as_jobs_1(files) -> None:
    args = [*logs(files, 4, 0, 2, 1, 3), "--model", files["models"], "--json"]
    one, two = run(*args, "--jobs", "1"), run(*args, "--jobs", "2")
    assert one.exit_code == two.exit_code == 3
    assert one.stdout == two.stdout
    document = json.loads(two.stdout)
    assert [d["log"] for d in document["decisions"]] == [str(p) for p in logs(files, 4, 0, 2, 1, 3)]
    table_one, table_two = run(*args[:-1], "--jobs", "1"), run(*args[:-1], "--jobs", "2")
    assert table_one.stdout == table_two.stdout


def test_json_spliced_from_the_workers_text_is_the_document_json_dumps_writes(files) -> None:
    # --json has each worker render its results; the client splices them into the document. The
    # bytes must be those of rendering the whole document at once: scored pairs, a pair that failed
    # (no ink cup), a log that could not be read, and a document with no results at all.
    from ripcli.api import recognise as api
    from ripcli.cli.common import json_text
    from ripcli.io import results

    paths = [files["model"], files["uncalibrated"]]
    models = [load_model(path) for path in paths]
    names = [str(files["log0"]), str(files["no_cup"]), str(files["garbage"]), str(files["log2"])]
    plain, rendered = (api.Scoring(tuple(map(str, paths)), tuple(models), 1.5, str(Path.cwd()), render=render)
                       for render in (False, True))
    outcomes = [api.score_task(name, plain) for name in names]
    spliced = [api.score_task(name, rendered) for name in names]
    assert [len(outcome["results"]) for outcome in outcomes] == [2, 0, 0, 2]
    assert [len(outcome.get("results_json", [])) for outcome in spliced] == [2, 0, 0, 2]
    for chosen in (slice(None), slice(2, 3)):
        expected = json_text(results.json_document(outcomes[chosen], paths, models, 1.5, 1), indent=2)
        assert results.json_document_text(spliced[chosen], paths, models, 1.5, 1) == expected
        assert results.json_document_text(outcomes[chosen], paths, models, 1.5, 1) == expected


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=30)


@given(JSON_VALUES, st.integers(0, 3))
def test_indented_json_is_json_dumps_with_indent_2(value: object, level: int) -> None:
    from ripcli.cli.common import json_text
    from ripcli.io.results import indented_json

    nested = json_text(value, indent=2).replace("\n", "\n" + "  " * level)
    assert indented_json(value, level) == nested


def test_a_directory_of_models_is_expanded_in_name_order(files) -> None:
    result = run(files["log0"], "--model", files["models"], "--json")
    assert result.exit_code == 0
    document = json.loads(result.stdout)
    assert [m["model"] for m in document["models"]] == [str(files["models"] / "a.json"),
                                                       str(files["models"] / "b.json")]
    assert len(document["results"]) == 2 and len(document["decisions"]) == 1


def test_empty_model_directory_is_one_line_exit_1(files) -> None:
    result = run(files["log0"], "--model", files["empty"])
    assert result.exit_code == 1
    assert error_lines(result.stderr) == [f"ripcli: error: {files['empty']}: no model files (*.json) in this "
                                          "directory (give model files, or a directory that has some)."]
    assert "Traceback" not in result.output


def test_invalid_model_is_one_line_exit_1(files) -> None:
    result = run(files["log0"], "--model", files["not_a_model"])
    assert result.exit_code == 1
    lines = error_lines(result.stderr)
    assert len(lines) == 1 and "not-a-model.json: not a ripcli model" in lines[0]
    assert "Traceback" not in result.output


def test_model_without_calibration_needs_a_threshold(files) -> None:
    refused = run(files["log0"], "--model", files["uncalibrated"])
    assert refused.exit_code == 1
    assert "has no calibration" in refused.stderr and "--threshold" in refused.stderr
    accepted = run(files["log0"], "--model", files["uncalibrated"], "--threshold", "-1000", "--json")
    assert accepted.exit_code == 0
    assert json.loads(accepted.stdout)["models"][0]["threshold_source"] == "--threshold"


def test_missing_fiducial_is_reported_for_that_pair_and_the_rest_is_scored(files) -> None:
    result = run(files["no_cup"], files["log0"], "--model", files["model"], "--json")
    assert result.exit_code == 1
    lines = error_lines(result.stderr)
    assert len(lines) == 1 and str(files["no_cup"]) in lines[0]
    assert "lacks fiducial(s) ink_cup" in lines[0]
    document = json.loads(result.stdout)
    assert [r["log"] for r in document["results"]] == [str(files["log0"])]
    assert document["decisions"][1]["recognised"] and document["decisions"][0]["label"] == "error"
    assert document["errors"][0]["model"] == str(files["model"]) and document["exit_code"] == 1


def test_log_of_other_dimensions_and_unreadable_log_are_errors(files) -> None:
    result = run(files["flat"], files["garbage"], files["log0"], "--model", files["model"])
    assert result.exit_code == 1
    lines = error_lines(result.stderr)
    assert len(lines) == 2
    assert "log is 2-D but model 'line-drawing' is 3-D" in lines[0]
    assert str(files["garbage"]) in lines[1]
    rows = [line for line in result.stdout.splitlines() if ".mcap" in line]
    assert len(rows) == 3 and "recognised" in rows[2]
    assert "Traceback" not in result.output


def flat(demo: Demonstration) -> Demonstration:
    """The demonstration seen from above: x, y only (a 2-D log of the same scene)."""
    return Demonstration(times=demo.times, positions=demo.positions[:, :2], metadata={"n_dims": 2},
                         fiducials={name: FiducialTrack.fixed(track.initial[:2])
                                    for name, track in demo.fiducials.items()})


def test_a_library_of_other_kinds_skips_the_pairs_that_do_not_apply(files, tmp_path: Path) -> None:
    """A 3-D and a 2-D model in one library: each log is scored by the model of its kind, the other
    pair is skipped with a note (not an error: exit 0), and --json lists it; alone, the same pair is
    an error (test_log_of_other_dimensions_and_unreadable_log_are_errors)."""
    rng = np.random.default_rng(SEED + 1)
    demos = [flat(scenarios.synthesise(rng=rng, rate=100.0)) for _ in range(4)]
    save_model(tmp_path / "top.json", pipeline.characterise(demos[:3], rng=rng, name="top").model)
    mcap_io.write_demonstration(tmp_path / "top.mcap", demos[3])
    result = run(files["log0"], tmp_path / "top.mcap", "--model", files["model"], "--model", tmp_path / "top.json",
                 "--threshold", "-1e9", "--json")
    assert result.exit_code == 0, result.output
    assert error_lines(result.stderr) == []
    assert "ripcli: note: 2 (log, model) pair(s) skipped: the log is of another kind" in result.stderr
    document = json.loads(result.stdout)
    assert [d["model"] for d in document["decisions"]] == [str(files["model"]), str(tmp_path / "top.json")]
    skipped = {(pair["log"], pair["model"]): pair["message"] for pair in document["not_applicable"]}
    assert set(skipped) == {(str(files["log0"]), str(tmp_path / "top.json")),
                            (str(tmp_path / "top.mcap"), str(files["model"]))}
    assert "log is 3-D but model 'top' is 2-D" in skipped[(str(files["log0"]), str(tmp_path / "top.json"))]
    assert document["errors"] == [] and document["exit_code"] == 0
    table = run(files["log0"], tmp_path / "top.mcap", "--model", files["model"], "--model", tmp_path / "top.json",
                "--threshold", "-1e9")
    assert table.exit_code == 0 and "; --json lists them" in table.stderr


def test_a_model_given_twice_is_scored_once(files) -> None:
    """-m models -m models/a.json: a.json is one model, in its first place (it was scored twice)."""
    result = run(files["log0"], "--model", files["models"], "--model", files["models"] / "a.json", "--json")
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert [m["model"] for m in document["models"]] == [str(files["models"] / "a.json"),
                                                         str(files["models"] / "b.json")]
    assert len(document["results"]) == 2


def test_threshold_overrides_every_model(files) -> None:
    assert run(*logs(files, 0, 1), "--model", files["model"], "--threshold", "1e9").exit_code == 3
    assert run(*logs(files, 0, 1), "--model", files["model"], "--threshold", "-1e9").exit_code == 0


def test_a_threshold_does_not_override_a_missed_rip(files) -> None:
    """--threshold bounds the score; a RIP passed 3 or more tolerances off still rejects the log (the
    skip-dip and line-elsewhere logs were accepted at --threshold -1e9 before)."""
    result = run(*logs(files, 2, 3), "--model", files["model"], "--threshold", "-1e9", "--json")
    assert result.exit_code == 3
    document = json.loads(result.stdout)
    assert [r["threshold"] for r in document["results"]] == [-1e9, -1e9]
    assert not any(r["recognised"] for r in document["results"])
    assert all("missed RIP" in d["reason"] for d in document["decisions"]), document["decisions"]


@pytest.mark.parametrize("args", [["LOG"], ["--model", "MODEL"], ["LOG", "--model", "MODEL", "--jobs", "0"]])
def test_usage_errors_exit_2(files, args: list[str]) -> None:
    replaced = [{"LOG": str(files["log0"]), "MODEL": str(files["model"])}.get(a, a) for a in args]
    assert run(*replaced).exit_code == 2


def test_help_documents_the_exit_codes() -> None:
    result = run("--help")
    assert result.exit_code == 0
    for text in ("Exit codes:", "0  every log is recognised by some model", "1  error",
                 "2  usage error", "3  at least one log is recognised by no model", "--jobs", "--threshold"):
        assert text in result.stdout


def test_installed_command_runs_in_a_subprocess(files) -> None:
    process = subprocess.run([sys.executable, "-m", "ripcli", "recognise", str(files["log2"]), "--model",
                              str(files["model"]), "--json"], capture_output=True, text=True, timeout=120)
    assert process.returncode == 3, process.stderr
    assert json.loads(process.stdout)["decisions"][0]["label"] == "unknown"
    assert process.stderr == ""


def test_a_log_3_tolerances_off_a_precise_rip_is_unknown_naming_the_rip_in_mm(files, tmp_path: Path) -> None:
    """Issue 27 goal 6: diagnosed AND rejected (it was diagnosed and recognised). The log is a correct
    held-out demonstration with its trace near the most precise RIP moved 3 tolerances off, on disk."""
    from tests.support.grasps import grasp_off_rip

    model = load_model(files["model"])
    r = min((r for r, rip in enumerate(model.rips) if rip.label != "start"), key=lambda r: model.rips[r].spread)
    tolerance = recognition.rip_tolerances(model)[r]
    log = scenarios.synthesise(rng=np.random.default_rng([SEED, 27]), rate=100.0)
    paths = {}
    for k in (1, 3):
        paths[k] = tmp_path / f"off-{k}.mcap"
        mcap_io.write_demonstration(paths[k], grasp_off_rip(log, model, r, k * tolerance))
    result = run(paths[1], "--model", files["model"])
    assert result.exit_code == 0, result.output
    result = run(paths[3], "--model", files["model"])
    assert result.exit_code == 3, result.output
    row = next(line for line in result.stdout.splitlines() if "off-3.mcap" in line)
    assert "unknown" in row and f"missed RIP {r} ({model.rips[r].label}) by {3 * tolerance * 1e3:.1f} mm" in row, row
