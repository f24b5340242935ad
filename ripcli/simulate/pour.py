r"""Synthesised pouring demonstrations: the tool's orientation is the behaviour (issue 30, goal 6).

Core module (numpy, scipy's ``Rotation``; the stylus uses scipy.signal). A demonstrator holds a jug by
its handle (the stylus tip is the grasp point; the stylus's gimbal reads the jug's orientation) and:

1. waits at ``start`` (a dwell, the jug upright with a loose yaw: precise in position, loose in
   orientation);
2. carries it, upright, along a bowed arc to the pour point beside and above the cup, turning it on the
   way so that its spout faces the cup (the jug's +x towards the cup's axis);
3. hovers there (a short pause), tilts it by ``tilt`` (100 deg) about the cup's own +y axis (so the top
   of the jug goes over the cup), holds it tilted while pouring, and turns it back upright;
4. carries it away to a loose end point, and stops.

The cup is an oriented fiducial: its base centre and its yaw about +z (uniform over +-180 deg from scene
to scene), so the pour point and the tilt axis are fixed in the cup's frame and turn with it in the
world: a behaviour only an object-frame RIP with orientation can learn. In the cup's frame the pour
point is ``pour_offset`` and the tilted jug's orientation is R_y(tilt), whatever the scene.

Variants: ``correct``; ``no-tilt`` (the same moves and timing, the jug held upright over the cup);
``wrong-way`` (tilted by -tilt about the same axis: the top of the jug away from the cup); ``wobble``
(a correct pour, but the jug rocks by up to WOBBLE_DEGREES (60) about its own x axis at WOBBLE_HZ
through the middle half of the carry, a sin^2 envelope; no extra random draw). The wrong variants
reach every position milestone of the correct one: only the orientation tells them apart.

The demonstrator's care is the line drawing's (``ripcli.simulate.scenarios``): positions are sums of
minimum-jerk submovements with bell-shaped bows, followed by the simulated PD stylus; milestone
positions carry ``milestone_std`` (0.5 mm) per axis; durations and speeds vary by +-``timing_spread``
(25 %). Orientation moves are minimum-jerk slerps (geodesic, s(tau) of the position moves) between
key orientations; the pour's tilt angle varies by ``tilt_std`` and its axis by ``axis_std`` (deg), the
upright jug at the pour point is off by ``upright_std``, the start's and end's yaw are loose; a hand
tremor (two sinusoids per axis, ``tremor`` deg, 4-9 Hz) and the gimbal's sensor noise (``sensor_std``
deg per axis, per logged sample) ride on top. Orientations are tool -> world unit quaternions (x, y, z, w).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import rotation_matrix, yaw_quaternion
from ripcli.core.units import sample_count
from ripcli.errors import InputError, SceneError
from ripcli.simulate.moves import MoveScript, minimum_jerk
from ripcli.simulate.stylus import StylusParameters, simulate
from ripcli.simulate.variants import check_variant

POUR_SCENARIOS: dict[str, tuple[str, ...]] = {"pour": ("correct", "no-tilt", "wrong-way", "wobble")}
WOBBLE_DEGREES = 60.0  # the wobble variant's oscillation amplitude mid-carry
WOBBLE_HZ = 1.5
POUR_FIDUCIALS = ("start", "cup")

_DEFAULT_STYLUS = StylusParameters()


@dataclass(frozen=True)
class PourGeometry:
    """The scene, the pour and the demonstrator's precision and looseness (m, s, deg)."""

    workspace: tuple[float, float, float] = (0.381, 0.267, 0.191)  # m, the Phantom's box (table z = 0)
    cup_radius: float = 0.035        # m
    cup_height: float = 0.07         # m, the rim above the table
    pour_offset: tuple[float, float, float] = (-0.06, 0.0, 0.13)  # m, the grasp point while pouring, in
    #                                  the cup's frame (beside the cup on its -x side, above the rim)
    tilt: float = 100.0              # deg, about the cup's +y axis (the jug's top towards the cup's +x)
    tilt_std: float = 1.0            # deg, per-demonstration std of the tilt angle
    axis_std: float = 1.0            # deg, per-axis std of the tilted orientation's error (rotation vector)
    upright_std: float = 1.5         # deg, per-axis std of the upright jug's orientation at the pour point
    loose_yaw: float = 180.0         # deg, the start's yaw is uniform over +- this
    loose_tilt: float = 4.0          # deg, per-axis std of the start's and end's tilt (a hand at rest)
    start_height: tuple[float, float] = (0.10, 0.17)  # m
    start_gap: float = 0.08          # m, least horizontal distance from the start to the pour point
    margin: float = 0.015            # m, the pour point and the cup from the workspace's edge
    arc_rise: float = 0.02           # m, most extra height of the transfer arc at mid-move
    arc_sideways: float = 0.015      # m, std of its sideways bow (clipped at 2 std)
    retreat: tuple[float, float] = (0.03, 0.06)  # m, range of the horizontal retreat from the cup
    milestone_std: float = 0.0005    # m, per-axis std of the precise points
    timing_spread: float = 0.25      # fraction: durations and speeds vary uniformly by +- this
    tremor: float = 0.15             # deg, amplitude of each of the tremor's sinusoids
    sensor_std: float = 0.05         # deg, per-axis std of the gimbal's reading noise
    poured_tilt: float = 60.0        # deg: a path whose jug tilts at least this far towards the cup pours

    @property
    def pour_point_radius(self) -> float:
        """m, horizontal distance of the pour point from the cup's axis."""
        return float(math.hypot(self.pour_offset[0], self.pour_offset[1]))


