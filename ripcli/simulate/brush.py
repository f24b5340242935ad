r"""Synthesised brush demonstrations: a tool angle that is precise where the position is loose (issue 30,
goal 2: "a RIP can be precise in orientation and loose in position").

Core module (numpy, scipy's ``Rotation``). A demonstrator holds a brush (the stylus tip is the brush's
tip; the stylus's gimbal reads its orientation) and:

1. waits at ``start`` (a dwell, the brush loosely upright with a loose yaw);
2. carries it, as it was held at the start, to ``hover`` above a point ``touch`` along the canvas's +x
   axis that varies uniformly by +-``touch_range`` (40 mm) from demonstration to demonstration;
3. lowers it onto the canvas there, leaning it on the way down to ``angle`` (45 deg) about the
   canvas's own +y axis (the brush leans along +x, the stroke's direction), strokes ``stroke`` (10 mm)
   along +x holding the angle, and lifts off, straightening it loosely (a random yaw) on the way up;
4. carries it away to a loose end point and stops.

The canvas is an oriented fiducial (its centre and its yaw about +z, uniform over +-180 deg), so the
angle is fixed in the canvas's frame and turns with it in the world; no position is repeated to within
the RIP tolerance but the start (the touch varies by +-40 mm along the stroke), so the behaviour's
milestone is an orientation: an orientation-only RIP (ripcli.characterise.orientation, docs/design.md
"Orientation-only RIPs").

Variants: ``correct``; ``wrong-angle`` (the same moves and timing, the angle off by WRONG_DEGREES (30)).
The demonstrator's care is the pour's (ripcli.simulate.pour): minimum-jerk moves through the simulated
PD stylus, +-25 % timing, minimum-jerk slerps, the angle's std ``angle_std`` and its axis's ``axis_std``,
a 4-9 Hz tremor and the gimbal's sensor noise.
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
from ripcli.simulate.pour import PoseScript, oriented_fiducial, start_away_from
from ripcli.simulate.stylus import StylusParameters, simulate
from ripcli.simulate.variants import check_variant

BRUSH_SCENARIOS: dict[str, tuple[str, ...]] = {"brush": ("correct", "wrong-angle")}
BRUSH_FIDUCIALS = ("canvas", "start")
WRONG_DEGREES = 30.0

_DEFAULT_STYLUS = StylusParameters()


@dataclass(frozen=True)
class BrushGeometry:
    """The scene, the stroke and the demonstrator's precision and looseness (m, s, deg)."""

    workspace: tuple[float, float, float] = (0.381, 0.267, 0.191)  # m, the Phantom's box (table z = 0)
    surface: float = 0.01            # m, the canvas's surface above its fiducial (the table)
    touch: float = 0.0               # m, the touch point's mean along the canvas's +x from its centre
    touch_range: float = 0.04        # m, the touch point varies uniformly by +- this along +x
    stroke: float = 0.01             # m, the stroke's length along +x (short: strokes +-40 mm apart do not cross)
    hover: float = 0.04              # m, above the touch point where the brush comes down from
    angle: float = 45.0              # deg, the brush's lean about the canvas's +y axis
    angle_std: float = 1.0           # deg, per-demonstration std of the angle
    axis_std: float = 1.0            # deg, per-axis std of the held orientation's error (rotation vector)
    loose_yaw: float = 180.0         # deg, the start's yaw is uniform over +- this
    loose_tilt: float = 4.0          # deg, per-axis std of the start's and end's tilt
    start_height: tuple[float, float] = (0.10, 0.17)  # m
    start_gap: float = 0.08          # m, least horizontal distance from the start to the canvas
    margin: float = 0.04             # m, the stroke from the workspace's edge
    arc_rise: float = 0.02           # m
    arc_sideways: float = 0.015      # m
    retreat: tuple[float, float] = (0.04, 0.08)  # m, the end's distance from the lift-off
    milestone_std: float = 0.0005    # m, per-axis std of the surface contact (height)
    timing_spread: float = 0.25
    tremor: float = 0.15
    sensor_std: float = 0.05


def check_brush(scenario: str, variant: str) -> None:
    check_variant(BRUSH_SCENARIOS, scenario, variant)


