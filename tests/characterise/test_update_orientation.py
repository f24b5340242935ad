"""``characterise --update`` on an oriented model (issues 30 + 32): each RIP's tool orientation and each
segment's orientation mixture updated from stored statistics, against scipy and the full refit."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ripcli import characterise as pipeline
from ripcli.characterise.update import update_model, with_statistics
from ripcli.characterise.update_orientation import (
    combine_rip_orientation,
    rip_orientation_statistics,
    updated_segment_orientation,
)
from ripcli.core import rotations
from ripcli.errors import ModelFileError
from ripcli.gmm import GaussianMixture, mixture_statistics
from ripcli.io.model_file import dumps_model, model_from_dict, model_from_text
from ripcli.model import OrientationStatistics, SegmentOrientation
from ripcli.recognise import recognise_log
from ripcli.simulate.pour import synthesise_pour


def _cluster(rng: np.random.Generator, n: int, spread_deg: float) -> np.ndarray:
    centre = Rotation.from_rotvec(rng.normal(0, 1.0, 3))
    noise = Rotation.from_rotvec(np.radians(spread_deg) * rng.normal(size=(n, 3)))
    q = (centre * noise).as_quat()
    return q * np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]  # either sign: the double cover


@pytest.mark.parametrize("seed", range(6))
def test_the_updated_rip_mean_is_the_mean_of_all_points_and_the_spread_within_a_thousandth_degree(seed):
    rng = np.random.default_rng(seed)
    q = _cluster(rng, 9, 4.0)
    old, new = q[:4], q[4:]
    mean, spread, stats = combine_rip_orientation(rip_orientation_statistics(old, "cup"), new)
    reference = Rotation.from_quat(q).mean()  # scipy: the same eigenvector definition, computed independently
    assert np.degrees(rotations.angles(mean, reference.as_quat())) < 1e-9
    angles = (Rotation.from_quat(q) * reference.inv()).magnitude()
    assert spread == pytest.approx(np.degrees(np.sqrt(np.mean(angles ** 2))), abs=1e-3)
    assert stats.frame == "cup" and np.trace(stats.outer) == pytest.approx(9.0)  # each q q^T has trace 1
    # a second update from the combined statistics: still every point's mean
    more = _cluster(np.random.default_rng(seed + 100), 3, 4.0)
    mean2, _, _ = combine_rip_orientation(stats, more)
    assert np.degrees(rotations.angles(mean2, Rotation.from_quat(np.vstack([q, more])).mean().as_quat())) < 1e-9
    # logs without an orientation add no point: the mean and spread stay (the count is the outer sum's trace)
    mean3, spread3, same = combine_rip_orientation(stats, np.zeros((0, 4)))
    assert np.degrees(rotations.angles(mean3, mean)) < 1e-9 and spread3 == pytest.approx(spread, abs=1e-9)
    assert np.trace(same.outer) == pytest.approx(9.0)


def test_an_update_with_one_component_is_the_maximum_likelihood_gaussian_of_all_rows():
    rng = np.random.default_rng(3)
    rows = np.column_stack([rng.uniform(0, 2, 600), np.radians(5.0) * rng.normal(size=(600, 3)) + 0.1])
    old, new = rows[:400], rows[400:]
    floor = np.array([1e-6, 1e-8, 1e-8, 1e-8])  # far below the rows' spread: not binding
    start = GaussianMixture(np.ones(1), old.mean(axis=0)[None], np.cov(old.T, bias=True)[None])
    orientation = SegmentOrientation(base=np.array([0.0, 0.0, 0.0, 1.0]), mixture=start, frame="cup")
    stats = OrientationStatistics(floor=floor, mixture=mixture_statistics(old, start))
    updated, combined = updated_segment_orientation(orientation, stats, [new[:100], new[100:]])
    np.testing.assert_allclose(updated.mixture.means[0], rows.mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(updated.mixture.covariances[0], np.cov(rows.T, bias=True), rtol=1e-9, atol=1e-15)
    assert combined.mixture.counts[0] == pytest.approx(600.0)
    assert updated.frame == "cup" and np.array_equal(updated.base, orientation.base)


def _quiet(function, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return function(*args, **kwargs)


def _pours(seed: int, n: int, variant: str = "correct", stream: int = 0) -> list:
    rng = np.random.default_rng([seed, stream])
    return [synthesise_pour(rng=rng, rate=100.0, variant=variant) for _ in range(n)]


def _pour_rip(model) -> int:
    return min((r for r, rip in enumerate(model.rips) if rip.fiducials == ("cup",)),
               key=lambda r: abs(model.rips[r].normalised_time - 0.5))


def _updated_and_full(seed: int):
    demos = _pours(seed, 5)
    config = pipeline.CharacteriseConfig()
    first = _quiet(pipeline.characterise, demos[:3], config, rng=np.random.default_rng(seed))
    model = model_from_text(dumps_model(with_statistics(first, config, demos[:3])))  # through the file
    for k in (3, 4):
        model = _quiet(update_model, model, [demos[k]], config, rng=np.random.default_rng(k)).model
    full = _quiet(pipeline.characterise, demos, config, rng=np.random.default_rng(seed)).model
    return first.model, model, full


def _auc(positives: list[float], negatives: list[float]) -> float:
    return sum((p > n) + 0.5 * (p == n) for p in positives for n in negatives) / (len(positives) * len(negatives))


def _check_against_refit(seed: int) -> None:
    first, updated, full = _updated_and_full(seed)
    r = _pour_rip(updated)
    assert _pour_rip(full) == r and updated.rips[r].orientation_frame == full.rips[r].orientation_frame == "cup"
    assert np.degrees(rotations.angles(updated.rips[r].orientation, full.rips[r].orientation)) < 1.0
    assert abs(updated.rips[r].orientation_spread - full.rips[r].orientation_spread) < 1.0
    assert updated.rips[r].orientation_spread != first.rips[r].orientation_spread  # it was updated, not kept
    stats = updated.statistics
    assert stats is not None and np.trace(stats.rips[r].orientation.outer) == pytest.approx(5.0)
    for segment, old, kept in zip(updated.segments, first.segments, stats.segments, strict=True):
        assert kept.orientation is not None
        assert kept.orientation.mixture.counts.sum() == pytest.approx(5 * stats.samples_per_segment)
        assert not np.array_equal(segment.orientation.mixture.means, old.orientation.mixture.means)
    held = _pours(seed, 4, stream=7)
    for variant in ("no-tilt", "wrong-way"):
        wrong = _pours(seed, 4, variant, stream=8)
        aucs = [_auc([_quiet(recognise_log, d, [model]).results[0].margin for d in held],
                     [_quiet(recognise_log, d, [model]).results[0].margin for d in wrong]) for model in (updated, full)]
        assert aucs[0] >= aucs[1] - 1e-9 and aucs[0] == 1.0, (variant, aucs)


def test_three_plus_one_plus_one_pours_match_the_full_refit_at_the_pour_rip():
    _check_against_refit(0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_three_plus_one_plus_one_pours_match_the_full_refit_on_more_seeds(seed):
    _check_against_refit(seed)


def test_an_oriented_updatable_model_stores_and_counts_its_orientation_statistics():
    demos = _pours(5, 3)
    config = pipeline.CharacteriseConfig()
    result = _quiet(pipeline.characterise, demos, config, rng=np.random.default_rng(0))
    model = with_statistics(result, config, demos)
    doc = json.loads(dumps_model(model))
    assert doc["version"] == "1.7"
    rips = doc["statistics"]["rips"]
    assert all("orientation" in r and len(r["orientation"]["outer"]) == 10 for r in rips)
    assert all("orientation" in s for s in doc["statistics"]["segments"])
    loaded = model_from_text(dumps_model(model))
    assert loaded.statistics.n_doubles == model.statistics.n_doubles
    position_only = sum(1 + (r.length is not None) for r in model.statistics.rips) + 3 + sum(
        2 + len(s.floor) + s.mixture.n_doubles for s in model.statistics.segments)
    extra = 14 * len(rips) + sum(4 + s.orientation.mixture.n_doubles for s in model.statistics.segments)
    assert model.statistics.n_doubles == position_only + extra
    for r, rip in enumerate(model.rips):  # the stored sums give back the model's mean and frame
        stored = loaded.statistics.rips[r].orientation
        if rip.oriented:
            assert stored.frame == rip.orientation_frame
            _, vectors = np.linalg.eigh(stored.outer)
            assert np.degrees(rotations.angles(vectors[:, -1], rip.orientation)) < 1e-6
    jsonschema.validate(doc, json.loads((Path(__file__).parents[2] / "docs" / "model.schema.json").read_text()))
    bad = json.loads(dumps_model(model))
    bad["statistics"]["rips"][1]["orientation"]["frame"] = "nowhere"
    with pytest.raises(ModelFileError, match=r"m.json: .*RIP 1's orientation statistics are in 'nowhere'"):
        model_from_dict(bad, source="m.json", verify=False)
    bad = json.loads(dumps_model(model))
    bad["statistics"]["segments"][0]["orientation"]["floor"] = [1.0, 0.0, 1.0, 1.0]
    with pytest.raises(ModelFileError, match=r"m.json: statistics.segments\[0\].orientation.floor"):
        model_from_dict(bad, source="m.json", verify=False)


def test_the_cli_updates_an_oriented_model_from_mcap_logs(tmp_path):
    from click.testing import CliRunner

    from ripcli.cli import cli
    from ripcli.io.model_file import load_model

    def run(*args):
        return CliRunner().invoke(cli, [str(a) for a in args])

    assert run("record", "synth", "--scenario", "pour", "--demos", 5, "--seed", 3, "--rate", 100,
               "-o", tmp_path / "logs").exit_code == 0
    logs = sorted((tmp_path / "logs").glob("*.mcap"))
    done = run("-q", "characterise", *logs[:3], "--updatable", "-o", tmp_path / "m3.json")
    assert done.exit_code == 0, done.output
    done = run("characterise", "--update", tmp_path / "m3.json", *logs[3:], "-o", tmp_path / "m5.json", "--json")
    assert done.exit_code == 0, done.output
    reported = json.loads(done.stdout)["rips"]
    before, after = load_model(tmp_path / "m3.json"), load_model(tmp_path / "m5.json")
    r = _pour_rip(after)
    assert after.statistics.n_demonstrations == 5
    assert np.trace(after.statistics.rips[r].orientation.outer) == pytest.approx(5.0)
    assert after.rips[r].orientation_spread != before.rips[r].orientation_spread
    assert reported[r]["orientation_spread_degrees"] == after.rips[r].orientation_spread
    assert reported[r]["orientation_frame"] == "cup" and len(reported[r]["orientation"]) == 4
    assert np.degrees(rotations.angles(after.rips[r].orientation, before.rips[r].orientation)) < 3.0
