r"""A simulated PD-controlled stylus: the paper's Phantom Premium under a set-point controller.

Core module (numpy, plus scipy.signal.lfilter for the unsaturated fast path). Section 2.1 of the
paper: "During reproduction the Phantom was controlled with a PD (Proportional-Derivative) set point
controller that was fed points provided by imitation architecture." Here the same controller also
produces the synthetic demonstrations, so every log carries real dynamics, quantisation and noise.

Physics, per axis, with the actuator force saturated on its Euclidean norm:

    m x'' = sat(kp (r - x) + kd (r' - x')) + f_ext,     sat(F) = F min(1, F_max / |F|)

r is the set point, r' its rate, f_ext = -m g on the last axis when gravity is not compensated
(otherwise 0). Integration is semi-implicit (symplectic) Euler at the servo rate, h = 1 / rate:

    F_k = sat(kp (r_k - x_k) + kd (r'_k - v_k))
    v_{k+1} = v_k + h (F_k + f_ext) / m
    x_{k+1} = x_k + h v_{k+1}

so v_k = (x_k - x_{k-1}) / h exactly. The set-point rate is the matching backward difference
r'_k = (r_k - r_{k-1}) / h, which makes the damping term kd (e_k - e_{k-1}) / h a consistent
difference of the error e = r - x -- what a digital PD loop computes from two encoder readings -- and
keeps the closed loop within O(omega h) of the continuous transfer functions

    X / R = (kd s + kp) / (m s^2 + kd s + kp),     E / R = m s^2 / (m s^2 + kd s + kp).

To first order in h the discrete loop is the continuous one with the mass m - kd h / 2 in place of m
on the left-hand side (the backward difference is the velocity half a tick ago), and its positions run
half a tick ahead of the continuous response from the same initial state: with the defaults,
omega_n 90.0 rad/s and zeta 0.90 instead of 86.6 and 0.866.

The controller acts on the true state; encoder quantisation and sensor noise belong to the logged
reading only (``StylusRun.positions``), so the noise does not feed back into the motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.units import sample_count
from ripcli.errors import InputError

GRAVITY = 9.81  # m/s^2, used only when gravity_compensated is False


@dataclass(frozen=True)
class StylusParameters:
    """Tip dynamics, controller gains and sensor of the simulated Phantom Premium 1.5.

    With the defaults, omega_n = sqrt(kp / m) = 86.6 rad/s (13.8 Hz) and
    zeta = kd / (2 sqrt(kp m)) = 0.866: a well-damped loop with 0.43 % overshoot and a 2 % settling
    time of about 60 ms. ``max_force`` bounds the norm of the actuator force vector (the Phantom's
    8.5 N peak force is a norm, and saturating the norm keeps the force's direction).
    ``gravity_compensated=True`` (the Phantom's default) leaves gravity out; False adds -m g along the
    last axis, which sags a resting tip by m g / kp (1.3 mm with the defaults).
    """

    mass: float = 0.08  # kg, effective tip mass (per axis)
    kp: float = 600.0  # N/m
    kd: float = 12.0  # N*s/m
    max_force: float = 8.5  # N, limit on the norm of the actuator force
    rate: float = 1000.0  # Hz, servo loop
    encoder_resolution: float = 2e-5  # m, quantisation step of the reading (0: none)
    noise_std: float = 2e-5  # m, std of the Gaussian sensor noise on the reading (0: none)
    gravity_compensated: bool = True

    def __post_init__(self) -> None:
        positive = {"mass": self.mass, "kp": self.kp, "max_force": self.max_force, "rate": self.rate}
        for name, value in positive.items():
            if not value > 0:  # also rejects nan
                raise InputError(f"stylus {name} must be > 0, got {value} (use a positive value).")
        non_negative = {"kd": self.kd, "encoder_resolution": self.encoder_resolution,
                        "noise_std": self.noise_std}
        for name, value in non_negative.items():
            if not (value >= 0 and math.isfinite(value)):
                raise InputError(f"stylus {name} must be finite and >= 0, got {value}.")

    @property
    def natural_frequency(self) -> float:
        """rad/s, omega_n = sqrt(kp / m) of the unsaturated loop."""
        return math.sqrt(self.kp / self.mass)

    @property
    def damping_ratio(self) -> float:
        """zeta = kd / (2 sqrt(kp m)) of the unsaturated loop."""
        return self.kd / (2.0 * math.sqrt(self.kp * self.mass))

    @property
    def period(self) -> float:
        """s, servo period h = 1 / rate."""
        return 1.0 / self.rate


@dataclass(frozen=True, eq=False)
class StylusRun:
    """One simulated run of the stylus, sampled at the servo rate.

    times : ndarray of shape (n,)            s, servo ticks from the reference's first time
    setpoints : ndarray of shape (n, d)      m, set point r_k interpolated onto the ticks
    positions : ndarray of shape (n, d)      m, the reading: true position + noise, then quantised
    true_positions : ndarray of shape (n, d) m, x_k
    velocities : ndarray of shape (n, d)     m/s, v_k
    forces : ndarray of shape (n, d)         N, actuator force F_k after saturation (without gravity)
    n_saturated : int                        ticks at which the force limit was active
    commanded_orientations : ndarray (n, 4) or None   the tool orientation commanded at each tick
    orientations : ndarray (n, 4) or None    the gimbal's reading of the tool's orientation
                                             (``follow_orientation``); None: a position-only run
    """

    times: FloatArray
    setpoints: FloatArray
    positions: FloatArray
    true_positions: FloatArray
    velocities: FloatArray
    forces: FloatArray
    n_saturated: int = 0
    commanded_orientations: FloatArray | None = None
    orientations: FloatArray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", frozen_array(self.times, ndim=1, name="times"))
        for name in ("setpoints", "positions", "true_positions", "velocities", "forces"):
            array = frozen_array(getattr(self, name), ndim=2, name=name)
            if array.shape != (len(self.times), array.shape[1]):
                raise ValueError(f"`{name}` must have one row per time, got shape {array.shape}.")
            object.__setattr__(self, name, array)
        for name in ("commanded_orientations", "orientations"):
            if getattr(self, name) is not None:
                array = frozen_array(getattr(self, name), ndim=2, name=name)
                if array.shape != (len(self.times), 4):
                    raise ValueError(f"`{name}` must be (n, 4) quaternions, one per time, got {array.shape}.")
                object.__setattr__(self, name, array)


@dataclass(frozen=True)
class TrackingError:
    """How far the reading strays from the set point (Euclidean norm per tick)."""

    rms: float  # m, root mean square over the ticks
    max: float  # m, largest
    orientation_rms: float | None = None  # deg, angle between reading and command (None: position only)
    orientation_max: float | None = None  # deg


def simulate(times: FloatArray, setpoints: FloatArray, params: StylusParameters = StylusParameters(),
             *, rng: np.random.Generator, initial_position: FloatArray | None = None,
             initial_velocity: FloatArray | None = None) -> StylusRun:
    """Drive the PD-controlled stylus along a set-point trajectory (section 2.1's PD set-point control).

    ``setpoints`` (n, d), d = 2 or 3, given at increasing ``times`` (n,) s, are linearly interpolated
    onto servo ticks ``times[0] + k / rate`` up to ``times[-1]``. The tip starts at
    ``initial_position`` (default: the first set point) with ``initial_velocity`` (default: rest).
    ``rng`` draws the sensor noise: one normal array of shape (ticks, d) when ``noise_std > 0``.
    Inputs are not modified.
    """
    grid, reference = _servo_reference(times, setpoints, params.rate)
    n, d = reference.shape
    h = params.period
    rate_of_reference = np.empty_like(reference)
    rate_of_reference[1:] = np.diff(reference, axis=0) / h
    rate_of_reference[0] = rate_of_reference[1]  # the reference is taken to continue backwards
    x0 = _initial_vector(initial_position, reference[0], "initial_position")
    v0 = _initial_vector(initial_velocity, np.zeros(d), "initial_velocity")
    external = np.zeros(d)
    if not params.gravity_compensated:
        external[-1] = -params.mass * GRAVITY
    feedforward = params.kp * reference + params.kd * rate_of_reference

    x, v, force = _integrate_linear(feedforward, x0, v0, external, params)
    norms = np.linalg.norm(force, axis=1)
    n_saturated = int(np.count_nonzero(norms > params.max_force))
    if n_saturated:  # the linear solution is exact only while the limit is never reached
        x, v, force, n_saturated = _integrate_saturated(feedforward, x0, v0, external, params)
    return StylusRun(times=grid, setpoints=reference, positions=_read_sensor(x, params, rng),
                     true_positions=x, velocities=v, forces=force, n_saturated=n_saturated)


def tracking_error(run: StylusRun) -> TrackingError:
    """RMS and maximum of |reading - set point| over the run's ticks, in metres."""
    distance = np.linalg.norm(run.positions - run.setpoints, axis=1)
    if run.orientations is None or run.commanded_orientations is None:
        return TrackingError(rms=float(np.sqrt(np.mean(distance**2))), max=float(distance.max()))
    dots = np.clip(np.abs(np.einsum("ij,ij->i", run.orientations, run.commanded_orientations)), 0.0, 1.0)
    angles = np.degrees(2.0 * np.arccos(dots))  # q and -q alike
    return TrackingError(rms=float(np.sqrt(np.mean(distance**2))), max=float(distance.max()),
                         orientation_rms=float(np.sqrt(np.mean(angles**2))), orientation_max=float(angles.max()))


GIMBAL_NOISE_DEG = 0.05  # deg, per-axis std of the gimbal encoders' reading noise (as the pour scenario's)


def follow_orientation(run: StylusRun, commanded: FloatArray, *, rng: np.random.Generator,
                       noise_deg: float = GIMBAL_NOISE_DEG) -> StylusRun:
    """The run with the tool's orientation: the commanded path itself, read through the gimbal.

    The Phantom Premium 1.5 exerts force, not torque: its wrist gimbal is passive and only measures
    the tool's orientation. The simulated hand (or an ideal robot wrist) holds the tool at the commanded
    orientation, so the reading is the command composed with the encoders' noise (a rotation vector of
    per-axis std ``noise_deg``, one normal (ticks, 3) draw from ``rng``); ``tracking_error`` reports the
    angle between the two. No orientation servo is simulated (a stated simplification: the position's
    PD dynamics are not mirrored for the wrist).
    """
    from scipy.spatial.transform import Rotation  # deferred: position-only runs never need it

    q = np.asarray(commanded, dtype=np.float64)
    if q.shape != (len(run.times), 4):
        raise InputError(f"commanded orientations must be (ticks, 4) = ({len(run.times)}, 4), got {q.shape}.")
    reading = Rotation.from_quat(q)
    if noise_deg > 0:
        reading = reading * Rotation.from_rotvec(rng.normal(0.0, math.radians(noise_deg), size=(len(q), 3)))
    read = reading.as_quat()
    read *= np.where(np.einsum("ij,ij->i", read, q) < 0, -1.0, 1.0)[:, None]  # the command's hemisphere
    return StylusRun(times=run.times, setpoints=run.setpoints, positions=run.positions,
                     true_positions=run.true_positions, velocities=run.velocities, forces=run.forces,
                     n_saturated=run.n_saturated, commanded_orientations=q, orientations=read)


def _servo_reference(times: FloatArray, setpoints: FloatArray, rate: float) -> tuple[FloatArray, FloatArray]:
    """Servo ticks (n,) and the set points linearly interpolated onto them, (n, d)."""
    t = np.array(times, dtype=np.float64)
    r = np.array(setpoints, dtype=np.float64)
    if t.ndim != 1 or r.ndim != 2 or len(t) != len(r) or len(t) < 2:
        raise InputError(f"set points must be (n, d) with n >= 2 matching times (n,), "
                         f"got times {t.shape} and setpoints {r.shape}.")
    if r.shape[1] not in (2, 3):
        raise InputError(f"set points must be 2-D or 3-D, got {r.shape[1]} columns.")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
        raise InputError("set-point trajectory has non-finite values (remove nan/inf samples).")
    if np.any(np.diff(t) <= 0):
        raise InputError("set-point times must be strictly increasing (sort or deduplicate them).")
    n = sample_count(t[-1] - t[0], rate)
    if n < 2:
        raise InputError(f"set-point trajectory lasts {t[-1] - t[0]:.3g} s, less than one servo "
                         f"period ({1.0 / rate:.3g} s); give a longer trajectory.")
    grid = t[0] + np.arange(n) / rate
    reference = np.column_stack([np.interp(grid, t, r[:, j]) for j in range(r.shape[1])])
    return grid, reference


def _initial_vector(value: FloatArray | None, default: FloatArray, name: str) -> FloatArray:
    vector = np.array(default if value is None else value, dtype=np.float64)
    if vector.shape != default.shape or not np.all(np.isfinite(vector)):
        raise InputError(f"{name} must be finite with shape {default.shape}, got {vector!r}.")
    return vector


def _integrate_linear(feedforward: FloatArray, x0: FloatArray, v0: FloatArray, external: FloatArray,
                      params: StylusParameters) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The unsaturated loop as a second-order recursion, solved by lfilter over all axes at once.

    Substituting v_k = (x_k - x_{k-1}) / h into the integrator gives
    x_{k+1} = c1 x_k + c2 x_{k-1} + (h^2 / m)(u_k + f_ext), u_k = kp r_k + kd r'_k, with
    c1 = 2 - h kd / m - h^2 kp / m, c2 = h kd / m - 1 and x_{-1} = x_0 - h v_0.
    """
    # imported here: scipy.signal loads scipy.stats (~0.5 s), and `ripcli reproduce` without --simulate
    # (like every command but `record synth`) never runs the stylus
    from scipy.signal import lfilter

    h, m = params.period, params.mass
    c1 = 2.0 - h * params.kd / m - h * h * params.kp / m
    c2 = h * params.kd / m - 1.0
    x_before = x0 - h * v0
    initial_state = np.vstack([c1 * x0 + c2 * x_before, c2 * x0])  # transposed direct form II
    drive = feedforward[:-1] + external
    later, _ = lfilter([h * h / m], [1.0, -c1, -c2], drive, axis=0, zi=initial_state)
    x = np.vstack([x0, later])
    v = np.empty_like(x)
    v[0] = v0
    v[1:] = np.diff(x, axis=0) / h
    force = feedforward - params.kp * x - params.kd * v
    return x, v, force


def _integrate_saturated(feedforward: FloatArray, x0: FloatArray, v0: FloatArray, external: FloatArray,
                         params: StylusParameters) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """The saturating loop, tick by tick on Python floats (faster than numpy on 2-3 element vectors)."""
    h, kp, kd, limit = params.period, params.kp, params.kd, params.max_force
    gain = h / params.mass
    axes = range(len(x0))
    x, v = x0.tolist(), v0.tolist()
    pull = [gain * f for f in external.tolist()]
    xs, vs, fs = [], [], []
    n_saturated = 0
    for u in feedforward.tolist():
        xs.append(x[:])
        vs.append(v[:])
        f = [u[j] - kp * x[j] - kd * v[j] for j in axes]
        norm = math.sqrt(sum(c * c for c in f))
        if norm > limit:
            n_saturated += 1
            f = [c * (limit / norm) for c in f]
        fs.append(f)
        v = [v[j] + gain * f[j] + pull[j] for j in axes]
        x = [x[j] + h * v[j] for j in axes]
    return np.array(xs), np.array(vs), np.array(fs), n_saturated


def _read_sensor(x: FloatArray, params: StylusParameters, rng: np.random.Generator) -> FloatArray:
    """The logged reading: Gaussian noise, then the encoder's quantisation (the noise dithers it)."""
    reading = x.copy()
    if params.noise_std > 0:
        reading += rng.normal(0.0, params.noise_std, size=x.shape)
    if params.encoder_resolution > 0:
        reading = np.round(reading / params.encoder_resolution) * params.encoder_resolution
    return reading
