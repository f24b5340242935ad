"""The tool's orientation on a demonstration (issue 30): unit, one hemisphere along the trace, 3-D only."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ripcli.core.demonstration import Demonstration, hemisphere_continuous


def _demo(orientations, n_dims=3):
    n = len(orientations)
    return Demonstration(times=np.arange(n) * 0.01, positions=np.zeros((n, n_dims)), fiducials={},
                         orientations=orientations)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40))
def test_signs_are_continuous_and_rotations_unchanged(seed, n):
    rng = np.random.default_rng(seed)
    # a slowly turning tool whose quaternions arrive with random signs, as sources write them
    steps = Rotation.from_rotvec(rng.normal(scale=0.2, size=(n, 3)))
    truth = np.cumprod(np.array(steps, dtype=object))
    q = np.array([r.as_quat() for r in truth]) * rng.choice([-1.0, 1.0], size=(n, 1))
    demo = _demo(q * rng.uniform(0.5, 2.0, size=(n, 1)))
    out = demo.orientations
    assert out.shape == (n, 4) and not out.flags.writeable
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", out[1:], out[:-1]) >= 0)
    # the same rotations: each output is +-1 times the normalised input
    expected = q / np.linalg.norm(q, axis=1)[:, None]
    assert np.allclose(np.abs(np.einsum("ij,ij->i", out, expected)), 1.0)


def test_a_sign_flip_halfway_is_undone():
    q = np.tile([0.0, 0.0, np.sin(0.1), np.cos(0.1)], (6, 1))
    q[3:] *= -1
    out = hemisphere_continuous(q)
    np.testing.assert_array_equal(out, np.tile(q[0], (6, 1)))


def test_position_only_and_refusals():
    assert not Demonstration(times=[0.0, 1.0], positions=np.zeros((2, 3)), fiducials={}).oriented
    assert _demo(np.tile([0, 0, 0, 1.0], (2, 1))).oriented
    with pytest.raises(ValueError, match="needs a 3-D trace"):
        _demo(np.tile([0, 0, 0, 1.0], (2, 1)), n_dims=2)
    with pytest.raises(ValueError, match="zero"):
        _demo(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="non-finite"):
        _demo(np.array([[0, 0, 0, 1.0], [np.nan, 0, 0, 1]]))
    with pytest.raises(ValueError, match="one orientation per sample"):
        Demonstration(times=[0.0, 1.0, 2.0], positions=np.zeros((3, 3)), fiducials={},
                      orientations=np.tile([0, 0, 0, 1.0], (2, 1)))
