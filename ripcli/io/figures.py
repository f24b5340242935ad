"""Figures of the paper for the user's own data: figs. 2 (demonstrations), 3 (RIPs), 5 (a segment's
mixture and generated path) and 6 (a complete reproduction).

Boundary module: builds matplotlib figures from ripcli values and writes them as PNG or SVG.
matplotlib is the optional ``plot`` extra, so it is imported only inside the functions that draw
(``require_matplotlib`` says how to install it); importing this module never imports matplotlib.

Conventions (docs/design.md):

* World coordinates are drawn in millimetres. 2-D data is one x-y panel; 3-D data is two
  projections side by side, a top view (x-y) and a side view (x-z), sharing the x-axis. Flat views
  with equal aspect keep distances readable and obstacles exact (a sphere projects to a circle of
  its radius, a box to a rectangle), which a perspective 3-D axes does not.
* A segment (fig. 5) is drawn in its normalised frame (section 2.1.3): x_n against each lateral axis
  (y_n, and z_n in 3-D, one column each). A FULL segment's x_n is the fraction of the start-to-end
  distance (no unit) and its lateral axes are in mm, so that panel has no equal aspect; a
  TRANSLATE segment is in mm throughout. Each mixture component is drawn as its one-standard-
  deviation ellipse: the marginal of its spatial covariance on the plotted plane (time and the
  other axis integrated out).
* Same inputs, same bytes: the matplotlib defaults (not the user's matplotlibrc) plus ``STYLE``, a
  fixed size and dpi, no software or date metadata, and a fixed SVG id salt.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.core.normalisation import TRANSLATE
from ripcli.core.obstacles import as_obstacles
from ripcli.errors import DataError, RipcliError
from ripcli.io.files import atomic_output, output_suffix
from ripcli.model import BehaviourModel
from ripcli.recognise import match_rips, segment_pieces
from ripcli.reproduce import Reproduction

if TYPE_CHECKING:  # annotations only: matplotlib stays optional
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FORMATS = (".png", ".svg")
INSTALL_HINT = "pip install 'ripcli[plot]'"
MM = 1000.0       # mm per m: world coordinates are drawn in millimetres
DPI = 120         # PNG pixels per inch
PANEL = (6.0, 5.0)  # in, width and height of one panel
PATH_SAMPLES = 2001  # points at which a reproduction's spline is drawn
LABEL_MERGE = 0.03  # RIPs closer than this fraction of the path's extent on a panel share one label
STYLE: dict[str, Any] = {
    "font.family": "DejaVu Sans",  # bundled with matplotlib: the same glyphs everywhere
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "figure.titlesize": 11.0,
    "legend.fontsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "svg.fonttype": "path",   # text as paths: no font needed to view, and stable bytes
    "svg.hashsalt": "ripcli",  # ids in an SVG are hashes salted with this (else a random salt)
    "savefig.dpi": DPI,
}
METADATA = {".png": {"Software": None}, ".svg": {"Date": None, "Creator": None}}
FIDUCIAL_MARKERS = ("s", "^", "D", "v", "P", "X", "h", "<", ">", "p")
COMPONENT_FACE = "#f2c400"  # the paper's "yellow blobs"
COMPONENT_EDGE = "#a07800"


# ------------------------------------------------------------------------------------ matplotlib

def require_matplotlib() -> None:
    """RipcliError (one line, with the install command) unless matplotlib can be imported."""
    matplotlib_home()
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise RipcliError(f"plotting needs matplotlib, which is not installed - install it with "
                          f"{INSTALL_HINT}") from exc


def matplotlib_home() -> None:
    """Before matplotlib is first imported: when its config or cache directory cannot be made (an
    unwritable HOME, a CI sandbox) and MPLCONFIGDIR is unset, point MPLCONFIGDIR at a private
    temporary directory that is removed as the process ends. matplotlib would otherwise log two raw
    lines on stderr and make a ``matplotlib-*`` directory in the temporary directory on every run."""
    import sys

    if "MPLCONFIGDIR" in os.environ or "matplotlib" in sys.modules:
        return
    home = os.path.expanduser("~")
    places = (os.environ.get("XDG_CONFIG_HOME") or os.path.join(home, ".config"),
              os.environ.get("XDG_CACHE_HOME") or os.path.join(home, ".cache"))
    if all(_writable_directory(os.path.join(place, "matplotlib")) for place in places):
        return
    import atexit
    import shutil
    import tempfile

    private = tempfile.mkdtemp(prefix="ripcli-matplotlib-")
    atexit.register(shutil.rmtree, private, ignore_errors=True)
    os.environ["MPLCONFIGDIR"] = private


def _writable_directory(path: str) -> bool:
    """matplotlib's test of its config and cache directories: made if need be, then writable."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


