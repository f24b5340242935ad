"""ripcli.core.rips' templates against eq. 1-3 written out here: placement of displacement and pair
RIPs (lateral offsets rotated by hand), the validation messages and the labels -- the rules mutation
testing found unguarded (bench/mutation.py)."""

from __future__ import annotations

import numpy as np
import pytest

from ripcli.core.rips import (
    DISPLACEMENT,
    PAIR,
    check_pair_reference,
    check_rip_kind,
    locate_rip,
    rip_label,
)


def test_a_displacement_rip_is_the_fiducial_plus_its_offset():
    scene = {"cup": np.array([0.1, 0.2, 0.3]), "paper": np.array([9.0, 9.0, 9.0])}
    got = locate_rip(DISPLACEMENT, ["cup"], np.array([0.01, -0.02, 0.03]), None, scene)
    np.testing.assert_allclose(got, [0.11, 0.18, 0.33], rtol=1e-15)


def test_a_displacement_rip_in_the_object_frame_turns_with_it():
    # a quarter turn about z (xyzw quaternion): the offset (1, 0, 0) cm becomes (0, 1, 0) cm
    quarter = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    got = locate_rip(DISPLACEMENT, ["cup"], np.array([0.01, 0.0, 0.0]), None, {"cup": np.array([1.0, 2.0, 3.0])},
                     frame="object", orientations={"cup": quarter})
    np.testing.assert_allclose(got, [1.0, 2.01, 3.0], atol=1e-15)


@pytest.mark.parametrize("K", [-0.5, 0.0, 0.25, 1.0])
def test_a_pair_rip_on_the_line_is_eq_1(K):
    a, b = np.array([0.3, 0.1, 0.0]), np.array([0.1, 0.1, 0.0])
    got = locate_rip(PAIR, ["a", "b"], np.array([0.2 * (1 + K), 0.0, 0.0]), K, {"a": a, "b": b})
    np.testing.assert_allclose(got, b + (a - b) * (1 + K), atol=1e-15)


def test_a_pair_rips_lateral_offset_is_in_the_pairs_frame():
    # the pair points along +y: the frame's x is +y, its z world up, so its y is -x (right-handed)
    a, b = np.array([0.0, 0.2, 0.0]), np.array([0.0, 0.0, 0.0])
    got = locate_rip(PAIR, ["a", "b"], np.array([0.2, 0.03, 0.04]), 0.5, {"a": a, "b": b})
    np.testing.assert_allclose(got, [-0.03, 0.3, 0.04], atol=1e-15)
    # a roll reference along world +x turns the frame's z onto +x (its y onto +z)
    sideways = locate_rip(PAIR, ["a", "b"], np.array([0.2, 0.03, 0.0]), 0.5, {"a": a, "b": b},
                          reference=np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(sideways, [0.0, 0.3, 0.03], atol=1e-15)
    # in 2-D the frame's y is x's left
    flat = locate_rip(PAIR, ["a", "b"], np.array([0.2, 0.03]), 0.0, {"a": a[:2], "b": b[:2]})
    np.testing.assert_allclose(flat, [-0.03, 0.2], atol=1e-15)


@pytest.mark.parametrize(("args", "message"), [
    (("corner", ["a"], None), "RIP kind must be 'displacement' or 'pair', got 'corner'."),
    ((DISPLACEMENT, ["a", "b"], None), "a displacement RIP names 1 fiducial(s), got 2."),
    ((PAIR, ["a"], 0.1), "a pair RIP names 2 fiducial(s), got 1."),
    ((PAIR, ["a", "b"], None), "K is required for a pair RIP and absent for a displacement RIP (pair)."),
    ((DISPLACEMENT, ["a"], 0.1), "K is required for a pair RIP and absent for a displacement RIP (displacement)."),
    ((PAIR, ["a", "b"], 0.1, "object"),
     "RIP frame must be 'world' or (displacement only) 'object', got 'object' for a pair RIP."),
    ((DISPLACEMENT, ["a"], None, "table"),
     "RIP frame must be 'world' or (displacement only) 'object', got 'table' for a displacement RIP."),
])
def test_a_bad_rip_is_refused_with_its_reason(args, message):
    with pytest.raises(ValueError) as caught:
        check_rip_kind(*args)
    assert str(caught.value) == message


def test_good_rips_pass_the_check():
    assert check_rip_kind(DISPLACEMENT, ["a"], None) is None
    assert check_rip_kind(DISPLACEMENT, ["a"], None, "object") is None
    assert check_rip_kind(PAIR, ["a", "b"], 0.0) is None


def test_labels():
    assert rip_label(DISPLACEMENT, ["ink_cup"], None) == "ink_cup"
    assert rip_label(DISPLACEMENT, ["paper"], None, "object") == "paper [object frame]"
    assert rip_label(PAIR, ["paper", "start"], 0.25) == "paper<-start (K=0.25)"
    assert rip_label(PAIR, ["a", "b"], 1 / 3) == "a<-b (K=0.333)"


def test_a_roll_reference_belongs_to_a_3d_pair_and_is_a_unit_vector():
    assert check_pair_reference(PAIR, np.zeros(3), None) is None
    got = check_pair_reference(PAIR, np.zeros(3), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(got, [0.0, 1.0, 0.0])
    assert got.flags.writeable is False
    for kind, offset in ((DISPLACEMENT, np.zeros(3)), (PAIR, np.zeros(2))):
        with pytest.raises(ValueError) as caught:
            check_pair_reference(kind, offset, [0.0, 0.0, 1.0])
        assert str(caught.value) == "only a 3-D pair RIP has a roll reference."
    for bad in ([0.0, 0.0, 2.0], [0.0, 1.0]):
        with pytest.raises(ValueError) as caught:
            check_pair_reference(PAIR, np.zeros(3), bad)
        assert str(caught.value) == f"a roll reference must be a unit 3-vector, got {[float(x) for x in bad]}."
