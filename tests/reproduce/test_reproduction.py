"""Section 2.2: the reproduced path is likely, passes every RIP, is C1, avoids obstacles, and is cheap.

Models are built by hand (mixtures along known routes), so every expectation has a closed form: the
route the path must follow, the RIPs it must pass, where the GMR mean must fail.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.stats import multivariate_normal

from ripcli import reproduce as R
from ripcli.core.normalisation import FULL, TRANSLATE
from ripcli.core.obstacles import Box, ObstacleField, Sphere
from ripcli.errors import DataError, InputError, RipcliWarning, SceneError
from ripcli.gmm import GaussianMixture, log_density, regress
from ripcli.model import DISPLACEMENT, BehaviourModel, ModelRip, SegmentModel
from ripcli.simulate.stylus import tracking_error
from tests.support.hand_models import (
    BUMP,
    DURATION,
    NOISE,
    SCENE,
    arc,
    arc_model,
    bimodal_model,
    chain_mixture,
    join_mixtures,
    lift,
    model_of,
    rips_ab,
)

# RATCHET, not a specification: the implementation's own Nelder-Mead evaluation counts on the arc model
# (ARC_MODEL with the tail, SCENE) when they were last lowered; a change that makes reproduction slower
# fails here (allowed: +20 %). Lower them when the code gets cheaper; never raise them to pass.
RATCHET_EVALUATIONS = {"robust": 790, "literal": 8830}  # literal: as_written (the reading spends fewer)


@pytest.fixture(scope="module")
def arc_result() -> R.Reproduction:
    return R.reproduce(arc_model(), SCENE)


def world_route(result: R.Reproduction, route, segment: int = 0) -> np.ndarray:
    s = np.linspace(0.0, 1.0, 2001)
    return result.segments[segment].normalisation.invert(route(s))


def distance_to(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Least distance of each point to the densely sampled polyline's vertices, shape (n,)."""
    return np.linalg.norm(points[:, None, :] - polyline[None, :, :], axis=2).min(axis=1)


# --------------------------------------------------------------------------------------------------
# The density kernels against references
# --------------------------------------------------------------------------------------------------


def test_segment_density_matches_gmm_and_scipy(rng: np.random.Generator) -> None:
    mixture = chain_mixture(arc(), DURATION, 5, NOISE)
    density = R.SegmentDensity(mixture)
    points = np.column_stack([rng.uniform(0, DURATION, 50), rng.normal(0.5, 0.4, 50),
                              rng.normal(0, 0.05, (50, 2))])
    ours = density.log_density(points[:, 1:], points[:, 0])
    np.testing.assert_allclose(ours, log_density(points, mixture), rtol=1e-10, atol=1e-9)
    with np.errstate(divide="ignore"):  # far points underflow scipy's linear densities to 0
        reference = np.log(sum(w * multivariate_normal(m, c).pdf(points) for w, m, c in
                               zip(mixture.weights, mixture.means, mixture.covariances, strict=True)))
    finite = np.isfinite(reference)
    np.testing.assert_allclose(ours[finite], reference[finite], rtol=1e-8, atol=1e-8)


def brute_step_log_likelihood(mixture: GaussianMixture, x: np.ndarray, time: float, last: np.ndarray,
                              last_time: float, midpoints: int) -> float:
    fractions = np.arange(1, midpoints + 1) / (midpoints + 1)
    mids = np.column_stack([last_time + fractions * (time - last_time),
                            last + fractions[:, None] * (x - last)])
    point = log_density(np.concatenate([[time], x])[None], mixture)[0]
    return float(point + log_density(mids, mixture).mean())


@given(arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0)))
def test_step_cost_is_the_likelihood_of_the_point_and_its_midpoints(x: np.ndarray) -> None:
    mixture = chain_mixture(arc(), DURATION, 6, NOISE)
    density = R.SegmentDensity(mixture)
    last = np.array([0.4, 0.04, 0.001])
    cost = R.StepCost(density, 1.0, last, 0.9, 3)
    expected = brute_step_log_likelihood(mixture, x, 1.0, last, 0.9, 3)
    # far points underflow the shifted sum and take the exact fallback; both must agree
    assert cost.log_likelihood(x) == pytest.approx(expected, rel=1e-9, abs=1e-7)
    assert cost(x) == pytest.approx(-expected, rel=1e-9, abs=1e-7)
    assert cost.point_log_density(x) == pytest.approx(
        log_density(np.concatenate([[1.0], x])[None], mixture)[0], rel=1e-9, abs=1e-7)


def test_step_cost_batch_equals_single_calls(rng: np.random.Generator) -> None:
    density = R.SegmentDensity(chain_mixture(arc(), DURATION, 6, NOISE))
    cost = R.StepCost(density, 0.7, np.array([0.3, 0.04, 0.0]), 0.6, 3)
    X = np.vstack([rng.normal([0.35, 0.045, 0.0], 0.01, (5, 3)), [[50.0, 50.0, 50.0]]])
    np.testing.assert_allclose(cost.batch(X), [cost(x) for x in X], rtol=1e-12)


@pytest.mark.parametrize("case", range(40))
def test_our_nelder_mead_is_scipys_move_for_move(case: int) -> None:
    """The robust search's kernel (R.nelder_mead) against scipy.optimize.minimize on real step costs:
    the same point, cost and evaluation count, whether it stops on the initial simplex or runs on."""
    from scipy.optimize import minimize

    rng = np.random.default_rng([20261217, case])
    density = R.SegmentDensity(bimodal_model().segments[0].mixture)
    time = float(rng.uniform(0.1, 1.9))
    last = np.array([time / DURATION - 0.02, rng.normal(0.0, 0.03), rng.normal(0.0, 0.003)])
    cost = R.StepCost(density, time, last, time - 0.02, 3)
    factor = density.conditional_cholesky[int(rng.integers(density.n_components))]
    x0 = last + rng.normal(0.0, 0.01, 3)
    scale = [0.1, 1.0, 5.0][case % 3]  # the default simplex, and larger ones that make it search
    xatol, fatol = [(0.1, 1e-2), (1e-4, 1e-6)][case % 2]
    simplex = np.vstack([np.zeros(3), scale * np.eye(3)])
    options = {"xatol": xatol, "fatol": fatol, "maxiter": 100, "maxfev": 200, "initial_simplex": simplex}
    expected = minimize(lambda w: cost(x0 + factor @ w), np.zeros(3), method="Nelder-Mead", options=options)
    values = [cost(x0 + factor @ w) for w in simplex]
    found = R.nelder_mead(lambda w: cost(x0 + factor @ w), simplex, xatol=xatol, fatol=fatol, maxiter=100,
                          maxfev=200, values=values)
    np.testing.assert_array_equal(found.x, expected.x)
    assert (found.fun, found.nfev, found.nit, found.success) == \
        (expected.fun, expected.nfev, expected.nit, expected.success)


