"""The model file: round trips exactly, is byte-stable, and refuses what it cannot trust."""

from __future__ import annotations

import copy
import json
import re
import shutil
import subprocess
import warnings
from dataclasses import replace
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from ripcli import gmm
from ripcli.errors import ModelFileError, RipcliWarning
from ripcli.gmm import GaussianMixture
from ripcli.io.model_file import VERSION, dumps_model, load_model, model_from_dict, model_to_dict, save_model
from ripcli.model import BehaviourModel, Calibration, ModelRip, SegmentModel
from tests.support.random_models import SCHEMA, random_mixture


def make_model(rng: np.random.Generator, n_dims: int = 3) -> BehaviourModel:
    rips = (
        ModelRip("displacement", ("start",), np.zeros(n_dims), None, 1e-5, 0.0),
        ModelRip("displacement", ("ink_cup",), rng.normal(size=n_dims) * 0.01, None, 4e-4, 0.33, 0.03),
        ModelRip("pair", ("paper", "ink_cup"), np.array([0.1, 0.002, 0.0][:n_dims]), 0.25, 7e-4, 0.7, 0.02),
    )
    segments = (
        SegmentModel(0, 1, "full", 1.9, 0.2, random_mixture(rng, 2, n_dims + 1)),
        SegmentModel(1, 2, "full", 2.1, 0.1, random_mixture(rng, 3, n_dims + 1)),
        SegmentModel(2, None, "translate", 0.9, 0.05, random_mixture(rng, 1, n_dims + 1)),
    )
    return BehaviourModel(name="test", n_dims=n_dims, fiducials=("ink_cup", "paper", "start"), rips=rips,
                          segments=segments, calibration=Calibration(np.array([4.0, 4.2, 3.9]),
                                                                     np.array([3.1, 3.3, 2.8])),
                          provenance={"seed": 3})


def assert_models_equal(a: BehaviourModel, b: BehaviourModel) -> None:
    assert (a.name, a.n_dims, a.fiducials) == (b.name, b.n_dims, b.fiducials)
    for ra, rb in zip(a.rips, b.rips, strict=True):
        assert (ra.kind, ra.fiducials, ra.K, ra.spread, ra.normalised_time) == (
            rb.kind, rb.fiducials, rb.K, rb.spread, rb.normalised_time)
        np.testing.assert_array_equal(ra.offset, rb.offset)
    for sa, sb in zip(a.segments, b.segments, strict=True):
        assert (sa.start_rip, sa.end_rip, sa.kind, sa.duration_mean) == (sb.start_rip, sb.end_rip, sb.kind,
                                                                           sb.duration_mean)
        np.testing.assert_array_equal(sa.mixture.weights, sb.mixture.weights)
        np.testing.assert_array_equal(sa.mixture.means, sb.mixture.means)
        np.testing.assert_array_equal(sa.mixture.covariances, sb.mixture.covariances)


@pytest.mark.parametrize("n_dims", [2, 3])
def test_round_trip_is_exact_and_byte_stable(rng: np.random.Generator, tmp_path: Path, n_dims: int) -> None:
    model = make_model(rng, n_dims)
    path = tmp_path / "m.json"
    save_model(path, model)
    loaded = load_model(path)
    assert_models_equal(model, loaded)
    assert dumps_model(loaded) == path.read_text()
    jsonschema.validate(json.loads(path.read_text()), SCHEMA)


def test_a_pair_roll_reference_round_trips_and_is_checked(rng: np.random.Generator, tmp_path: Path) -> None:
    model = make_model(rng)
    vertical = replace(model.rips[2], reference=np.array([1.0, 0.0, 0.0]))
    model = replace(model, rips=(*model.rips[:2], vertical))
    path = tmp_path / "m.json"
    save_model(path, model)
    document = json.loads(path.read_text())
    assert document["version"] == "1.4" and document["rips"][2]["roll_reference"] == [1.0, 0.0, 0.0]
    assert all("roll_reference" not in rip for rip in document["rips"][:2])  # written only where it is not up
    jsonschema.validate(document, SCHEMA)
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.rips[2].reference, [1.0, 0.0, 0.0])
    assert loaded.rips[0].reference is None
    scene = {"paper": np.array([0.0, 0.0, 0.0]), "ink_cup": np.array([0.0, 0.0, 0.2])}  # a vertical pair
    np.testing.assert_array_equal(loaded.rips[2].locate(scene), vertical.locate(scene))
    assert not np.allclose(vertical.locate(scene), replace(vertical, reference=None).locate(scene))
    for rip, value, message in ((0, [1.0, 0.0, 0.0], "only a 3-D pair RIP has a roll reference"),
                                (2, [0.0, 2.0, 0.0], "must be a unit vector")):
        bad = copy.deepcopy(document)
        bad["rips"][rip]["roll_reference"] = value
        with pytest.raises(ModelFileError, match=rf"rips\[{rip}\]\.roll_reference: {message}"):
            model_from_dict(bad, verify=False)


