"""Tables and summaries shared by the commands (rich only; no computation here)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from rich.table import Table

from ripcli.gmm import GaussianMixture, mixture_blocks
from ripcli.model import BehaviourModel


def mm(values: Any) -> str:
    """Metres as a compact millimetre string: ``(12.0, -3.5, 40.2)``."""
    array = np.atleast_1d(np.asarray(values, dtype=np.float64)) * 1000.0
    return "(" + ", ".join(f"{v:.1f}" for v in array) + ")"


def rip_report_table(verdicts: Sequence[Any], kept: Sequence[Any], orientations: Sequence[Any] = ()) -> Table:
    """Every candidate RIP: what it is, how tight, when, and what became of it (2.1.1-2.1.2); with
    ``orientations`` (characterise.orientation.RipOrientation per candidate) the tool's spread too."""
    kept_index = {id(rip): i for i, rip in enumerate(kept)}
    table = Table(title="Relational interest points (candidates)", title_justify="left")
    columns = [("#", "right"), ("fiducial(s)", "left"), ("type", "left"), ("frame", "left"),
               ("offset mm", "right"), ("spread mm", "right"), ("time", "right"), ("verdict", "left")]
    if orientations:
        columns.insert(6, ("tool spread °", "right"))
    for column, justify in columns:
        table.add_column(column, justify=justify)
    for i, verdict in enumerate(verdicts):
        rip = verdict.rip
        kind = rip.kind if rip.K is None else f"{rip.kind} K={rip.K:.3f}"
        kind = "tool orientation" if getattr(rip, "orientation_spread", None) is not None else kind
        status = f"kept as RIP {kept_index[id(rip)]}" if verdict.kept else f"culled: {verdict.reason}"
        row = [str(i), "/".join(rip.fiducials), kind, frame_label(rip), mm(rip.offset),
               f"{rip.spread * 1000:.2f}", f"{float(np.mean(rip.normalised_times)):.3f}", status]
        if orientations:
            row.insert(6, orientation_cell(orientations[i].spread, orientations[i].frame, orientations[i].agrees))
        table.add_row(*row)
    return table


def orientation_cell(spread: float | None, frame: str | None, agrees: bool) -> str:
    """The tool's orientation at a RIP: ``2.1 (cup)``: its spread in degrees and the frame it is held in
    (``world``); ``26 loose`` where the demonstrations do not agree on it; ``-`` without one."""
    if spread is None:
        return "-"
    return f"{spread:.1f} ({frame or 'world'})" if agrees else f"{spread:.0f} loose"


def model_summary_table(model: BehaviourModel) -> Table:
    """Segments and their mixtures, one row each."""
    table = Table(title=f"Model {model.name!r}: {len(model.rips)} RIPs, {len(model.segments)} segments, "
                        f"{model.n_doubles} doubles ({model.rip_doubles} in the RIPs, "
                        f"{sum(model.segment_doubles)} in the segments)", title_justify="left")
    for column in ("segment", "from", "to", "normalisation", "duration s", "components", "covariances", "doubles"):
        table.add_column(column)
    for i, (segment, doubles) in enumerate(zip(model.segments, model.segment_doubles, strict=True)):
        table.add_row(str(i), anchor_label(model, segment.start_rip, "trace start"),
                      anchor_label(model, segment.end_rip, "trace end"), segment.kind,
                      f"{segment.duration_mean:.2f} ± {segment.duration_std:.2f}",
                      str(segment.mixture.n_components), structure_label(segment.mixture), str(doubles))
    return table


def structure_label(mixture: GaussianMixture) -> str:
    """Each component's covariance blocks over (t, x, y[, z]): ``tx|y|z`` (t and x vary together), ``txyz`` full."""
    names = "txyz"
    return " ".join("|".join("".join(names[f] for f in block) for block in blocks)
                    for blocks in mixture_blocks(mixture))


def rips_table(model: BehaviourModel) -> Table:
    """A model's RIPs, one row each: what, where (offset), how tight (spread, and the tolerance recognition
    holds a log to: ripcli.recognise.matching.rip_tolerance) and when."""
    from ripcli.recognise.matching import rip_tolerances  # numpy only, like the rest of inspect

    table = Table(title="RIPs", title_justify="left")
    oriented = any(rip.orientation_spread is not None for rip in model.rips)
    columns = ["RIP", "fiducial(s)", "type", "frame", "offset mm", "spread mm", "tolerance mm", "time"]
    for column in columns + (["tool spread °"] if oriented else []):
        table.add_column(column)
    for i, (rip, tolerance) in enumerate(zip(model.rips, rip_tolerances(model), strict=True)):
        kind = rip.kind if rip.K is None else f"{rip.kind} K={rip.K:.3f}"
        kind = "tool orientation" if rip.by_orientation else kind
        row = [str(i), "/".join(rip.fiducials), kind, frame_label(rip), mm(rip.offset),
               f"{rip.spread * 1000:.2f}", f"{tolerance * 1000:.2f}", f"{rip.normalised_time:.3f}"]
        if oriented:
            row.append(orientation_cell(rip.orientation_spread, rip.orientation_frame, rip.oriented))
        table.add_row(*row)
    return table


def frame_label(rip: Any) -> str:
    """The axes of a RIP's offset: ``world``, or ``object`` (its fiducial's own, turning with it)."""
    return rip.frame


def anchor_label(model: BehaviourModel, index: int | None, default: str) -> str:
    """A segment's end as the tables name it: ``RIP 1 (ink_cup)``, or ``default`` (the trace's start / end)."""
    if index is None:
        return default
    return f"RIP {index} ({model.rips[index].label})"
