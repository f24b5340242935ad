"""ripcli.core.rotations against scipy's Rotation (an independent implementation)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from ripcli.core import rotations

quaternion = arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False)).filter(
    lambda q: np.linalg.norm(q) > 0.1)
vector = arrays(np.float64, 3, elements=st.floats(-3.1, 3.1, allow_nan=False)).filter(
    lambda r: np.linalg.norm(r) < np.pi - 1e-6)


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return bool(min(np.abs(a - b).max(), np.abs(a + b).max()) < atol)


@given(quaternion, quaternion)
def test_multiply_matches_scipy_composition(a, b):
    expected = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert same_rotation(rotations.multiply(a / np.linalg.norm(a), b / np.linalg.norm(b)), expected)


@given(vector)
def test_exp_matches_scipy_rotvec(r):
    assert same_rotation(rotations.exp(r), Rotation.from_rotvec(r).as_quat())


@given(quaternion)
def test_log_matches_scipy_rotvec_for_either_sign(q):
    q = q / np.linalg.norm(q)
    expected = Rotation.from_quat(q).as_rotvec()
    if np.linalg.norm(expected) < np.pi - 1e-6:  # at pi, r and -r are one rotation
        np.testing.assert_allclose(rotations.log(q), expected, atol=1e-9)
        np.testing.assert_allclose(rotations.log(-q), expected, atol=1e-9)


@given(quaternion, vector)
def test_log_map_exp_map_round_trip(base, r):
    q = rotations.exp_map(base, r[None, :])
    np.testing.assert_allclose(rotations.log_map(base, q)[0], r, atol=1e-8)
    np.testing.assert_allclose(rotations.log_map(-base, -q)[0], r, atol=1e-8)  # the double cover


@given(quaternion, quaternion)
def test_exp_map_of_log_map_is_the_rotation(base, q):
    back = rotations.exp_map(base, rotations.log_map(base, q[None, :]))[0]
    assert same_rotation(back, q, atol=1e-8)


@given(quaternion, quaternion)
def test_angles_match_scipy_magnitude(a, b):
    expected = (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()
    assert rotations.angles(a, b) == pytest.approx(expected, abs=1e-8)
    assert rotations.angles(a, -b) == pytest.approx(expected, abs=1e-8)


@pytest.mark.parametrize("angle", [np.pi - 1e-3, np.pi - 1e-7, np.pi])
def test_rotations_near_180_degrees(angle):
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    q = Rotation.from_rotvec(axis * angle).as_quat()
    r = rotations.log(q)
    assert np.linalg.norm(r) == pytest.approx(angle, abs=1e-9)
    assert same_rotation(rotations.exp(r), q)
    assert np.degrees(rotations.angles(np.array([0, 0, 0, 1.0]), q)) == pytest.approx(np.degrees(angle), abs=1e-6)


@settings(max_examples=50)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 1.0))
def test_mean_matches_scipy_mean_whatever_the_signs(seed, scale):
    rng = np.random.default_rng(seed)
    centre = Rotation.random(random_state=seed)
    q = (centre * Rotation.from_rotvec(rng.normal(0, scale, (12, 3)))).as_quat()
    signs = rng.choice([-1.0, 1.0], size=12)[:, None]
    weights = rng.uniform(0.1, 1.0, 12)
    expected = Rotation.from_quat(q).mean(weights=weights).as_quat()
    assert same_rotation(rotations.mean_rotation(q * signs, weights), expected, atol=1e-7)


def test_mean_of_symmetric_pair_is_the_midpoint_and_spread_is_its_half_angle():
    centre = Rotation.from_rotvec([0.2, -0.4, 1.0])
    offsets = Rotation.from_rotvec([[0, 0, np.radians(30)], [0, 0, -np.radians(30)]])
    q = (centre * offsets).as_quat()
    assert same_rotation(rotations.mean_rotation(q), centre.as_quat())
    assert rotations.spread_degrees(q) == pytest.approx(30.0, abs=1e-9)
    assert rotations.spread_degrees(q * np.array([[1.0], [-1.0]])) == pytest.approx(30.0, abs=1e-9)


@given(quaternion)
def test_matrix_round_trips_against_scipy(q):
    np.testing.assert_allclose(rotations.to_matrices(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
    assert same_rotation(rotations.from_matrix(Rotation.from_quat(q).as_matrix()), q, atol=1e-9)


def test_bad_quaternions_are_refused():
    with pytest.raises(ValueError, match="finite and non-zero"):
        rotations.unit(np.zeros(4))
    with pytest.raises(ValueError, match="4 components"):
        rotations.unit(np.ones(3))
