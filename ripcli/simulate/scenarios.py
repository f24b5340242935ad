r"""Synthesised demonstrations of the paper's line-drawing task (section 2.1, figs. 2, 4 and 6).

Core module (numpy; the stylus uses scipy.signal). A demonstrator takes a brush from a start point in
the air into an ink cup, makes a "dipping motion" in the ink, and draws a line on a sheet of paper.
The intent is a smooth set-point trajectory -- a sum of minimum-jerk submovements -- which the
simulated PD-controlled stylus (``ripcli.simulate.stylus``) follows, so the log carries real dynamics,
quantisation and noise.

Coordinates (m): the table is the plane z = 0 and the Phantom Premium 1.5's workspace is the box
x in +-0.1905, y in +-0.1335, z in [0, 0.191] (381 x 267 x 191 mm). Fiducials:

* ``start``: where the nib starts, in the air (the first set point);
* ``ink_cup``: the centre of the cup's base; the cup is an upright thin-walled cylinder;
* ``paper``: the centre of the sheet; the sheet lies on the table with its edges along x and y, so the
  line's place is a fixed displacement from the fiducial (the paper's eq. 2 RIP). With
  ``turn_objects`` the sheet also turns on the table: its yaw is uniform over +-180 deg, the line is
  fixed on the sheet (so in the world it turns with it), and the paper fiducial carries the sheet's
  orientation (a quaternion about +z); a behaviour only an object-frame RIP can learn.

Precise points ("milestones", the RIPs to be found): the start (a dwell), the dip bottom relative to the
cup, the line's start and end relative to the paper (each to ~1 mm, each with a short pause). The
line's middle bows sideways by a few millimetres, and arc heights, via points, the end point, speeds
and durations are loose.

Moves never pass through the cup wall by construction: crossing between the cup and elsewhere
happens at least ``rim_clearance[0]`` (1 cm) above the rim, less under a millimetre where moves
blend, and every descent below the rim is (nearly) vertical, inside the cup or over the paper, which
keeps ``placement_margin`` away from the cup. (Measured over 1,600 demonstrations: the closest
approach to the wall or rim is 12 mm.)
Submovements that chain through a via point overlap by ``ripcli.simulate.moves.BLEND`` of the first's duration (the
way people blend movements), which leaves the tip within 0.9 % of that move's horizontal travel of
the via point when the next move starts -- millimetres, far inside these margins.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import rotation_matrix, yaw_quaternion
from ripcli.core.units import sample_count
from ripcli.errors import InputError, SceneError
from ripcli.simulate import loops
from ripcli.simulate.brush import BRUSH_SCENARIOS, synthesise_brush
from ripcli.simulate.detour import DETOUR_SCENARIOS, synthesise_detour
from ripcli.simulate.moves import MoveScript
from ripcli.simulate.pour import POUR_SCENARIOS, synthesise_pour
from ripcli.simulate.stylus import StylusParameters, simulate
from ripcli.simulate.variants import check_variant

SCENARIOS: dict[str, tuple[str, ...]] = {
    "line-drawing": ("correct", "skip-dip", "line-elsewhere", "reversed"),
    **dict.fromkeys(loops.LOOP_SCENARIOS, loops.LOOP_VARIANTS),  # ripcli.simulate.loops
    **DETOUR_SCENARIOS,  # ripcli.simulate.detour: routes round an undeclared post
    **POUR_SCENARIOS,  # ripcli.simulate.pour: a jug tilted over a turning cup (the tool's orientation)
    **BRUSH_SCENARIOS,  # ripcli.simulate.brush: a brush's angle to a turned canvas, anywhere along a stroke
}
LINE_DRAWING_FIDUCIALS = ("start", "ink_cup", "paper")

_DEFAULT_STYLUS = StylusParameters()  # frozen: safe as a shared default


@dataclass(frozen=True)
class LineDrawingGeometry:
    """The scene's objects, the demonstrator's precision and looseness, and the checks' tolerances."""

    workspace: tuple[float, float, float] = (0.381, 0.267, 0.191)  # m, x, y, z extent (table z = 0)
    cup_radius: float = 0.035  # m, inner radius of the cup (wall thickness neglected)
    cup_height: float = 0.07  # m, rim height above the table
    dip_height: float = 0.015  # m, dip bottom above the cup's base (in the ink), on the cup's axis
    paper_size: tuple[float, float] = (0.15, 0.12)  # m, x and y extent of the sheet
    line_start: tuple[float, float] = (-0.04, -0.03)  # m, line start relative to the paper's centre
    line_end: tuple[float, float] = (0.04, -0.03)  # m, line end: 8 cm along +x from the start
    elsewhere_offset: tuple[float, float] = (0.0, 0.065)  # m, shift of the "line-elsewhere" line
    placement_margin: float = 0.015  # m, least gap between cup and paper, and from the lines to the
    #                                   workspace's edge
    start_height: tuple[float, float] = (0.10, 0.17)  # m, range of the start's height
    rim_clearance: tuple[float, float] = (0.01, 0.04)  # m, range of via-point heights above the rim
    arc_rise: float = 0.03  # m, most extra height of a transfer arc at mid-move
    arc_sideways: float = 0.02  # m, std of a transfer arc's sideways bow at mid-move (clipped at 2 std)
    via_jitter: float = 0.008  # m, most horizontal offset of a via point above the line
    hover_height: float = 0.025  # m, above the rim: the demonstrator aims the brush over the cup's
    #                              centre (a precise point, a short hover) before dipping and after
    cup_bow: float = 0.006  # m, std of the sideways bow of the moves inside the cup (clipped at 2 std)
    lift: tuple[float, float] = (0.03, 0.07)  # m, range of the final lift's height
    lift_sideways: float = 0.015  # m, most horizontal travel of the final lift
    milestone_std: float = 0.0005  # m, per-axis std of the precise points (about +-1 mm)
    bow_std: float = 0.004  # m, std of the line's sideways bow at its middle
    timing_spread: float = 0.25  # fraction, speeds and durations vary uniformly by +- this
    dip_tolerance: float = 0.003  # m, |lowest height in the cup - dip_height| counted as a dip
    contact_tolerance: float = 0.002  # m, height above the paper counted as touching it

    @property
    def rim(self) -> float:
        """m, height of the cup's rim."""
        return self.cup_height

    @property
    def line_length(self) -> float:
        """m, length of the intended line."""
        return float(np.hypot(self.line_end[0] - self.line_start[0], self.line_end[1] - self.line_start[1]))

    def line_ends(self, paper: FloatArray, *, elsewhere: bool = False,
                  yaw: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """World positions (3,) of the intended line's start and end for a paper fiducial (3,) whose
        sheet is turned by ``yaw`` rad about +z (the line is fixed on the sheet)."""
        shift = np.array([*self.elsewhere_offset, 0.0]) if elsewhere else np.zeros(3)
        if yaw:
            turn = _yaw_matrix(yaw)
            start = np.asarray(paper, dtype=np.float64) + turn @ (np.array([*self.line_start, 0.0]) + shift)
            end = np.asarray(paper, dtype=np.float64) + turn @ (np.array([*self.line_end, 0.0]) + shift)
            return start, end
        start = np.asarray(paper, dtype=np.float64) + np.array([*self.line_start, 0.0]) + shift
        end = np.asarray(paper, dtype=np.float64) + np.array([*self.line_end, 0.0]) + shift
        return start, end


@dataclass(frozen=True, eq=False)
class DemonstrationPlan:
    """The demonstrator's intent: set points to feed the stylus, and when each milestone is reached.

    times : ndarray of shape (n,)        s, from 0 at the servo rate
    setpoints : ndarray of shape (n, 3)  m, smooth set-point trajectory
    events : tuple of (name, time s)     milestones in order, e.g. ("dip", 2.1), ("line_start", 4.0)
    """

    times: FloatArray
    setpoints: FloatArray
    events: tuple[tuple[str, float], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", frozen_array(self.times, ndim=1, name="times"))
        object.__setattr__(self, "setpoints", frozen_array(self.setpoints, ndim=2, name="setpoints"))

    @property
    def duration(self) -> float:
        """s, time of the last set point."""
        return float(self.times[-1])


@dataclass(frozen=True)
class LineDrawingCheck:
    """What a path (demonstrated or reproduced) did in a line-drawing scene.

    Distances are in metres; ``inf`` means the thing never happened (never in the cup, never on the
    paper), and an index is None then. Indices count samples of the checked path.
    """

    dipped: bool  # went below the rim inside the cup and reached the dip depth within dip_tolerance
    dip_depth_error: float  # m, lowest height inside the cup minus the intended dip height
    min_wall_clearance: float  # m, least distance from a sample to the cup's wall (rim included)
    passes_through_wall: bool  # some segment between consecutive samples crosses the wall below the rim
    line_start_error: float  # m, intended line start to the closest sample touching the paper
    line_end_error: float  # m, intended line end to the closest sample touching the paper
    drew_on_paper: bool  # touched the paper along a stretch at least half the line's length
    dip_index: int | None  # sample of the lowest point inside the cup
    line_start_index: int | None  # sample closest to the intended line start, touching the paper
    line_end_index: int | None  # sample closest to the intended line end, touching the paper

    @property
    def events(self) -> tuple[str, ...]:
        """Names of the events that happened, in the order of their samples."""
        found = [(index, name) for name, index in (("dip", self.dip_index),
                                                   ("line_start", self.line_start_index),
                                                   ("line_end", self.line_end_index)) if index is not None]
        return tuple(name for _, name in sorted(found))


def random_scene(rng: np.random.Generator, scenario: str = "line-drawing", *,
                 geometry: LineDrawingGeometry = LineDrawingGeometry()) -> dict[str, FloatArray]:
    """Fiducial positions (3,) m for one demonstration: cup and paper apart on the table, start above.

    The cup lies wholly inside the workspace's footprint; the paper may overhang it, but both
    variants' lines stay ``placement_margin`` inside. Cup and paper are at least ``placement_margin``
    apart (rejection sampling).
    """
    _check_scenario(scenario, "correct")
    g = geometry
    half = np.array(g.workspace[:2]) / 2
    line_points = np.array([g.line_start, g.line_end,
                            np.add(g.line_start, g.elsewhere_offset), np.add(g.line_end, g.elsewhere_offset)])
    paper_low = -half + g.placement_margin - line_points.min(axis=0)
    paper_high = half - g.placement_margin - line_points.max(axis=0)
    cup_reach = half - g.cup_radius
    paper_half = np.array(g.paper_size) / 2
    for _ in range(10_000):
        paper = rng.uniform(paper_low, paper_high)
        cup = rng.uniform(-cup_reach, cup_reach)
        if _disc_rectangle_gap(cup, g.cup_radius, paper, paper_half) >= g.placement_margin:
            break
    else:  # unreachable with the default geometry (about one draw in two is accepted)
        raise InputError("line-drawing geometry: cup and paper do not fit apart in the workspace "
                         "(shrink them or the placement_margin).")
    start_xy = rng.uniform(-half + 0.02, half - 0.02)
    start = np.array([*start_xy, rng.uniform(*g.start_height)])
    return {"start": start, "ink_cup": np.array([*cup, 0.0]), "paper": np.array([*paper, 0.0])}


def random_turned_scene(rng: np.random.Generator, *, geometry: LineDrawingGeometry = LineDrawingGeometry()
                        ) -> tuple[dict[str, FloatArray], float]:
    """``random_scene`` with the sheet turned: fiducial positions (3,) m and the sheet's yaw (rad),
    uniform over [-pi, pi).

    The paper's centre keeps every line point of both variants ``placement_margin`` inside the
    workspace at any yaw (a disc of the farthest line point's radius); the cup keeps
    ``placement_margin`` from the turned sheet (the gap computed in the sheet's frame).
    """
    g = geometry
    half = np.array(g.workspace[:2]) / 2
    line_points = np.array([g.line_start, g.line_end,
                            np.add(g.line_start, g.elsewhere_offset), np.add(g.line_end, g.elsewhere_offset)])
    reach = float(np.linalg.norm(line_points, axis=1).max())
    paper_low, paper_high = -half + g.placement_margin + reach, half - g.placement_margin - reach
    cup_reach = half - g.cup_radius
    paper_half = np.array(g.paper_size) / 2
    for _ in range(10_000):
        paper = rng.uniform(paper_low, paper_high)
        yaw = float(rng.uniform(-math.pi, math.pi))
        cup = rng.uniform(-cup_reach, cup_reach)
        local = _yaw_matrix(yaw)[:2, :2].T @ (cup - paper)
        if _disc_rectangle_gap(local, g.cup_radius, np.zeros(2), paper_half) >= g.placement_margin:
            break
    else:  # unreachable with the default geometry
        raise InputError("line-drawing geometry: cup and turned paper do not fit apart in the workspace "
                         "(shrink them or the placement_margin).")
    start_xy = rng.uniform(-half + 0.02, half - 0.02)
    start = np.array([*start_xy, rng.uniform(*g.start_height)])
    return {"start": start, "ink_cup": np.array([*cup, 0.0]), "paper": np.array([*paper, 0.0])}, yaw


def paper_yaw(orientations: Mapping[str, FloatArray] | None) -> float:
    """rad, the sheet's yaw from the paper fiducial's quaternion (x, y, z, w); 0 without one."""
    if not orientations or "paper" not in orientations:
        return 0.0
    matrix = rotation_matrix(np.asarray(orientations["paper"], dtype=np.float64), 3)
    return float(math.atan2(matrix[1, 0], matrix[0, 0]))


def plan_line_drawing(scene: Mapping[str, FloatArray], *, rng: np.random.Generator,
                      variant: str = "correct", rate: float = 1000.0,
                      geometry: LineDrawingGeometry = LineDrawingGeometry(), yaw: float = 0.0) -> DemonstrationPlan:
    """The demonstrator's set-point trajectory for one variant of the line-drawing task (section 2.1).

    correct: start -> over the lip -> dip (pause) -> back over the lip -> line start (pause) -> line
    -> line end (pause) -> lift. skip-dip: no cup visit. line-elsewhere: the line is shifted by
    ``elsewhere_offset`` on the paper. reversed: the line first, then the dip. Set points are
    sampled at ``rate`` Hz from t = 0. ``yaw`` (rad): the sheet is turned, the line with it.
    """
    _check_scenario("line-drawing", variant)
    start, cup, paper = (_fiducial(scene, name) for name in LINE_DRAWING_FIDUCIALS)
    script = _Script(start, rng, geometry)
    script.pause(0.5)
    if variant == "reversed":
        _draw_line(script, paper, elsewhere=False, yaw=yaw)
        script.rise_to_transfer_height()
        _dip(script, cup)
        script.lift(script.at + _sideways(rng, geometry.lift_sideways)
                    + [0.0, 0.0, rng.uniform(0.0, geometry.lift[0])])
    else:
        if variant != "skip-dip":
            _dip(script, cup)
        _draw_line(script, paper, elsewhere=variant == "line-elsewhere", yaw=yaw)
        script.lift(script.at + _sideways(rng, geometry.lift_sideways)
                    + [0.0, 0.0, rng.uniform(*geometry.lift)])
    script.pause(0.3)
    return script.plan(rate)


def synthesise(scenario: str = "line-drawing", *, rng: np.random.Generator, variant: str = "correct",
               rate: float = 1000.0, scene: Mapping[str, FloatArray] | None = None,
               stylus: StylusParameters = _DEFAULT_STYLUS,
               geometry: LineDrawingGeometry = LineDrawingGeometry(), turn_objects: bool = False,
               orientations: Mapping[str, FloatArray] | None = None, index: int = 0) -> Demonstration:
    """One synthetic demonstration: the plan followed by the simulated stylus, logged at ``rate`` Hz.

    Draws from ``rng`` in this order: the scene (only when ``scene`` is None, see ``random_scene``,
    or ``random_turned_scene`` with ``turn_objects``), the plan (``plan_line_drawing``), the stylus's
    sensor noise (``stylus.simulate``). The log samples the servo-rate reading at the latest tick at
    or before each k / rate (a logger polling the device), so times are servo ticks from 0.
    ``turn_objects`` (or a given ``orientations`` with a "paper" quaternion): the sheet is turned and
    the paper fiducial carries its orientation. A detour scenario (``ripcli.simulate.detour``) is
    synthesised there: ``index`` (the demonstration's place in its set) chooses its route. The pour
    scenario (``ripcli.simulate.pour``) is synthesised there, with ``scene`` and ``orientations``.
    """
    _check_scenario(scenario, variant)
    if scenario in loops.LOOP_SCENARIOS:  # kinematic, no stylus: the timing is the point
        return loops.synthesise_loop(scenario, rng=rng, variant=variant, rate=rate, scene=scene)
    if scenario in DETOUR_SCENARIOS:
        return synthesise_detour(scenario, rng=rng, variant=variant, index=index, rate=rate, stylus=stylus)
    if scenario in POUR_SCENARIOS:
        return synthesise_pour(scenario, rng=rng, variant=variant, rate=rate, scene=scene,
                               orientations=orientations, stylus=stylus)
    if scenario in BRUSH_SCENARIOS:
        return synthesise_brush(scenario, rng=rng, variant=variant, rate=rate, scene=scene,
                                orientations=orientations, stylus=stylus)
    if not (0 < rate <= stylus.rate):
        raise InputError(f"log rate must be in (0, {stylus.rate:g}] Hz (the servo rate), got {rate} "
                         f"(use a lower --rate).")
    yaw = paper_yaw(orientations)
    if scene is not None:
        fiducials = scene
    elif turn_objects:
        fiducials, yaw = random_turned_scene(rng, geometry=geometry)
    else:
        fiducials = random_scene(rng, scenario, geometry=geometry)
    turned = turn_objects or (orientations is not None and "paper" in orientations)
    plan = plan_line_drawing(fiducials, rng=rng, variant=variant, rate=stylus.rate, geometry=geometry, yaw=yaw)
    run = simulate(plan.times, plan.setpoints, stylus, rng=rng)
    n_log = sample_count(run.times[-1], rate)
    ticks = np.floor(np.arange(n_log) * (stylus.rate / rate) + 1e-9).astype(np.int64)
    ticks = ticks[ticks < len(run.times)]
    if len(ticks) < 2:  # a demonstration needs two samples: say which rate would give them
        raise InputError(f"log rate {rate:g} Hz gives {len(ticks)} sample over this {run.times[-1]:.3f} s "
                         f"demonstration; need at least 2 (use --rate {2.0 / max(run.times[-1], 1e-9):.3g} "
                         f"or more).")
    tracks = {name: FiducialTrack.fixed(_fiducial(fiducials, name)) for name in LINE_DRAWING_FIDUCIALS}
    metadata: dict[str, object] = {"scenario": scenario, "variant": variant, "rate": float(rate),
                                   "source": "synth", "units": "m", "n_dims": 3}
    if turned:  # only then: the default scenario's logs keep their bytes
        tracks["paper"] = FiducialTrack.fixed(_fiducial(fiducials, "paper"), yaw_quaternion(yaw))
        metadata["turn_objects"] = True
    return Demonstration(times=run.times[ticks] - run.times[0], positions=run.positions[ticks],
                         fiducials=tracks, start_ns=0, metadata=metadata)


def line_drawing_checks(positions: FloatArray, scene: Mapping[str, FloatArray],
                        geometry: LineDrawingGeometry = LineDrawingGeometry(),
                        orientations: Mapping[str, FloatArray] | None = None) -> LineDrawingCheck:
    """Did a path (n, 3) m dip in the ink, avoid the cup wall, and draw the intended line, in what order?

    ``orientations``: the paper's quaternion, when the sheet is turned (``turn_objects``)."""
    path = np.asarray(positions, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 3 or len(path) < 2:
        raise InputError(f"line-drawing checks need a 3-D path of shape (n >= 2, 3), got {path.shape}.")
    cup, paper = _fiducial(scene, "ink_cup"), _fiducial(scene, "paper")
    g = geometry
    radial = np.linalg.norm(path[:, :2] - cup[:2], axis=1)
    height_in_cup = path[:, 2] - cup[2]
    inside = (radial < g.cup_radius) & (height_in_cup < g.rim) & (height_in_cup >= 0)
    dip_index, dip_error = None, math.inf
    if inside.any():
        dip_index = int(np.flatnonzero(inside)[np.argmin(height_in_cup[inside])])
        dip_error = float(height_in_cup[dip_index] - g.dip_height)
    below_rim_gap = np.maximum.reduce([np.zeros(len(path)), height_in_cup - g.rim, -height_in_cup])
    clearance = float(np.hypot(radial - g.cup_radius, below_rim_gap).min())

    yaw = paper_yaw(orientations)
    start, end = g.line_ends(paper, yaw=yaw)
    on_paper = _touching_paper(path, paper, g, yaw)
    start_index, start_error = _closest_touch(path, on_paper, start)
    end_index, end_error = _closest_touch(path, on_paper, end)
    return LineDrawingCheck(
        dipped=dip_index is not None and abs(dip_error) <= g.dip_tolerance,
        dip_depth_error=dip_error, min_wall_clearance=clearance,
        passes_through_wall=_crosses_wall(path, cup, g),
        line_start_error=start_error, line_end_error=end_error,
        drew_on_paper=_longest_touch(path, on_paper) >= 0.5 * g.line_length,
        dip_index=dip_index, line_start_index=start_index, line_end_index=end_index,
    )


# --- the demonstrator's script ------------------------------------------------------------------


class _Script(MoveScript):
    """The line drawing's moves (ripcli.simulate.moves): transfers, descents, rises, milestones."""

    def transfer(self, target: FloatArray) -> None:
        """An arc from one point at transfer height to another: higher in the middle, bowed sideways."""
        travel = target[:2] - self.at[:2]
        across = np.array([-travel[1], travel[0], 0.0]) / max(float(np.linalg.norm(travel)), 1e-9)
        sideways = float(np.clip(self.rng.normal(0.0, self.g.arc_sideways), -2 * self.g.arc_sideways,
                                 2 * self.g.arc_sideways))
        bow = sideways * across + [0.0, 0.0, self.rng.uniform(0.0, self.g.arc_rise)]
        self.move(target, 0.45, 0.4, bow=bow, blend=True)

    def descend(self, target: FloatArray, *, bow: FloatArray | None = None) -> None:
        self.move(target, 0.3, 0.3, bow=bow, blend=True)

    def rise(self, target: FloatArray, *, bow: FloatArray | None = None) -> None:
        self.move(target, 0.3, 0.3, bow=bow)

    def cup_bow(self) -> FloatArray:
        """A sideways bow (3,) for a move inside the cup: loose, but well inside the wall."""
        most = 2 * self.g.cup_bow
        return np.clip(self.rng.normal(0.0, self.g.cup_bow, size=3), -most, most) * [1.0, 1.0, 0.0]

    def rise_to_transfer_height(self) -> None:
        self.rise([*self.at[:2], self.transfer_height()])

    def lift(self, target: FloatArray) -> None:
        self.move(target, 0.3, 0.25)

    def transfer_height(self) -> float:
        return self.g.rim + float(self.rng.uniform(*self.g.rim_clearance))

    def via_above(self, point: FloatArray) -> FloatArray:
        """A loose via point over ``point`` at transfer height."""
        return np.array([*(point[:2] + _sideways(self.rng, self.g.via_jitter)[:2]), self.transfer_height()])

    def precise(self, point: FloatArray, *, vertical: bool = True) -> FloatArray:
        """A milestone: ``point`` plus the demonstrator's small error (none in height on the paper)."""
        error = self.rng.normal(0.0, self.g.milestone_std, size=3)
        return point + (error if vertical else error * [1.0, 1.0, 0.0])

    def plan(self, rate: float) -> DemonstrationPlan:
        n = sample_count(self.free_at, rate)
        times = np.arange(n) / rate
        return DemonstrationPlan(times=times, setpoints=self.setpoints(times), events=tuple(self.events))


def _dip(script: _Script, cup: FloatArray) -> None:
    """Over the lip to a hover above the cup's centre, down into the ink to a precise bottom, a
    pause, back up to the hover, and away: precise where the cup demands it, loose in between."""
    g = script.g
    if script.at[2] < g.rim + g.rim_clearance[0]:
        script.rise_to_transfer_height()
    hover = cup + [0.0, 0.0, g.rim + g.hover_height]
    script.transfer(script.precise(hover))
    script.mark("hover")
    script.pause(0.15)
    script.descend(script.precise(cup + [0.0, 0.0, g.dip_height]), bow=script.cup_bow())
    script.mark("dip")
    script.pause(0.3)
    script.rise(script.precise(hover), bow=script.cup_bow())
    script.mark("hover")
    script.pause(0.1)


def _draw_line(script: _Script, paper: FloatArray, *, elsewhere: bool, yaw: float = 0.0) -> None:
    """Over to the line's start, touch down (pause), draw the bowed line to its end (pause)."""
    g = script.g
    if script.at[2] < g.rim + g.rim_clearance[0]:
        script.rise_to_transfer_height()
    start, end = g.line_ends(paper, elsewhere=elsewhere, yaw=yaw)
    start, end = script.precise(start, vertical=False), script.precise(end, vertical=False)
    script.transfer(script.via_above(start))
    script.descend(start)
    script.mark("line_start")
    script.pause(0.25)
    along = (end - start) / np.linalg.norm(end - start)
    across = np.array([-along[1], along[0], 0.0])
    script.move(end, 0.45, 0.25, bow=script.rng.normal(0.0, g.bow_std) * across)
    script.mark("line_end")
    script.pause(0.2)


def _sideways(rng: np.random.Generator, most: float) -> FloatArray:
    """A horizontal offset (3,) drawn uniformly from the disc of radius ``most``."""
    angle, radius = rng.uniform(0.0, 2 * math.pi), most * math.sqrt(rng.uniform())
    return np.array([radius * math.cos(angle), radius * math.sin(angle), 0.0])


# --- geometry of the checks ---------------------------------------------------------------------


def _disc_rectangle_gap(centre: FloatArray, radius: float, middle: FloatArray, half: FloatArray) -> float:
    """Least distance between a disc and an axis-aligned rectangle (negative when they overlap)."""
    outside = np.maximum(np.abs(np.asarray(centre) - middle) - half, 0.0)
    return float(np.linalg.norm(outside)) - radius


def _touching_paper(path: FloatArray, paper: FloatArray, g: LineDrawingGeometry, yaw: float = 0.0) -> np.ndarray:
    """Samples within contact_tolerance of the paper's plane, over the (turned) sheet."""
    local = path[:, :2] - paper[:2]
    if yaw:
        local = local @ _yaw_matrix(yaw)[:2, :2]  # rows R^T (x - paper): the sheet's own axes
    over_sheet = np.all(np.abs(local) <= np.array(g.paper_size) / 2, axis=1)
    return over_sheet & (np.abs(path[:, 2] - paper[2]) <= g.contact_tolerance)


def _closest_touch(path: FloatArray, on_paper: np.ndarray, point: FloatArray) -> tuple[int | None, float]:
    if not on_paper.any():
        return None, math.inf
    candidates = np.flatnonzero(on_paper)
    distance = np.linalg.norm(path[candidates] - point, axis=1)
    best = int(np.argmin(distance))
    return int(candidates[best]), float(distance[best])


def _longest_touch(path: FloatArray, on_paper: np.ndarray) -> float:
    """m, the largest span (first to farthest sample) of one uninterrupted stretch on the paper."""
    longest = 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on_paper.astype(np.int8), [0]])))
    for first, stop in zip(edges[::2], edges[1::2], strict=True):
        longest = max(longest, float(np.linalg.norm(path[first:stop] - path[first], axis=1).max()))
    return longest


