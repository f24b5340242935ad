"""``ripcli diff``: what changed between two versions of a behaviour model, with a verdict for CI."""

from __future__ import annotations

from pathlib import Path

import click

from ripcli.api.diff import diff_files, diff_json
from ripcli.cli.common import EXIT_NOT_RECOGNISED, EXIT_OK, FiniteFloatRange, json_text, state
from ripcli.cli.stdio import is_stdio, one_stdin, read_stdin
from ripcli.compare import (
    DEFAULT_TOLERANCE_DEGREES,
    DEFAULT_TOLERANCE_DIVERGENCE,
    DEFAULT_TOLERANCE_MM,
    DEFAULT_TOLERANCE_SCORE,
    Tolerances,
)
from ripcli.io.model_file import MAX_FILE_BYTES

EPILOG = """\b
Exit codes:
  0  same behaviour: no change exceeds its tolerance
  1  error: an unreadable model, or models with no RIP in common (not two
     versions of one behaviour)
  2  usage error
  3  changed: the changes are listed largest first (value / tolerance)

RIPs are paired within each (type, fiducials, frame) by the Hungarian assignment
on offset distance. Segments are compared in their normalised frame (Cauchy-
Schwarz divergence, closed form; Monte Carlo KL with its standard error), and
both models are reproduced in --scenes seeded scenes generated from their
fiducials: the paths' discrete Frechet distance (mm) and each path scored by
the other model (cross-recognition: how much lower, in nats/sample, than its own;
with the tool's orientation when the models carry it). Oriented models: each
paired RIP's mean orientation turned (degrees; a mean only one model has is a
change) and each segment's orientation mixture (Cauchy-Schwarz divergence,
B's mapped into A's tangent base when the bases differ)."""


