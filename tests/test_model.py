"""The behaviour model's values (ripcli.model): sizes in doubles against a hand count, RIPs placed in a
scene, the fiducials a scene must give, and every inconsistency refused with its reason."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ripcli.core.frames import OBJECT
from ripcli.gmm import GaussianMixture
from ripcli.model import DISPLACEMENT, PAIR, PAUSE_SPEED, BehaviourModel, Calibration, ModelRip, SegmentModel


def mixture(k: int, features: int, coupled: bool = True) -> GaussianMixture:
    """``k`` components with full covariances (every column coupled), or diagonal ones."""
    covariance = np.eye(features) + (0.1 * (1 - np.eye(features)) if coupled else 0.0)
    return GaussianMixture(np.full(k, 1.0 / k), np.arange(k * features, dtype=float).reshape(k, features),
                           np.stack([covariance] * k))


RIPS = (
    ModelRip(DISPLACEMENT, ("start",), np.zeros(3), None, 1e-3, 0.0),
    ModelRip(DISPLACEMENT, ("ink_cup",), np.array([0.0, 0.0, 0.02]), None, 1e-3, 0.4, speed=0.002),
    ModelRip(PAIR, ("paper", "ink_cup"), np.array([0.1, 0.0, 0.0]), 0.25, 1e-3, 0.8),
)


def model(**changes) -> BehaviourModel:
    fields = dict(name="test", n_dims=3, fiducials=("ink_cup", "paper", "start"), rips=RIPS,
                  segments=(SegmentModel(0, 1, "full", 2.0, 0.1, mixture(2, 4)),
                            SegmentModel(1, 2, "full", 1.5, 0.1, mixture(1, 4)),
                            SegmentModel(2, None, "translate", 0.5, 0.05, mixture(3, 4))))
    fields.update(changes)
    return BehaviourModel(**fields)


def test_doubles_are_the_hand_count() -> None:
    # RIPs: three offsets of 3 and the pair's K. A segment: its duration, per component a mean (4) and a
    # covariance's lower triangle (10), and K - 1 weights.
    built = model()
    assert built.rip_doubles == 3 + 3 + 3 + 1
    assert built.segment_doubles == (1 + 2 * 14 + 1, 1 + 14, 1 + 3 * 14 + 2)
    assert built.n_doubles == 10 + 30 + 15 + 45
    # a diagonal covariance is four 1x1 blocks: 4 doubles, not 10
    diagonal = model(segments=(SegmentModel(0, None, "full", 1.0, 0.1, mixture(1, 4, coupled=False)),))
    assert diagonal.segment_doubles == (1 + 4 + 4,)


def test_a_scene_must_give_the_rips_fiducials() -> None:
    built = model()
    assert built.required_fiducials == ("ink_cup", "paper", "start")
    assert built.oriented_fiducials == ()
    oriented = model(rips=(RIPS[0], ModelRip(DISPLACEMENT, ("paper",), np.zeros(3), None, 1e-3, 0.5, frame=OBJECT),
                           ModelRip(DISPLACEMENT, ("paper",), np.ones(3), None, 1e-3, 0.9, frame=OBJECT)))
    assert oriented.oriented_fiducials == ("paper",)
    assert oriented.segment_frame(oriented.segments[1]) == "paper"  # RIP 1 -> RIP 2, both in the paper's frame
    assert oriented.segment_frame(oriented.segments[0]) is None


def test_a_displacement_rip_is_its_fiducial_plus_its_offset() -> None:
    scene = {"ink_cup": np.array([0.1, 0.2, 0.0])}
    np.testing.assert_array_equal(RIPS[1].locate(scene), [0.1, 0.2, 0.02])
    assert RIPS[1].label == "ink_cup" and RIPS[2].label == "paper<-ink_cup (K=0.25)"


def test_a_rip_pauses_below_the_pause_speed() -> None:
    assert RIPS[1].pauses and RIPS[1].speed < PAUSE_SPEED
    assert not RIPS[0].pauses  # speed unknown
    assert not ModelRip(DISPLACEMENT, ("a",), np.zeros(2), None, 1e-3, 0.0, speed=PAUSE_SPEED).pauses


def test_values_are_frozen() -> None:
    built = model(provenance={"seed": 3})
    with pytest.raises(TypeError):
        built.provenance["seed"] = 4  # type: ignore[index]
    with pytest.raises(ValueError, match="read-only"):
        built.rips[1].offset[0] = 1.0


@pytest.mark.parametrize("changes, message", [
    (dict(fiducials=("paper", "paper", "start")), "fiducials are listed twice: paper, paper, start"),
    (dict(rips=(RIPS[1], RIPS[0], RIPS[2])), r"RIPs must be in temporal order \(normalised times 0.4, 0, 0.8\)"),
    (dict(segments=(SegmentModel(0, 3, "full", 1.0, 0.1, mixture(1, 4)),)),
     "segment refers to RIP 3, but the model has 3"),
    (dict(segments=(SegmentModel(0, 1, "full", 1.0, 0.1, mixture(1, 3)),)),
     r"a segment's mixture has 3 features; a 3-D model needs 4 \(t and space\)"),
    (dict(segments=(SegmentModel(1, 2, "full", 1.0, 0.1, mixture(1, 4)), SegmentModel(0, 1, "full", 1.0, 0.1,
                                                                                      mixture(1, 4)))),
     r"segment 1 \(RIP 0 -> RIP 1\) is out of temporal order"),
    (dict(segments=(SegmentModel(None, None, "full", 1.0, 0.1, mixture(1, 4)),
                    SegmentModel(0, 1, "full", 1.0, 0.1, mixture(1, 4)))),
     r"segment 1 \(RIP 0 -> RIP 1\) is out of temporal order"),
])
def test_an_inconsistent_model_says_what_is_wrong(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        model(**changes)


def test_a_segment_reference_must_be_a_unit_vector() -> None:
    SegmentModel(0, 1, "full", 1.0, 0.1, mixture(1, 4), reference=np.array([0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match=r"roll reference must be a unit 3-vector, got \[0.0, 0.0, 2.0\]"):
        SegmentModel(0, 1, "full", 1.0, 0.1, mixture(1, 4), reference=np.array([0.0, 0.0, 2.0]))


def test_calibration_needs_two_scores_of_each_kind() -> None:
    calibration = Calibration(np.array([4.0, 4.2]), np.array([3.1, 3.3]))
    assert calibration.loo_scores.shape == (2,) and not calibration.loo_scores.flags.writeable
    with pytest.raises(ValueError, match=r"one training and one leave-one-out score per demonstration \(>= 2\), "
                                         "got 2 and 1"):
        Calibration(np.array([4.0, 4.2]), np.array([3.1]))
    assert math.isclose(float(calibration.training_scores.sum()), 8.2)
