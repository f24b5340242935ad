r"""Synthesised demonstrations that go round an object the scene file does not declare (issue 27, goal 1).

Core module (numpy; the stylus uses scipy.signal). A demonstrator moves between declared fiducials, and
half-way a post (a vertical cylinder, or a disc in 2-D) stands in the way. It is *not* a fiducial: each
demonstration takes one of a few routes round it -- left, right, over, or a wider or higher variant --
and records the post only as ground truth in its metadata (``ground_truth``), so a model can learn the
routes only from the paths. Which route demonstration ``index`` takes is fixed by the variant:

* ``balanced``: route ``index % R`` (R routes, equal counts);
* ``unbalanced``: the pattern (0, 0, 1, ..., R-1) repeated: route 0 has about twice any other's count;
* ``unbalanced-last``: the same with route R-1 the majority (so "the first route" is not the answer);
* ``dominant``: the pattern (R-1, 0, R-1, 1, ..., R-1, R-2) repeated: route R-1 takes just over half and
  the others share the rest (3 routes, 9 demonstrations: 2/2/5);
* ``through``: a wrong variant, straight through the post (no detour);
* ``skip-press`` (press-then-drop only): a wrong variant, no press at the button.

Scenarios (:data:`DETOUR_SCENARIOS`, their routes in :data:`ROUTES`):

* ``detour-2``, ``detour-3``, ``detour-4``: a 3-D press-then-drop: from ``start`` (a dwell) down onto the
  ``button`` (a short press), up, across to the ``bin`` past the post, down into the bin (a drop) and up;
  routes left / right (2), + over (3), + high-left (4): routes that differ in side or in height;
* ``reach-2``, ``reach-3``: a 2-D reach from ``start`` to ``target`` (a pause) past a disc; routes
  left / right (2), + wide-left (3);
* ``turned-3``: ``detour-3``'s task and routes in a scene turned about the vertical by a random angle
  (uniform over the full turn, about the scene's centre), in every demonstration and every new scene:
  left and right are the line's, not the world's.

Each route's detour is a via point 70 mm (+-8 mm per demonstration) from the straight line at the post
(or above its top), two minimum-jerk moves blended through it, so the demonstrations pass the post's axis
at about 55-80 mm; durations and speeds vary by
+-``timing_spread``, scenes by the ranges below, and the stylus adds its dynamics and noise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.units import sample_count
from ripcli.errors import InputError
from ripcli.simulate.stylus import StylusParameters, simulate
from ripcli.simulate.variants import check_variant

# route: (lateral sign, height step): lateral offsets of DETOUR m left (+) / right (-) of the line's
# direction, and heights of DETOUR m above the side routes' transfer height, at the post
ROUTES: dict[str, tuple[tuple[str, tuple[float, float]], ...]] = {
    "detour-2": (("left", (1.0, 0.0)), ("right", (-1.0, 0.0))),
    "detour-3": (("left", (1.0, 0.0)), ("right", (-1.0, 0.0)), ("over", (0.0, 1.0))),
    "detour-4": (("left", (1.0, 0.0)), ("right", (-1.0, 0.0)), ("over", (0.0, 1.0)), ("high-left", (1.0, 1.0))),
    "reach-2": (("left", (1.0, 0.0)), ("right", (-1.0, 0.0))),
    "reach-3": (("left", (1.0, 0.0)), ("right", (-1.0, 0.0)), ("wide-left", (2.0, 0.0))),
    "turned-3": (("left", (1.0, 0.0)), ("right", (-1.0, 0.0)), ("over", (0.0, 1.0))),
}
_VARIANTS_3D = ("balanced", "unbalanced", "unbalanced-last", "dominant", "through", "skip-press")
_VARIANTS_2D = ("balanced", "unbalanced", "unbalanced-last", "dominant", "through")
DETOUR_SCENARIOS: dict[str, tuple[str, ...]] = {
    name: _VARIANTS_2D if name.startswith("reach") else _VARIANTS_3D for name in ROUTES}
DETOUR_FIDUCIALS = {"detour": ("start", "button", "bin"), "reach": ("start", "target"),
                    "turned": ("start", "button", "bin")}

_DEFAULT_STYLUS = StylusParameters()
_BLEND = 0.3  # fraction of the move to a via point that the move on from it overlaps


@dataclass(frozen=True)
class DetourGeometry:
    """The scenes' ranges, the post, the detours and the demonstrator's looseness (m, s)."""

    detour: float = 0.07              # m, a route's offset from the straight line at the post
    detour_jitter: float = 0.008      # m, most per-demonstration change of that offset
    post_radius: float = 0.025        # m
    post_height: float = 0.10         # m (3-D): the side routes pass below its top, "over" above it
    transfer_height: float = 0.08     # m (3-D): the side routes' height, +- height_jitter
    height_jitter: float = 0.01       # m
    press_height: float = 0.02        # m, the press point above the button's fiducial
    drop_height: float = 0.03         # m, the drop point above the bin's fiducial
    milestone_std: float = 0.0005     # m, per-axis std of the precise points
    timing_spread: float = 0.25       # fraction: durations and speeds vary uniformly by +- this
    along_jitter: float = 0.015       # m, most shift of the post along the line from the middle, and of
    #                                   a via point along the line from the post


def route_index(variant: str, index: int, n_routes: int) -> int:
    """The route demonstration ``index`` takes under ``variant`` (module docstring); -1: through the post."""
    if variant == "through":
        return -1
    if variant == "balanced":
        return index % n_routes
    if variant == "dominant":
        slot = index % (2 * n_routes - 1)
        return n_routes - 1 if slot % 2 == 0 else (slot - 1) // 2
    slot = index % (n_routes + 1)
    route = 0 if slot < 2 else slot - 1
    return n_routes - 1 - route if variant == "unbalanced-last" else route


def route_counts(scenario: str, variant: str, n: int) -> list[int]:
    """How many of demonstrations 0..n-1 take each route of ``scenario`` under ``variant``."""
    routes = ROUTES[scenario]
    counts = [0] * len(routes)
    for index in range(n):
        r = route_index(variant, index, len(routes))
        if r >= 0:
            counts[r] += 1
    return counts


def random_detour_scene(rng: np.random.Generator, scenario: str) -> tuple[dict[str, FloatArray], FloatArray]:
    """Fiducial positions and the post's base (its axis's foot; (3,) or (2,)) for one demonstration."""
    if scenario.startswith("reach"):
        start = np.array([rng.uniform(-0.17, -0.12), rng.uniform(-0.03, 0.03)])
        target = np.array([rng.uniform(0.12, 0.17), rng.uniform(-0.03, 0.03)])
        fiducials = {"start": start, "target": target}
        ends = (start, target)
    else:
        start = np.array([rng.uniform(-0.12, 0.0), rng.uniform(0.06, 0.10), rng.uniform(0.12, 0.16)])
        button = np.array([rng.uniform(-0.17, -0.12), rng.uniform(-0.03, 0.03), 0.0])
        bin_ = np.array([rng.uniform(0.12, 0.17), rng.uniform(-0.03, 0.03), 0.0])
        fiducials = {"start": start, "button": button, "bin": bin_}
        ends = (button, bin_)
    along = ends[1] - ends[0]
    post = 0.5 * (ends[0] + ends[1]) + rng.uniform(-1.0, 1.0) * DetourGeometry().along_jitter * along / \
        np.linalg.norm(along)
    if len(post) == 3:
        post[2] = 0.0
    if scenario.startswith("turned"):  # the whole scene about the vertical through its centre (0, 0)
        angle = rng.uniform(-np.pi, np.pi)
        turn = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
        fiducials = {name: turn @ position for name, position in fiducials.items()}
        post = turn @ post
    return fiducials, post


class _Moves:
    """A set-point trajectory as a sum of minimum-jerk moves (C^2 throughout)."""

    def __init__(self, start: FloatArray, rng: np.random.Generator, spread: float) -> None:
        self.origin, self.at = np.array(start, dtype=np.float64), np.array(start, dtype=np.float64)
        self.rng, self.spread_fraction = rng, spread
        self.free_at = 0.0
        self.moves: list[tuple[float, float, FloatArray, FloatArray]] = []

    def spread(self) -> float:
        return float(self.rng.uniform(1.0 - self.spread_fraction, 1.0 + self.spread_fraction))

    def pause(self, seconds: float) -> None:
        self.free_at += seconds * self.spread()

    def move(self, target: FloatArray, base: float, speed: float, *, blend: bool = False) -> None:
        """To ``target`` in (base + distance / speed) s, varied; ``blend``: overlapping the last move by
        a third of its duration (the way people chain movements through a via point)."""
        displacement = np.asarray(target, dtype=np.float64) - self.at
        duration = (base + float(np.linalg.norm(displacement)) / (speed * self.spread())) * self.spread()
        begin = self.free_at
        if blend and self.moves:
            begin = self.moves[-1][0] + (1.0 - _BLEND) * self.moves[-1][1]
        self.moves.append((begin, duration, displacement))
        self.at = self.at + displacement
        self.free_at = max(self.free_at, begin + duration)

    def setpoints(self, rate: float) -> tuple[FloatArray, FloatArray]:
        times = np.arange(sample_count(self.free_at, rate)) / rate
        begin, duration, displacement = (np.array(column) for column in zip(*self.moves, strict=True))
        tau = np.clip((times[None, :] - begin[:, None]) / duration[:, None], 0.0, 1.0)
        jerk = tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))
        return times, self.origin + jerk.T @ displacement


def plan_detour(scenario: str, fiducials: Mapping[str, FloatArray], post: FloatArray, route: int, *,
                rng: np.random.Generator,
                variant: str = "balanced", rate: float = 1000.0,
                geometry: DetourGeometry = DetourGeometry()) -> tuple[FloatArray, FloatArray]:
    """The set points (times (n,), positions (n, d)) of one demonstration taking ``route`` (-1: through)."""
    g = geometry
    precise = lambda point: np.asarray(point) + rng.normal(0.0, g.milestone_std, size=len(point))  # noqa: E731
    reach = scenario.startswith("reach")
    script = _Moves(fiducials["start"], rng, g.timing_spread)
    script.pause(0.5)
    if reach:
        begin, end = script.at.copy(), precise(fiducials["target"])
    else:
        press = precise(fiducials["button"] + [0.0, 0.0, g.press_height])
        transfer = g.transfer_height + rng.uniform(-g.height_jitter, g.height_jitter)
        if variant != "skip-press":
            script.move(press + [0.0, 0.0, 0.03], 0.4, 0.3)
            script.move(press, 0.3, 0.2)
            script.pause(0.3)
        script.move([*script.at[:2], transfer], 0.3, 0.3)
        begin = script.at.copy()
        end = precise(fiducials["bin"] + [0.0, 0.0, g.drop_height])
        end_above = np.array([*end[:2], transfer])
    target = end if reach else end_above
    if route >= 0:
        # a via point beside (or over) the post, two moves blended through it: each half's duration
        # varies on its own, so the detour's moment in the segment varies as a person's does
        side, height = ROUTES[scenario][route][1]
        travel = target[:2] - begin[:2]
        left = np.array([-travel[1], travel[0]]) / np.linalg.norm(travel)
        amount = g.detour + rng.uniform(-g.detour_jitter, g.detour_jitter)
        via = post.copy() if reach else np.array([*post[:2], begin[2]])
        lateral = np.sign(side) * (amount + (abs(side) - 1.0) * g.detour)  # wide-left: a detour further out
        if not side:  # over the top: the hand wanders sideways as much as a side route's offset varies
            lateral = rng.uniform(-g.detour_jitter, g.detour_jitter)
        via[:2] += lateral * left + rng.uniform(-1.0, 1.0) * g.along_jitter * travel / np.linalg.norm(travel)
        if height:
            via[2] = g.post_height + amount * height
        script.move(via, 0.3, 0.3, blend=False)
        script.move(target, 0.3, 0.3, blend=True)
    else:
        script.move(target, 0.6, 0.25)
    if reach:
        script.pause(0.4)
    else:
        script.move(end, 0.3, 0.2)
        script.pause(0.3)
        script.move(end + [0.0, 0.0, 0.05 + rng.uniform(0.0, 0.03)], 0.3, 0.25)
    script.pause(0.3)
    return script.setpoints(rate)


def synthesise_detour(scenario: str, *, rng: np.random.Generator, variant: str = "balanced", index: int = 0,
                      rate: float = 1000.0, stylus: StylusParameters = _DEFAULT_STYLUS,
                      geometry: DetourGeometry = DetourGeometry()) -> Demonstration:
    """One demonstration of a detour scenario: demonstration ``index`` of a set takes the route
    ``route_index(variant, index, R)``. Draws from ``rng``: the scene, the plan, the stylus's noise."""
    check_detour(scenario, variant)
    if not (0 < rate <= stylus.rate):
        raise InputError(f"log rate must be in (0, {stylus.rate:g}] Hz (the servo rate), got {rate} "
                         f"(use a lower --rate).")
    fiducials, post = random_detour_scene(rng, scenario)
    route = route_index(variant, index, len(ROUTES[scenario]))
    times, setpoints = plan_detour(scenario, fiducials, post, route, rng=rng, variant=variant, rate=stylus.rate,
                                   geometry=geometry)
    run = simulate(times, setpoints, stylus, rng=rng)
    n_log = sample_count(run.times[-1], rate)
    ticks = np.floor(np.arange(n_log) * (stylus.rate / rate) + 1e-9).astype(np.int64)
    ticks = ticks[ticks < len(run.times)]
    tracks = {name: FiducialTrack.fixed(position) for name, position in fiducials.items()}
    truth = {"post": [float(v) for v in post], "post_radius": geometry.post_radius,
             "route": "through" if route < 0 else ROUTES[scenario][route][0]}
    if len(post) == 3:
        truth["post_height"] = geometry.post_height
    metadata: dict[str, object] = {"scenario": scenario, "variant": variant, "rate": float(rate),
                                   "source": "synth", "units": "m", "n_dims": len(post), "ground_truth": truth}
    return Demonstration(times=run.times[ticks] - run.times[0], positions=run.positions[ticks],
                         fiducials=tracks, start_ns=0, metadata=metadata)


def post_distances(positions: FloatArray, post: FloatArray, height: float | None = None) -> FloatArray:
    """m, each point's distance from the post's axis: the vertical segment from ``post`` up ``height``
    (3-D), or the disc's centre (2-D) -- the clearance the benchmarks and tests count."""
    path = np.asarray(positions, dtype=np.float64)
    post = np.asarray(post, dtype=np.float64)
    if path.shape[1] == 2 or height is None:
        return np.linalg.norm(path[:, :2] - post[:2], axis=1)
    above = np.clip(path[:, 2] - post[2], 0.0, height) + post[2]
    return np.linalg.norm(path - np.column_stack([np.broadcast_to(post[:2], (len(path), 2)), above]), axis=1)


def check_detour(scenario: str, variant: str) -> None:
    check_variant(DETOUR_SCENARIOS, scenario, variant)

