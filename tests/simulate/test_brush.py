"""The brush scenario (issue 30, goal 2): the brush is leant to 45 degrees about the turned canvas's own
y axis wherever along the canvas it touches (+-40 mm); the wrong variant leans it 30 degrees further."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ripcli.errors import InputError
from ripcli.simulate import brush, scenarios

SEEDS = (0, 7, 23)


def in_canvas_frame(demo):
    """The brush tip in the canvas's frame (n, 3) m and its rotation relative to the canvas (scipy)."""
    canvas = demo.fiducials["canvas"]
    r = Rotation.from_quat(canvas.orientations[0])
    return r.inv().apply(demo.positions - canvas.positions[0]), r.inv() * Rotation.from_quat(demo.orientations)


@pytest.fixture(scope="module")
def demos():
    return {(seed, variant): [brush.synthesise_brush(rng=np.random.default_rng([seed, k]), rate=100.0, variant=variant)
                              for k in range(6)] for seed in SEEDS for variant in ("correct", "wrong-angle")}


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(("variant", "lean"), [("correct", 45.0), ("wrong-angle", 75.0)])
def test_the_brush_leans_about_the_canvas_axis_while_it_touches(demos, seed, variant, lean):
    for demo in demos[seed, variant]:
        local, relative = in_canvas_frame(demo)
        touching = np.abs(local[:, 2] - brush.BrushGeometry().surface) < 0.003
        assert touching.sum() >= 20  # the stroke: >= 0.2 s on the canvas
        wanted = Rotation.from_rotvec([0.0, np.radians(lean), 0.0])
        angles = np.degrees((wanted.inv() * relative[touching]).magnitude())
        assert np.median(angles) < 4.0, angles


def test_the_touch_point_varies_along_the_canvas_by_tens_of_mm(demos):
    for seed in SEEDS:
        touch = []
        for demo in demos[seed, "correct"]:
            local, _ = in_canvas_frame(demo)
            first = int(np.flatnonzero(np.abs(local[:, 2] - brush.BrushGeometry().surface) < 0.001)[0])
            touch.append(local[first])
        touch = np.array(touch)
        assert np.all(np.abs(touch[:, 0]) <= 0.045) and np.ptp(touch[:, 0]) > 0.02  # loose along x
        assert np.ptp(touch[:, 1]) < 0.01  # on the stroke's line


def test_scenes_turn_the_canvas_and_one_seed_gives_one_demonstration():
    yaws = [Rotation.from_quat(brush.random_brush_scene(np.random.default_rng(k))[1]["canvas"]).as_rotvec()[2]
            for k in range(40)]
    assert np.ptp(yaws) > np.radians(300)
    a = scenarios.synthesise("brush", rng=np.random.default_rng(5), rate=100.0)
    b = scenarios.synthesise("brush", rng=np.random.default_rng(5), rate=100.0)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.orientations, b.orientations)
    assert a.metadata["scenario"] == "brush" and a.oriented


def test_an_unknown_variant_is_refused_with_the_known_ones():
    with pytest.raises(InputError, match=r"variant 'upside-down' is unknown for brush; known: correct, wrong-angle"):
        brush.synthesise_brush(rng=np.random.default_rng(0), variant="upside-down")