def random_brush_scene(rng: np.random.Generator, *, geometry: BrushGeometry = BrushGeometry()
                       ) -> tuple[dict[str, FloatArray], dict[str, FloatArray]]:
    """Fiducial positions (3,) m and orientations (the canvas's yaw quaternion) for one scene."""
    g = geometry
    half = np.array(g.workspace[:2]) / 2
    reach = half - g.margin - (abs(g.touch) + g.touch_range + g.stroke)
    yaw = float(rng.uniform(-math.pi, math.pi))
    canvas = np.array([*rng.uniform(-reach, reach), 0.0])
    start = start_away_from(rng, half, g.start_height, canvas, g.start_gap,
                            "brush geometry: no start fits the workspace away from the canvas.")
    return {"canvas": canvas, "start": start}, {"canvas": yaw_quaternion(yaw)}


def _canvas_pose(scene: Mapping[str, FloatArray],
                 orientations: Mapping[str, FloatArray] | None) -> tuple[FloatArray, FloatArray]:
    return oriented_fiducial(scene, orientations, "canvas", "brush", BRUSH_FIDUCIALS)


def brush_target(scene: Mapping[str, FloatArray], orientations: Mapping[str, FloatArray] | None = None, *,
                 variant: str = "correct", geometry: BrushGeometry = BrushGeometry()) -> FloatArray:
    """The intended brush orientation on the canvas (4,) x, y, z, w, tool -> world: R_canvas R_y(angle)
    (R_y(angle + WRONG_DEGREES) for ``wrong-angle``)."""
    from scipy.spatial.transform import Rotation

    check_brush("brush", variant)
    _, q = _canvas_pose(scene, orientations)
    angle = geometry.angle + (WRONG_DEGREES if variant == "wrong-angle" else 0.0)
    return (Rotation.from_quat(q) * Rotation.from_rotvec([0.0, math.radians(angle), 0.0])).as_quat()


def contact_height(positions: FloatArray, scene: Mapping[str, FloatArray],
                   geometry: BrushGeometry = BrushGeometry()) -> FloatArray:
    """m (n,): the brush tip's height above the canvas's surface."""
    canvas = np.asarray(scene["canvas"], dtype=np.float64)
    return np.asarray(positions, dtype=np.float64)[:, 2] - canvas[2] - geometry.surface


def plan_brush(scene: Mapping[str, FloatArray], orientations: Mapping[str, FloatArray] | None = None, *,
               rng: np.random.Generator, variant: str = "correct", rate: float = 1000.0,
               geometry: BrushGeometry = BrushGeometry()) -> tuple[FloatArray, FloatArray, FloatArray,
                                                                  tuple[tuple[str, float], ...]]:
    """The demonstrator's plan: times (n,) s, set points (n, 3) m, the hand's orientation (n, 4) and the
    milestones (name, time s) in order."""
    from scipy.spatial.transform import Rotation

    check_brush("brush", variant)
    g = geometry
    if "start" not in scene:
        raise SceneError(f"scene has no fiducial 'start'; brush needs {', '.join(BRUSH_FIDUCIALS)}.")
    start = np.array(scene["start"], dtype=np.float64)
    canvas, canvas_q = _canvas_pose(scene, orientations)
    canvas_rotation = Rotation.from_quat(canvas_q)
    axes = rotation_matrix(canvas_q, 3)

    def noise(std: float) -> FloatArray:
        return rng.normal(0.0, math.radians(std), size=3)

    def rest(base: Rotation, yaw: float) -> FloatArray:
        return (Rotation.from_rotvec(noise(g.loose_tilt) * [1.0, 1.0, 0.0])
                * Rotation.from_rotvec([0.0, 0.0, yaw]) * base).as_quat()

    script = PoseScript(start, rest(Rotation.identity(), float(rng.uniform(-1.0, 1.0)) * math.radians(g.loose_yaw)),
                        rng, g)
    script.pause(0.5)
    script.mark("start")
    along = g.touch + float(rng.uniform(-g.touch_range, g.touch_range))
    touch = canvas + axes @ np.array([along, 0.0, g.surface]) + [0.0, 0.0, rng.normal(0.0, g.milestone_std)]
    above = touch + [0.0, 0.0, g.hover]
    travel = above[:2] - script.at[:2]
    across = np.array([-travel[1], travel[0], 0.0]) / max(float(np.linalg.norm(travel)), 1e-9)
    sideways = float(np.clip(rng.normal(0.0, g.arc_sideways), -2 * g.arc_sideways, 2 * g.arc_sideways))
    script.move(above, 0.5, 0.35, bow=sideways * across + [0.0, 0.0, rng.uniform(0.0, g.arc_rise)])
    angle = math.radians(g.angle + (WRONG_DEGREES if variant == "wrong-angle" else 0.0)
                         + rng.normal(0.0, g.angle_std))
    held = (canvas_rotation * Rotation.from_rotvec([0.0, angle, 0.0])
            * Rotation.from_rotvec(noise(g.axis_std))).as_quat()
    begin = script.free_at
    descent = script.move(touch, 0.3, 0.15)
    script.turn(held, begin, 0.9 * descent)  # leaning the brush onto the canvas as it comes down
    script.mark("touch")
    script.move(touch + axes @ np.array([g.stroke, 0.0, 0.0]), 0.3, 0.1)
    script.mark("stroke")
    begin = script.free_at
    lift = script.move(script.at + [0.0, 0.0, g.hover], 0.3, 0.15)
    script.turn(rest(Rotation.identity(), float(rng.uniform(-1.0, 1.0)) * math.radians(g.loose_yaw)),
                begin + 0.1 * lift, 0.9 * lift)  # and straightening it, loosely, as it lifts off
    away = -travel / max(float(np.linalg.norm(travel)), 1e-9)
    half = np.array(g.workspace[:2]) / 2 - 0.015
    end = script.at + [*(rng.uniform(*g.retreat) * away), rng.uniform(0.0, 0.03)]
    end[:2] = np.clip(end[:2], -half, half)
    end[2] = min(end[2], g.workspace[2] - 0.015)
    script.move(end, 0.4, 0.3)
    script.pause(0.3)

    times = np.arange(sample_count(script.free_at, rate)) / rate
    planned = Rotation.from_quat(script.orientations(times))
    frequencies = rng.uniform(4.0, 9.0, size=(2, 3))
    phases = rng.uniform(0.0, 2 * math.pi, size=(2, 3))
    tremor = math.radians(g.tremor) * np.sin(2 * math.pi * frequencies[None] * times[:, None, None]
                                             + phases[None]).sum(axis=1)
    hand = (planned * Rotation.from_rotvec(tremor)).as_quat()
    return times, script.setpoints(times), hand, tuple(script.events)