def test_our_nelder_mead_finds_scipys_minimum_of_rosenbrock() -> None:
    from scipy.optimize import minimize, rosen

    simplex = np.array([[-1.2, 1.0], [-1.1, 1.0], [-1.2, 1.1]])
    options = {"xatol": 1e-10, "fatol": 1e-12, "maxiter": 2000, "maxfev": 4000, "initial_simplex": simplex}
    expected = minimize(rosen, simplex[0], method="Nelder-Mead", options=options)
    found = R.nelder_mead(rosen, simplex, xatol=1e-10, fatol=1e-12, maxiter=2000, maxfev=4000)
    np.testing.assert_array_equal(found.x, expected.x)
    np.testing.assert_allclose(found.x, [1.0, 1.0], atol=1e-8)
    assert found.nfev == expected.nfev and found.success
    capped = R.nelder_mead(rosen, simplex, xatol=1e-10, fatol=1e-12, maxiter=2000, maxfev=30)
    assert capped.nfev == 30 and not capped.success and "evaluations" in capped.message


def test_component_optima_are_the_single_component_optima() -> None:
    """Seeds: with one component the weighted quadratic's minimiser is the exact optimum of the cost."""
    mixture = chain_mixture(arc(), DURATION, 1, NOISE)
    density = R.SegmentDensity(mixture)
    cost = R.StepCost(density, 1.2, np.array([0.5, 0.01, 0.0]), 1.0, 3)
    optimum = cost.component_optima[0]
    for direction in np.eye(3):
        for step in (1e-4, -1e-4):
            assert cost(optimum + step * direction) > cost(optimum)


# --------------------------------------------------------------------------------------------------
# Threshold
# --------------------------------------------------------------------------------------------------


def test_robust_threshold_is_the_mixture_mass_quantile(rng: np.random.Generator) -> None:
    """Well-separated components: the computed level leaves 1 % of the model's own draws below it."""
    mixture = GaussianMixture(np.array([0.3, 0.7]), np.array([[0.0, 0.0, 0.0, 0.0], [5.0, 3.0, 0.0, 0.0]]),
                              np.array([np.diag([0.1, 0.01, 0.02, 0.03]), np.diag([0.2, 0.05, 0.01, 0.01])]))
    density = R.SegmentDensity(mixture)
    level = R.log_threshold(density, R.ReproductionConfig())
    draws = np.vstack([rng.multivariate_normal(m, c, size=int(200_000 * w))
                       for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True)])
    below = np.mean(log_density(draws, mixture) < level)
    assert below == pytest.approx(0.01, abs=0.0015)


def test_robust_threshold_is_unit_free_and_literal_is_absolute() -> None:
    mixture = chain_mixture(arc(), DURATION, 6, NOISE)
    scale = np.array([1000.0, 1.0, 1000.0, 1000.0])  # time in ms, lateral in mm
    scaled = GaussianMixture(mixture.weights, mixture.means * scale,
                             mixture.covariances * np.outer(scale, scale))
    robust = R.ReproductionConfig()
    shift = (R.log_threshold(R.SegmentDensity(scaled), robust)
             - R.log_threshold(R.SegmentDensity(mixture), robust))
    assert shift == pytest.approx(-np.log(scale).sum(), abs=1e-6)  # exactly the density's change of units
    literal = R.ReproductionConfig(variant="literal", as_written=True)
    assert R.log_threshold(R.SegmentDensity(scaled), literal) == pytest.approx(math.log(1e-16))
    # the literal reading's L is the robust level, as unit-free
    reading = R.ReproductionConfig(variant="literal")
    assert R.log_threshold(R.SegmentDensity(scaled), reading) == pytest.approx(
        R.log_threshold(R.SegmentDensity(scaled), robust))


def test_robust_skips_times_the_model_does_not_support_and_literal_does_not() -> None:
    """Components with a 0.4 s gap in time: p(x, T) mid-gap is < e^-10 of the peak; 1e-16 still accepts it."""
    first = chain_mixture(lambda s: arc()(0.4 * s), 0.8, 4, NOISE)
    second = chain_mixture(lambda s: arc()(0.6 + 0.4 * s), 0.8, 4, NOISE)
    shifted = GaussianMixture(second.weights, second.means + [1.2, 0, 0, 0], second.covariances)
    model = model_of(SegmentModel(0, 1, FULL, DURATION, 0.1, join_mixtures(first, shifted)))
    robust = R.reproduce(model, SCENE).segments[0]
    literal = R.reproduce(model, SCENE, config=R.ReproductionConfig(variant="literal", as_written=True)).segments[0]
    skipped = robust.grid[~robust.accepted]
    assert len(skipped) >= 6 and skipped.min() > 0.8 and skipped.max() < 1.2
    assert literal.accepted.all()
    mid_gap = np.abs(literal.grid - 1.0) < 0.05
    assert literal.log_densities[mid_gap].max() < literal.log_densities.max() - 10


# --------------------------------------------------------------------------------------------------
# The path: RIPs, continuity, route, determinism, cost
# --------------------------------------------------------------------------------------------------


def test_path_passes_through_every_rip_exactly(arc_result: R.Reproduction) -> None:
    np.testing.assert_allclose(arc_result.rip_positions, [SCENE["a"], SCENE["b"]], atol=0)
    np.testing.assert_allclose(arc_result.rip_times, [0.0, DURATION])
    np.testing.assert_allclose(arc_result.spline(arc_result.rip_times), arc_result.rip_positions, atol=1e-12)


def test_path_is_c1_everywhere_and_starts_and_ends_at_rest(arc_result: R.Reproduction) -> None:
    spline = arc_result.spline
    x, c = spline.x, spline.c  # p(t) = sum_k c[k, i] (t - x[i])^(3 - k)
    h = np.diff(x)[:, None]
    end_of_piece = c[0] * h**3 + c[1] * h**2 + c[2] * h + c[3]
    slope_at_end = 3 * c[0] * h**2 + 2 * c[1] * h + c[2]
    np.testing.assert_allclose(end_of_piece[:-1], c[3, 1:], atol=1e-12)   # position continuous
    np.testing.assert_allclose(slope_at_end[:-1], c[2, 1:], atol=1e-9)    # velocity continuous
    join = np.searchsorted(x, DURATION)
    assert x[join] == DURATION  # the RIP between the two segments is a breakpoint
    np.testing.assert_allclose(spline(0.0, 1), 0.0, atol=1e-12)
    np.testing.assert_allclose(spline(arc_result.duration, 1), 0.0, atol=1e-12)


def test_path_follows_the_demonstrated_route(arc_result: R.Reproduction) -> None:
    _, samples = arc_result.sample(200.0)
    first = samples[: int(DURATION * 200)]
    assert distance_to(first, world_route(arc_result, arc())).max() < 2 * NOISE
    segment = arc_result.segments[0]
    # every optimised time is accepted (section 2.2.2 step 3 skips none), the pins are the segment's ends
    assert segment.n_skipped == 0 and segment.pinned[0] and segment.pinned[-1]
    assert segment.n_accepted == len(segment.grid) - np.count_nonzero(segment.pinned)
    assert segment.converged.all()


def test_translate_tail_is_anchored_at_its_start_rip(arc_result: R.Reproduction) -> None:
    tail = arc_result.segments[1]
    np.testing.assert_allclose(tail.normalisation.origin, SCENE["b"])
    np.testing.assert_allclose(tail.normalisation.rotation, np.eye(3))
    np.testing.assert_allclose(arc_result.positions[-1], SCENE["b"] + [0, 0, 0.05], atol=2 * NOISE)