@dataclass(frozen=True)
class PourCheck:
    """What a pose path did in a pour scene (angles in degrees, distances in metres).

    The pour sample is the one of largest tilt (the jug's up axis from the vertical); its errors are
    measured against the intended pour pose (``pour_target``).
    """

    max_tilt: float                # deg, the largest tilt of the jug's up axis from the vertical
    towards_cup: bool              # at that sample the jug's top leans towards the cup's axis
    pour_index: int                # sample of the largest tilt
    position_error: float          # m, |grasp point - intended pour point| at the pour sample
    orientation_error: float       # deg, angle from the intended tilted orientation at the pour sample
    poured: bool                   # tilted >= poured_tilt towards the cup within 1 cm of the pour point


def check_pour(scenario: str, variant: str) -> None:
    check_variant(POUR_SCENARIOS, scenario, variant)


def random_pour_scene(rng: np.random.Generator, *, geometry: PourGeometry = PourGeometry()
                      ) -> tuple[dict[str, FloatArray], dict[str, FloatArray]]:
    """Fiducial positions (3,) m and orientations (the cup's yaw quaternion (4,)) for one scene.

    The cup's yaw is uniform over [-pi, pi); the cup and the pour point at any yaw stay ``margin``
    inside the workspace's footprint; the start is ``start_gap`` or more from the pour point
    (rejection sampling).
    """
    g = geometry
    half = np.array(g.workspace[:2]) / 2
    reach = half - g.margin - max(g.cup_radius, g.pour_point_radius)
    yaw = float(rng.uniform(-math.pi, math.pi))
    cup = np.array([*rng.uniform(-reach, reach), 0.0])
    pour = pour_point({"cup": cup}, {"cup": yaw_quaternion(yaw)}, geometry=g)
    start = start_away_from(rng, half, g.start_height, pour, g.start_gap,
                            "pour geometry: no start fits the workspace away from the pour point.")
    return {"start": start, "cup": cup}, {"cup": yaw_quaternion(yaw)}


def start_away_from(rng: np.random.Generator, half: FloatArray, heights: tuple[float, float], point: FloatArray,
                    gap: float, failure: str) -> FloatArray:
    """A start position in the workspace (``half`` its x, y half-extent, 2 cm in from the edge) at least
    ``gap`` from ``point`` in x, y (rejection sampling; InputError ``failure`` if none fits)."""
    for _ in range(10_000):
        start = np.array([*rng.uniform(-half + 0.02, half - 0.02), rng.uniform(*heights)])
        if np.linalg.norm(start[:2] - point[:2]) >= gap:
            return start
    raise InputError(failure)  # unreachable with the default geometries


def oriented_fiducial(scene: Mapping[str, FloatArray], orientations: Mapping[str, FloatArray] | None, name: str,
                      task: str, needed: tuple[str, ...]) -> tuple[FloatArray, FloatArray]:
    """The position (3,) m and unit quaternion (identity if none is given) of the scene's fiducial ``name``
    (SceneError naming what ``task`` needs when it is missing or not a finite 3-D position)."""
    if name not in scene:
        raise SceneError(f"scene has no fiducial '{name}'; {task} needs {', '.join(needed)}, got "
                         f"{', '.join(scene) or 'none'} (add it to the scene).")
    position = np.array(scene[name], dtype=np.float64)
    if position.shape != (3,) or not np.all(np.isfinite(position)):
        raise SceneError(f"fiducial '{name}' must be a finite 3-D position in m, got {scene[name]!r}.")
    q = np.asarray((orientations or {}).get(name, [0.0, 0.0, 0.0, 1.0]), dtype=np.float64)
    return position, q / np.linalg.norm(q)


