"""Loop-round-a-post scenarios whose timing varies (``record synth --scenario loop-2d-30`` ...).

Simulation module (numpy). A demonstration rests at ``start``, spirals in to a circle of radius
44-55 mm round ``post``, follows it and spirals out to ``goal``, sweeping 340 degrees about the post
(start and goal 10 degrees either side of the post's -x axis, 12 cm from it; 3-D: the loop rises and
falls by 2 cm). Its clock is warped: the phase runs at 1 + v c sin(2 pi tau + psi) of its mean rate
(|c| = 1: the speed varies by +-v along the loop, not only overall), and the whole lasts
3 s x U(1 - v, 1 + v); v is 0.15 or 0.30 by scenario. Variants:
``correct``; ``slow`` (the same shape at 1.25 (1 + v) x 3 s, slower than any of the others); and the
wrong shapes ``shrunk`` (0.8x the radius), ``partial`` (250 of the 340 degrees, then straight to the
goal) and ``square`` (a square of the circle's half-width). Positions carry 0.2 mm sensor noise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.units import sample_count

LOOP_SCENARIOS: dict[str, tuple[int, float]] = {  # name: (dimensions, timing variation v)
    "loop-2d-15": (2, 0.15), "loop-2d-30": (2, 0.30), "loop-3d-15": (3, 0.15), "loop-3d-30": (3, 0.30)}
LOOP_VARIANTS = ("correct", "slow", "shrunk", "partial", "square")
LOOP_FIDUCIALS = ("start", "goal", "post")


@dataclass(frozen=True)
class LoopGeometry:
    radius: tuple[float, float] = (0.044, 0.055)  # m, the circle's radius, uniform per demonstration
    reach: float = 0.12         # m, start and goal from the post
    gate: float = 10.0          # degrees, start and goal either side of the post's -x axis
    duration: float = 3.0       # s, mean duration of the movement
    rest: float = 0.3           # s at rest before and after it
    ramp: float = 0.12          # share of the sweep spent spiralling in (and out)
    lift: float = 0.02          # m, 3-D: the loop's rise at its middle
    noise: float = 2e-4         # m, sensor noise (std per axis)
    shrink: float = 0.8         # the shrunk variant's radius factor
    partial_cut: float = 90.0   # degrees the partial variant leaves out


def random_loop_scene(rng: np.random.Generator, n_dims: int, geometry: LoopGeometry = LoopGeometry()
                      ) -> dict[str, FloatArray]:
    """Fiducials (n_dims,) m: the post anywhere in a 40 cm square, start and goal round it on its -x side.

    The layout keeps its orientation: every point of the ring round the post is passed by every
    demonstration, so with the layout turned at random one of them is taken for a RIP of the post at
    a different phase of each demonstration's loop (found so: a RIP 48 mm from the post, spread 3 mm)."""
    post = rng.uniform(-0.2, 0.2, 2)
    yaw = 0.0
    scene = {"post": post}
    for name, sign in (("start", 1.0), ("goal", -1.0)):
        angle = yaw + np.pi + sign * np.radians(geometry.gate)
        scene[name] = post + geometry.reach * np.array([np.cos(angle), np.sin(angle)])
    if n_dims == 3:
        scene = {name: np.append(p, 0.0) for name, p in scene.items()}
    return scene


def phase_warp(tau: FloatArray, v: float, sign: float, psi: float) -> FloatArray:
    """tau in [0, 1] -> [0, 1], monotone, derivative 1 + v sign sin(2 pi tau + psi) in [1 - v, 1 + v]."""
    return tau + v * sign * (np.cos(psi) - np.cos(2 * np.pi * tau + psi)) / (2 * np.pi)


def _smoothstep(u: FloatArray) -> FloatArray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10 - 15 * u + 6 * u * u)


