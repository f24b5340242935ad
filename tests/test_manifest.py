"""``characterise --manifest``: many behaviours in one run, locally or on a real Dask cluster, each model
byte-identical to characterising that behaviour alone."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from ripcli.cli import cli

FIXTURES = Path(__file__).parents[1] / "fixtures" / "line-drawing"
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