def _cup_pose(scene: Mapping[str, FloatArray],
              orientations: Mapping[str, FloatArray] | None) -> tuple[FloatArray, FloatArray]:
    return oriented_fiducial(scene, orientations, "cup", "pour", POUR_FIDUCIALS)


def pour_point(scene: Mapping[str, FloatArray], orientations: Mapping[str, FloatArray] | None = None, *,
               geometry: PourGeometry = PourGeometry()) -> FloatArray:
    """m (3,), the intended grasp point while pouring: ``pour_offset`` in the cup's frame."""
    cup, q = _cup_pose(scene, orientations)
    return cup + rotation_matrix(q, 3) @ np.array(geometry.pour_offset)


def pour_target(scene: Mapping[str, FloatArray], orientations: Mapping[str, FloatArray] | None = None, *,
                variant: str = "correct", geometry: PourGeometry = PourGeometry()) -> tuple[FloatArray, FloatArray]:
    """The intended pour pose: the grasp point (3,) m and the jug's tilted orientation (4,) (x, y, z, w),
    tool -> world, R_cup R_y(tilt) (the upright R_cup for ``no-tilt``, R_cup R_y(-tilt) for ``wrong-way``)."""
    from scipy.spatial.transform import Rotation

    check_pour("pour", variant)
    _, q = _cup_pose(scene, orientations)
    angle = {"correct": 1.0, "no-tilt": 0.0, "wrong-way": -1.0, "wobble": 1.0}[variant] * geometry.tilt
    tilted = Rotation.from_quat(q) * Rotation.from_rotvec([0.0, math.radians(angle), 0.0])
    return pour_point(scene, orientations, geometry=geometry), tilted.as_quat()


def pour_checks(positions: FloatArray, orientations: FloatArray, scene: Mapping[str, FloatArray],
                scene_orientations: Mapping[str, FloatArray] | None = None, *,
                geometry: PourGeometry = PourGeometry()) -> PourCheck:
    """Did a pose path (positions (n, 3) m, orientations (n, 4) x, y, z, w) pour into the cup, and how
    close to the intended pour pose (the correct variant's) was it at its most tilted sample?"""
    from scipy.spatial.transform import Rotation

    path = np.asarray(positions, dtype=np.float64)
    q = np.asarray(orientations, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 3 or q.shape != (len(path), 4) or len(path) < 1:
        raise InputError(f"pour checks need positions (n, 3) and orientations (n, 4), got {path.shape} "
                         f"and {q.shape}.")
    rotations = Rotation.from_quat(q)
    up = rotations.apply([0.0, 0.0, 1.0])
    tilt = np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))
    index = int(np.argmax(tilt))
    cup, _ = _cup_pose(scene, scene_orientations)
    towards = float(np.dot(up[index, :2], cup[:2] - path[index, :2])) > 0
    target_position, target_q = pour_target(scene, scene_orientations, geometry=geometry)
    error = (Rotation.from_quat(target_q).inv() * rotations[index]).magnitude()
    position_error = float(np.linalg.norm(path[index] - target_position))
    return PourCheck(max_tilt=float(tilt[index]), towards_cup=towards, pour_index=index,
                     position_error=position_error, orientation_error=float(np.degrees(error)),
                     poured=bool(tilt[index] >= geometry.poured_tilt and towards and position_error <= 0.01))


