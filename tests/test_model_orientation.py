"""The model's orientation values (issue 30): SegmentOrientation's checks and routes, ModelRip's checks."""

from __future__ import annotations

import numpy as np
import pytest

from ripcli.gmm import GaussianMixture
from ripcli.model import ModelRip, SegmentOrientation


def mixture(k: int, features: int = 4) -> GaussianMixture:
    means = np.arange(k * features, dtype=np.float64).reshape(k, features)
    return GaussianMixture(weights=np.full(k, 1.0 / k), means=means,
                           covariances=np.repeat(np.eye(features)[None], k, axis=0))


def test_a_route_mixture_keeps_that_routes_components_reweighted():
    orientation = SegmentOrientation(base=np.array([0, 0, 0, 1.0]), mixture=mixture(3), routes=(0, 1, 0))
    chosen = orientation.route_mixture(0)
    np.testing.assert_array_equal(chosen.means, mixture(3).means[[0, 2]])
    np.testing.assert_allclose(chosen.weights, [0.5, 0.5])
    assert orientation.route_mixture(1).n_components == 1
    assert SegmentOrientation(base=np.array([0, 0, 0, 1.0]), mixture=mixture(2)).route_mixture(1).n_components == 2


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"base": np.array([0, 0, 1.0, 1.0]), "mixture": mixture(1)}, "base rotation must be a unit quaternion"),
    ({"base": np.array([0, 0, 0, 1.0]), "mixture": mixture(1, 5)}, r"over \(t, r1, r2, r3\), got 5"),
    ({"base": np.array([0, 0, 0, 1.0]), "mixture": mixture(2), "routes": (0,)}, "one route per component"),
])
def test_a_bad_segment_orientation_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SegmentOrientation(**kwargs)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"orientation_spread": 200.0}, "within 0..180 degrees"),
    ({"orientation_spread": 2.0, "orientation": np.array([0, 0, 0, 2.0])}, "must be a unit quaternion"),
    ({"orientation_spread": 2.0, "orientation": np.array([0, 0, 0, 1.0]), "orientation_frame": "paper"},
     "must be one of its fiducials"),
    ({"orientation": np.array([0, 0, 0, 1.0])}, "a spread within 0..180 degrees"),
])
def test_a_bad_rip_orientation_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ModelRip(kind="displacement", fiducials=("cup",), offset=np.zeros(3), K=None, spread=0.001,
                 normalised_time=0.5, **kwargs)
