"""The simulated PD stylus against closed forms, a naive reference loop, and its sensor statistics."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ripcli.errors import InputError
from ripcli.simulate.stylus import GRAVITY, StylusParameters, StylusRun, simulate, tracking_error

EXACT = {"noise_std": 0.0, "encoder_resolution": 0.0}  # the reading equals the true position


def exact(**changes: float) -> StylusParameters:
    return StylusParameters(**{**EXACT, **changes})


def with_damping(zeta: float) -> StylusParameters:
    base = StylusParameters()
    return exact(kd=2.0 * zeta * math.sqrt(base.kp * base.mass))


def reference_simulation(times, setpoints, params, x0, v0):
    """The stated equations, one numpy step at a time (no recursion trick, no fast path)."""
    h = 1.0 / params.rate
    n = int(math.floor((times[-1] - times[0]) * params.rate + 1e-9)) + 1
    grid = times[0] + np.arange(n) * h
    r = np.column_stack([np.interp(grid, times, setpoints[:, j]) for j in range(setpoints.shape[1])])
    r_dot = np.vstack([r[1] - r[0], np.diff(r, axis=0)]) / h
    gravity = np.zeros(r.shape[1])
    if not params.gravity_compensated:
        gravity[-1] = -params.mass * GRAVITY
    x, v = np.array(x0, dtype=float), np.array(v0, dtype=float)
    xs = []
    for k in range(n):
        xs.append(x.copy())
        force = params.kp * (r[k] - x) + params.kd * (r_dot[k] - v)
        norm = np.linalg.norm(force)
        if norm > params.max_force:
            force *= params.max_force / norm
        v = v + h * (force + gravity) / params.mass
        x = x + h * v
    return np.array(xs)


def step_run(params: StylusParameters, offset: float = 0.01, duration: float = 0.5) -> StylusRun:
    """Regulation from rest at -offset to a fixed set point at 0: the standard step response y = 1 - x/x0."""
    return simulate(np.array([0.0, duration]), np.zeros((2, 3)), params, rng=np.random.default_rng(0),
                    initial_position=[-offset, 0.0, 0.0])


def closed_form_step(t: np.ndarray, zeta: float, omega_n: float) -> np.ndarray:
    """Unit step response of omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2), 0 < zeta < 1."""
    root = math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * omega_n * t) * (np.cos(omega_n * root * t)
                                                 + zeta / root * np.sin(omega_n * root * t))


def settling_time(t: np.ndarray, y: np.ndarray, band: float = 0.02) -> float:
    return float(t[np.flatnonzero(np.abs(y - 1.0) > band)[-1] + 1])


def test_default_gains_are_well_damped() -> None:
    params = StylusParameters()
    assert params.natural_frequency == pytest.approx(86.60, abs=0.01)
    assert params.damping_ratio == pytest.approx(0.866, abs=0.001)
    assert params.period == 1e-3


@pytest.mark.parametrize("zeta", [0.3, StylusParameters().damping_ratio])
def test_step_response_matches_the_second_order_closed_form(zeta: float) -> None:
    params = with_damping(zeta)
    run = step_run(params)
    t, y = run.times, 1.0 - run.true_positions[:, 0] / -0.01
    omega_n = params.natural_frequency
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    assert y.max() - 1.0 == pytest.approx(overshoot, abs=0.006)  # 0.6 % of the step
    dense = np.linspace(0.0, 0.5, 500_001)
    assert settling_time(t, y) == pytest.approx(settling_time(dense, closed_form_step(dense, zeta, omega_n)),
                                                abs=0.003)
    # first order in h: mass m - kd h / 2 and positions half a tick ahead (module docstring)
    m_eff = params.mass - params.kd * params.period / 2
    zeta_eff = params.kd / (2 * math.sqrt(params.kp * m_eff))
    shifted = closed_form_step(t + params.period / 2, zeta_eff, math.sqrt(params.kp / m_eff))
    assert np.abs(y - shifted).max() < 0.003
    assert np.abs(run.true_positions[:, 1:]).max() == 0.0  # other axes stay put


def test_low_damping_peaks_at_the_damped_half_period() -> None:
    params = with_damping(0.3)
    run = step_run(params)
    omega_d = params.natural_frequency * math.sqrt(1 - 0.3**2)
    assert run.times[np.argmax(run.true_positions[:, 0])] == pytest.approx(math.pi / omega_d, abs=0.002)


def test_slow_sine_is_tracked_as_the_error_transfer_function_predicts() -> None:
    params = StylusParameters()
    amplitude, omega = 0.05, math.pi  # 5 cm at 0.5 Hz
    t = np.linspace(0.0, 4.0, 4001)
    r = np.zeros((len(t), 3))
    r[:, 0] = amplitude * np.sin(omega * t)
    run = simulate(t, r, params, rng=np.random.default_rng(1), initial_velocity=[amplitude * omega, 0, 0])
    s = 1j * omega
    e_over_r = params.mass * s**2 / (params.mass * s**2 + params.kd * s + params.kp)
    predicted = amplitude * abs(e_over_r)  # 66 um
    late = run.times >= 1.0  # two whole periods after the (small) start-up transient
    error = (run.setpoints - run.true_positions)[late, 0]
    basis = np.column_stack([np.sin(omega * run.times[late]), np.cos(omega * run.times[late])])
    (a, b), *_ = np.linalg.lstsq(basis, error, rcond=None)
    assert math.hypot(a, b) == pytest.approx(predicted, rel=0.02)
    assert math.atan2(b, a) == pytest.approx(np.angle(e_over_r), abs=0.02)
    sensor = math.sqrt(params.noise_std**2 + params.encoder_resolution**2 / 12)
    tracking = tracking_error(run)
    # the distance is over three axes, each with its own sensor error
    assert tracking.rms == pytest.approx(math.sqrt(predicted**2 / 2 + 3 * sensor**2), rel=0.05)
    assert predicted < tracking.max < predicted + 6 * sensor


@pytest.mark.parametrize("gravity_compensated", [True, False])
@pytest.mark.parametrize("offset", [0.002, 0.1])  # unsaturated (fast path) and saturated (tick loop)
def test_matches_the_naive_reference_loop(offset: float, gravity_compensated: bool) -> None:
    params = exact(gravity_compensated=gravity_compensated)
    t = np.array([0.0, 0.1, 0.25, 0.6])
    r = np.array([[0.0, 0.0, 0.0], [0.02, -0.01, 0.01], [0.03, 0.0, -0.02], [0.0, 0.01, 0.0]])
    x0, v0 = np.array([-offset, offset / 2, 0.0]), np.array([0.0, 0.0, 0.05])
    run = simulate(t, r, params, rng=np.random.default_rng(2), initial_position=x0, initial_velocity=v0)
    assert (run.n_saturated > 0) == (offset > 0.05)
    np.testing.assert_allclose(run.true_positions, reference_simulation(t, r, params, x0, v0), atol=1e-12)


def test_saturation_limits_the_force_norm_and_keeps_its_direction() -> None:
    params = exact()
    direction = np.array([1.0, -2.0, 2.0]) / 3.0
    run = simulate(np.array([0.0, 0.3]), np.zeros((2, 3)), params, rng=np.random.default_rng(3),
                   initial_position=-0.1 * direction)  # kp |e| = 60 N, far over 8.5 N
    norms = np.linalg.norm(run.forces, axis=1)
    assert norms.max() <= params.max_force * (1 + 1e-12)
    assert norms[0] == pytest.approx(params.max_force, rel=1e-12)
    assert run.n_saturated >= 10
    assert np.sum(np.isclose(norms, params.max_force, rtol=1e-12)) == run.n_saturated
    np.testing.assert_allclose(run.forces[0] / norms[0], direction, atol=1e-12)
    # the saturated start accelerates at F_max / m, not kp |e| / m
    assert np.linalg.norm(run.velocities[1]) == pytest.approx(params.max_force / params.mass * params.period)
    assert np.abs(run.true_positions[-1]).max() < 1e-4  # and still settles


@given(knots=st.lists(st.tuples(*[st.floats(-0.2, 0.2)] * 2), min_size=2, max_size=5),
       max_force=st.floats(0.5, 20.0))
def test_force_never_exceeds_the_limit(knots: list[tuple[float, float]], max_force: float) -> None:
    params = exact(max_force=max_force)
    t = np.linspace(0.0, 0.15, len(knots))
    run = simulate(t, np.array(knots), params, rng=np.random.default_rng(4))
    assert np.linalg.norm(run.forces, axis=1).max() <= max_force * (1 + 1e-12)


def test_uncompensated_gravity_sags_the_resting_tip_by_mg_over_kp() -> None:
    for d in (2, 3):
        params = exact(gravity_compensated=False)
        run = simulate(np.array([0.0, 1.0]), np.full((2, d), 0.05), params, rng=np.random.default_rng(5))
        sag = 0.05 - run.true_positions[-1]
        np.testing.assert_allclose(sag[:-1], 0.0, atol=1e-15)
        assert sag[-1] == pytest.approx(params.mass * GRAVITY / params.kp, rel=1e-9)  # 1.3 mm


def test_noise_and_quantisation_statistics(rng: np.random.Generator) -> None:
    params = StylusParameters()
    hold = np.array([0.012345, -0.0271, 0.05])  # off the encoder grid
    run = simulate(np.array([0.0, 2.0]), np.vstack([hold, hold]), params, rng=rng)
    reading_error = (run.positions - run.true_positions).ravel()
    expected_std = math.sqrt(params.noise_std**2 + params.encoder_resolution**2 / 12)
    assert abs(reading_error.mean()) < 4 * expected_std / math.sqrt(reading_error.size)  # dithered: unbiased
    assert reading_error.std() == pytest.approx(expected_std, rel=0.05)
    steps = run.positions / params.encoder_resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # readings sit on the encoder grid
    assert len(np.unique(run.positions[:, 0])) > 3


def test_quantisation_alone_is_a_bounded_uniform_error(rng: np.random.Generator) -> None:
    params = exact(encoder_resolution=1e-4)
    t = np.array([0.0, 2.0])
    run = simulate(t, np.array([[0.0, 0.0], [0.0173, -0.0311]]), params, rng=rng)
    error = run.positions - run.true_positions
    assert np.abs(error).max() <= 0.5e-4 + 1e-15
    assert error.std() == pytest.approx(1e-4 / math.sqrt(12), rel=0.05)


def test_noise_alone_is_gaussian_with_the_stated_std(rng: np.random.Generator) -> None:
    params = exact(noise_std=1e-4)
    run = simulate(np.array([0.0, 2.0]), np.zeros((2, 3)), params, rng=rng)
    error = (run.positions - run.true_positions).ravel()
    assert error.std() == pytest.approx(1e-4, rel=0.05)
    assert np.mean(np.abs(error) < 1e-4) == pytest.approx(0.6827, abs=0.02)


def test_exact_sensor_reads_the_true_position() -> None:
    run = simulate(np.array([0.0, 0.5]), np.array([[0.0, 0.0], [0.01, 0.02]]), exact(),
                   rng=np.random.default_rng(9))
    np.testing.assert_array_equal(run.positions, run.true_positions)


def test_same_seed_same_run_and_noise_does_not_feed_back(rng: np.random.Generator) -> None:
    t = np.linspace(0.0, 1.0, 11)
    r = np.column_stack([0.03 * np.sin(3 * t), 0.02 * t, np.zeros_like(t)])
    seed = int(rng.integers(2**32))
    first, again = (simulate(t, r, rng=np.random.default_rng(seed)) for _ in range(2))
    other = simulate(t, r, rng=np.random.default_rng(seed + 1))
    for name in ("times", "setpoints", "positions", "true_positions", "velocities", "forces"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    np.testing.assert_array_equal(first.true_positions, other.true_positions)
    assert not np.array_equal(first.positions, other.positions)


def test_axes_are_decoupled_so_2d_equals_the_first_two_axes_of_3d() -> None:
    t = np.linspace(0.0, 1.0, 21)
    r3 = np.column_stack([0.04 * np.sin(2 * t), 0.03 * np.cos(5 * t), 0.02 * t])
    run3 = simulate(t, r3, exact(), rng=np.random.default_rng(12))
    run2 = simulate(t, r3[:, :2], exact(), rng=np.random.default_rng(12))
    assert run2.positions.shape == (1001, 2) and run3.positions.shape == (1001, 3)
    np.testing.assert_allclose(run2.true_positions, run3.true_positions[:, :2], atol=1e-15)


def test_setpoints_are_interpolated_onto_the_servo_grid() -> None:
    t = np.array([0.0, 0.0104, 0.3, 0.5003])
    r = np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.02], [0.0, 0.0]])
    run = simulate(t, r, StylusParameters(rate=500.0), rng=np.random.default_rng(13))
    assert len(run.times) == 251
    np.testing.assert_allclose(np.diff(run.times), 1 / 500.0)
    assert run.times[-1] <= t[-1] < run.times[-1] + 1 / 500.0
    np.testing.assert_allclose(run.setpoints[:, 1], np.interp(run.times, t, r[:, 1]))


def test_inputs_are_not_modified() -> None:
    t = np.linspace(0.0, 0.5, 6)
    r = np.column_stack([t * 0.1, -t * 0.05, t * 0.0])
    x0, v0 = np.array([0.001, 0.0, 0.0]), np.array([0.0, 0.01, 0.0])
    copies = [a.copy() for a in (t, r, x0, v0)]
    for array in (t, r, x0, v0):
        array.setflags(write=False)  # any write inside simulate would raise
    run = simulate(t, r, rng=np.random.default_rng(14), initial_position=x0, initial_velocity=v0)
    for array, copy in zip((t, r, x0, v0), copies, strict=True):
        np.testing.assert_array_equal(array, copy)
    assert not run.positions.flags.writeable and not run.forces.flags.writeable


def test_a_ten_second_trajectory_simulates_fast() -> None:
    t = np.linspace(0.0, 10.0, 101)
    r = np.column_stack([0.05 * np.sin(np.pi * t), 0.03 * np.cos(2 * t), 0.02 * np.sin(3 * t)])
    best = math.inf
    for _ in range(3):
        begin = time.process_time()  # CPU time: a loaded machine does not stretch it
        simulate(t, r, rng=np.random.default_rng(15))
        best = min(best, time.process_time() - begin)
    assert best < 0.1  # measured ~2 ms (lfilter fast path)


def test_tracking_error_is_rms_and_max_of_the_distance() -> None:
    n = 4
    setpoints = np.zeros((n, 2))
    positions = np.array([[3e-3, 4e-3], [0.0, 0.0], [0.0, 1e-3], [0.0, 0.0]])
    run = StylusRun(times=np.arange(n) * 1e-3, setpoints=setpoints, positions=positions,
                    true_positions=positions, velocities=setpoints, forces=setpoints)
    error = tracking_error(run)
    assert error.max == pytest.approx(5e-3)
    assert error.rms == pytest.approx(math.sqrt((25e-6 + 1e-6) / 4))


@pytest.mark.parametrize(("times", "setpoints", "message"), [
    ([0.0, 1.0], np.zeros((3, 3)), "matching times"),
    ([0.0, 1.0], np.zeros((2, 4)), "2-D or 3-D"),
    ([0.0, 0.5, 0.5], np.zeros((3, 2)), "strictly increasing"),
    ([0.0, np.nan], np.zeros((2, 2)), "non-finite"),
    ([0.0, 1e-4], np.zeros((2, 2)), "less than one servo period"),
])
def test_bad_trajectories_are_rejected(times, setpoints, message: str) -> None:
    with pytest.raises(InputError, match=message):
        simulate(np.array(times), setpoints, rng=np.random.default_rng(16))


def test_bad_parameters_and_initial_state_are_rejected() -> None:
    with pytest.raises(InputError, match="stylus mass must be > 0"):
        StylusParameters(mass=0.0)
    with pytest.raises(InputError, match="noise_std must be finite and >= 0"):
        StylusParameters(noise_std=-1.0)
    with pytest.raises(InputError, match=r"initial_position must be finite with shape \(2,\)"):
        simulate(np.array([0.0, 1.0]), np.zeros((2, 2)), rng=np.random.default_rng(17),
                 initial_position=[0.0, 0.0, 0.0])
