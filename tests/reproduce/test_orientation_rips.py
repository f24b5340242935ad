"""Reproduction honours a RIP precise in the tool's orientation and loose in position (issue 30, goal 2):
at the RIP's moment the brush has the demonstrated angle to the canvas (within 5 degrees of the intended
45, scipy) in new scenes, and touches the canvas there."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.reproduce.behaviour import reproduce
from ripcli.simulate.brush import brush_target, contact_height, random_brush_scene, synthesise_brush
from tests.support.seed import SEED


@pytest.mark.parametrize("seed", (SEED, SEED + 1, SEED + 2))
def test_the_angle_at_the_rip_in_new_scenes_is_within_5_degrees(seed):
    rng = np.random.default_rng(seed)
    demos = [synthesise_brush(rng=rng, rate=100.0) for _ in range(6)]
    model = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(0)).model
    (r,) = [r for r, rip in enumerate(model.rips) if rip.by_orientation]
    for k in range(4):
        scene, orientations = random_brush_scene(np.random.default_rng([seed, 99, k]))
        path = reproduce(model, scene, orientations=orientations)
        t = np.array([path.rip_times[r]])
        held = Rotation.from_quat(path.orientation_at(t)[0])
        wanted = Rotation.from_quat(brush_target(scene, orientations))
        assert np.degrees((wanted.inv() * held).magnitude()) < 5.0
        assert abs(contact_height(path.spline(t), scene)[0]) < 0.003  # on the canvas, where along it is loose
