"""End to end through the CLI on real MCAP logs: record synth (a detour round an undeclared post) ->
characterise -> reproduce; the path takes the majority route round the post and the summary says so."""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from ripcli.cli import cli
from ripcli.io.mcap import read_demonstration
from ripcli.simulate import detour


def run(*args: object) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_synth_characterise_reproduce_keeps_the_majority_route(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    result = run("record", "synth", "--scenario", "reach-2", "--variant", "unbalanced-last", "--demos", "9",
                 "--seed", "3", "--rate", "100", "-o", logs)
    assert result.exit_code == 0, result.output
    files = sorted(logs.glob("demo-*.mcap"))
    demos = [read_demonstration(path) for path in files]
    assert all("post" not in demo.fiducials for demo in demos)  # the post is ground truth only
    truths = [demo.metadata["ground_truth"] for demo in demos]
    assert [t["route"] for t in truths].count("right") == 6
    median = statistics.median(float(detour.post_distances(d.positions, t["post"]).min())
                               for d, t in zip(demos, truths, strict=True))

    model = tmp_path / "model.json"
    result = run("characterise", *files, "-o", model, "--seed", "1", "--json")
    assert result.exit_code == 0, result.output
    document = json.loads(model.read_text())
    assert document["version"] == "1.5" and "routes" in document["segments"][0]

    fiducials, post = detour.random_detour_scene(np.random.default_rng(77), "reach-2")
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"fiducials": {k: v.tolist() for k, v in fiducials.items()}}))
    out = tmp_path / "path.csv"
    result = run("reproduce", model, "--fiducials", scene, "-o", out, "--json")
    assert result.exit_code == 0, result.output
    route = json.loads(result.stdout)["segments"][0]["route"]
    assert route["chosen"] == 0 and route["n_routes"] == 2 and route["shares"][0] == 6 / 9
    assert route["why"].startswith("the majority route")
    rows = list(csv.reader(out.open()))
    header = rows[0]
    xy = np.array([[float(r[header.index("x")]), float(r[header.index("y")])] for r in rows[1:]])
    assert detour.post_distances(xy, post).min() >= 0.75 * median
    along = fiducials["target"] - fiducials["start"]
    left = np.array([-along[1], along[0]]) / np.linalg.norm(along)
    near = np.abs((xy - post) @ (along / np.linalg.norm(along))) < 0.01
    assert np.median((xy[near] - post) @ left) < -0.04  # right of the line: the majority's side
