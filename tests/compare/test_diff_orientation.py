"""``ripcli diff`` on oriented models (issues 30 + 32): RIP orientation angles, segment orientation mixtures
in one tangent base, end to end on synthesised pour logs."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from ripcli.cli import cli
from ripcli.compare import Tolerances, diff_models
from ripcli.compare.orientation import in_base, rip_orientation_change
from ripcli.core import rotations
from ripcli.gmm import GaussianMixture, sample
from ripcli.io.model_file import load_model
from ripcli.model import SegmentOrientation


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def pours(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("diff-pour")
    out = {}
    for variant in ("correct", "no-tilt", "wrong-way"):
        done = run("record", "synth", "--scenario", "pour", "--variant", variant, "--demos", 5, "--seed", 11,
                   "--rate", 100, "-o", root / variant)
        assert done.exit_code == 0, done.output
        logs = sorted((root / variant).glob("*.mcap"))
        for seed in ((0, 3) if variant == "correct" else (0,)):
            out[f"{variant}{seed}"] = root / f"{variant}{seed}.json"
            done = run("-q", "characterise", *logs, "--seed", seed, "-o", out[f"{variant}{seed}"])
            assert done.exit_code == 0, done.output
    return out


def test_an_oriented_model_against_itself_and_another_seed_is_the_same_behaviour(pours):
    for other in ("correct0", "correct3"):
        result = run("diff", pours["correct0"], pours[other], "--json", "--scenes", 3)
        assert result.exit_code == 0, result.output
        doc = json.loads(result.stdout)
        oriented = [p for p in doc["rips"]["pairs"] if p["orientation"] == "both"]
        assert oriented and all(p["orientation_degrees"] == pytest.approx(0.0, abs=1e-6) for p in oriented)
        segments = [s["orientation"] for s in doc["segments"]["pairs"]]
        assert segments and all(s["cauchy_schwarz_nats"] == pytest.approx(0.0, abs=1e-9) for s in segments)
        assert doc["tolerances"]["degrees"] == 5.0


@pytest.mark.parametrize("variant, least", [("no-tilt", 60.0), ("wrong-way", 120.0)])
def test_a_pour_against_a_wrong_variant_is_changed_by_an_orientation_line(pours, variant, least):
    result = run("diff", pours["correct0"], pours[f"{variant}0"], "--scenes", 0, "--json")
    assert result.exit_code == 3, result.output
    doc = json.loads(result.stdout)
    first = doc["changes"][0]
    assert first["what"] == "rip orientation" and "(cup" in first["message"] and first["exceeds"]
    assert first["value"] >= least  # the tilt is 100 degrees: upright is 100 off, the other way ~160-200
    table = run("diff", pours["correct0"], pours[f"{variant}0"], "--scenes", 0)
    assert table.exit_code == 3 and "Tool orientation at the RIPs" in table.output
    assert "the tool's orientation turned" in table.output.splitlines()[0]


def test_the_degrees_tolerance_decides(pours):
    a, b = load_model(pours["correct0"]), load_model(pours["correct0"])
    r = next(i for i, rip in enumerate(b.rips) if rip.oriented)
    turned = Rotation.from_quat(b.rips[r].orientation) * Rotation.from_rotvec([0.0, 0.0, np.radians(3.0)])
    rips = list(b.rips)
    rips[r] = replace(rips[r], orientation=rotations.positive(turned.as_quat()))
    b = replace(b, rips=tuple(rips))
    for tolerance, same in ((5.0, True), (2.0, False)):
        found = diff_models(a, b, rng=np.random.default_rng(0), n_scenes=0, kl_samples=200,
                            tolerances=Tolerances(degrees=tolerance))
        change = next(c for c in found.changes if c.what == "rip orientation")
        assert change.value == pytest.approx(3.0, abs=1e-9) and found.same == same


def test_rip_orientation_status():
    base = dict(orientation_spread=2.0, orientation=np.array([0.0, 0.0, 0.0, 1.0]), orientation_frame="cup")

    class Rip:  # the four fields rip_orientation_change reads
        def __init__(self, **kw):
            self.orientation_spread = kw.get("orientation_spread")
            self.orientation = kw.get("orientation")
            self.orientation_frame = kw.get("orientation_frame")
            self.oriented = self.orientation is not None

    quarter = Rip(**{**base, "orientation": Rotation.from_rotvec([np.pi / 2, 0, 0]).as_quat(),
                     "orientation_spread": 3.5})
    assert rip_orientation_change(Rip(**base), quarter) == ("both", pytest.approx(90.0), pytest.approx(1.5))
    assert rip_orientation_change(Rip(**base), Rip(**{**base, "orientation_frame": None}))[0] == "frames"
    assert rip_orientation_change(Rip(**base), Rip(orientation_spread=30.0))[0] == "disappeared"
    assert rip_orientation_change(Rip(orientation_spread=30.0), Rip(**base))[0] == "appeared"
    assert rip_orientation_change(Rip(), Rip()) == (None, None, None)


@pytest.mark.parametrize("seed", range(4))
def test_a_base_change_by_the_delta_method_matches_monte_carlo(seed):
    rng = np.random.default_rng(seed)
    k = 3
    means = np.column_stack([rng.uniform(0, 2, k), np.radians(10.0) * rng.normal(size=(k, 3))])
    covariances = np.array([np.diag([0.05, *np.radians(rng.uniform(1.0, 4.0, 3)) ** 2]) for _ in range(k)])
    mixture = GaussianMixture(np.full(k, 1 / k), means, covariances)
    base_b = Rotation.from_rotvec(rng.normal(0, 0.5, 3)).as_quat()
    base_a = (Rotation.from_quat(base_b) * Rotation.from_rotvec(np.radians(20.0) * rng.normal(size=3))).as_quat()
    orientation = SegmentOrientation(base=rotations.positive(base_b), mixture=mixture)
    moved = in_base(orientation, rotations.positive(base_a))
    assert in_base(orientation, orientation.base) is mixture  # same base: as it is
    for c in range(k):  # each component's rows mapped exactly (scipy), against the delta method
        one = GaussianMixture(np.ones(1), means[c:c + 1], covariances[c:c + 1])
        rows = sample(one, 40_000, rng)
        exact = (Rotation.from_quat(base_a).inv() * Rotation.from_quat(base_b)
                 * Rotation.from_rotvec(rows[:, 1:])).as_rotvec()
        np.testing.assert_allclose(moved.means[c, 1:], exact.mean(axis=0), atol=np.radians(0.1))
        np.testing.assert_allclose(np.sqrt(np.diag(moved.covariances[c])[1:]), exact.std(axis=0),
                                   rtol=0.03)
        assert moved.means[c, 0] == means[c, 0]
