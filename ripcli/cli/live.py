"""``ripcli recognise --follow SOURCE``: live events on stdout, one JSON object a line (a line of text on a TTY)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from ripcli.api.live import LiveOptions, follow_recognise
from ripcli.api.recognise import load_recogniser
from ripcli.cli.common import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_NOT_RECOGNISED, EXIT_OK, json_text, printable


def human_line(event: dict[str, Any]) -> str:
    """One event as a line for a person at a terminal."""
    kind, at = event["event"], f"{event.get('time', 0.0):8.3f} s"
    final = " (final)" if event.get("final") and kind != "end" else ""
    if kind == "rip":
        state = "reached" if event["reached"] else "missed"
        return (f"{at}  {event['model']}: RIP {event['rip']} ({event['label']}) {state}, "
                f"{event['distance_mm']:.2f} mm = {event['spreads']:.2f} tolerances{final}")
    if kind == "progress":
        return f"{at}  {event['model']}: segment {event['segment']}, log-likelihood {event['log_likelihood']:.2f}"
    if kind == "verdict":
        verdict = "RECOGNISED" if event["recognised"] else "not recognised"
        score = f"{event['log_likelihood']:.2f} vs {event['threshold']:.2f}"
        return f"{at}  {event['model']}: {verdict}{final}, {score}: {event['reason']}"
    if kind == "ranking":
        return f"{at}  ranking{final}: {', '.join(event['ranking'])} -> {event['label']}"
    if kind == "error":
        return f"{at}  {event['model']}: cannot score: {event['message']}"
    return f"{at}  end ({event['reason']}): {event['n_samples']} samples, {event['label']}"


def follow_command(st: Any, source: str, model_args: Sequence[Path], threshold: float | None, *,
                   until: float | None, idle: float, topic: str | None, fiducials_path: str | None,
                   stretch: bool = True, as_jsonl: bool = False) -> int:
    """Run one live session; the exit code (0 recognised, 3 unknown, 1 no model could score, 130 Ctrl-C).
    Events are JSON lines, or lines of text (``human_line``) when stdout is a terminal and not ``as_jsonl``."""
    recogniser = load_recogniser(model_args, threshold, warn=st.warn, stretch=stretch)
    labels = [str(path) for path in recogniser.paths]
    human = sys.stdout.isatty() and not as_jsonl

    def emit(event: dict[str, Any]) -> None:
        click.echo(printable(human_line(event)) if human else json_text(event))
        sys.stdout.flush()

    options = LiveOptions(topic=topic, fiducials_path=fiducials_path, until=until, idle=idle,
                          thresholds=[threshold] * len(labels))
    try:
        outcome = follow_recognise(source, recogniser.models, labels, emit, options,
                                   note=lambda message: st.stderr.print(f"ripcli: note: {printable(message)}"))
    except KeyboardInterrupt:
        if not st.quiet:
            st.stderr.print("ripcli: interrupted; the final events score the log up to the last sample read")
        return EXIT_INTERRUPTED
    if outcome.decision is None:
        return EXIT_ERROR
    return EXIT_OK if outcome.decision.winner is not None else EXIT_NOT_RECOGNISED