class _PoseScript(MoveScript):
    """Position moves (ripcli.simulate.moves) and orientation moves (minimum-jerk slerps from the
    orientation in force to a key orientation), each starting when the last of its kind ends."""

    def __init__(self, start: FloatArray, orientation: FloatArray, rng: np.random.Generator,
                 geometry: PourGeometry) -> None:
        super().__init__(start, rng, geometry)
        self.orientation0 = np.array(orientation, dtype=np.float64)
        self.turns: list[tuple[float, float, FloatArray]] = []  # (begin, duration, target quaternion)

    def turn(self, target: FloatArray, begin: float, duration: float) -> None:
        """Slerp to ``target`` (4,) from ``begin`` s over ``duration`` s (orientation only)."""
        self.turns.append((begin, duration, np.asarray(target, dtype=np.float64)))

    def turn_now(self, target: FloatArray, base: float) -> None:
        """An orientation move while the position holds: the timeline waits for it."""
        duration = base * self.spread()
        self.turn(target, self.free_at, duration)
        self.free_at += duration

    def orientations(self, times: FloatArray) -> FloatArray:
        """(n, 4) the planned orientation at ``times``: the geodesic from each key to the next."""
        from scipy.spatial.transform import Rotation

        out = np.broadcast_to(self.orientation0, (len(times), 4)).copy()
        current = Rotation.from_quat(self.orientation0)
        for begin, duration, target in sorted(self.turns, key=lambda turn: turn[0]):
            step = (current.inv() * Rotation.from_quat(target)).as_rotvec()
            tau = np.clip((times - begin) / duration, 0.0, 1.0)
            later = times >= begin
            moved = current * Rotation.from_rotvec(minimum_jerk(tau[later])[:, None] * step)
            out[later] = moved.as_quat()
            current = Rotation.from_quat(target)
        return out


def _rotvec_noise(rng: np.random.Generator, std_deg: float) -> FloatArray:
    return rng.normal(0.0, math.radians(std_deg), size=3)


def plan_pour(scene: Mapping[str, FloatArray], orientations: Mapping[str, FloatArray] | None = None, *,
              rng: np.random.Generator, variant: str = "correct", rate: float = 1000.0,
              geometry: PourGeometry = PourGeometry()) -> tuple[FloatArray, FloatArray, FloatArray,
                                                                tuple[tuple[str, float], ...]]:
    """The demonstrator's plan: times (n,) s at ``rate``, set points (n, 3) m, the hand's orientation
    (n, 4) (x, y, z, w, tremor included) and the milestones (name, time s) in order."""
    from scipy.spatial.transform import Rotation

    check_pour("pour", variant)
    g = geometry
    if "start" not in scene:
        raise SceneError(f"scene has no fiducial 'start'; pour needs {', '.join(POUR_FIDUCIALS)}.")
    start = np.array(scene["start"], dtype=np.float64)
    cup, cup_q = _cup_pose(scene, orientations)
    cup_rotation = Rotation.from_quat(cup_q)
    def rest(base: Rotation, yaw: float) -> FloatArray:  # a hand at rest: loosely upright, turned by yaw
        return (Rotation.from_rotvec(_rotvec_noise(rng, g.loose_tilt) * [1.0, 1.0, 0.0])
                * Rotation.from_rotvec([0.0, 0.0, yaw]) * base).as_quat()

    start_q = rest(Rotation.identity(), float(rng.uniform(-1.0, 1.0)) * math.radians(g.loose_yaw))
    script = _PoseScript(start, start_q, rng, g)
    script.pause(0.5)
    script.mark("start")

    pour = pour_point(scene, orientations, geometry=g) + rng.normal(0.0, g.milestone_std, size=3)
    travel = pour[:2] - script.at[:2]
    across = np.array([-travel[1], travel[0], 0.0]) / max(float(np.linalg.norm(travel)), 1e-9)
    sideways = float(np.clip(rng.normal(0.0, g.arc_sideways), -2 * g.arc_sideways, 2 * g.arc_sideways))
    bow = sideways * across + [0.0, 0.0, rng.uniform(0.0, g.arc_rise)]
    begin = begin_carry = script.free_at
    carry = script.move(pour, 0.5, 0.35, bow=bow)
    upright = (cup_rotation * Rotation.from_rotvec(_rotvec_noise(rng, g.upright_std))).as_quat()
    script.turn(upright, begin + 0.1 * carry, 0.8 * carry)  # turning to face the cup on the way
    script.mark("pour_point")
    script.pause(0.25)

    sign = {"correct": 1.0, "no-tilt": 0.0, "wrong-way": -1.0, "wobble": 1.0}[variant]
    angle = math.radians(g.tilt + rng.normal(0.0, g.tilt_std))
    tilted = (cup_rotation * Rotation.from_rotvec([0.0, sign * angle, 0.0])
              * Rotation.from_rotvec(_rotvec_noise(rng, g.axis_std))).as_quat()
    script.turn_now(tilted if sign else upright, 0.7)
    script.mark("pour")
    script.pause(0.9)
    script.turn_now(upright, 0.6)
    script.mark("upright")
    script.pause(0.15)

    away = -np.array(travel) / max(float(np.linalg.norm(travel)), 1e-9)
    half = np.array(g.workspace[:2]) / 2 - g.margin
    end = pour + [*(rng.uniform(*g.retreat) * away), rng.uniform(0.0, 0.03)]
    end[:2] = np.clip(end[:2], -half, half)
    end[2] = min(end[2], g.workspace[2] - g.margin)
    begin = script.free_at
    leave = script.move(end, 0.4, 0.3)
    script.turn(rest(cup_rotation, float(rng.uniform(-0.5, 0.5))), begin + 0.2 * leave, 0.7 * leave)
    script.pause(0.3)

    times = np.arange(sample_count(script.free_at, rate)) / rate
    planned = Rotation.from_quat(script.orientations(times))
    frequencies = rng.uniform(4.0, 9.0, size=(2, 3))
    phases = rng.uniform(0.0, 2 * math.pi, size=(2, 3))
    tremor = math.radians(g.tremor) * np.sin(2 * math.pi * frequencies[None] * times[:, None, None]
                                             + phases[None]).sum(axis=1)
    if variant == "wobble":  # mid-carry: tau in [0.25, 0.75] of the carry, a sin^2 envelope
        tau = np.clip(((times - begin_carry) / carry - 0.25) / 0.5, 0.0, 1.0)
        rock = math.radians(WOBBLE_DEGREES) * np.sin(math.pi * tau) ** 2 * np.sin(2 * math.pi * WOBBLE_HZ
                                                                                 * (times - begin_carry))
        planned = planned * Rotation.from_rotvec(np.column_stack([rock, 0.0 * rock, 0.0 * rock]))
    hand = (planned * Rotation.from_rotvec(tremor)).as_quat()
    return times, script.setpoints(times), hand, tuple(script.events)