def test_ratchet_evaluation_counts_stay_within_their_budget() -> None:
    for variant, pinned in RATCHET_EVALUATIONS.items():
        result = R.reproduce(arc_model(), SCENE, config=R.ReproductionConfig(variant=variant, as_written=True))
        assert result.total_evaluations <= pinned * 1.2, (variant, result.total_evaluations)


def test_same_inputs_same_bits() -> None:
    first = R.reproduce(arc_model(), SCENE)
    second = R.reproduce(arc_model(), {name: value.copy() for name, value in SCENE.items()})
    assert first.positions.tobytes() == second.positions.tobytes()
    assert first.spline.c.tobytes() == second.spline.c.tobytes()


def test_literal_variant_seeds_from_the_previous_point() -> None:
    # blend=0: the comparison is about seeding; the robust variant's end blend is tested on its own
    robust = R.reproduce(arc_model(tail=False), SCENE, config=R.ReproductionConfig(blend=0.0)).segments[0]
    literal = R.reproduce(arc_model(tail=False), SCENE,
                          config=R.ReproductionConfig(variant="literal", as_written=True)).segments[0]
    assert literal.log_threshold == pytest.approx(math.log(1e-16))
    # from the previous point with a 5 % simplex every step is a real search; the robust seed is the optimum
    assert literal.n_evaluations[1:-1].min() > robust.n_evaluations[1:-1].max()
    np.testing.assert_allclose(literal.knots, robust.knots, atol=5e-4)


def test_the_path_keeps_to_one_route_where_the_gmr_mean_takes_the_empty_middle() -> None:
    model = bimodal_model()
    result = R.reproduce(model, SCENE)
    mean = R.gmr_path(model, SCENE)
    segment = result.segments[0]
    lateral = segment.normalised[segment.accepted, 1]
    times = segment.grid[segment.accepted]
    middle = (times > 0.2 * DURATION) & (times < 0.8 * DURATION)
    assert np.all(np.sign(lateral[middle]) == np.sign(lateral[middle][0]))  # one route throughout
    assert np.abs(lateral[middle]).min() > 0.5 * BUMP
    assert np.abs(mean.segments[0].normalised[1:-1, 1]).max() < 0.2 * BUMP  # GMR: the empty middle

    def min_log_density_along(path: R.Reproduction) -> float:
        times, samples = path.sample(100.0)
        inside = times < DURATION
        normalised = path.segments[0].normalisation.apply(samples[inside])
        rows = np.column_stack([times[inside], normalised])
        return float(log_density(rows, model.segments[0].mixture).min())

    assert min_log_density_along(result) > min_log_density_along(mean) + math.log(1e6)


def test_gmr_path_is_the_regression_mean_through_the_rips() -> None:
    model = arc_model(tail=False)
    mean = R.gmr_path(model, SCENE)
    segment = mean.segments[0]
    expected, _ = regress(model.segments[0].mixture, segment.grid)
    np.testing.assert_allclose(segment.normalised[1:-1], expected[1:-1], atol=1e-12)
    np.testing.assert_allclose(mean.spline(mean.rip_times), mean.rip_positions, atol=1e-12)
    assert mean.variant == R.GMR and mean.total_evaluations == 0


# --------------------------------------------------------------------------------------------------
# Extra cost terms
# --------------------------------------------------------------------------------------------------


def test_an_obstacle_on_the_route_is_avoided_with_clearance() -> None:
    plain = R.reproduce(arc_model(), SCENE)
    on_route = plain.segments[0].normalisation.invert(arc()(np.array([0.5])))[0]
    ball = Sphere(on_route, 0.015, name="obstacles[0]")
    config = R.ReproductionConfig(clearance=0.01)
    result = R.reproduce(arc_model(), SCENE, obstacles=[ball], config=config)
    _, samples = result.sample(1000.0)
    assert ball.signed_distance(samples).min() > 0.5 * config.clearance
    assert result.min_clearance == pytest.approx(ball.signed_distance(samples).min(), abs=1e-3)
    assert plain.min_clearance is None and ball.signed_distance(plain.sample(1000.0)[1]).min() < 0
    np.testing.assert_allclose(result.spline(result.rip_times), result.rip_positions, atol=1e-12)
    assert result.segments[0].constrained.any()


def test_a_box_on_the_route_is_avoided_too() -> None:
    plain = R.reproduce(arc_model(tail=False), SCENE)
    centre = plain.segments[0].normalisation.invert(arc()(np.array([0.5])))[0]
    box = Box(centre - 0.01, centre + 0.01, name="obstacles[0]")
    result = R.reproduce(arc_model(tail=False), SCENE, obstacles=[box])
    assert box.signed_distance(result.sample(1000.0)[1]).min() > 0.005


def test_the_clearance_check_refuses_a_spline_that_enters_an_obstacle() -> None:
    """_min_clearance on a straight spline through a ball of radius 1 cm: the depth (1 cm at the centre,
    sampled at 1 kHz) and the time are in the error; a ball beside the line gives its clearance."""
    times = np.linspace(0.0, 1.0, 11)
    line = np.column_stack([times * 0.2, np.zeros(11), np.zeros(11)])  # 0.2 m/s along x
    spline = R.fit_spline(times, line)
    on_line = ObstacleField.of([Sphere(np.array([0.1, 0.0, 0.0]), 0.01, name="obstacles[3]")], 3)
    with pytest.raises(DataError, match=r"enters obstacles\[3\] \(sphere at \(0.1, 0, 0\), radius 0.01 m\) "
                                        r"10 mm deep at t = 0.500 s; nothing written"):
        R.min_clearance(spline, 1.0, on_line)
    beside = ObstacleField.of([Sphere(np.array([0.1, 0.05, 0.0]), 0.01, name="obstacles[0]")], 3)
    assert R.min_clearance(spline, 1.0, beside) == pytest.approx(0.04, abs=1e-9)


def test_a_wall_across_the_route_is_refused() -> None:
    wall = Box(np.array([0.14, -10.0, -10.0]), np.array([0.16, 10.0, 10.0]), name="obstacles[0]")
    with pytest.raises(DataError, match=r"the path enters obstacles\[0\] \(box from .*\) [0-9.]+ mm deep"):
        R.reproduce(arc_model(), SCENE, obstacles=[wall])


def test_an_obstacle_that_swallows_a_rip_is_a_clear_error() -> None:
    ball = Sphere(SCENE["b"] + [0.005, 0.0, 0.0], 0.02, name="obstacles[1]")
    with pytest.raises(DataError, match=r"obstacles\[1\].*contains RIP 1 \(b\)"):
        R.reproduce(arc_model(), SCENE, obstacles=[ball])


def corner(s: np.ndarray) -> np.ndarray:
    """A normalised route with a right-angle corner: out 0.1 m sideways, then along to the end."""
    leg = np.minimum(s / 0.3, 1.0)
    along = np.clip((s - 0.3) / 0.7, 0.0, 1.0)
    return np.column_stack([along, 0.1 * leg, np.zeros_like(s)])