def test_n_doubles_counts_lower_triangles(rng: np.random.Generator) -> None:
    model = make_model(rng)
    # RIPs: 3 + 3 + (3 + K); segments: 1 + k (4 + 10) + (k - 1) weights for k = 2, 3, 1
    assert model.n_doubles == 10 + (1 + 29) + (1 + 44) + (1 + 14)


def test_block_diagonal_covariances_store_their_blocks_only(rng: np.random.Generator) -> None:
    # t-x coupled, y and z apart: 3 + 1 + 1 covariance entries instead of 10; one component, no weight
    covariance = np.diag([0.04, 0.09, 1e-6, 4e-6])
    covariance[0, 1] = covariance[1, 0] = 0.05
    single = GaussianMixture(np.ones(1), rng.normal(size=(1, 4)), covariance[None])
    pair = GaussianMixture(np.array([0.25, 0.75]), rng.normal(size=(2, 4)),
                           np.array([covariance, random_mixture(rng, 1, 4).covariances[0]]))
    model = make_model(rng)
    model = replace(model, segments=(replace(model.segments[0], mixture=single),
                                     replace(model.segments[1], mixture=pair), model.segments[2]))
    document = model_to_dict(model)
    first, second = (seg["mixture"] for seg in document["segments"][:2])
    assert "weights" not in first and first["blocks"] == [[[0, 1], [2], [3]]]
    assert first["covariances"] == [[0.04, 0.05, 0.09, 1e-6, 4e-6]]
    assert second["blocks"] == [[[0, 1], [2], [3]], [[0, 1, 2, 3]]] and len(second["weights"]) == 2
    assert [len(c) for c in second["covariances"]] == [5, 10]
    assert "blocks" not in document["segments"][2]["mixture"]  # all full: the 1.2 layout
    loaded = model_from_dict(document)
    assert_models_equal(model, loaded)  # bit for bit, zeros between blocks included
    assert np.array_equal(loaded.segments[0].mixture.covariances[0], covariance)
    assert model.segment_doubles[:2] == (1 + 4 + 5, 1 + (4 + 5) + (4 + 10) + 1)
    assert gmm.covariance_blocks(loaded.segments[1].mixture.covariances[1]) == ((0, 1, 2, 3),)


def test_a_1_2_model_still_loads(rng: np.random.Generator) -> None:
    # before 1.3 every covariance was a full lower triangle and a single component had weights [1.0]
    model = make_model(rng)
    document = model_to_dict(model)
    document["version"] = "1.2"
    rows, cols = np.tril_indices(4)
    for seg, segment in zip(document["segments"], model.segments, strict=True):
        seg["mixture"]["weights"] = [float(w) for w in segment.mixture.weights]
        seg["mixture"]["covariances"] = [[float(v) for v in c[rows, cols]] for c in segment.mixture.covariances]
        seg["mixture"].pop("blocks", None)
    assert_models_equal(model, model_from_dict(document, verify=False))


def test_blocks_that_are_no_partition_are_refused(rng: np.random.Generator) -> None:
    document = model_to_dict(make_model(rng))
    mixture = document["segments"][0]["mixture"]
    mixture["blocks"] = [[[0, 1], [1, 2, 3]]] * mixture["n_components"]
    with pytest.raises(ModelFileError, match=r"segments\[0\]\.mixture\.blocks\[0\]: must split the features 0..3"):
        model_from_dict(document, verify=False)
    mixture["blocks"] = [[[0, 1], [2], [3]]] * mixture["n_components"]  # 5 entries each, 10 given
    with pytest.raises(ModelFileError, match=r"covariances\[0\]: expected 5 numbers, got 10"):
        model_from_dict(document, verify=False)
    del mixture["weights"]
    with pytest.raises(ModelFileError, match="missing weights"):
        model_from_dict(document, verify=False)


