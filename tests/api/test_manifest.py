"""``characterise --manifest``: many behaviours in one run, locally or on a real Dask cluster, each model
byte-identical to characterising that behaviour alone."""

from __future__ import annotations

import codecs
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from ripcli.cli import cli
from tests.support.read_only import read_only

FIXTURES = Path(__file__).parents[2] / "fixtures" / "line-drawing"
FAST = ["--iterations", "3", "--em-iterations", "40", "--seed", "4"]


def run(*args: str, cwd: Path | None = None):
    here = os.getcwd()
    os.chdir(cwd or here)
    try:
        return CliRunner().invoke(cli, ["characterise", *args])
    finally:
        os.chdir(here)


@pytest.fixture(scope="module")
def behaviours(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A manifest with logs relative to its own directory, a behaviour that fails, and the models
    characterised one behaviour at a time, to compare with."""
    root = tmp_path_factory.mktemp("manifest")
    (root / "demos").mkdir()
    for log in FIXTURES.glob("demo-*.mcap"):
        shutil.copy(log, root / "demos" / log.name)
    manifest = {"all-three": ["demos/demo-000.mcap", "demos/demo-001.mcap", "demos/demo-002.mcap"],
                "first-two": ["demos/demo-000.mcap", "demos/demo-001.mcap"],
                "broken": ["demos/demo-000.mcap", "demos/missing.mcap"]}
    (root / "behaviours.json").write_text(json.dumps(manifest))
    (root / "alone").mkdir()
    for name in ("all-three", "first-two"):
        result = run(*manifest[name], "-o", f"alone/{name}.json", *FAST, cwd=root)
        assert result.exit_code == 0, result.output
    return root


def check(root: Path, out: str, result) -> None:
    assert result.exit_code == 1, result.output
    document = json.loads(result.stdout)
    assert [row["behaviour"] for row in document["models"]] == ["all-three", "first-two", "broken"]
    assert document["models"][2]["error"].endswith("demos/missing.mcap: no such file")
    assert document["models"][2]["summary"] is None and document["exit_code"] == 1
    assert "ripcli: error: broken: " in result.stderr
    for name in ("all-three", "first-two"):
        assert (root / out / f"{name}.json").read_bytes() == (root / "alone" / f"{name}.json").read_bytes()
        assert document["models"][["all-three", "first-two"].index(name)]["summary"]["name"] == name
    assert not (root / out / "broken.json").exists()
    assert [p.name for p in (root / out).iterdir() if p.name.startswith(".")] == []  # no temporaries left
    warned = [line for line in result.stderr.splitlines() if line.startswith("ripcli: warning: ")]
    assert warned and all(line.startswith(("ripcli: warning: all-three: ", "ripcli: warning: first-two: "))
                          for line in warned)  # each names its behaviour: with --jobs they interleave


def test_manifest_fits_every_behaviour_like_one_at_a_time(behaviours: Path) -> None:
    result = run("--manifest", str(behaviours / "behaviours.json"), "-o", str(behaviours / "local"), *FAST,
                 "--json")  # from elsewhere: the logs are found beside the manifest
    check(behaviours, "local", result)


def test_manifest_with_two_jobs_gives_the_same_models(behaviours: Path) -> None:
    result = run("--manifest", "behaviours.json", "-o", "jobs2", *FAST, "--json", "--jobs", "2", cwd=behaviours)
    check(behaviours, "jobs2", result)


def test_manifest_on_a_dask_cluster_gives_the_same_models(behaviours: Path, cluster) -> None:
    result = run("--manifest", "behaviours.json", "-o", "cluster", *FAST, "--json",
                 "--scheduler", cluster.address, cwd=behaviours)
    check(behaviours, "cluster", result)


@pytest.mark.parametrize(("text", "message"), [
    ("[]", 'a manifest is a non-empty JSON object {"behaviour": ["log", ...]}'),
    ('{"a": ["x.mcap"], "a": ["y.mcap"]}', "behaviour 'a' appears twice in the manifest"),
    ('{"../up": ["x.mcap"]}', "behaviour name '../up' cannot be a file name"),
    ('{"a": "x.mcap"}', "behaviour 'a' must list its logs as strings"),
    ("{nope", "manifest is not JSON"),
])
def test_bad_manifest_is_one_line_exit_1(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "m.json").write_text(text)
    result = run("--manifest", str(tmp_path / "m.json"), "-o", str(tmp_path / "out"))
    assert result.exit_code == 1
    assert result.stderr.startswith(f"ripcli: error: {tmp_path / 'm.json'}: {message}")


def test_manifest_excludes_logs_and_name(behaviours: Path) -> None:
    result = run("--manifest", "behaviours.json", "demos/demo-000.mcap", "-o", "x", cwd=behaviours)
    assert result.exit_code == 2 and "--manifest names the behaviours" in result.stderr


def test_characterise_logs_from_a_list(behaviours: Path) -> None:
    (behaviours / "three.txt").write_text("# the three demonstrations\ndemos/demo-000.mcap\ndemos/demo-001.mcap\n"
                                          "demos/demo-002.mcap\n")
    result = run("--logs-from", "three.txt", "-o", "listed.json", "--name", "all-three", *FAST, cwd=behaviours)
    assert result.exit_code == 0, result.output
    assert (behaviours / "listed.json").read_bytes() == (behaviours / "alone" / "all-three.json").read_bytes()


# ------------------------------------------------- -o DIR: checked before any fit, never '-', BOM allowed

def test_an_uncreatable_output_directory_is_one_line_before_any_fit(behaviours: Path, tmp_path: Path) -> None:
    """-o under a regular file was an internal error (NotADirectoryError); "broken" would add a line if fitted."""
    (tmp_path / "afile.json").write_text("{}")
    out = tmp_path / "afile.json" / "sub"
    result = run("--manifest", "behaviours.json", "-o", str(out), *FAST, cwd=behaviours)
    assert result.exit_code == 1, result.output
    assert result.stderr == f"ripcli: error: {out}: cannot create the output directory (Not a directory); " \
                            f"choose another directory\n"
    assert (tmp_path / "afile.json").read_text() == "{}"


def test_a_read_only_output_directory_is_one_line_before_any_fit(behaviours: Path, tmp_path: Path) -> None:
    """Each behaviour used to be fitted, then fail on writing its model: one line per behaviour, at the end."""
    out = tmp_path / "ro"
    out.mkdir()
    try:
        done = subprocess.run([*read_only(out), sys.executable, "-m", "ripcli", "characterise", "--manifest",
                               "behaviours.json", "-o", str(out), *FAST], capture_output=True, text=True,
                              cwd=behaviours, timeout=300)
    finally:
        out.chmod(0o755)
    assert done.returncode == 1, done.stderr
    assert done.stderr.startswith(f"ripcli: error: {out}: cannot write in the output directory (")
    assert done.stderr.endswith("); choose another directory\n") and done.stderr.count("\n") == 1
    assert list(out.iterdir()) == []


def test_dash_o_with_a_manifest_is_a_usage_error(behaviours: Path) -> None:
    """'-' is stdout everywhere else in ripcli; it made a directory named '-'."""
    result = run("--manifest", "behaviours.json", "-o", "-", *FAST, cwd=behaviours)
    assert result.exit_code == 2, result.output
    assert "-o -: a manifest writes one model per behaviour into a directory" in result.stderr
    assert not (behaviours / "-").exists()


def test_a_manifest_with_a_utf8_bom_reads(behaviours: Path) -> None:
    """Windows editors write a BOM; it was 'not JSON (Unexpected UTF-8 BOM ...)'."""
    manifest = json.dumps({"first-two": ["demos/demo-000.mcap", "demos/demo-001.mcap"]})
    (behaviours / "bom.json").write_bytes(codecs.BOM_UTF8 + manifest.encode())
    result = run("--manifest", "bom.json", "-o", "bom", *FAST, cwd=behaviours)
    assert result.exit_code == 0, result.output
    assert (behaviours / "bom" / "first-two.json").read_bytes() == \
        (behaviours / "alone" / "first-two.json").read_bytes()