def figure_format(path: str | os.PathLike[str]) -> str:
    """The figure format an output path asks for (its lower-case suffix); OutputError if unsupported."""
    return output_suffix(path, FORMATS, "figure")


@contextlib.contextmanager
def plot_style() -> Iterator[None]:
    """matplotlib's defaults plus STYLE for the duration: the user's matplotlibrc cannot change a figure."""
    require_matplotlib()
    import matplotlib.style

    with matplotlib.style.context(["default", STYLE]):
        yield


def new_figure(n_rows: int, n_cols: int) -> tuple[Figure, np.ndarray]:
    """A constrained-layout figure of n_rows x n_cols panels on an Agg canvas, axes as a 2-D array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(PANEL[0] * n_cols, PANEL[1] * n_rows + 0.8), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(n_rows, n_cols, squeeze=False)
    return figure, axes


def save_figure(figure: Figure, path: str | os.PathLike[str]) -> None:
    """Write the figure as PNG or SVG (by the suffix), atomically, with no date or version inside."""
    suffix = figure_format(path)
    with plot_style(), atomic_output(path, "wb") as handle:
        figure.savefig(handle, format=suffix[1:], dpi=DPI, metadata=METADATA[suffix])


# ----------------------------------------------------------------------------------------- views

def world_planes(n_dims: int) -> tuple[tuple[int, int, str], ...]:
    """The projections a world figure shows: (first axis, second axis, title) per panel."""
    if n_dims == 2:
        return ((0, 1, "x-y"),)
    return ((0, 1, "top view (x-y)"), (0, 2, "side view (x-z)"))


AXIS_NAMES = ("x", "y", "z")


def _world_axes(axes: Sequence[Axes], planes: Sequence[tuple[int, int, str]]) -> None:
    for ax, (i, j, title) in zip(axes, planes, strict=True):
        ax.set_title(title)
        ax.set_xlabel(f"{AXIS_NAMES[i]} (mm)")
        ax.set_ylabel(f"{AXIS_NAMES[j]} (mm)")
        ax.set_aspect("equal", adjustable="datalim")


def _project(points: FloatArray, i: int, j: int) -> tuple[FloatArray, FloatArray]:
    """Columns i and j of (n, d) points in metres, as mm."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, np.shape(points)[-1])
    return points[:, i] * MM, points[:, j] * MM


def _legend(figure: Figure, axes: Sequence[Axes], n_cols: int) -> None:
    """One legend for the figure, below its ``n_cols`` columns of panels, from the labelled artists of
    ``axes``; two legend columns per panel column fit the panel's width."""
    handles, labels = [], []
    for ax in axes:
        more_handles, more_labels = ax.get_legend_handles_labels()
        handles += more_handles
        labels += more_labels
    if handles:
        figure.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 2 * n_cols),
                      frameon=False)


def _fiducial_positions(demo: Demonstration) -> dict[str, FloatArray]:
    """Every distinct position of every fiducial, (m, d) m, in time order (a moving fiducial has several)."""
    result = {}
    for name, track in demo.fiducials.items():
        _, first = np.unique(track.positions, axis=0, return_index=True)
        result[name] = track.positions[np.sort(first)]
    return result