def test_the_first_covariance_that_is_not_positive_definite_is_named(rng: np.random.Generator) -> None:
    document = _document(rng)
    mixture = next(seg["mixture"] for seg in document["segments"] if len(seg["mixture"]["means"]) >= 3)
    for bad in (2, 1):  # components 1 and 2 broken: the error names 1
        mixture["covariances"][bad] = [-1.0] + mixture["covariances"][bad][1:]
    index = document["segments"].index(next(s for s in document["segments"] if s["mixture"] is mixture))
    with pytest.raises(ModelFileError, match=rf"segments\[{index}\]\.mixture\.covariances\[1\]: not positive definite"):
        model_from_dict(document, verify=False)


def _document(rng: np.random.Generator) -> dict:
    return model_to_dict(make_model(rng))


MUTATIONS = {
    "nan mean": (lambda d: d["segments"][0]["mixture"]["means"][0].__setitem__(0, float("nan")), "non-finite"),
    "weights not summing to one": (lambda d: d["segments"][0]["mixture"]["weights"].__setitem__(0, 0.99),
                                   "sum to 1"),
    "not positive definite": (lambda d: d["segments"][0]["mixture"]["covariances"].__setitem__(
        0, [-1.0] + d["segments"][0]["mixture"]["covariances"][0][1:]), "positive definite"),
    "newer major version": (lambda d: d.__setitem__("version", "2.0"), "newer than this ripcli"),
    "wrong format": (lambda d: d.__setitem__("format", "other"), "not a ripcli model"),
    "bad kind": (lambda d: d["rips"][0].__setitem__("kind", "magic"), "rips[0].kind"),
    "offset of wrong length": (lambda d: d["rips"][1].__setitem__("offset", [0.0, 1.0]), "rips[1].offset"),
    "unknown fiducial": (lambda d: d["rips"][1].__setitem__("fiducials", ["moon"]), "moon"),
    "segment anchor out of range": (lambda d: d["segments"][0].__setitem__("end_rip", 9), "end_rip"),
    "too many components": (lambda d: d["segments"][0]["mixture"].__setitem__("weights", [1e-7] * 10**5),
                            "over the limit"),
    "n_dims 7": (lambda d: d.__setitem__("n_dims", 7), "n_dims"),
    "missing segments": (lambda d: d.pop("segments"), "missing segments"),
    "string spread": (lambda d: d["rips"][0].__setitem__("spread", "0.1"), "expected a number"),
    # found by a black-box run: each loaded, and reproduce or recognise used it
    "segments reversed": (lambda d: d.__setitem__("segments", d["segments"][::-1]),
                          "segment 1 (RIP 1 -> RIP 2) is out of temporal order"),
    "RIPs out of time order": (lambda d: d["rips"][0].__setitem__("normalised_time", 0.9),
                               "RIPs must be in temporal order (normalised times 0.9, 0.33, 0.7)"),
    "fiducial listed twice": (lambda d: d["fiducials"].append("paper"), "fiducials are listed twice"),
    "one leave-one-out score": (lambda d: d["calibration"].__setitem__("loo_scores", [3.1]),
                                "one training and one leave-one-out score per demonstration (>= 2), got 3 and 1"),
}


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_mutated_models_are_rejected_by_loader_and_schema(rng: np.random.Generator, name: str) -> None:
    mutate, message = MUTATIONS[name]
    document = _document(rng)
    mutate(document)
    with pytest.raises(ModelFileError, match=re.escape(message)):
        model_from_dict(copy.deepcopy(document), source="m.json", verify=False)
    # the schema states shapes and types, the loader the arithmetic; NaN cannot reach the schema
    # through JSON text at all (the parser refuses it), only through a parsed document like this one
    semantic_only = {"nan mean", "weights not summing to one", "not positive definite", "unknown fiducial",
                     "segment anchor out of range", "too many components", "segments reversed",
                     "RIPs out of time order", "one leave-one-out score"}
    if name not in semantic_only:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(document, SCHEMA)