def max_curvature(result: R.Reproduction, low: float, high: float) -> float:
    t = np.linspace(low, high, 4000)
    v, a = result.spline(t, 1), result.spline(t, 2)
    speed = np.linalg.norm(v, axis=1)
    return float((np.linalg.norm(np.cross(v, a), axis=1) / np.maximum(speed, 1e-9) ** 3).max())


def test_min_radius_reduces_the_max_curvature() -> None:
    model = model_of(SegmentModel(0, 1, FULL, DURATION, 0.1, chain_mixture(corner, DURATION, 10, NOISE)))
    # the same light filter on both, so the difference is the min-radius term's own
    sharp = R.reproduce(model, SCENE, config=R.ReproductionConfig(smoothing=0.02))
    round_ = R.reproduce(model, SCENE, config=R.ReproductionConfig(smoothing=0.02, min_radius=0.05))
    window = (0.15 * DURATION, 0.75 * DURATION)  # around the corner (t = 0.6 s), away from the pinned ends
    assert max_curvature(round_, *window) < 0.5 * max_curvature(sharp, *window)
    np.testing.assert_allclose(round_.spline(round_.rip_times), round_.rip_positions, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Scene checks and configuration
# --------------------------------------------------------------------------------------------------


def test_missing_fiducials_are_named() -> None:
    with pytest.raises(SceneError, match=r"scene.json: missing fiducial\(s\) a, b"):
        R.check_scene_fiducials(arc_model(), {"c": np.zeros(3)}, source="scene.json", warn=False)
    with pytest.raises(SceneError, match=r"missing fiducial\(s\) b"):
        R.reproduce(arc_model(), {"a": np.zeros(3)})


def test_unknown_fiducials_warn_and_are_ignored() -> None:
    with pytest.warns(RipcliWarning, match="ignoring fiducial.*lamp"):
        checked = R.check_scene_fiducials(arc_model(), {**SCENE, "lamp": np.ones(3)}, source="s.json")
    assert sorted(checked) == ["a", "b"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        R.reproduce(arc_model(tail=False), {**SCENE, "lamp": np.ones(3)})


@pytest.mark.parametrize(("value", "message"), [
    (np.zeros(2), "fiducial 'a' has 2 coordinate"), (np.array([0.0, np.nan, 0.0]), "non-finite")])
def test_bad_fiducial_values_are_scene_errors(value: np.ndarray, message: str) -> None:
    with pytest.raises(SceneError, match=message):
        R.reproduce(arc_model(), {**SCENE, "a": value})


def test_coincident_rips_of_a_full_segment_are_an_error() -> None:
    with pytest.raises(DataError, match="RIPs 0 and 1 coincide"):
        R.reproduce(arc_model(), {"a": SCENE["a"], "b": SCENE["a"].copy()})


@pytest.mark.parametrize("bad", [{"variant": "fast"}, {"points": 1}, {"min_radius": -1.0},
                                 {"threshold_quantile": 1.5}, {"clearance": 0.0}])
def test_bad_configuration_is_an_input_error(bad: dict) -> None:
    with pytest.raises(InputError):
        R.ReproductionConfig(**bad)


# --------------------------------------------------------------------------------------------------
# Filter, obstacles, execution
# --------------------------------------------------------------------------------------------------


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.01, 0.5))
def test_low_pass_leaves_straight_lines_alone(slope: float, offset: float, width: float) -> None:
    times = np.sort(np.concatenate([np.linspace(0.0, 1.0, 30), [0.111, 0.5001]]))
    line = np.column_stack([offset + slope * times, 2 * offset - slope * times])
    np.testing.assert_allclose(R.low_pass(times, line, np.zeros(len(times), bool), width), line, atol=1e-9)


def test_low_pass_smooths_noise_and_keeps_pins(rng: np.random.Generator) -> None:
    times = np.linspace(0.0, 1.0, 100)
    noisy = np.column_stack([np.sin(times), np.cos(times)]) + rng.normal(0, 0.01, (100, 2))
    fixed = np.zeros(100, bool)
    fixed[[0, -1]] = True
    smoothed = R.low_pass(times, noisy, fixed, 0.02)
    np.testing.assert_array_equal(smoothed[fixed], noisy[fixed])
    assert np.abs(np.diff(smoothed, 2, axis=0)).mean() < 0.3 * np.abs(np.diff(noisy, 2, axis=0)).mean()


def test_low_pass_runs_continuously_into_its_pins() -> None:
    """A fast segment (0.2 s, a full period of a 10 cm sine) under the default 0.05 s kernel: the knot
    next to a pin is no further from it than the path's own largest step (one width everywhere put it
    at the fit of a window half the segment long: a step of several cm)."""
    times = np.linspace(0.0, 0.2, 100)
    path = np.column_stack([0.1 * np.sin(2 * np.pi * times / 0.2), 25.0 * times**2])
    fixed = np.zeros(100, bool)
    fixed[[0, -1]] = True
    smoothed = R.low_pass(times, path, fixed, 0.05)
    largest_step = np.linalg.norm(np.diff(path, axis=0), axis=1).max()
    assert np.linalg.norm(smoothed[1] - smoothed[0]) <= largest_step
    assert np.linalg.norm(smoothed[-1] - smoothed[-2]) <= largest_step
    assert np.linalg.norm(np.diff(smoothed, axis=0), axis=1).max() <= 1.5 * largest_step


def weighted_line_fit(times: np.ndarray, values: np.ndarray, i: int, width: float) -> np.ndarray:
    """The reference: the least-squares line with Gaussian weights around t_i, by numpy's lstsq."""
    root = np.sqrt(np.exp(-0.5 * ((times - times[i]) / width) ** 2))
    design = np.column_stack([np.ones_like(times), times - times[i]]) * root[:, None]
    coefficients = np.linalg.lstsq(design, values * root[:, None], rcond=None)[0]
    return coefficients[0]


@settings(max_examples=60, deadline=None)
@given(st.integers(5, 60), st.floats(1.0, 8.0), st.integers(0, 2**32 - 1))
def test_low_pass_is_the_weighted_line_fit_with_the_width_narrowed_at_pins(n: int, width_steps: float,
                                                                           seed: int) -> None:
    rng = np.random.default_rng(seed)
    step = 0.01
    times = np.arange(n) * step + rng.uniform(-0.2, 0.2, n) * step
    values = rng.normal(size=(n, 2))
    fixed = rng.random(n) < 0.15
    width = width_steps * step
    smoothed = R.low_pass(times, values, fixed, width)
    for i in range(n):
        if fixed[i]:
            np.testing.assert_array_equal(smoothed[i], values[i])
            continue
        narrowed = min([width] + [abs(times[i] - times[f]) for f in np.flatnonzero(fixed)])
        np.testing.assert_allclose(smoothed[i], weighted_line_fit(times, values, i, narrowed), atol=1e-9)


