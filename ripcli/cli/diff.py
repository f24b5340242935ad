"""``ripcli diff``: what changed between two versions of a behaviour model, with a verdict for CI."""

from __future__ import annotations

from pathlib import Path

import click

from ripcli.api.diff import diff_files, diff_json
from ripcli.cli.common import EXIT_NOT_RECOGNISED, EXIT_OK, FiniteFloatRange, json_text, state
from ripcli.cli.stdio import is_stdio, one_stdin, read_stdin
from ripcli.compare import DEFAULT_TOLERANCE_DIVERGENCE, DEFAULT_TOLERANCE_MM, DEFAULT_TOLERANCE_SCORE, Tolerances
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
the other model (cross-recognition: how much lower, in nats/sample, than its own)."""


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
@click.option("--scenes", type=click.IntRange(min=0, max=1000), default=8, show_default=True,
              help="Generated scenes both models are reproduced in (0: RIPs and segments only).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the scenes and the Monte Carlo KL.")
@click.option("--json", "as_json", is_flag=True, help="Print the whole comparison as JSON on stdout.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the JSON document to this file (atomically).")
@click.pass_context
def diff(ctx: click.Context, a: Path, b: Path, tolerance_mm: float, tolerance_divergence: float,
         tolerance_score: float, scenes: int,
         seed: int, as_json: bool, output: Path | None) -> None:
    """Compare two behaviour models: RIPs, segments and reproduced behaviour; exit 3 if changed (- reads stdin)."""
    st = state()
    one_stdin(a, b)
    stdin_text = read_stdin("a model file", MAX_FILE_BYTES) if is_stdio(a) or is_stdio(b) else None
    result = diff_files(a, b, tolerances=Tolerances(mm=tolerance_mm, divergence=tolerance_divergence,
                                                    score=tolerance_score),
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
    segments = Table(title="Segments (A -> B)", title_justify="left")
    for column in ("A", "B", "anchors", "duration change s", "components", "doubles", "CS nats", "KL(A||B) nats",
                   "KL(B||A) nats"):
        segments.add_column(column, justify="left" if column == "anchors" else "right")
    for s in result.segments:
        def kl(value):
            return "-" if value is None else f"{value[0]:.3g} +- {value[1]:.2g}"
        segments.add_row(str(s.a), str(s.b), s.anchors, f"{s.duration_change_s:+.3f}",
                         f"{s.components[0]} -> {s.components[1]}", f"{s.doubles[0]} -> {s.doubles[1]}",
                         "-" if s.cauchy_schwarz is None else f"{s.cauchy_schwarz:.3g}", kl(s.kl_ab), kl(s.kl_ba))
    st.stdout.print(segments)
    if result.scenes:
        median = result.frechet_median_mm
        shown = "-" if median is None else f"{median:.2f} mm"
        st.stdout.print(f"behaviour: {len(result.scenes)} scenes, median Frechet distance {shown}")