def _draw_fiducials(ax: Axes, demos: Sequence[Demonstration], colours: Sequence[str], i: int, j: int,
                    markers: dict[str, str], *, label: bool) -> None:
    """Each demonstration's fiducials in its colour, one marker shape per name. With ``label``, each
    name is written once per distinct place (demonstrations in one scene share it) and the legend gets
    the marker shapes; the other panels rely on those shapes (labels pile up in a side view, where
    every object sits on the table)."""
    written: set[tuple[str, float, float]] = set()
    for demo, colour in zip(demos, colours, strict=True):
        for name, positions in _fiducial_positions(demo).items():
            x, y = _project(positions, i, j)
            if len(x) > 1:  # a fiducial that moved: its track
                ax.plot(x, y, ":", color=colour, linewidth=1.0)
            ax.scatter(x, y, marker=markers[name], s=60, facecolor=colour, edgecolor="black", linewidth=0.8,
                       zorder=4)
            for xv, yv in zip(x, y, strict=True):
                key = (name, round(float(xv), 1), round(float(yv), 1))
                if label and key not in written:
                    written.add(key)
                    ax.annotate(name, (xv, yv), xytext=(6, 6), textcoords="offset points", fontsize=8,
                                color=colour)
    if label:
        for name, marker in markers.items():
            ax.scatter([], [], marker=marker, s=60, facecolor="0.8", edgecolor="black", linewidth=0.8,
                       label=f"fiducial {name}")


def _marker_map(demos: Sequence[Demonstration]) -> dict[str, str]:
    names = sorted({name for demo in demos for name in demo.fiducials})
    return {name: FIDUCIAL_MARKERS[k % len(FIDUCIAL_MARKERS)] for k, name in enumerate(names)}


def _colours(n: int) -> list[str]:
    return [f"C{k % 10}" for k in range(n)]


def _check_dims(demos: Sequence[Demonstration], names: Sequence[str], n_dims: int | None = None) -> int:
    """The common dimension of the demonstrations (and the model's, if given); DataError if they differ."""
    dims = {demo.n_dims for demo in demos} | ({n_dims} if n_dims is not None else set())
    if len(dims) > 1:
        listing = ", ".join(f"{name}: {demo.n_dims}-D" for name, demo in zip(names, demos, strict=True))
        model = f", model: {n_dims}-D" if n_dims is not None else ""
        raise DataError(f"cannot draw 2-D and 3-D data in one figure ({listing}{model}); "
                        "plot them separately.")
    return dims.pop()


# ------------------------------------------------------------------------------- fig. 2: demos

def demos_figure(demos: Sequence[Demonstration], names: Sequence[str]) -> Figure:
    """Fig. 2: the demonstrations, each in its colour, a black circle at each one's first sample, and
    their fiducials (marker shape per fiducial name)."""
    n_dims = _check_dims(demos, names)
    planes = world_planes(n_dims)
    colours = _colours(len(demos))
    markers = _marker_map(demos)
    with plot_style():
        figure, grid = new_figure(1, len(planes))
        axes = list(grid[0])
        for p, (ax, (i, j, _)) in enumerate(zip(axes, planes, strict=True)):
            for demo, name, colour in zip(demos, names, colours, strict=True):
                ax.plot(*_project(demo.positions, i, j), color=colour, linewidth=1.2, label=name)
            starts = np.array([demo.positions[0] for demo in demos])
            # rings, not discs: a `start` fiducial usually sits where the recording starts
            ax.plot(*_project(starts, i, j), "o", markerfacecolor="none", markeredgecolor="black",
                    markersize=13, markeredgewidth=1.8, linestyle="none", label="start of a recording",
                    zorder=5)
            _draw_fiducials(ax, demos, colours, i, j, markers, label=p == 0)
        _world_axes(axes, planes)
        figure.suptitle(f"{len(demos)} demonstration{'s' * (len(demos) != 1)} and their fiducials")
        _legend(figure, axes[:1], len(planes))
    return figure


# --------------------------------------------------------------------------------- fig. 3: RIPs

