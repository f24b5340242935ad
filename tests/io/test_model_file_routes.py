"""segments[].routes (model format 1.5): round trip, the schema, bad values, and 1.4 files as one route."""

from __future__ import annotations

import copy
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from ripcli import reproduce as R
from ripcli.errors import ModelFileError
from ripcli.io.model_file import dumps_model, load_model, model_from_dict, model_to_dict, save_model
from tests.support.detours import characterised
from tests.support.random_models import SCHEMA


@pytest.fixture(scope="module")
def routed():
    return characterised("reach-2", "unbalanced-last", 9, 3).model


def test_routes_round_trip_byte_stable_and_valid(routed, tmp_path: Path) -> None:
    assert routed.segments[0].routes is not None and routed.segments[0].n_routes == 2
    path = tmp_path / "m.json"
    save_model(path, routed)
    loaded = load_model(path)
    assert loaded.segments[0].routes == routed.segments[0].routes
    assert dumps_model(loaded) == path.read_text()
    document = model_to_dict(routed)
    assert document["version"] == "1.5" and document["segments"][0]["routes"] == list(routed.segments[0].routes)
    jsonschema.validate(document, SCHEMA)
    # the route numbers are stored: one per component
    k = routed.segments[0].mixture.n_components
    assert loaded.n_doubles == routed.n_doubles
    assert routed.segment_doubles[0] == 1 + (k - 1) + sum(
        3 + 6 for _ in range(k)) - _structure_savings(routed.segments[0].mixture) + k


def _structure_savings(mixture) -> int:
    from ripcli.gmm import mixture_blocks
    full = 6  # a 3 x 3 covariance's lower triangle
    return sum(full - sum(len(b) * (len(b) + 1) // 2 for b in blocks) for blocks in mixture_blocks(mixture))


@pytest.mark.parametrize(("routes", "message"), [
    ([0], "names 1 routes but the mixture has"),
    ("gap", "without gaps"),
    ("negative", r"routes\[0\]"),
])
def test_bad_routes_are_named(routed, routes, message: str) -> None:
    document = copy.deepcopy(model_to_dict(routed))
    k = routed.segments[0].mixture.n_components
    if routes == "gap":
        routes = [0] * (k - 1) + [2]
    elif routes == "negative":
        routes = [-1] + [0] * (k - 1)
    document["segments"][0]["routes"] = routes
    with pytest.raises(ModelFileError, match=message):
        model_from_dict(document, verify=False)


def test_a_1_4_model_loads_as_one_route_and_reproduces_as_before(routed, tmp_path: Path) -> None:
    """A 1.4 file (no routes) is one route: reproduction conditions on the whole mixture, exactly as a
    model without routes did; and a 1.4 file of a one-route model reproduces bit for bit as its 1.5 file."""
    document = model_to_dict(routed)
    document["version"] = "1.4"
    del document["segments"][0]["routes"]
    old = model_from_dict(document, verify=False)
    assert old.segments[0].routes is None and old.segments[0].n_routes == 1
    assert old.segments[0].route_mixture() is old.segments[0].mixture
    single = characterised("detour-2", "through", 8, 5).model
    document = model_to_dict(single)
    document["version"] = "1.4"
    assert all("routes" not in s for s in document["segments"])
    scene = {"start": np.array([-0.15, 0.0, 0.14]), "button": np.array([-0.14, 0.01, 0.0]),
             "bin": np.array([0.15, -0.01, 0.0])}
    a = R.reproduce(model_from_dict(model_to_dict(single), verify=False), scene)
    b = R.reproduce(model_from_dict(document, verify=False), scene)
    assert np.array_equal(a.positions, b.positions)


def test_route_mixture_is_the_majority_routes_components(routed) -> None:
    segment = routed.segments[0]
    chosen = np.array(segment.routes) == segment.majority_route
    mixture = segment.route_mixture()
    assert mixture.n_components == int(chosen.sum())
    np.testing.assert_allclose(mixture.weights, segment.mixture.weights[chosen] / segment.mixture.weights[chosen].sum())
    np.testing.assert_array_equal(mixture.means, segment.mixture.means[chosen])
    # 6 of 9 demonstrations took the majority route
    assert segment.route_weights[segment.majority_route] == pytest.approx(6 / 9)