def synthesise_brush(scenario: str = "brush", *, rng: np.random.Generator, variant: str = "correct",
                     rate: float = 1000.0, scene: Mapping[str, FloatArray] | None = None,
                     orientations: Mapping[str, FloatArray] | None = None,
                     stylus: StylusParameters = _DEFAULT_STYLUS,
                     geometry: BrushGeometry = BrushGeometry()) -> Demonstration:
    """One brush demonstration logged at ``rate`` Hz (as ripcli.simulate.pour.synthesise_pour: positions
    from the simulated stylus, the orientation from the hand through the passive gimbal, with its noise).
    Draws from ``rng``: the scene (when ``scene`` is None), the plan, the stylus's and gimbal's noise."""
    from scipy.spatial.transform import Rotation

    check_brush(scenario, variant)
    if not (0 < rate <= stylus.rate):
        raise InputError(f"log rate must be in (0, {stylus.rate:g}] Hz (the servo rate), got {rate} "
                         f"(use a lower --rate).")
    if scene is None:
        scene, orientations = random_brush_scene(rng, geometry=geometry)
    canvas, canvas_q = _canvas_pose(scene, orientations)
    times, setpoints, hand, _ = plan_brush(scene, {"canvas": canvas_q}, rng=rng, variant=variant,
                                           rate=stylus.rate, geometry=geometry)
    run = simulate(times, setpoints, stylus, rng=rng)
    n_log = sample_count(run.times[-1], rate)
    ticks = np.floor(np.arange(n_log) * (stylus.rate / rate) + 1e-9).astype(np.int64)
    ticks = ticks[ticks < len(run.times)]
    if len(ticks) < 2:
        raise InputError(f"log rate {rate:g} Hz gives {len(ticks)} sample over this {run.times[-1]:.3f} s "
                         f"demonstration; need at least 2 (use a higher --rate).")
    read = Rotation.from_quat(hand[ticks]) * Rotation.from_rotvec(
        rng.normal(0.0, math.radians(geometry.sensor_std), size=(len(ticks), 3)))
    tracks = {"canvas": FiducialTrack.fixed(canvas, canvas_q),
              "start": FiducialTrack.fixed(np.array(scene["start"], dtype=np.float64))}
    metadata: dict[str, object] = {"scenario": scenario, "variant": variant, "rate": float(rate),
                                   "source": "synth", "units": "m", "n_dims": 3}
    return Demonstration(times=run.times[ticks] - run.times[0], positions=run.positions[ticks],
                         fiducials=tracks, start_ns=0, metadata=metadata, orientations=read.as_quat())