def _crosses_wall(path: FloatArray, cup: FloatArray, g: LineDrawingGeometry) -> bool:
    """Does a straight segment between consecutive samples cross the cylinder rho = r, 0 <= z <= rim?

    On each segment f(t) = |a + t b|^2 - r^2 (horizontal components, t in [0, 1]) is a convex
    quadratic. Ends on opposite sides (f(0), f(1) of opposite sign; on the wall counts as outside)
    cross once: entering at the smaller root, leaving at the larger. Both ends outside cross twice
    when the vertex lies inside (a chord between two samples). Both ends inside never cross --
    decided by the signs alone, so tiny segments cannot fake a root. A crossing counts when its
    height is between the table and the rim.
    """
    p, q = path[:-1] - cup, path[1:] - cup
    a, b = p[:, :2], q[:, :2] - p[:, :2]
    qa = np.einsum("ij,ij->i", b, b)
    qb = 2.0 * np.einsum("ij,ij->i", a, b)
    f0 = np.einsum("ij,ij->i", a, a) - g.cup_radius**2
    f1 = np.einsum("ij,ij->i", q[:, :2], q[:, :2]) - g.cup_radius**2
    out0, out1 = f0 >= 0, f1 >= 0
    vertex = -qb / (2.0 * np.where(qa > 0, qa, 1.0))
    chord = out0 & out1 & (qa > 0) & (vertex > 0) & (vertex < 1) & (f0 + vertex * qb / 2 < 0)
    entering, leaving = out0 & ~out1, ~out0 & out1
    half_width = np.sqrt(np.maximum(qb * qb - 4.0 * qa * f0, 0.0)) / (2.0 * np.where(qa > 0, qa, 1.0))
    for crosses, t in ((entering | chord, vertex - half_width), (leaving | chord, vertex + half_width)):
        z = p[:, 2] + np.clip(t, 0.0, 1.0) * (q[:, 2] - p[:, 2])
        if np.any(crosses & (z >= 0) & (z <= g.rim)):
            return True
    return False


def _yaw_matrix(yaw: float) -> FloatArray:
    """R (3, 3) of a turn by ``yaw`` rad about +z (object -> world), from the quaternion."""
    return rotation_matrix(yaw_quaternion(yaw), 3)


def _check_scenario(scenario: str, variant: str) -> None:
    check_variant(SCENARIOS, scenario, variant)


def _fiducial(scene: Mapping[str, FloatArray], name: str) -> FloatArray:
    if name not in scene:
        raise SceneError(f"scene has no fiducial {name!r}; line-drawing needs "
                         f"{', '.join(LINE_DRAWING_FIDUCIALS)}, got {', '.join(scene) or 'none'} "
                         f"(add it to the scene).")
    position = np.array(scene[name], dtype=np.float64)
    if position.shape != (3,) or not np.all(np.isfinite(position)):
        raise SceneError(f"fiducial {name!r} must be a finite 3-D position in m, got {scene[name]!r}.")
    return position
