"""Obstacles as signed distances (ripcli.core.obstacles): closed forms, the stacked field against
the shapes one by one, and every rejection's message."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from ripcli.core.obstacles import Box, ObstacleField, Sphere, as_obstacles


def test_a_sphere_is_negative_inside_zero_on_and_positive_outside() -> None:
    ball = Sphere(np.array([1.0, 0.0, 0.0]), 0.5)
    points = np.array([[1.0, 0.0, 0.0], [1.5, 0.0, 0.0], [1.0, 2.0, 0.0]])
    np.testing.assert_allclose(ball.signed_distance(points), [-0.5, 0.0, 1.5])
    assert ball.signed_distance(np.array([1.0, 0.0, 0.5])).shape == (1,)  # one point is (d,)


def test_a_box_distance_is_euclidean_outside_and_to_the_nearest_face_inside() -> None:
    box = Box(np.array([0.0, 0.0]), np.array([2.0, 1.0]))
    points = np.array([[1.0, 0.5], [1.0, 0.9], [3.0, 0.5], [3.0, 2.0]])
    np.testing.assert_allclose(box.signed_distance(points), [-0.5, -0.1, 1.0, math.sqrt(2.0)])


def test_the_field_is_each_shape_in_order_spheres_then_boxes(rng: np.random.Generator) -> None:
    shapes = [Box(np.zeros(3), np.ones(3)), Sphere(np.array([2.0, 0.0, 0.0]), 0.3), Sphere(np.zeros(3), 0.0)]
    field = ObstacleField.of(shapes, 3)
    points = rng.uniform(-1.0, 3.0, (50, 3))
    assert len(field) == 3 and field.obstacles == (shapes[1], shapes[2], shapes[0])
    expected = np.column_stack([shape.signed_distance(points) for shape in field.obstacles])
    np.testing.assert_allclose(field.signed_distances(points), expected, atol=1e-15)
    assert ObstacleField.of([], 2).signed_distances(np.zeros((4, 2))).shape == (4, 0)


def test_labels_name_the_shape_and_where_it_is() -> None:
    assert Sphere(np.array([0.1, 0.2]), 0.05, name="cup").label == "cup (sphere at (0.1, 0.2), radius 0.05 m)"
    assert Box(np.zeros(2), np.ones(2)).label == "box (box from (0, 0) to (1, 1))"


def test_anything_shaped_like_an_obstacle_becomes_one_named_by_position() -> None:
    ball = Sphere(np.zeros(3), 1.0, name="ball")
    shapes = as_obstacles([ball, SimpleNamespace(centre=[0.0, 0.0], radius=0.1),
                           SimpleNamespace(min=[0.0, 0.0], max=[1.0, 1.0], name="wall")])
    assert shapes[0] is ball
    assert [type(s).__name__ for s in shapes] == ["Sphere", "Sphere", "Box"]
    assert [s.name for s in shapes] == ["ball", "obstacles[1]", "wall"]
    with pytest.raises(TypeError, match=r"obstacles\[0\] is neither a sphere nor a box: 3"):
        as_obstacles([3])


@pytest.mark.parametrize("make, message", [
    (lambda: Sphere(np.zeros(4), 1.0), r"a sphere's centre must be 2 or 3 finite numbers, got \[0.0, 0.0, 0.0, 0.0\]"),
    (lambda: Sphere(np.array([0.0, math.nan]), 1.0), "a sphere's centre must be 2 or 3 finite numbers"),
    (lambda: Sphere(np.zeros(3), -0.1), r"a sphere's radius must be finite and >= 0, got -0.1"),
    (lambda: Box(np.zeros(2), np.ones(3)), "a box's corners must both have 2 or 3 numbers"),
    (lambda: Box(np.ones(2), np.zeros(2)), r"min <= max on every axis, got min \[1.0, 1.0\] and max \[0.0, 0.0\]"),
])
def test_a_bad_shape_says_what_is_wrong(make, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make()


def test_points_and_fields_of_other_dimensions_are_refused() -> None:
    ball = Sphere(np.zeros(3), 1.0, name="ball")
    with pytest.raises(ValueError, match=r"points must have shape \(n, 3\) for a 3-D obstacle, got \(2, 2\)"):
        ball.signed_distance(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"ball \(sphere at \(0, 0, 0\), radius 1 m\) is 3-D but the scene is 2-D"):
        ObstacleField.of([ball], 2)