def test_low_pass_in_blocks_is_the_whole_fit() -> None:
    """Over three blocks of rows (1,300 knots) the banded fit is the reference's at every knot."""
    times = np.linspace(0.0, 2.6, 1300)
    noise = np.random.default_rng(3).normal(0, 0.01, (1300, 2))
    values = np.column_stack([np.sin(5 * times), np.cos(3 * times)]) + noise
    fixed = np.zeros(1300, bool)
    fixed[[0, 640, -1]] = True
    smoothed = R.low_pass(times, values, fixed, 0.02)
    for i in (1, 100, 511, 512, 513, 639, 641, 1023, 1024, 1298):
        narrowed = min(0.02, *(abs(times[i] - times[f]) for f in np.flatnonzero(fixed)))
        np.testing.assert_allclose(smoothed[i], weighted_line_fit(times, values, i, narrowed), atol=1e-9)


def test_low_pass_keeps_isolated_knots() -> None:
    times = np.array([0.0, 0.01, 5.0, 9.99, 10.0])
    values = np.arange(10.0).reshape(5, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = R.low_pass(times, values, np.zeros(5, bool), 0.001)
    np.testing.assert_allclose(out[2], values[2])


def brute_box_distance(point: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    outside = np.linalg.norm(point - np.clip(point, low, high))
    if outside > 0:
        return float(outside)
    return -float(min(np.min(point - low), np.min(high - point)))


@given(arrays(np.float64, (3,), elements=st.floats(-1.0, 1.0)))
def test_signed_distances_match_brute_force(point: np.ndarray) -> None:
    box = Box(np.array([-0.2, -0.1, 0.0]), np.array([0.3, 0.1, 0.4]))
    ball = Sphere(np.array([0.1, 0.2, -0.1]), 0.25)
    expected_box = brute_box_distance(point, box.min, box.max)
    assert box.signed_distance(point)[0] == pytest.approx(expected_box, abs=1e-12)
    expected_ball = np.linalg.norm(point - ball.centre) - 0.25
    assert ball.signed_distance(point)[0] == pytest.approx(expected_ball, abs=1e-12)
    field = ObstacleField.of([box, ball], 3)
    np.testing.assert_allclose(field.signed_distances(point[None])[0],
                               [ball.signed_distance(point)[0], box.signed_distance(point)[0]], atol=1e-12)


def test_execution_starts_at_rest_and_tracks_closely(arc_result: R.Reproduction) -> None:
    run = R.execute(arc_result, rng=np.random.default_rng(0))
    np.testing.assert_allclose(run.true_positions[0], arc_result.positions[0])
    np.testing.assert_allclose(run.velocities[0], 0.0)
    assert run.times[-1] == pytest.approx(arc_result.duration, abs=1e-3)
    error = tracking_error(run)
    assert error.rms < 0.002 and error.max < 0.005


# --------------------------------------------------------------------------------------------------
# End to end: synthesised demonstrations -> characterise -> reproduce in a new scene -> execute
# --------------------------------------------------------------------------------------------------

LINE_TOLERANCE = 0.005  # m: RIP spread (~1 mm) + the stylus's lag on a slow line (~1 mm) + margin
NEW_SCENES = (2024, 2025, 2026)  # no demonstration used these seeds


@pytest.fixture(scope="module")
def line_model() -> BehaviourModel:
    from ripcli import characterise as pipeline
    from ripcli.simulate import scenarios

    demos = [scenarios.synthesise(rng=np.random.default_rng(100 + i), rate=100.0) for i in range(4)]
    return pipeline.characterise(demos, rng=np.random.default_rng(1)).model


def cup_wall(cup: np.ndarray, radius: float = 0.004) -> list[Sphere]:
    """The cup's wall below the rim as overlapping balls (1.5 radii apart), for the obstacle term."""
    from ripcli.simulate.scenarios import LineDrawingGeometry

    g = LineDrawingGeometry()
    count = int(np.ceil(2 * np.pi * g.cup_radius / (1.5 * radius)))
    around = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return [Sphere(cup + [g.cup_radius * np.cos(a), g.cup_radius * np.sin(a), h], radius, name="cup wall")
            for h in np.arange(radius, g.rim + 1e-9, 1.5 * radius) for a in around]


@pytest.mark.parametrize("seed", NEW_SCENES)
def test_line_drawing_is_reproduced_and_executed_in_a_new_scene(line_model: BehaviourModel,
                                                                 seed: int) -> None:
    from ripcli.simulate import scenarios

    scene = scenarios.random_scene(np.random.default_rng(seed))
    result = R.reproduce(line_model, scene)
    run = R.execute(result, rng=np.random.default_rng(seed))
    check = scenarios.line_drawing_checks(run.positions, scene)
    assert check.dipped and abs(check.dip_depth_error) < 0.003
    assert not check.passes_through_wall and check.min_wall_clearance > 0.003  # over the lip, no obstacles given
    assert check.drew_on_paper
    assert check.line_start_error <= LINE_TOLERANCE and check.line_end_error <= LINE_TOLERANCE
    assert check.events == ("dip", "line_start", "line_end")
    assert tracking_error(run).max < 0.0007  # issue 15: no worse than before the compact mixtures
    assert all(segment.n_skipped == 0 for segment in result.segments)


@pytest.mark.parametrize("seed", NEW_SCENES)
def test_with_the_cup_wall_as_obstacles_the_executed_path_never_crosses_it(line_model: BehaviourModel,
                                                                           seed: int) -> None:
    """The obstacle term on top: with the wall given as obstacles the path keeps a clearance margin."""
    from ripcli.simulate import scenarios

    scene = scenarios.random_scene(np.random.default_rng(seed))
    result = R.reproduce(line_model, scene, obstacles=cup_wall(scene["ink_cup"]))
    assert result.min_clearance > 0.005
    run = R.execute(result, rng=np.random.default_rng(seed))
    check = scenarios.line_drawing_checks(run.positions, scene)
    assert not check.passes_through_wall and check.min_wall_clearance > 0.005
    assert check.dipped and check.events == ("dip", "line_start", "line_end")
    assert check.line_start_error <= LINE_TOLERANCE and check.line_end_error <= LINE_TOLERANCE
    # the re-timing into pauses and the join smoothing run with obstacles too (2.2 mm without them)
    assert tracking_error(run).max < 0.0007


def test_core_modules_import_no_click_or_rich() -> None:
    import subprocess
    import sys

    code = ("import sys, ripcli.reproduce, ripcli.core.obstacles\n"
            "print(','.join(m for m in ('click', 'rich') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == ""


def test_an_obstacle_of_the_wrong_dimension_is_a_scene_error() -> None:
    with pytest.raises(SceneError, match="obstacles\\[0\\].*2-D but the scene is 3-D"):
        R.reproduce(arc_model(), SCENE, obstacles=[Sphere(np.zeros(2), 0.1, name="obstacles[0]")])


def test_blend_brings_the_path_onto_its_rips_without_a_jump() -> None:
    grid = np.linspace(0.0, 1.0, 11)
    normalised = np.column_stack([np.linspace(0.0, 0.8, 11), np.zeros(11)])  # falls short of x = 1
    normalised[-1] = [1.0, 0.0]
    accepted = np.ones(11, dtype=bool)
    pinned = np.zeros(11, dtype=bool)
    pinned[[0, -1]] = True
    before = normalised.copy()
    R.blend_to_pins(grid, normalised, accepted, pinned, 0.3)
    np.testing.assert_array_equal(normalised[:7], before[:7])  # the start already leads from its pin
    steps, unblended = np.diff(normalised[:, 0]), np.diff(before[:, 0])
    assert np.all(steps > 0)                                       # still monotone
    assert steps.max() < 0.7 * unblended.max()                     # the 0.28 jump onto the pin is spread out
    assert np.abs(np.diff(steps)).max() < 0.5 * np.abs(np.diff(unblended)).max()  # speed changes gradually


def test_the_blend_is_not_steered_by_a_hand_over_in_the_last_step() -> None:
    """The free path rests 0.05 beyond the end RIP and its last point, where the components hand over,
    is already at the RIP: the bend must not extrapolate that one step's speed (-1 per s) into a gap
    that pushes the whole end of the path further away (to 1.10: a 5 mm step at the RIP on a 10 cm
    chord)."""
    grid = np.linspace(0.0, 1.0, 21)
    normalised = np.column_stack([np.full(21, 1.05), np.zeros(21)])
    normalised[0] = [0.0, 0.0]
    normalised[-2:] = [[1.0, 0.0], [1.0, 0.0]]
    accepted = np.ones(21, dtype=bool)
    pinned = np.zeros(21, dtype=bool)
    pinned[[0, -1]] = True
    before = normalised.copy()
    R.blend_to_pins(grid, normalised, accepted, (pinned & (grid > 0.5)), 0.3)
    assert np.abs(normalised[1:-1, 0] - 1.0).max() <= np.abs(before[1:-1, 0] - 1.0).max() + 1e-12


@settings(max_examples=60, deadline=None)
@given(st.floats(0.1, 10.0), st.floats(0.01, 0.5), st.booleans(), st.booleans())
def test_pause_time_warp_is_the_integral_of_its_speed_profile(duration: float, ease: float, rest_start: bool,
                                                            rest_end: bool) -> None:
    """phi' ramps along a smoothstep from e (0 at a pause, 1 in motion) to a constant c over the
    window at each end; phi(0) = 0, phi(D) = D: checked against the profile integrated numerically."""
    from scipy.integrate import cumulative_trapezoid

    tau = np.linspace(0.0, duration, 20001)
    width = ease * duration
    e_s, e_e = (0.0 if rest_start else 1.0), (0.0 if rest_end else 1.0)
    c = (duration - 0.5 * (e_s + e_e) * width) / (duration - width)

    def step(u):
        u = np.clip(u, 0.0, 1.0)
        return 3 * u**2 - 2 * u**3
    speed = c + (e_s - c) * (1 - step(tau / width)) + (e_e - c) * (1 - step((duration - tau) / width))
    expected = cumulative_trapezoid(speed, tau, initial=0.0)
    got = R.pause_time_warp(tau, duration, width, rest_start, rest_end)
    np.testing.assert_allclose(got, expected, atol=1e-7 * duration)
    assert got[0] == 0.0 and got[-1] == pytest.approx(duration, abs=1e-12)
    assert np.all(np.diff(got) >= 0.0)
    assert np.diff(got).max() / (tau[1] - tau[0]) <= 1.0 / (1.0 - ease) + 1e-6  # never faster than 1 / (1 - ease)
    if not (rest_start or rest_end):
        np.testing.assert_allclose(got, tau, atol=1e-12)


def test_a_path_eases_into_a_pause_without_speeding_up() -> None:
    """A straight segment run at constant speed into a RIP the demonstrations paused at: the path
    slows to rest there on the same route and at the same time, never faster than 1 / (1 - ease /
    2) of the constant speed (a re-timing of the pause window alone peaked at 1.5x)."""
    line = chain_mixture(lambda s: np.column_stack([s, 0 * s, 0 * s]), DURATION, 1, NOISE)
    rips = (rips_ab()[0], ModelRip(DISPLACEMENT, ("b",), np.zeros(3), None, 0.001, 0.8, speed=0.0))
    model = model_of(SegmentModel(0, 1, FULL, DURATION, 0.1, line),
                     SegmentModel(1, None, TRANSLATE, 0.5, 0.05, chain_mixture(lift, 0.5, 1, NOISE)), rips=rips)
    assert model.rips[1].pauses
    result = R.reproduce(model, SCENE)
    chord = float(np.linalg.norm(SCENE["b"] - SCENE["a"]))
    t = np.linspace(0.6, DURATION, 1401)  # the segment's second part: its start ramps up from t = 0
    speed = np.linalg.norm(result.spline(t, 1), axis=1)
    ease = R.ReproductionConfig().ease
    assert speed.max() <= 1.02 * chord / DURATION / (1.0 - ease / 2)
    assert speed.max() >= 0.98 * chord / DURATION  # it does move at about the mean speed
    assert np.linalg.norm(result.spline(DURATION, 1)) < 1e-9 and result.rip_times[1] == DURATION
    route = result.spline(t)
    along = (route - SCENE["a"]) @ (SCENE["b"] - SCENE["a"]) / chord
    lateral = route - SCENE["a"] - np.outer(along / chord, SCENE["b"] - SCENE["a"])
    assert np.abs(lateral).max() < 1e-4  # on the straight route
    assert np.all(np.diff(along) > -1e-9)  # never backwards


# --------------------------------------------------------------------------------------------------
# The robust step for every T at once (conditional_modes, midpoint_log_likelihoods, robust_points)
# --------------------------------------------------------------------------------------------------


def test_conditional_mode_of_one_gaussian_is_its_conditional_mean() -> None:
    """Closed form: with one component the mode of p(x, T) over x is the regression mean E[x | T]."""
    mixture = chain_mixture(arc(), DURATION, 1, NOISE)
    density = R.SegmentDensity(mixture)
    times = np.linspace(0.0, DURATION, 7)
    expected, _ = regress(mixture, times)
    seeds = expected[:, None, :] + np.array([[0.3, -0.2, 0.1], [-1.0, 2.0, 0.5]])  # far from the answer
    found = R.conditional_modes(density, times, seeds)
    np.testing.assert_allclose(found.points, np.repeat(expected[:, None, :], 2, axis=1), atol=1e-12)
    assert found.converged.all() and found.iterations.max() == 1  # lands in one step and knows it
    np.testing.assert_allclose(found.log_densities[:, 0], density.log_density(expected, times), rtol=1e-12)


@pytest.mark.parametrize("case", range(12))
def test_conditional_modes_are_scipys_nelder_mead_optima(case: int) -> None:
    """Where both run (no mid-point term), against scipy's Nelder-Mead on -log p(x, T) with tight
    tolerances: on one route of wide overlapping components (a unimodal slice) both end at the same
    maximum from the same seed; on two routes scipy, started at each fixed point, stays there."""
    from scipy.optimize import minimize

    rng = np.random.default_rng([20261218, case])
    one_route = chain_mixture(arc(), DURATION, 4, 5 * NOISE)
    two_routes = join_mixtures(one_route, chain_mixture(arc(-1.0, 0.5 * BUMP), DURATION, 3, 3 * NOISE))
    time = float(rng.uniform(0.05, 1.95))
    options = {"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20000, "maxfev": 40000}
    for mixture, from_seed in ((one_route, True), (two_routes, False)):
        density = R.SegmentDensity(mixture)
        means, _ = density.slices(np.array([time]))
        seeds = means + rng.normal(0.0, 0.01, means.shape)                       # (1, K, 3)
        found = R.conditional_modes(density, np.array([time]), seeds, xtol=1e-9, maxiter=5000)
        assert found.converged.all()
        for seed, point, value in zip(seeds[0], found.points[0], found.log_densities[0], strict=True):
            expected = minimize(lambda x, d=density: -d.log_density(x[None], np.array([time]))[0],
                                seed if from_seed else point, method="Nelder-Mead", options=options)
            assert expected.success
            np.testing.assert_allclose(point, expected.x, atol=1e-6)
            assert value == pytest.approx(-expected.fun, abs=1e-8)


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=25, deadline=None)
def test_the_fixed_point_step_never_lowers_the_density(seed: int) -> None:
    """Each step of conditional_modes maximises a minorant of log p(x, T): log p never decreases."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 5))
    means = np.column_stack([rng.uniform(0, 1, k), rng.normal(0, 0.05, (k, 2))])
    covariances = np.array([np.diag([0.05, *rng.uniform(1e-4, 1e-2, 2)]) for _ in range(k)])
    covariances[:, 0, 1] = covariances[:, 1, 0] = 0.3 * np.sqrt(covariances[:, 0, 0] * covariances[:, 1, 1])
    density = R.SegmentDensity(GaussianMixture(rng.dirichlet(np.ones(k)), means, covariances))
    times = np.array([float(rng.uniform(0, 1))])
    path = [rng.normal(0.0, 0.2, (1, 3, 2))]
    for _ in range(15):
        path.append(R.conditional_modes(density, times, path[-1], maxiter=1).points)
    values = np.array([density.log_density(p[0], np.repeat(times, 3)) for p in path])
    assert np.all(np.diff(values, axis=0) >= -1e-9)


def test_midpoint_term_is_the_step_costs() -> None:
    """The batched mid-point term equals StepCost's (its own matrix-product implementation)."""
    density = R.SegmentDensity(bimodal_model().segments[0].mixture)
    anchors = np.array([[[0.30, 0.04, 0.0], [0.31, -0.04, 0.001]]])
    points = np.array([[[0.33, 0.045, 0.0], [0.32, -0.03, 0.0], [0.5, 0.0, 0.0]]])
    mean, least = R.midpoint_log_likelihoods(density, anchors, np.array([0.6]), points, np.array([0.66]), 3)
    for a, anchor in enumerate(anchors[0]):
        cost = R.StepCost(density, 0.66, anchor, 0.6, 3)
        for c, x in enumerate(points[0]):
            assert mean[0, a, c] == pytest.approx(cost.log_likelihood(x) - cost.point_log_density(x), abs=1e-9)
            s = np.arange(1, 4) / 4
            singles = density.log_density(anchor + s[:, None] * (x - anchor), 0.6 + s * 0.06)
            assert least[0, a, c] == pytest.approx(singles.min(), abs=1e-12)


def test_robust_points_are_the_gmr_mean_where_it_is_likely_and_a_mode_where_not() -> None:
    """The reading of 2.2.2 / 3.2: on one route the path is the GMR mean wherever it clears L; on two
    routes the mean (the empty middle) fails L, or lies in a valley between the modes, and every point
    is a mode of p(x, T), on one route."""
    from ripcli.reproduce.robust import in_valley

    for model, kept in ((arc_model(tail=False), True), (bimodal_model(), False)):
        segment = model.segments[0]
        density = R.SegmentDensity(segment.mixture)
        grid = np.linspace(0.0, DURATION, 100)
        log_l = R.log_threshold(density, R.ReproductionConfig())
        start, end = np.zeros(3), np.eye(3)[0]
        found = R.robust_points(density, grid, start, end, R.ReproductionConfig(), log_l)
        mean, _ = regress(segment.mixture, grid)
        inner = slice(1, -1)
        likely = density.log_density(mean, grid)[inner] >= log_l
        assert likely.all() == kept and (kept or not likely[20:-20].any())
        means, _ = density.slices(grid)
        # ... unless the mean lies in a valley between two modes (robust.in_valley; issue 27: routes)
        distinct = R.distinct_modes(density, R.conditional_modes(density, grid, np.concatenate(
            [means, mean[:, None]], axis=1)))
        kept_mean = likely & ~in_valley(distinct.log_densities, density.log_density(mean, grid), log_l)[inner]
        assert kept or not kept_mean[20:-20].any()  # two routes: the mean is kept only where they meet
        at_mean = np.all(np.isclose(found.normalised[inner], mean[inner], atol=1e-12), axis=1)
        np.testing.assert_array_equal(at_mean[kept_mean], True)
        modes = R.conditional_modes(density, grid, means).points
        at_mode = np.isclose(found.normalised[inner, None, :], modes[inner], atol=1e-6).all(axis=2).any(axis=1)
        assert np.all(at_mode[~kept_mean]) and found.accepted.all() and found.n_evaluations.sum() == 0
        lateral = found.normalised[20:-20, 1]
        assert np.all(np.sign(lateral) == np.sign(lateral[0]))


def test_keep_clearance_resets_only_knots_pulled_into_the_margin() -> None:
    field = ObstacleField.of([Sphere(np.zeros(3), 0.1)], 3)
    before = np.array([[0.2, 0.0, 0.0], [0.0, 0.115, 0.0], [0.0, 0.0, 0.3]])
    after = np.array([[0.25, 0.0, 0.0], [0.0, 0.105, 0.0], [0.0, 0.0, 0.29]])
    kept = R.keep_clearance(field, before, after, clearance=0.01)
    np.testing.assert_array_equal(kept, [after[0], before[1], after[2]])


def test_distinct_modes_merges_seeds_that_reach_the_same_mode() -> None:
    """One Gaussian: every seed climbs to its conditional mean, one candidate left; two routes: at
    least one mode on each side, and the merged set is the set of distinct points."""
    grid = np.linspace(0.1, 1.9, 9)
    single = R.SegmentDensity(chain_mixture(arc(), DURATION, 1, NOISE))
    expected, _ = regress(single.mixture, grid)
    seeds = expected[:, None, :] + np.array([[0.0, 0.01, 0.0], [0.02, 0.0, 0.0], [0.0, 0.0, -0.01]])
    merged = R.distinct_modes(single, R.conditional_modes(single, grid, seeds))
    assert merged.points.shape == (9, 1, 3)
    np.testing.assert_allclose(merged.points[:, 0], expected, atol=1e-12)
    density = R.SegmentDensity(bimodal_model().segments[0].mixture)
    means, _ = density.slices(grid)
    found = R.conditional_modes(density, grid, means)
    merged = R.distinct_modes(density, found)
    kept = np.isfinite(merged.log_densities)
    for i in range(len(grid)):
        distinct = {tuple(np.round(p / 1e-4)) for p in found.points[i]}
        assert kept[i].sum() <= len(distinct) and kept[i].sum() >= 2
        lateral = merged.points[i, kept[i], 1]
        assert lateral.max() > 0.5 * BUMP * np.sin(np.pi * grid[i] / DURATION) > 0 > lateral.min()


def test_the_bend_onto_a_rip_spans_at_most_blend_max_seconds() -> None:
    # a 6 s segment whose demonstrations stop 10 % short of the end RIP: 15 % of it would bend the last
    # 0.9 s; capped, the path is the unblended one until blend_max before the pin
    short = lambda s: np.column_stack([0.9 * s, BUMP * np.sin(np.pi * s), np.zeros_like(s)])  # noqa: E731
    model = model_of(SegmentModel(0, 1, FULL, 6.0, 0.1, chain_mixture(short, 6.0, 8, NOISE)))

    def knots(**options: float) -> R.SegmentPath:
        return R.reproduce(model, SCENE, config=R.ReproductionConfig(smoothing=0.0, join_smoothing=0.0,
                                                                     **options)).segments[0]

    free, capped, wide = knots(blend=0.0), knots(), knots(blend_max=10.0)
    reach = R.ReproductionConfig().blend_max
    assert reach < 0.15 * 6.0
    middle = (free.grid > reach) & (free.grid < 6.0 - reach)  # beyond blend_max of either pin
    np.testing.assert_allclose(capped.normalised[middle], free.normalised[middle], atol=1e-12)
    assert np.abs(capped.normalised[-2] - free.normalised[-2]).max() > 0.01  # it does bend near the pin
    late = middle & (free.grid > 6.0 - 0.15 * 6.0 + 0.1)
    assert np.abs(wide.normalised[late] - free.normalised[late]).max() > 1e-3  # uncapped: 0.9 s of bend


def _straight_behind(t0: float, duration: float = 1.0, n: int = 201) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A free path x = (T - t0) / (duration - t0) that starts behind its start pin and ends on its end pin,
    pinned at both ends: grid, normalised (n, 2), and the free mask."""
    grid = np.linspace(0.0, duration, n)
    normalised = np.column_stack([(grid - t0) / (duration - t0), np.zeros(n)])
    normalised[0] = [0.0, 0.0]
    free = np.ones(n, dtype=bool)
    free[[0, -1]] = False
    return grid, normalised, free


def test_a_bend_long_enough_keeps_a_straight_free_path_from_running_back_past_its_pin() -> None:
    # closed form (run_back_widths' docstring): the smoothstep bend stays ahead of the pin iff w >= 9/8 t0
    t0 = 0.2
    broad = R.SegmentDensity(GaussianMixture(np.ones(1), np.array([[0.5, 0.5, 0.0]]),
                                             np.diag([0.3, 0.5, 0.01])[None]))  # (T, x, y): holding is likely

    def bent(width: float | tuple[float, float]) -> np.ndarray:
        grid, normalised, free = _straight_behind(t0)
        R.blend_to_pins(grid, normalised, free | ~free, ~free, width)
        return normalised[:, 0]

    assert bent(0.15).min() < -0.05                           # the fixed bend: runs back 5 % of the chord
    assert bent(9 / 8 * t0 * 1.001).min() >= -1e-12           # just long enough
    assert bent(1.0 * t0).min() < -1e-4                       # 9/8 is the bound, not a margin
    grid, normalised, free = _straight_behind(t0)
    widths = R.run_back_widths(broad, grid, normalised, free, 0.15, 1.5, -np.inf, 0.4)
    assert widths[0] == pytest.approx(1.5 * t0, abs=1e-12) and widths[1] == 0.15  # x reaches 0 at t0, on the grid
    assert bent(widths).min() >= 0.0
    # where holding at the pin is unlikely (the model puts the demonstrations behind it), the fixed bend stays
    assert R.run_back_widths(broad, grid, normalised, free, 0.15, 1.5, np.inf, 0.4) == (0.15, 0.15)
    assert R.run_back_widths(broad, grid, normalised, free, 0.15, 1.5, -np.inf, 0.25)[0] == 0.25  # blend_max
    assert R.run_back_widths(broad, grid, normalised, ~free & free, 0.15, 1.5, -np.inf, 0.4) == (0.15, 0.15)
    assert R.ReproductionConfig().blend_reach == 1.5
    with pytest.raises(InputError, match="blend_reach must be >= 0"):
        R.ReproductionConfig(blend_reach=-1.0)


def test_a_three_demonstration_line_drawing_does_not_dip_below_its_demonstrations() -> None:
    # three drawings whose dip -> hover segment gets one component (the evidence allows no more): its
    # conditional mean starts 20 mm below the dip; the fixed bend left the path 3 mm below every demonstration
    from ripcli import characterise as pipeline
    from ripcli.simulate import scenarios

    rng = np.random.default_rng([7, 3, 1])
    demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(3)]
    model = pipeline.characterise(demos, pipeline.CharacteriseConfig(calibrate=False),
                                  rng=np.random.default_rng(1)).model
    lowest = min(float(np.min(d.positions[:, 2] - d.fiducials["ink_cup"].initial[2],
                              where=np.linalg.norm(d.positions[:, :2] - d.fiducials["ink_cup"].initial[:2], axis=1)
                              < 0.02, initial=1.0)) for d in demos)
    scene = scenarios.random_scene(np.random.default_rng([99, 1, 0]))
    cup = scene["ink_cup"]

    def bottom(**options: float) -> tuple[float, bool]:
        _, path = R.reproduce(model, scene, config=R.ReproductionConfig(**options)).sample(200.0)
        inside = np.linalg.norm(path[:, :2] - cup[:2], axis=1) < 0.02
        return float((path[inside, 2] - cup[2]).min()), scenarios.line_drawing_checks(path, scene).dipped

    fixed, reached = bottom(blend_reach=0.0), bottom()
    assert lowest - fixed[0] > 0.002 and not fixed[1]
    assert lowest - reached[0] < 0.001 and reached[1]


def test_only_a_one_component_segment_bends_longer_onto_a_rip_it_runs_back_past() -> None:
    def route(x):  # along the chord only
        return lambda s: np.column_stack([x(s), np.zeros_like(s), np.zeros_like(s)])

    def start_of(x, n_components: int, reach: float) -> np.ndarray:
        mixture = chain_mixture(route(x), DURATION, n_components, NOISE)
        path = R.reproduce(model_of(SegmentModel(0, 1, FULL, DURATION, 0.1, mixture)), SCENE,
                           config=R.ReproductionConfig(blend_reach=reach)).segments[0]
        return path.normalised[:, 0]

    def rest_then_move(s):  # rests at its start RIP for the first quarter
        return np.clip((s - 0.25) / 0.75, 0.0, 1.0)

    def backwards(s):  # really starts backwards, 10 % of the chord
        return s - 0.5 * np.sin(np.pi * s)

    one_fixed, one_reached = start_of(rest_then_move, 1, 0.0), start_of(rest_then_move, 1, 1.5)
    assert one_fixed.min() < -0.03 and one_reached.min() > -0.005  # the line's run back is bent away
    two = start_of(backwards, 2, 1.5)
    assert two.min() < -0.02  # two components: the path behind the pin is the model's own, and it stays
    np.testing.assert_array_equal(two, start_of(backwards, 2, 0.0))