def rips_figure(model: BehaviourModel, demos: Sequence[Demonstration], names: Sequence[str]) -> Figure:
    """Fig. 3: the model's RIPs where each log passes them (``recognition.match_rips``), red circles.

    The first log is the blue path and its RIPs are labelled ``r: fiducial(s)`` (``ripcli inspect``'s
    numbering); further logs are drawn in grey behind it, their RIPs unlabelled.
    """
    n_dims = _check_dims(demos, names, model.n_dims)
    matches = [match_rips(model, demo) for demo in demos]
    planes = world_planes(n_dims)
    with plot_style():
        figure, grid = new_figure(1, len(planes))
        axes = list(grid[0])
        for ax, (i, j, _) in zip(axes, planes, strict=True):
            for k in range(len(demos) - 1, -1, -1):  # the first log on top
                demo, match = demos[k], matches[k]
                first = k == 0
                ax.plot(*_project(demo.positions, i, j), color="C0" if first else "0.7",
                        linewidth=1.4 if first else 0.9, label=names[k] if first else None,
                        zorder=3 if first else 2)
                ax.plot(*_project(demo.positions[match], i, j), "o", markerfacecolor="none",
                        markeredgecolor="red", markersize=11 if first else 8,
                        markeredgewidth=2 if first else 1, linestyle="none", zorder=4,
                        label="RIP" if first else None)
            x, y = _project(demos[0].positions[matches[0]], i, j)
            extent = max(np.ptp(_project(demos[0].positions, i, j)[0]),
                         np.ptp(_project(demos[0].positions, i, j)[1]), 1e-9)
            for (xv, yv), text in rip_labels(np.column_stack([x, y]), [rip.label for rip in model.rips],
                                             LABEL_MERGE * extent):
                ax.annotate(text, (xv, yv), xytext=(8, -12), textcoords="offset points", fontsize=8,
                            color="darkred", va="top")
            if len(demos) > 1:
                ax.plot([], [], color="0.7", linewidth=0.9, label=f"{len(demos) - 1} other log(s)")
        _world_axes(axes, planes)
        figure.suptitle(f"RIPs of model {model.name!r} located on {names[0]}")
        _legend(figure, axes[:1], len(planes))
    return figure


def rip_labels(points: FloatArray, labels: Sequence[str],
               tolerance: float) -> list[tuple[FloatArray, str]]:
    """One text per cluster of RIPs closer than ``tolerance`` on the panel (a way into the cup and back
    out passes one place twice): ``1, 3: ink_cup``, or one line per label when the labels differ.

    points : (n_rips, 2) in the panel's units. Clusters are single-linkage; each is named by its first RIP.
    """
    points = np.asarray(points, dtype=np.float64)
    cluster = list(range(len(points)))
    for a in range(len(points)):
        for b in range(a):
            if np.linalg.norm(points[a] - points[b]) < tolerance:
                keep, merge = sorted((cluster[a], cluster[b]))
                cluster = [keep if c == merge else c for c in cluster]
    result = []
    for root in sorted(set(cluster)):
        members = [r for r in range(len(points)) if cluster[r] == root]
        by_label: dict[str, list[int]] = {}
        for r in members:
            by_label.setdefault(labels[r], []).append(r)
        text = "\n".join(f"{', '.join(map(str, rs))}: {label}" for label, rs in by_label.items())
        result.append((points[members[0]], text))
    return result


# ---------------------------------------------------------------------------- fig. 5: segments

def segment_index_check(model: BehaviourModel, index: int) -> None:
    """DataError unless ``index`` names one of the model's segments."""
    n = len(model.segments)
    if not 0 <= index < n:
        raise DataError(f"--segment {index}: model {model.name!r} has {n} segment(s), numbered 0 to {n - 1} "
                        f"(ripcli inspect lists them).")


def normalised_pieces(model: BehaviourModel, demos: Sequence[Demonstration], index: int) -> list[FloatArray]:
    """Segment ``index`` of each log as rows (t [s], normalised position), cut at the matched RIPs.

    The cut is at the samples ``recognition.match_rips`` picks (integer anchors, so no interpolated
    points) and each piece is normalised by the rule characterise used (section 2.1.3,
    ``recognition.segment_pieces``). The model keeps no per-log indices, so for a training log the
    cut can differ from characterise's by a few samples within a RIP's dwell.
    """
    segment_index_check(model, index)
    return [segment_pieces(model, demo, match_rips(model, demo))[index][0] for demo in demos]


def normalised_scale(kind: str, n_dims: int) -> FloatArray:
    """Drawing units per normalised unit, per spatial axis: x_n of a FULL segment has no unit (1), the
    rest are metres drawn in mm."""
    scale = np.full(n_dims, MM)
    if kind != TRANSLATE:
        scale[0] = 1.0
    return scale


