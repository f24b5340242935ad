"""Model format 1.6: the tool's orientation at RIPs and along segments (issue 30, goal 7)."""

from __future__ import annotations

import copy
import json

import jsonschema
import numpy as np
import pytest

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.errors import ModelFileError
from ripcli.io.model_file import dumps_model, model_from_dict, model_from_text, model_to_dict, written_version
from ripcli.model import ModelRip
from ripcli.simulate.pour import synthesise_pour
from tests.support.random_models import SCHEMA
from tests.support.seed import SEED


@pytest.fixture(scope="module")
def oriented():
    rng = np.random.default_rng(SEED)
    demos = [synthesise_pour(rng=rng, rate=100.0) for _ in range(5)]
    return characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(SEED)).model


def test_an_oriented_model_is_written_at_1_6_and_round_trips_bit_for_bit(oriented):
    assert written_version(oriented) == (1, 6)
    text = dumps_model(oriented)
    document = json.loads(text)
    assert document["version"] == "1.6"
    jsonschema.validate(document, SCHEMA)
    back = model_from_text(text)
    assert dumps_model(back) == text
    for rip, again in zip(oriented.rips, back.rips, strict=True):
        assert rip.orientation_spread == again.orientation_spread and rip.orientation_frame == again.orientation_frame
        if rip.orientation is not None:
            np.testing.assert_array_equal(rip.orientation, again.orientation)
    for segment, again in zip(oriented.segments, back.segments, strict=True):
        np.testing.assert_array_equal(segment.orientation.mixture.covariances, again.orientation.mixture.covariances)
        np.testing.assert_array_equal(segment.orientation.base, again.orientation.base)
    # the pour's RIP holds its tilt relative to the cup, and the file says so in degrees
    pour = next(rip for rip in document["rips"] if rip.get("orientation_frame") == "cup")
    assert 0 < pour["orientation_spread"] < 5


def _broken(model, change):
    document = copy.deepcopy(model_to_dict(model))
    change(document)
    return document


def _pour_index(document):
    return next(i for i, rip in enumerate(document["rips"]) if rip.get("orientation") is not None)


@pytest.mark.parametrize(("change", "message"), [
    (lambda d: d["rips"][_pour_index(d)].__setitem__("orientation", [0.5, 0.5, 0.5, 0.6]),
     r"rips\[\d\]\.orientation: must be a unit quaternion"),
    (lambda d: d["rips"][_pour_index(d)].__setitem__("orientation_frame", "start"),
     r"rips\[\d\]\.orientation_frame: must be null or one of the RIP's fiducials"),
    (lambda d: d["rips"][_pour_index(d)].pop("orientation_spread"),
     r"rips\[\d\]\.orientation: needs orientation_spread"),
    (lambda d: d["rips"][_pour_index(d)].__setitem__("orientation_spread", 200.0),
     r"rips\[\d\]\.orientation_spread: 200 is beyond the limit of \+-180"),
    (lambda d: d["segments"][0]["orientation"].__setitem__("frame", "jug"),
     r"segments\[0\]\.orientation\.frame: must be null or one of the model's fiducials"),
    (lambda d: d["segments"][0]["orientation"]["mixture"]["means"][0].pop(),
     r"segments\[0\]\.orientation\.mixture\.means\[0\]: expected 4 numbers, got 3"),
    (lambda d: d["segments"][0]["orientation"].__setitem__("base", [0.0, 0.0, 0.6, 0.6]),
     r"segments\[0\]\.orientation\.base: must be a unit quaternion"),
    (lambda d: d["segments"][0]["orientation"].__setitem__("routes", [0] * 70),
     r"segments\[0\]\.orientation\.routes: 70 entries is over the limit"),
])
def test_bad_orientation_fields_are_named(oriented, change, message):
    with pytest.raises(ModelFileError, match=message):
        model_from_dict(_broken(oriented, change), source="m.json", verify=False)


def test_orientation_needs_3_d():
    with pytest.raises(ValueError, match="a RIP's tool orientation needs a 3-D RIP"):
        ModelRip(kind="displacement", fiducials=("cup",), offset=np.zeros(2), K=None, spread=0.001,
                 normalised_time=0.5, orientation_spread=2.0, orientation=np.array([0.0, 0.0, 0.0, 1.0]))


def test_the_digest_covers_the_orientation(oriented):
    document = _broken(oriented, lambda d: d["segments"][0]["orientation"]["base"].reverse())
    document["segments"][0]["orientation"]["base"] = model_to_dict(oriented)["segments"][0]["orientation"]["base"]
    document["rips"][_pour_index(document)]["orientation_spread"] += 0.5
    with pytest.raises(ModelFileError, match="digest mismatch"):
        model_from_dict(document, source="m.json")


def test_the_1_6_fixture_reads_the_pours_tilt_in_the_cups_frame():
    from pathlib import Path

    from scipy.spatial.transform import Rotation

    from ripcli.io.model_file import load_model

    model = load_model(Path(__file__).resolve().parents[2] / "fixtures" / "models" / "pour-1.6.json",
                       require_digest=True)
    (pour,) = [rip for rip in model.rips if rip.orientation_frame == "cup"]
    assert 0 < pour.orientation_spread < 5
    np.testing.assert_allclose(np.degrees(Rotation.from_quat(pour.orientation).as_rotvec()), [0, 100, 0], atol=3)
    assert model.oriented and all(segment.orientation.mixture.n_features == 4 for segment in model.segments)