@click.command(epilog=EPILOG)
@click.argument("a", metavar="A.json", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("b", metavar="B.json", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--tolerance-mm", type=FiniteFloatRange(min=0.0, min_open=True), default=DEFAULT_TOLERANCE_MM,
              show_default=True, help="Same behaviour when no RIP moved more and the median Frechet distance "
                                      "of the reproduced paths is at most this (mm).")
@click.option("--tolerance-divergence", type=FiniteFloatRange(min=0.0, min_open=True),
              default=DEFAULT_TOLERANCE_DIVERGENCE, show_default=True,
              help="Same behaviour when no segment's Cauchy-Schwarz divergence exceeds this (nats).")
@click.option("--tolerance-score", type=FiniteFloatRange(min=0.0, min_open=True), default=DEFAULT_TOLERANCE_SCORE,
              show_default=True, help="Same behaviour when neither model scores the other's reproduced paths more "
                                      "than this below its own (nats/sample, median over the scenes).")
@click.option("--tolerance-degrees", type=FiniteFloatRange(min=0.0, min_open=True), default=DEFAULT_TOLERANCE_DEGREES,
              show_default=True, help="Same behaviour when no paired RIP's mean tool orientation turned more than "
                                      "this (degrees; oriented models).")
@click.option("--scenes", type=click.IntRange(min=0, max=1000), default=8, show_default=True,
              help="Generated scenes both models are reproduced in (0: RIPs and segments only).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the scenes and the Monte Carlo KL.")
@click.option("--json", "as_json", is_flag=True, help="Print the whole comparison as JSON on stdout.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the JSON document to this file (atomically).")
@click.pass_context
def diff(ctx: click.Context, a: Path, b: Path, tolerance_mm: float, tolerance_divergence: float,
         tolerance_score: float, tolerance_degrees: float, scenes: int,
         seed: int, as_json: bool, output: Path | None) -> None:
    """Compare two behaviour models: RIPs, segments and reproduced behaviour; exit 3 if changed (- reads stdin)."""
    st = state()
    one_stdin(a, b)
    stdin_text = read_stdin("a model file", MAX_FILE_BYTES) if is_stdio(a) or is_stdio(b) else None
    result = diff_files(a, b, tolerances=Tolerances(mm=tolerance_mm, divergence=tolerance_divergence,
                                                    score=tolerance_score, degrees=tolerance_degrees),
                        scenes=scenes, seed=seed, stdin_text=stdin_text, output=output)
    if as_json:
        st.stdout.print_json(json_text(diff_json(result, str(a), str(b))))
    else:
        render(st, result)
    ctx.exit(EXIT_OK if result.same else EXIT_NOT_RECOGNISED)


def render(st, result) -> None:
    """The verdict line, the changes over their tolerance (largest first), then the RIP and segment tables."""
    from rich.table import Table

    changed = [c for c in result.changes if c.exceeds]
    st.stdout.print(f"{result.verdict}: {result.a_name!r} vs {result.b_name!r}"
                    + (f" - {changed[0].message}" if changed else ""))
    for change in changed[1:]:
        st.stdout.print(f"  {change.message}")
    rips = Table(title="RIPs (A -> B)", title_justify="left")
    for column in ("A", "B", "RIP", "moved mm", "spread change mm", "time moved", "time moved s"):
        rips.add_column(column, justify="left" if column == "RIP" else "right")
    for r in result.rips:
        rips.add_row(str(r.a), str(r.b), r.label, f"{r.offset_moved_mm:.2f}", f"{r.spread_change_mm:+.2f}",
                     f"{r.time_moved:+.3f}", f"{r.time_moved_s:+.3f}")
    for i in result.pairing.removed:
        rips.add_row(str(i), "-", result.a_labels[i], "removed", "", "", "")
    for j in result.pairing.added:
        rips.add_row("-", str(j), result.b_labels[j], "added", "", "", "")
    st.stdout.print(rips)
    oriented = [r for r in result.rips if r.orientation is not None]
    if oriented:
        turns = Table(title="Tool orientation at the RIPs (A -> B)", title_justify="left")
        for column in ("A", "B", "RIP", "turned deg", "spread change deg", "status"):
            turns.add_column(column, justify="left" if column in ("RIP", "status") else "right")
        for r in oriented:
            turns.add_row(str(r.a), str(r.b), r.label,
                          "-" if r.orientation_degrees is None else f"{r.orientation_degrees:.2f}",
                          "-" if r.orientation_spread_change_degrees is None
                          else f"{r.orientation_spread_change_degrees:+.2f}", r.orientation or "")
        st.stdout.print(turns)
    segments = Table(title="Segments (A -> B)", title_justify="left")
    for column in ("A", "B", "anchors", "duration change s", "components", "doubles", "CS nats", "KL(A||B) nats",
                   "KL(B||A) nats"):
        segments.add_column(column, justify="left" if column == "anchors" else "right")
    def kl(value):
        return "-" if value is None else f"{value[0]:.3g} +- {value[1]:.2g}"
    for s in result.segments:
        segments.add_row(str(s.a), str(s.b), s.anchors, f"{s.duration_change_s:+.3f}",
                         f"{s.components[0]} -> {s.components[1]}", f"{s.doubles[0]} -> {s.doubles[1]}",
                         "-" if s.cauchy_schwarz is None else f"{s.cauchy_schwarz:.3g}", kl(s.kl_ab), kl(s.kl_ba))
    st.stdout.print(segments)
    turned = [s for s in result.segments if s.orientation is not None or s.oriented != (False, False)]
    if turned:
        table = Table(title="Tool orientation along the segments (A -> B)", title_justify="left")
        for column in ("A", "B", "anchors", "CS nats", "KL(A||B) nats", "KL(B||A) nats", "GMR paths deg", "frame"):
            table.add_column(column, justify="left" if column in ("anchors", "frame") else "right")
        for s in turned:
            o = s.orientation
            if o is None:
                table.add_row(str(s.a), str(s.b), s.anchors, "-", "-", "-", "-",
                              f"oriented in {'A' if s.oriented[0] else 'B'} only")
                continue
            table.add_row(str(s.a), str(s.b), s.anchors, "-" if o.cauchy_schwarz is None else f"{o.cauchy_schwarz:.3g}",
                          kl(o.kl_ab), kl(o.kl_ba), "-" if o.path_degrees is None else f"{o.path_degrees:.3g}", o.how)
        st.stdout.print(table)
    if result.scenes:
        median = result.frechet_median_mm
        shown = "-" if median is None else f"{median:.2f} mm"
        st.stdout.print(f"behaviour: {len(result.scenes)} scenes, median Frechet distance {shown}")
