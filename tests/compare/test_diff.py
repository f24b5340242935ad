"""``ripcli diff`` end to end on real MCAP logs, and ripcli.compare on models changed by hand."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ripcli.cli import cli
from ripcli.compare import Tolerances, diff_models, match_model_rips
from ripcli.errors import NotApplicableError
from ripcli.io.model_file import load_model, save_model

FIXTURES = Path(__file__).parents[2] / "fixtures" / "line-drawing"
LOGS = sorted(str(p) for p in FIXTURES.glob("demo-*.mcap"))


def run(*args: object, stdin: str | None = None):
    return CliRunner().invoke(cli, [str(a) for a in args], input=stdin)


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("diff")
    out = {}
    for seed in (0, 5):
        out[f"seed{seed}"] = root / f"seed{seed}.json"
        assert run("-q", "characterise", *LOGS, "--seed", seed, "-o", out[f"seed{seed}"]).exit_code == 0
    done = run("record", "synth", "--variant", "skip-dip", "--demos", 3, "--seed", 4, "--rate", 100,
               "-o", root / "skip")
    assert done.exit_code == 0, done.output
    out["skip"] = root / "skip.json"
    assert run("-q", "characterise", *sorted((root / "skip").glob("*.mcap")), "-o", out["skip"]).exit_code == 0
    return out


def test_a_model_against_itself_is_zero_and_same(models):
    result = run("diff", models["seed0"], models["seed0"], "--json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["verdict"] == "same behaviour" and doc["same"]
    assert all(p["offset_moved_mm"] == 0.0 and p["time_moved"] == 0.0 for p in doc["rips"]["pairs"])
    assert [(p["a"], p["b"]) for p in doc["rips"]["pairs"]] == [(i, i) for i in range(len(doc["rips"]["pairs"]))]
    assert all(s["cauchy_schwarz_nats"] == pytest.approx(0.0, abs=1e-9) for s in doc["segments"]["pairs"])
    assert all(s["kl_ab_nats"]["value"] == 0.0 for s in doc["segments"]["pairs"])
    assert doc["behaviour"]["frechet_median_mm"] == 0.0
    assert not doc["rips"]["removed"] and not doc["rips"]["added"]


def test_two_seeds_of_the_same_logs_are_the_same_behaviour(models):
    result = run("diff", models["seed0"], models["seed5"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("same behaviour:")


def test_the_skip_dip_variant_is_changed_naming_rip_3(models):
    result = run("diff", models["seed0"], models["skip"])
    assert result.exit_code == 3, result.output
    first = result.stdout.splitlines()[0]
    assert first.startswith("changed:") and "RIP" in first and "3" in first.split("of A")[0]
    assert "ink_cup" in first
    doc = json.loads(run("diff", models["seed0"], models["skip"], "--json").stdout)
    assert doc["changes"][0]["what"] == "rips removed" and 3 in [r["a"] for r in doc["rips"]["removed"]]
    assert doc["behaviour"]["frechet_median_mm"] > 50.0
    ratios = [math.inf if c["structural"] else c["value"] / c["tolerance"] for c in doc["changes"]]
    assert ratios == sorted(ratios, reverse=True)


def test_stdin_json_and_an_atomic_report(models, tmp_path):
    text = models["seed0"].read_text()
    report = tmp_path / "report.json"
    result = run("diff", "-", models["skip"], "--json", "-o", report, stdin=text)
    assert result.exit_code == 3, result.output
    assert json.loads(report.read_text())["changes"] == json.loads(result.stdout)["changes"]
    assert json.loads(report.read_text())["a"] == "-"
    assert not list(tmp_path.glob(".*"))  # no temporary left beside it
    both = run("diff", "-", "-", stdin=text)
    assert both.exit_code == 2 and "only one input" in both.output


def test_an_output_over_an_input_is_refused_and_the_input_kept(models):
    before = models["skip"].read_bytes()
    result = run("diff", models["seed0"], models["skip"], "-o", models["skip"])
    assert result.exit_code == 1
    assert models["skip"].read_bytes() == before


def test_bad_input_is_one_line_naming_the_file(models, tmp_path):
    bad = tmp_path / "notes.json"
    bad.write_text('{"hello": 1}')
    result = run("diff", models["seed0"], bad)
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in result.output
    missing = run("diff", tmp_path / "nope.json", models["seed0"])
    assert missing.exit_code == 1 and "nope.json" in missing.output


def test_models_of_different_tasks_are_refused(models, tmp_path):
    model = load_model(models["seed0"])
    renamed = {"start": "home", "ink_cup": "bin", "paper": "table"}
    other = replace(model, fiducials=tuple(sorted(renamed.values())),
                    rips=tuple(replace(r, fiducials=tuple(renamed[f] for f in r.fiducials)) for r in model.rips))
    target = tmp_path / "other.json"
    save_model(target, other)
    result = run("diff", models["seed0"], target)
    assert result.exit_code == 1
    assert len(result.output.strip().splitlines()) == 1 and "no RIP in common" in result.output
    with pytest.raises(NotApplicableError, match="no RIP in common"):
        diff_models(model, other, rng=np.random.default_rng(0), n_scenes=0)


@pytest.mark.parametrize("rip, moved_mm", [(2, 3.0), (4, 12.0), (5, 30.0)])
def test_a_moved_rip_is_measured_and_judged_against_the_tolerance(models, rip, moved_mm):
    model = load_model(models["seed0"])
    direction = np.array([0.6, 0.0, 0.8])
    rips = list(model.rips)
    rips[rip] = replace(rips[rip], offset=rips[rip].offset + direction * moved_mm / 1000.0)
    moved = replace(model, rips=tuple(rips))
    found = diff_models(model, moved, rng=np.random.default_rng(1), n_scenes=0, tolerances=Tolerances(mm=8.0))
    change = next(r for r in found.rips if r.a == rip)
    assert change.offset_moved_mm == pytest.approx(moved_mm, rel=1e-9)
    assert all(r.offset_moved_mm == 0.0 for r in found.rips if r.a != rip)
    assert found.same == (moved_mm <= 8.0)
    if not found.same:
        assert found.changes[0].message.startswith(f"RIP {rip} ")


def test_rips_on_one_fiducial_pair_as_a_whole(models):
    """The line's two ends (both on the paper) listed in the other order in B pair by offset."""
    model = load_model(models["seed0"])
    a4, a5 = model.rips[4], model.rips[5]
    swapped = replace(a4, offset=a5.offset), replace(a5, offset=a4.offset)
    other = replace(model, rips=(*model.rips[:4], *swapped))
    pairing = match_model_rips(model, other)
    assert (4, 5) in pairing.pairs and (5, 4) in pairing.pairs and pairing.crossed
    found = diff_models(model, other, rng=np.random.default_rng(0), n_scenes=0)
    assert not found.same and found.changes[0].what == "rip order"