def test_digest_detects_a_changed_number(rng: np.random.Generator, tmp_path: Path) -> None:
    path = tmp_path / "m.json"
    save_model(path, make_model(rng))
    document = json.loads(path.read_text())
    document["rips"][1]["spread"] *= 1.0000001
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="digest mismatch"):
        load_model(path)


def integral_floats_as_ints(text: str) -> str:
    """What jq and JavaScript's JSON.stringify do to a model: the same numbers, 1.0 written as 1."""
    document = json.loads(text, parse_float=lambda t: int(float(t)) if float(t).is_integer() else float(t))
    return json.dumps(document, indent=2)


def test_a_model_rewritten_by_a_tool_that_drops_float_types_still_verifies(rng: np.random.Generator,
                                                                         tmp_path: Path) -> None:
    model = make_model(rng)
    text = dumps_model(model)
    rewritten = integral_floats_as_ints(text)
    assert rewritten.count(".0,") < text.count(".0,")  # the rewrite did turn floats into ints
    path = tmp_path / "m.json"
    path.write_text(rewritten)
    assert_models_equal(load_model(path, require_digest=True), model)
    edited = json.loads(rewritten)
    edited["segments"][0]["duration"]["mean"] = 2.0  # an integral number, but another one
    path.write_text(json.dumps(edited))
    with pytest.raises(ModelFileError, match="digest mismatch"):
        load_model(path)


@pytest.mark.skipif(shutil.which("jq") is None, reason="jq is not installed")
def test_a_model_through_jq_still_verifies(rng: np.random.Generator, tmp_path: Path) -> None:
    model = make_model(rng)
    source, out = tmp_path / "m.json", tmp_path / "jq.json"
    save_model(source, model)
    out.write_text(subprocess.run(["jq", ".", str(source)], capture_output=True, text=True, check=True).stdout)
    assert out.read_text() != source.read_text()
    assert_models_equal(load_model(out, require_digest=True), model)


def test_a_key_given_twice_is_refused_not_last_wins(rng: np.random.Generator, tmp_path: Path) -> None:
    """Scene files refuse a key given twice; a model did not, and took the last one silently."""
    text = dumps_model(make_model(rng))
    path = tmp_path / "twice.json"
    path.write_text(text.replace('"name": "test",', '"name": "test", "name": "other",', 1))
    assert path.read_text() != text
    with pytest.raises(ModelFileError, match=r"twice.json: not valid JSON \(key .name. appears twice in one object"):
        load_model(path)


def test_unknown_fields_warn_and_are_ignored(rng: np.random.Generator) -> None:
    document = _document(rng)
    document["comment"] = "from team B"
    document["version"] = "1.99"  # a minor version newer than any this ripcli reads
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = model_from_dict(document, source="m.json", verify=False)
    messages = [str(w.message) for w in caught if issubclass(w.category, RipcliWarning)]
    assert any("ignoring unknown field(s) comment" in m for m in messages)
    assert any(f"1.99 is newer than {VERSION[0]}.{VERSION[1]}" in m for m in messages)
    assert len(model.rips) == 3


@pytest.mark.parametrize("text, message", [
    ("{", "not valid JSON"),
    ("[" * 100000 + "]" * 100000, "nested too deeply|not valid JSON"),
    ('{"format": "ripcli-model", "version": "1.0", "n_dims": NaN}', "not valid JSON"),
    ("", "not valid JSON"),
])
def test_unparseable_text(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "m.json"
    path.write_text(text)
    with pytest.raises(ModelFileError, match=message):
        load_model(path)


def test_size_limit_is_checked_before_reading(tmp_path: Path) -> None:
    path = tmp_path / "big.json"
    with path.open("wb") as handle:
        handle.truncate(9 * 1024 * 1024)
    with pytest.raises(ModelFileError, match="over the model file limit"):
        load_model(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="no such model file"):
        load_model(tmp_path / "absent.json")


def test_a_timing_map_round_trips_counts_and_is_checked(rng: np.random.Generator, tmp_path: Path) -> None:
    model = make_model(rng, 2)
    knots = np.array([0.1, 0.22, 0.35, 0.5, 0.61, 0.77, 0.9])
    aligned = replace(model, segments=(replace(model.segments[0], timing=knots), *model.segments[1:]))
    path = tmp_path / "m.json"
    save_model(path, aligned)
    document = json.loads(path.read_text())
    assert document["version"] == "1.5" and document["segments"][0]["timing"] == knots.tolist()
    assert "timing" not in document["segments"][1]
    jsonschema.validate(document, SCHEMA)
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.segments[0].timing, knots)
    assert loaded.segments[1].timing is None
    assert aligned.n_doubles == model.n_doubles + 7
    document["segments"][0]["timing"] = [0.1, 0.05, 0.35, 0.5, 0.61, 0.77, 0.9]
    with pytest.raises(ModelFileError, match=r"segments\[0\]\.timing.*increase strictly"):
        model_from_dict(document, verify=False)