def synthesise_pour(scenario: str = "pour", *, rng: np.random.Generator, variant: str = "correct",
                    rate: float = 1000.0, scene: Mapping[str, FloatArray] | None = None,
                    orientations: Mapping[str, FloatArray] | None = None,
                    stylus: StylusParameters = _DEFAULT_STYLUS,
                    geometry: PourGeometry = PourGeometry()) -> Demonstration:
    """One pouring demonstration logged at ``rate`` Hz: positions from the simulated stylus, the jug's
    orientation from the hand (the Phantom's gimbal is passive: it reads, the hand turns it) with the
    gimbal's sensor noise. Draws from ``rng``: the scene (when ``scene`` is None), the plan, the
    stylus's noise, the gimbal's noise. ``orientations``: the given scene's cup quaternion (default:
    yaw 0)."""
    from scipy.spatial.transform import Rotation

    check_pour(scenario, variant)
    if not (0 < rate <= stylus.rate):
        raise InputError(f"log rate must be in (0, {stylus.rate:g}] Hz (the servo rate), got {rate} "
                         f"(use a lower --rate).")
    if scene is None:
        scene, orientations = random_pour_scene(rng, geometry=geometry)
    cup, cup_q = _cup_pose(scene, orientations)
    times, setpoints, hand, _ = plan_pour(scene, {"cup": cup_q}, rng=rng, variant=variant, rate=stylus.rate,
                                          geometry=geometry)
    run = simulate(times, setpoints, stylus, rng=rng)
    n_log = sample_count(run.times[-1], rate)
    ticks = np.floor(np.arange(n_log) * (stylus.rate / rate) + 1e-9).astype(np.int64)
    ticks = ticks[ticks < len(run.times)]
    if len(ticks) < 2:
        raise InputError(f"log rate {rate:g} Hz gives {len(ticks)} sample over this {run.times[-1]:.3f} s "
                         f"demonstration; need at least 2 (use a higher --rate).")
    read = Rotation.from_quat(hand[ticks]) * Rotation.from_rotvec(
        rng.normal(0.0, math.radians(geometry.sensor_std), size=(len(ticks), 3)))
    tracks = {"start": FiducialTrack.fixed(np.array(scene["start"], dtype=np.float64)),
              "cup": FiducialTrack.fixed(cup, cup_q)}
    metadata: dict[str, object] = {"scenario": scenario, "variant": variant, "rate": float(rate),
                                   "source": "synth", "units": "m", "n_dims": 3}
    return Demonstration(times=run.times[ticks] - run.times[0], positions=run.positions[ticks],
                         fiducials=tracks, start_ns=0, metadata=metadata, orientations=read.as_quat())


PoseScript = _PoseScript  # the demonstrator's pose script, shared with ripcli.simulate.brush
