"""Synthesised line-drawing demonstrations: structure of every variant, precision, dynamics, rates."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from ripcli.core.demonstration import Demonstration
from ripcli.errors import InputError, SceneError
from ripcli.simulate.scenarios import (
    SCENARIOS,
    LineDrawingGeometry,
    line_drawing_checks,
    plan_line_drawing,
    random_scene,
    synthesise,
)

GEOMETRY = LineDrawingGeometry()
SEEDS = range(12)


def scene_of(demo: Demonstration) -> dict[str, np.ndarray]:
    return {name: track.initial for name, track in demo.fiducials.items()}


def checks_of(variant: str, seed: int, rate: float = 100.0):
    demo = synthesise(rng=np.random.default_rng(seed), variant=variant, rate=rate)
    return demo, line_drawing_checks(demo.positions, scene_of(demo))


def two_point_check(p: list[float], q: list[float]):
    """Checks of the straight segment p -> q against a cup at the origin."""
    scene = {"ink_cup": np.zeros(3), "paper": np.array([1.0, 1.0, 0.0])}
    return line_drawing_checks(np.array([p, q]), scene)


def test_the_catalogue_names_the_four_line_drawing_variants() -> None:
    assert SCENARIOS["line-drawing"] == ("correct", "skip-dip", "line-elsewhere", "reversed")
    assert {name: variants for name, variants in SCENARIOS.items() if name.startswith("loop-")} == dict.fromkeys(
        ("loop-2d-15", "loop-2d-30", "loop-3d-15", "loop-3d-30"), ("correct", "slow", "shrunk", "partial", "square"))
    assert {name for name in SCENARIOS if not name.startswith("loop-")} == {
        "line-drawing", "detour-2", "detour-3", "detour-4", "reach-2", "reach-3", "turned-3", "pour", "brush"}
    assert SCENARIOS["pour"] == ("correct", "no-tilt", "wrong-way", "wobble")
    assert SCENARIOS["brush"] == ("correct", "wrong-angle")


@pytest.mark.parametrize("seed", SEEDS)
def test_correct_demonstrations_dip_clear_the_wall_and_draw_the_line(seed: int) -> None:
    demo, check = checks_of("correct", seed)
    assert check.dipped and abs(check.dip_depth_error) < 2e-3
    assert not check.passes_through_wall
    assert check.min_wall_clearance > 0.005
    assert check.line_start_error < 2e-3 and check.line_end_error < 2e-3
    assert check.drew_on_paper
    assert check.events == ("dip", "line_start", "line_end")


@pytest.mark.parametrize("seed", SEEDS)
def test_skip_dip_never_enters_the_cup(seed: int) -> None:
    _, check = checks_of("skip-dip", seed)
    assert not check.dipped and check.dip_index is None and check.dip_depth_error == math.inf
    assert check.line_start_error < 2e-3 and check.line_end_error < 2e-3
    assert check.events == ("line_start", "line_end")
    assert not check.passes_through_wall


@pytest.mark.parametrize("seed", SEEDS)
def test_line_elsewhere_draws_far_from_the_intended_ends(seed: int) -> None:
    _, check = checks_of("line-elsewhere", seed)
    assert check.dipped and check.drew_on_paper
    offset = math.hypot(*GEOMETRY.elsewhere_offset)
    assert check.line_start_error == pytest.approx(offset, abs=0.005)
    assert check.line_end_error == pytest.approx(offset, abs=0.005)
    assert not check.passes_through_wall


@pytest.mark.parametrize("seed", SEEDS)
def test_reversed_draws_the_line_before_the_dip(seed: int) -> None:
    _, check = checks_of("reversed", seed)
    assert check.dipped and check.drew_on_paper
    assert check.line_start_error < 2e-3 and check.line_end_error < 2e-3
    assert check.events == ("line_start", "line_end", "dip")
    assert not check.passes_through_wall


@pytest.mark.parametrize("variant", SCENARIOS["line-drawing"])
def test_demonstrations_stay_in_the_workspace_and_above_the_table(variant: str) -> None:
    half = np.array(GEOMETRY.workspace) / 2
    for seed in range(6):
        demo = synthesise(rng=np.random.default_rng(seed), variant=variant, rate=100.0)
        assert np.all(np.abs(demo.positions[:, :2]) <= half[:2])
        assert demo.positions[:, 2].min() > -1e-3  # the nib only touches the paper
        assert demo.positions[:, 2].max() < GEOMETRY.workspace[2]


def test_scenes_are_placed_as_described() -> None:
    g = GEOMETRY
    half = np.array(g.workspace[:2]) / 2
    for seed in range(200):
        scene = random_scene(np.random.default_rng(seed))
        cup, paper, start = scene["ink_cup"], scene["paper"], scene["start"]
        assert cup[2] == 0.0 and paper[2] == 0.0
        assert np.all(np.abs(cup[:2]) <= half - g.cup_radius)
        gap = np.linalg.norm(np.maximum(np.abs(cup[:2] - paper[:2]) - np.array(g.paper_size) / 2, 0.0))
        assert gap - g.cup_radius >= g.placement_margin
        for elsewhere in (False, True):
            for end in g.line_ends(paper, elsewhere=elsewhere):
                assert np.all(np.abs(end[:2]) <= half - g.placement_margin + 1e-12)
        assert g.start_height[0] <= start[2] <= g.start_height[1]
        assert np.all(np.abs(start[:2]) <= half)


@pytest.mark.parametrize("variant", SCENARIOS["line-drawing"])
def test_same_seed_gives_the_same_demonstration(rng: np.random.Generator, variant: str) -> None:
    seed = int(rng.integers(2**32))
    first = synthesise(rng=np.random.default_rng(seed), variant=variant)
    again = synthesise(rng=np.random.default_rng(seed), variant=variant)
    np.testing.assert_array_equal(first.times, again.times)
    np.testing.assert_array_equal(first.positions, again.positions)
    for name in first.fiducials:
        np.testing.assert_array_equal(first.fiducials[name].positions, again.fiducials[name].positions)


def test_different_seeds_give_different_scenes_and_timing() -> None:
    demos = [synthesise(rng=np.random.default_rng(seed), rate=100.0) for seed in range(5)]
    for name in ("start", "ink_cup", "paper"):
        positions = np.array([demo.fiducials[name].initial for demo in demos])
        assert np.all(np.ptp(positions[:, :2], axis=0) > 0.02)  # centimetres apart
    assert len({demo.n_samples for demo in demos}) == 5


@pytest.mark.parametrize(("variant", "low", "high"), [
    ("correct", 5.0, 8.0), ("line-elsewhere", 5.0, 8.0), ("reversed", 5.0, 8.5),  # one more rise
    ("skip-dip", 3.0, 5.5),  # no cup visit: shorter
])
def test_durations_are_in_the_intended_range(variant: str, low: float, high: float) -> None:
    durations = [synthesise(rng=np.random.default_rng(seed), variant=variant, rate=100.0).duration
                 for seed in range(20)]
    assert low <= min(durations) and max(durations) <= high
    assert np.std(durations) > 0.2  # timing varies


def test_the_log_carries_stylus_dynamics() -> None:
    demo = synthesise(rng=np.random.default_rng(4), rate=1000.0)
    rng = np.random.default_rng(4)  # the same draws: scene, then plan (then the stylus noise)
    plan = plan_line_drawing(random_scene(rng), rng=rng)
    assert demo.n_samples == len(plan.times)
    lag = np.linalg.norm(demo.positions - plan.setpoints, axis=1)
    assert 1e-4 < lag.max() < 3e-3  # real tracking error, millimetres at most
    np.testing.assert_allclose(demo.positions[0], demo.fiducials["start"].initial, atol=1e-4)


def test_the_plan_is_smooth_and_starts_and_ends_at_rest() -> None:
    rng = np.random.default_rng(5)
    scene = random_scene(rng)
    plan = plan_line_drawing(scene, rng=rng)
    h = plan.times[1]
    velocity = np.diff(plan.setpoints, axis=0) / h
    acceleration = np.diff(velocity, axis=0) / h
    jerk = np.diff(acceleration, axis=0) / h
    assert np.abs(acceleration).max() < 10.0  # m/s^2: no jumps in velocity
    assert np.abs(jerk).max() < 300.0  # m/s^3 (measured 130): no jump in acceleration beyond 0.3 m/s^2
    np.testing.assert_array_equal(plan.setpoints[0], scene["start"])
    assert np.abs(velocity[:100]).max() == 0.0 and np.abs(velocity[-100:]).max() < 1e-12
    assert [name for name, _ in plan.events] == ["hover", "dip", "hover", "line_start", "line_end"]
    check = line_drawing_checks(plan.setpoints, scene)
    assert check.dipped and not check.passes_through_wall


def test_milestones_are_precise_and_the_line_middle_is_loose() -> None:
    g = GEOMETRY
    dip_offsets, end_errors, bows = [], [], []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        scene = random_scene(rng)
        plan = plan_line_drawing(scene, rng=rng)
        events = dict(plan.events)
        at = {name: plan.setpoints[int(round(events[name] * 1000))] for name in events}
        dip_offsets.append(at["dip"] - scene["ink_cup"] - [0.0, 0.0, g.dip_height])
        start, end = g.line_ends(scene["paper"])
        end_errors += [at["line_start"] - start, at["line_end"] - end]
        line = plan.setpoints[int(round(events["line_start"] * 1000)):int(round(events["line_end"] * 1000))]
        middle = line[np.argmin(np.abs(line[:, 0] - (start[0] + end[0]) / 2))]
        bows.append(middle[1] - start[1])
    dip_std = np.std(dip_offsets, axis=0)
    end_std = np.std(end_errors, axis=0)
    assert np.all(dip_std < 1e-3) and np.all(end_std[:2] < 1e-3)
    assert np.abs(np.array(end_errors)[:, 2]).max() < 1e-9  # the nib is on the paper
    assert 0.003 < np.std(bows) < 0.006
    assert np.std(bows) > 4 * end_std[1]  # only the ends are milestones


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_log_rates(rate: float) -> None:
    demo = synthesise(rng=np.random.default_rng(6), rate=rate)
    np.testing.assert_allclose(np.diff(demo.times), 1.0 / rate, rtol=1e-9)
    assert demo.times[0] == 0.0 and demo.start_ns == 0
    assert demo.positions.shape == (demo.n_samples, 3)
    assert dict(demo.metadata) == {"scenario": "line-drawing", "variant": "correct", "rate": rate,
                                   "source": "synth", "units": "m", "n_dims": 3}
    assert all(track.is_static for track in demo.fiducials.values())


def test_a_100_hz_log_polls_the_same_run_as_the_1_khz_log() -> None:
    fast = synthesise(rng=np.random.default_rng(7), rate=1000.0)
    slow = synthesise(rng=np.random.default_rng(7), rate=100.0)
    np.testing.assert_array_equal(slow.positions, fast.positions[::10])
    np.testing.assert_allclose(slow.times, fast.times[::10])


def test_a_given_scene_is_used_and_not_modified(rng: np.random.Generator) -> None:
    scene = {"start": np.array([0.1, -0.1, 0.12]), "ink_cup": np.array([-0.12, 0.05, 0.0]),
             "paper": np.array([0.05, 0.0, 0.0])}
    copies = {name: position.copy() for name, position in scene.items()}
    for position in scene.values():
        position.setflags(write=False)
    demo = synthesise(rng=rng, scene=scene, rate=100.0)
    for name, position in copies.items():
        np.testing.assert_array_equal(demo.fiducials[name].initial, position)
        np.testing.assert_array_equal(scene[name], position)
    check = line_drawing_checks(demo.positions, scene)
    assert check.dipped and check.line_start_error < 2e-3 and not check.passes_through_wall


def test_a_low_start_rises_before_crossing_to_the_cup() -> None:
    scene = {"start": np.array([0.1, -0.1, 0.02]), "ink_cup": np.array([-0.12, 0.05, 0.0]),
             "paper": np.array([0.05, 0.0, 0.0])}
    for variant in ("correct", "skip-dip"):
        demo = synthesise(rng=np.random.default_rng(9), scene=scene, variant=variant, rate=100.0)
        assert not line_drawing_checks(demo.positions, scene).passes_through_wall


def test_generation_is_fast() -> None:
    best = math.inf
    for seed in range(3):
        begin = time.process_time()  # CPU time: a loaded machine does not stretch it
        synthesise(rng=np.random.default_rng(seed), rate=1000.0)
        best = min(best, time.process_time() - begin)
    assert best < 0.05  # measured ~3 ms


# --- the checks themselves ----------------------------------------------------------------------

R, RIM = GEOMETRY.cup_radius, GEOMETRY.rim


def test_wall_crossings_are_found_between_samples() -> None:
    assert two_point_check([-0.1, 0.0, 0.03], [0.0, 0.0, 0.03]).passes_through_wall  # into the cup
    assert two_point_check([0.0, 0.0, 0.03], [0.0, 0.1, 0.05]).passes_through_wall  # out of it
    assert two_point_check([-0.1, 0.01, 0.03], [0.1, 0.01, 0.03]).passes_through_wall  # in and out
    assert not two_point_check([-0.1, 0.0, RIM + 0.001], [0.1, 0.0, RIM + 0.001]).passes_through_wall
    assert not two_point_check([-0.1, 0.05, 0.03], [0.1, 0.05, 0.03]).passes_through_wall  # beside it
    assert not two_point_check([0.0, 0.0, 0.05], [0.01, 0.0, 0.1]).passes_through_wall  # up the middle


def test_wall_clearance_is_the_distance_to_the_wall_or_its_rim() -> None:
    assert two_point_check([0.0, 0.0, 0.03], [0.01, 0.0, 0.03]).min_wall_clearance == pytest.approx(R - 0.01)
    above = two_point_check([R + 0.003, 0.0, RIM + 0.004], [0.2, 0.0, RIM + 0.004])
    assert above.min_wall_clearance == pytest.approx(0.005)


_height = st.floats(0.002, RIM - 0.002)
_angle = st.floats(0.0, 2 * math.pi)


def _at(radius: float, angle: float, height: float) -> list[float]:
    return [radius * math.cos(angle), radius * math.sin(angle), height]


@given(st.floats(R + 0.001, 0.15), _angle, _height, st.floats(0.0, R - 0.001), _angle, _height)
def test_a_segment_from_outside_to_inside_below_the_rim_crosses(r1, a1, z1, r2, a2, z2) -> None:
    assert two_point_check(_at(r1, a1, z1), _at(r2, a2, z2)).passes_through_wall


@given(st.floats(0.0, 0.15), _angle, st.floats(0.0, 0.15), _angle, st.floats(RIM + 1e-4, 0.19),
       st.floats(RIM + 1e-4, 0.19))
def test_a_segment_above_the_rim_never_crosses(r1, a1, r2, a2, z1, z2) -> None:
    assert not two_point_check(_at(r1, a1, z1), _at(r2, a2, z2)).passes_through_wall


@given(st.floats(0.0, R - 0.001), _angle, st.floats(0.0, R - 0.001), _angle, _height, _height)
def test_a_segment_inside_the_cup_never_crosses(r1, a1, r2, a2, z1, z2) -> None:
    assert not two_point_check(_at(r1, a1, z1), _at(r2, a2, z2)).passes_through_wall


_coordinate = st.floats(-0.1, 0.1)


@given(st.tuples(_coordinate, _coordinate, st.floats(-0.01, 0.1)),
       st.tuples(_coordinate, _coordinate, st.floats(-0.01, 0.1)))
def test_wall_crossing_agrees_with_dense_sampling(p: tuple, q: tuple) -> None:
    s = np.linspace(0.0, 1.0, 20_001)[:, None]
    points = np.array(p) + s * (np.array(q) - np.array(p))
    rho = np.linalg.norm(points[:, :2], axis=1)
    side = rho >= R
    heights = points[np.flatnonzero(side[1:] != side[:-1]), 2]
    assume(abs(rho.min() - R) > 1e-4)  # not tangent to the wall
    assume(np.all(np.abs(heights) > 1e-4) and np.all(np.abs(heights - RIM) > 1e-4))  # nor at its edges
    expected = bool(np.any((heights >= 0) & (heights <= RIM)))
    assert two_point_check(list(p), list(q)).passes_through_wall == expected


def test_a_path_that_never_reaches_cup_or_paper_reports_infinities() -> None:
    scene = {"ink_cup": np.zeros(3), "paper": np.array([0.15, 0.0, 0.0])}
    check = line_drawing_checks(np.array([[0.0, 0.1, 0.1], [0.1, 0.1, 0.1]]), scene)
    assert check.line_start_error == math.inf and check.line_end_error == math.inf
    assert not check.dipped and not check.drew_on_paper and check.events == ()


def test_bad_requests_are_rejected_with_the_remedy() -> None:
    rng = np.random.default_rng(10)
    with pytest.raises(InputError, match="scenario 'pouring' is unknown; known: line-drawing"):
        synthesise("pouring", rng=rng)
    with pytest.raises(InputError, match="variant 'sideways' is unknown"):
        synthesise(rng=rng, variant="sideways")
    with pytest.raises(InputError, match=r"log rate must be in \(0, 1000\] Hz"):
        synthesise(rng=rng, rate=2000.0)
    with pytest.raises(SceneError, match="scene has no fiducial 'paper'"):
        synthesise(rng=rng, scene={"start": np.zeros(3), "ink_cup": np.zeros(3)})
    with pytest.raises(SceneError, match="must be a finite 3-D position"):
        line_drawing_checks(np.zeros((2, 3)), {"ink_cup": np.zeros(2), "paper": np.zeros(3)})
    with pytest.raises(InputError, match=r"shape \(n >= 2, 3\)"):
        line_drawing_checks(np.zeros((5, 2)), {"ink_cup": np.zeros(3), "paper": np.zeros(3)})