def ellipse_parameters(covariance: FloatArray) -> tuple[float, float, float]:
    """(width, height, angle in degrees) of the one-standard-deviation ellipse of a 2x2 covariance:
    the axes are twice the square roots of its eigenvalues, the angle that of the major eigenvector."""
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    values = np.maximum(values, 0.0)
    major = vectors[:, 1]
    angle = float(np.degrees(np.arctan2(major[1], major[0])))
    return 2.0 * float(np.sqrt(values[1])), 2.0 * float(np.sqrt(values[0])), angle


def _draw_mixture(ax: Axes, means: FloatArray, covariances: FloatArray, i: int, j: int, scale: FloatArray,
                  *, alpha: float, label: str | None) -> None:
    from matplotlib.patches import Ellipse

    plane = [i, j]
    factor = np.diag(scale[plane])
    for k, (mean, covariance) in enumerate(zip(means, covariances, strict=True)):
        marginal = factor @ covariance[np.ix_(plane, plane)] @ factor
        width, height, angle = ellipse_parameters(marginal)
        ax.add_patch(Ellipse((mean[i] * scale[i], mean[j] * scale[j]), width, height, angle=angle,
                             facecolor=COMPONENT_FACE, edgecolor=COMPONENT_EDGE, alpha=alpha, linewidth=0.8,
                             zorder=1, label=label if k == 0 else None))


def segment_figure(model: BehaviourModel, demos: Sequence[Demonstration], names: Sequence[str], index: int,
                   reproduction: Reproduction | None, *, no_path_reason: str = "") -> Figure:
    """Fig. 5: segment ``index``'s normalised pieces with its mixture's one-sd ellipses (top) and the
    generated path in the same frame (bottom): the optimised points as black dots (equal steps of T,
    section 3.2) and the spline through them in red. ``reproduction`` None: the bottom row says why.
    """
    n_dims = _check_dims(demos, names, model.n_dims)
    pieces = normalised_pieces(model, demos, index)
    segment = model.segments[index]
    scale = normalised_scale(segment.kind, n_dims)
    means, covariances = segment.mixture.means[:, 1:], segment.mixture.covariances[:, 1:, 1:]
    planes = [(0, j) for j in range(1, n_dims)]
    colours = _colours(len(demos))
    unit = "fraction of start->end" if segment.kind != TRANSLATE else "mm"
    with plot_style():
        figure, grid = new_figure(2, len(planes))
        for c, (i, j) in enumerate(planes):
            top, bottom = grid[0, c], grid[1, c]
            _draw_mixture(top, means, covariances, i, j, scale, alpha=0.45,
                          label="mixture component (1 sd)" if c == 0 else None)
            for rows, name, colour in zip(pieces, names, colours, strict=True):
                top.plot(rows[:, 1 + i] * scale[i], rows[:, 1 + j] * scale[j], color=colour, linewidth=1.2,
                         label=name if c == 0 else None, zorder=3)
            _draw_mixture(bottom, means, covariances, i, j, scale, alpha=0.25, label=None)
            if reproduction is not None:
                _draw_generated(bottom, reproduction, index, i, j, scale, label=c == 0)
            else:
                bottom.text(0.5, 0.5, f"no generated path:\n{no_path_reason}", transform=bottom.transAxes,
                            ha="center", va="center", wrap=True)
            for ax, what in ((top, "demonstrations and mixture"), (bottom, "generated path")):
                ax.set_title(f"{what} ({AXIS_NAMES[i]}_n-{AXIS_NAMES[j]}_n)")
                ax.set_xlabel(f"{AXIS_NAMES[i]}_n ({unit})")
                ax.set_ylabel(f"{AXIS_NAMES[j]}_n (mm)")
                if segment.kind == TRANSLATE:  # mm on both axes
                    ax.set_aspect("equal", adjustable="box")  # the limits are set: the box gives
            _same_limits(top, bottom)
        start = "trace start" if segment.start_rip is None else f"RIP {segment.start_rip}"
        end = "trace end" if segment.end_rip is None else f"RIP {segment.end_rip}"
        figure.suptitle(f"Segment {index} of {model.name!r}: {start} -> {end}, {segment.kind} normalisation, "
                        f"{segment.mixture.n_components} component{'s' if segment.mixture.n_components != 1 else ''}")
        _legend(figure, grid[:, 0], len(planes))
    return figure