def loop_path(phase: FloatArray, scene: Mapping[str, FloatArray], radius: float, variant: str,
              geometry: LoopGeometry = LoopGeometry()) -> FloatArray:
    """Positions (n, d) at phases in [0, 1] along the variant's shape (module docstring)."""
    g = geometry
    post, start, goal = (np.asarray(scene[k], dtype=np.float64) for k in ("post", "start", "goal"))
    a_start = np.arctan2(*(start - post)[1::-1])
    a_goal = np.arctan2(*(goal - post)[1::-1])
    sweep = (a_goal - a_start) % (2 * np.pi)  # counter-clockwise, the long way round
    if variant == "shrunk":
        radius *= g.shrink
    share, cut = 1.0, 1.0  # of the sweep the loop covers; of the phase it takes
    if variant == "partial":
        share, cut = 1.0 - np.radians(g.partial_cut) / sweep, 0.8
    u = np.clip(phase / cut, 0.0, 1.0)
    angle = a_start + u * sweep * share
    blend = np.minimum(_smoothstep(u * share / g.ramp), _smoothstep((1.0 - u) * share / g.ramp))
    circle = np.full(len(angle), radius)
    if variant == "square":
        relative = angle - a_start
        circle = radius / np.maximum(np.abs(np.cos(relative)), np.abs(np.sin(relative)))
    rho = g.reach + (circle - g.reach) * blend
    xy = post[:2] + rho[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    if variant == "partial":  # from where the loop stops (at the reach), straight to the goal
        end_angle = a_start + sweep * share
        last = post[:2] + g.reach * np.array([np.cos(end_angle), np.sin(end_angle)])
        chord = _smoothstep((phase - cut) / (1.0 - cut))[:, None]
        xy = np.where((phase > cut)[:, None], last + chord * (goal[:2] - last), xy)
    if len(post) == 2:
        return xy
    return np.column_stack([xy, post[2] + g.lift * np.sin(np.pi * np.clip(phase, 0.0, 1.0))])


def synthesise_loop(scenario: str, *, rng: np.random.Generator, variant: str = "correct", rate: float = 100.0,
                    scene: Mapping[str, FloatArray] | None = None,
                    geometry: LoopGeometry = LoopGeometry()) -> Demonstration:
    """One demonstration of a loop scenario. Draws from ``rng`` in this order: the scene (unless given),
    the radius, the duration, the warp's sign and phase, the sensor noise."""
    n_dims, v = LOOP_SCENARIOS[scenario]
    g = geometry
    fiducials = dict(scene) if scene is not None else random_loop_scene(rng, n_dims, g)
    radius = rng.uniform(*g.radius)
    duration = g.duration * rng.uniform(1 - v, 1 + v)
    sign, psi = (1.0 if rng.random() < 0.5 else -1.0), rng.uniform(0.0, 2 * np.pi)
    if variant == "slow":
        duration = g.duration * 1.25 * (1 + v)
    total = duration + 2 * g.rest
    times = np.arange(sample_count(total, rate)) / rate
    tau = np.clip((times - g.rest) / duration, 0.0, 1.0)
    warped = phase_warp(tau, v, sign, psi)
    phase = warped * warped * warped * (10 - 15 * warped + 6 * warped * warped)  # minimum jerk: at rest at the ends
    positions = loop_path(phase, fiducials, radius, variant, g)
    positions = positions + rng.normal(0.0, g.noise, positions.shape)
    tracks = {name: FiducialTrack.fixed(np.asarray(fiducials[name], dtype=np.float64)) for name in LOOP_FIDUCIALS}
    metadata: dict[str, object] = {"scenario": scenario, "variant": variant, "rate": float(rate),
                                   "source": "synth", "units": "m", "n_dims": n_dims}
    return Demonstration(times=times, positions=positions, fiducials=tracks, start_ns=0, metadata=metadata)


def loop_measures(positions: FloatArray, post: FloatArray, radius: float | None = None) -> tuple[float, float]:
    """(radius m, arc degrees) of a path round a post: the median distance (in the plane) from the post over
    the middle half of the angle it sweeps, and the angle it sweeps while within 20 % of ``radius``
    (default: its own) -- on the circle, not spiralling in or cutting across."""
    relative = np.asarray(positions, dtype=np.float64)[:, :2] - np.asarray(post, dtype=np.float64)[:2]
    angle = np.unwrap(np.arctan2(relative[:, 1], relative[:, 0]))
    swept = angle - angle[0]
    total = swept[-1]
    middle = (swept >= 0.25 * total) & (swept <= 0.75 * total) if total > 0 else np.ones(len(swept), bool)
    distance = np.linalg.norm(relative, axis=1)
    own = float(np.median(distance[middle]))
    reference = own if radius is None else radius
    on = np.abs(distance - reference) <= 0.2 * reference
    both = on[1:] & on[:-1]
    return own, float(np.degrees(np.abs(np.diff(angle))[both].sum()))
