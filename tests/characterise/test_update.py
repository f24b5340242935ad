"""``characterise --updatable`` / ``--update`` end to end on real MCAP logs, and the RIP update's arithmetic."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ripcli.characterise import CharacteriseConfig
from ripcli.characterise.update import update_model
from ripcli.cli import cli
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model
from ripcli.recognise import match_rips

FIXTURES = Path(__file__).parents[2] / "fixtures" / "line-drawing"
LOGS = sorted(str(p) for p in FIXTURES.glob("demo-*.mcap"))


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("update")
    for variant, seed in (("correct", 9), ("skip-dip", 9)):
        done = run("record", "synth", "--variant", variant, "--demos", 2, "--seed", seed, "--rate", 100,
                   "-o", root / variant)
        assert done.exit_code == 0, done.output
    out = {"root": root, "plain": root / "plain.json", "updatable": root / "updatable.json"}
    assert run("-q", "characterise", *LOGS, "-o", out["plain"]).exit_code == 0
    done = run("characterise", *LOGS, "--updatable", "-o", out["updatable"])
    assert done.exit_code == 0, done.output
    assert "doubles of update statistics" in done.output
    out["new"] = sorted((root / "correct").glob("*.mcap"))
    out["wrong"] = sorted((root / "skip-dip").glob("*.mcap"))
    return out


def test_updatable_is_format_1_7_and_the_plain_model_keeps_its_bytes(made):
    plain = json.loads(made["plain"].read_text())
    updatable = json.loads(made["updatable"].read_text())
    assert updatable["version"] == "1.7" and plain["version"] != "1.7" and "statistics" not in plain
    stripped = {k: v for k, v in updatable.items() if k not in ("statistics", "version", "digest", "name")}
    assert stripped == {k: v for k, v in plain.items() if k not in ("version", "digest", "name")}
    stats = updatable["statistics"]
    assert stats["n_demonstrations"] == 3 and [r["n"] for r in stats["rips"]] == [3] * len(plain["rips"])
    for seg, model_seg in zip(stats["segments"], plain["segments"], strict=True):
        counts = seg["mixture"]["counts"]
        assert len(counts) == model_seg["mixture"]["n_components"]
        assert sum(counts) == pytest.approx(3 * stats["samples_per_segment"])  # every resampled row counted
    model = load_model(made["updatable"])
    assert model.statistics is not None and model.statistics.n_doubles > 0


def test_update_adds_a_demonstration_lists_every_log_and_extends_calibration(made, tmp_path):
    target = tmp_path / "four.json"
    done = run("characterise", "--update", made["updatable"], made["new"][0], "-o", target)
    assert done.exit_code == 0, done.output
    assert "no new RIP candidates" in done.output
    doc = json.loads(target.read_text())
    old = json.loads(made["updatable"].read_text())
    assert [log["file"] for log in doc["provenance"]["logs"]] == \
        [log["file"] for log in old["provenance"]["logs"]] + [made["new"][0].name]
    assert doc["statistics"]["n_demonstrations"] == 4
    assert len(doc["calibration"]["loo_scores"]) == 4
    assert doc["calibration"]["loo_scores"][:3] == old["calibration"]["loo_scores"]
    again = tmp_path / "five.json"
    assert run("-q", "characterise", "--update", target, made["new"][1], "-o", again).exit_code == 0
    assert json.loads(again.read_text())["statistics"]["n_demonstrations"] == 5
    assert len(json.loads(again.read_text())["provenance"]["updates"]) == 2
    same = tmp_path / "five-again.json"
    assert run("-q", "characterise", "--update", target, made["new"][1], "-o", same).exit_code == 0
    assert same.read_bytes() == again.read_bytes()  # same inputs and seed: the same bytes


def test_each_rip_is_the_mean_of_its_old_and_new_points(made):
    """Eq. 4 over N + 1 points: (N x old mean + the new point) / (N + 1), the new point read off the log
    at recognition's match, independently of the update's code."""
    model = load_model(made["updatable"])
    demo = mcap_io.read_demonstration(made["new"][0])
    updated = update_model(model, [demo], CharacteriseConfig(), rng=np.random.default_rng(0)).model
    matched = match_rips(model, demo)
    for r, (before, after) in enumerate(zip(model.rips, updated.rips, strict=True)):
        if before.kind != "displacement" or before.frame != "world":
            continue
        point = demo.positions[matched[r]] - demo.fiducials[before.fiducials[0]].positions[0]
        np.testing.assert_allclose(after.offset, (3 * before.offset + point) / 4, rtol=0, atol=1e-12)
        spread2 = (3 * (before.spread**2 + np.sum((before.offset - after.offset) ** 2))
                   + np.sum((point - after.offset) ** 2)) / 4
        assert after.spread == pytest.approx(np.sqrt(spread2), rel=1e-9)
        t = demo.times[matched[r]] / demo.duration
        assert after.normalised_time == pytest.approx((3 * before.normalised_time + t) / 4, rel=1e-12)


def test_a_model_without_statistics_is_refused_with_the_remedy(made, tmp_path):
    done = run("characterise", "--update", made["plain"], made["new"][0], "-o", tmp_path / "x.json")
    assert done.exit_code == 1
    lines = done.output.strip().splitlines()
    assert len(lines) == 1 and str(made["plain"]) in lines[0] and "--updatable" in lines[0]
    assert not (tmp_path / "x.json").exists()


def test_a_contradicting_demonstration_rejects_the_rips_it_misses(made, tmp_path):
    """A skip-dip demonstration passes nowhere near the dip: the paper rejects the cup's RIPs (2.1.1), and the
    segments beside them are joined; what is left is the start and the line."""
    target = tmp_path / "joined.json"
    done = run("characterise", "--update", made["updatable"], made["wrong"][0], "-o", target)
    assert done.exit_code == 0, done.output
    assert "rejected RIP 1 (ink_cup)" in done.output and "too far" in done.output
    model, before = load_model(target), load_model(made["updatable"])
    assert [r.label for r in model.rips] == [r.label for r in before.rips if r.fiducials != ("ink_cup",)]
    assert [(s.start_rip, s.end_rip) for s in model.segments][:2] == [(0, 1), (1, 2)]
    assert model.statistics.n_demonstrations == 4
    verdict = run("diff", made["updatable"], target)
    assert verdict.exit_code == 3 and "ink_cup" in verdict.stdout.splitlines()[0]


def test_a_rip_that_cannot_be_dropped_without_the_old_logs_refuses(made, tmp_path):
    aligned = tmp_path / "aligned.json"
    assert run("-q", "characterise", *LOGS, "--align", "dtw", "--updatable", "-o", aligned).exit_code == 0
    done = run("characterise", "--update", aligned, made["wrong"][0], "-o", tmp_path / "x.json")
    assert done.exit_code == 1
    line = done.output.strip().splitlines()[-1]
    assert "RIP 1 (ink_cup)" in line and "too far" in line and "aligned in time" in line
    assert "re-characterise" in line and not (tmp_path / "x.json").exists()


def test_bad_new_log_and_output_over_an_input(made, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap at all")
    done = run("characterise", "--update", made["updatable"], bad, "-o", tmp_path / "x.json")
    assert done.exit_code == 1 and "bad.mcap" in done.output and "Traceback" not in done.output
    before = made["updatable"].read_bytes()
    over = run("characterise", "--update", made["updatable"], made["new"][0], "-o", made["updatable"])
    assert over.exit_code == 1 and made["updatable"].read_bytes() == before