def _same_limits(*axes: Axes) -> None:
    """One data range for panels that show the same frame, so top and bottom compare at a glance."""
    for ax in axes:
        ax.autoscale_view()
    x = [value for ax in axes for value in ax.get_xlim()]
    y = [value for ax in axes for value in ax.get_ylim()]
    for ax in axes:
        ax.set_xlim(min(x), max(x))
        ax.set_ylim(min(y), max(y))


def _draw_generated(ax: Axes, reproduction: Reproduction, index: int, i: int, j: int, scale: FloatArray,
                    *, label: bool) -> None:
    """The segment's optimised points (black dots) and the spline over its time span (red), normalised."""
    path = reproduction.segments[index]
    times = np.linspace(path.start_time, path.start_time + path.duration, 400)
    curve = path.normalisation.apply(reproduction.spline(times))
    ax.plot(curve[:, i] * scale[i], curve[:, j] * scale[j], color="red", linewidth=1.5, zorder=3,
            label="spline" if label else None)
    points = path.normalised[path.accepted & ~path.pinned]
    ax.plot(points[:, i] * scale[i], points[:, j] * scale[j], ".", color="black", markersize=4, zorder=4,
            label=f"optimised points (every {path.grid[1] - path.grid[0]:.3g} s)" if label else None)


# ------------------------------------------------------------------------ fig. 6: reproduction

def _draw_obstacles(ax: Axes, obstacles: Sequence[Any], i: int, j: int, *, label: bool) -> None:
    """Every obstacle's outline (spheres as circles, boxes as rectangles): its exact projection onto the
    (i, j) plane."""
    from matplotlib.patches import Circle, Rectangle

    patches = {"circle": Circle, "rectangle": Rectangle}

    for k, obstacle in enumerate(as_obstacles(obstacles)):
        style = {"facecolor": "0.6", "edgecolor": "0.3", "alpha": 0.5, "zorder": 1,
                 "label": "obstacle" if label and k == 0 else None}
        outline = obstacle.outline(i, j, MM)
        ax.add_patch(patches[outline.kind](outline.xy, *outline.size, **style))


def reproduction_figure(model: BehaviourModel, reproduction: Reproduction,
                        fiducials: Mapping[str, FloatArray], obstacles: Sequence[Any] = ()) -> Figure:
    """Fig. 6: the reproduced path, the labelled fiducials (large black circles), obstacles, the located
    RIPs (small red circles) and the end of the path (red star)."""
    planes = world_planes(model.n_dims)
    times = np.linspace(0.0, reproduction.duration, PATH_SAMPLES)
    path = reproduction.spline(times)
    names = sorted(fiducials)
    points = np.array([fiducials[name] for name in names]).reshape(-1, model.n_dims)
    with plot_style():
        figure, grid = new_figure(1, len(planes))
        axes = list(grid[0])
        for p, (ax, (i, j, _)) in enumerate(zip(axes, planes, strict=True)):
            first = p == 0
            _draw_obstacles(ax, obstacles, i, j, label=first)
            ax.plot(*_project(path, i, j), color="C0", linewidth=1.5, label="reproduced path", zorder=3)
            ax.plot(*_project(points, i, j), "o", color="black", markersize=12, linestyle="none",
                    label="fiducial" if first else None, zorder=4)
            for name, (xv, yv) in zip(names, zip(*_project(points, i, j), strict=True), strict=True):
                ax.annotate(name, (xv, yv), xytext=(9, 7), textcoords="offset points", fontsize=9,
                            fontweight="bold")
            if len(reproduction.rip_positions):
                ax.plot(*_project(reproduction.rip_positions, i, j), "o", markerfacecolor="none",
                        markeredgecolor="red", markersize=7, linestyle="none", zorder=5,
                        label="RIP" if first else None)
            ax.plot(*_project(path[-1], i, j), "*", color="red", markersize=16, markeredgecolor="darkred",
                    linestyle="none", zorder=6, label="end" if first else None)
        _world_axes(axes, planes)
        figure.suptitle(f"Reproduction of {model.name!r} ({reproduction.variant}, "
                        f"{reproduction.duration:.2f} s, {len(reproduction.rip_positions)} RIPs)")
        _legend(figure, axes[:1], len(planes))
    return figure