def test_a_1_4_model_loads_unchanged(rng: np.random.Generator) -> None:
    model = make_model(rng)
    document = model_to_dict(model)
    document["version"] = "1.4"
    loaded = model_from_dict(document, verify=False)
    assert_models_equal(model, loaded)
    assert all(segment.timing is None for segment in loaded.segments)


# --- files written by the real earlier commits (fixtures/models/README.md names each commit) -------

OLD_MODELS = Path(__file__).resolve().parents[2] / "fixtures" / "models"
VERSIONS = ("1.0", "1.1", "1.2", "1.3", "1.4", "1.5", "1.6", "1.7", "1.8")
OLD_NAMES = {"1.6": "pour"}  # a line drawing has no tool orientation: 1.6's file is a pour (README.md there)
# more than one file of a version: each of its new fields came from its own commit
EXTRA_FILES = (("1.8", "brush"),)


def _covariance_from_file(entries: list[float], blocks: list[list[int]] | None, dims: int) -> np.ndarray:
    """docs/model-format.md's layout, read independently of the reader: the lower triangle (row by row)
    of the full matrix, or of each block in turn (1.3+), zeros between blocks."""
    covariance = np.zeros((dims, dims))
    values = iter(entries)
    for block in blocks or [list(range(dims))]:
        for i in range(len(block)):
            for j in range(i + 1):
                covariance[block[i], block[j]] = covariance[block[j], block[i]] = next(values)
    assert next(values, None) is None
    return covariance


@pytest.mark.parametrize(("version", "name"),
                         [(v, OLD_NAMES.get(v, "line-drawing")) for v in VERSIONS] + list(EXTRA_FILES))
def test_a_file_written_by_the_commit_of_each_format_version_loads_verified(version: str, name: str) -> None:
    path = OLD_MODELS / f"{name}-{version}.json"
    document = json.loads(path.read_text())
    assert document["version"] == version
    model = load_model(path, verify=True, require_digest=True)  # the old commit's digest, checked
    assert model.name == name and list(model.fiducials) == document["fiducials"]
    assert len(model.rips) == len(document["rips"])
    for rip, stored in zip(model.rips, document["rips"], strict=True):
        assert rip.kind == stored["kind"] and list(rip.fiducials) == stored["fiducials"]
        np.testing.assert_array_equal(rip.offset, stored["offset"])
    assert len(model.segments) == len(document["segments"])
    for segment, stored in zip(model.segments, document["segments"], strict=True):
        mixture, raw = segment.mixture, stored["mixture"]
        dims = mixture.means.shape[1]
        np.testing.assert_array_equal(mixture.means, raw["means"])
        np.testing.assert_array_equal(mixture.weights, raw.get("weights", [1.0]))
        blocks = raw.get("blocks") or [None] * len(raw["means"])
        for covariance, entries, block in zip(mixture.covariances, raw["covariances"], blocks, strict=True):
            np.testing.assert_array_equal(covariance, _covariance_from_file(entries, block, dims))
    # today's writer keeps everything the old file said: written as 1.4, read back the same
    assert_models_equal(model, model_from_dict(json.loads(dumps_model(model))))


def test_the_old_files_cover_every_format_version() -> None:
    major, minor = VERSION
    assert {f"{OLD_NAMES.get(f'{major}.{m}', 'line-drawing')}-{major}.{m}.json" for m in range(minor + 1)} <= {
        p.name for p in OLD_MODELS.iterdir()}, \
        "a new format version needs a file written by its commit in fixtures/models/ (README.md there)"
