"""``ripcli recognise``: score logs against behaviour models; name each log's behaviour, or "unknown"."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ripcli import recognise as recognition
from ripcli.api.recognise import load_recogniser
from ripcli.cli.common import EXIT_ERROR, EXIT_NOT_RECOGNISED, EXIT_OK, FiniteFloatRange, json_text, state
from ripcli.cli.many import gather_logs, logs_from_option, scheduler_option
from ripcli.io.results import outcome_json

if TYPE_CHECKING:  # rich.table loads for the table only, not for --json or --jsonl
    from rich.table import Table

EPILOG = f"""\b
Exit codes:
  0  every log is recognised by some model
  1  error: an unreadable log or model, an empty model directory, a log that no
     model given applies to (its dimensions differ, or it lacks a fiducial the
     model needs; among other models such a pair is skipped, with a note)
     (reported per log and model; the other pairs are still scored)
  2  usage error
  3  at least one log is recognised by no model ("unknown")

A log is recognised by a model when its per-sample log-likelihood reaches the
model's threshold: by default the one-sided {recognition.THRESHOLD_CONFIDENCE:.0%} lower prediction
bound (Student's t) of a new demonstration's score from the N leave-one-out scores
characterise stores: mean - t(N-1) x max(their std, {recognition.SCALE_FLOOR:g}) x sqrt(1 + 1/N);
--threshold sets one for every model. A model with aligned segments (characterise
--align dtw) also bounds the worst 0.25 s stretch of each aligned segment's per-sample
log-likelihood by the same bound of its leave-one-out worst stretches (with a floor
of {recognition.STRETCH_SCALE_FLOOR:g} on their std): a shape wrong over part of a segment is not averaged
away by the rest; --no-stretch turns that off (the paper's score alone). A log that
passes a RIP {recognition.REJECT_TOLERANCES:g} or more of its tolerances away is not recognised,
whatever its score (the reason names the RIP, in mm).
Per log, the models whose threshold it clears
are ranked by log-likelihood and the best wins; the others follow by their margin
below their threshold (in leave-one-out spreads), the closest giving the reason."""


@click.command(epilog=EPILOG)
@click.argument("logs", nargs=-1, required=False, metavar="LOG...",
                type=click.Path(dir_okay=False, path_type=Path))
@logs_from_option
@click.option("-m", "--model", "model_args", multiple=True, required=True, metavar="MODEL",
              type=click.Path(path_type=Path),
              help="A model file, or a directory of model files (*.json); repeatable.")
@click.option("--threshold", type=FiniteFloatRange(), default=None,
              help="Per-sample log-likelihood threshold for every model [default: each model's calibration].")
@click.option("--stretch/--no-stretch", default=True, show_default=True,
              help="Hold an aligned model's worst 0.5 s stretch to its calibrated bound (--no-stretch: the "
                   "paper's mean score and the RIP rule alone).")
@click.option("--json", "as_json", is_flag=True,
              help="Print every score, decision and diagnosis as JSON on stdout.")
@click.option("--jsonl", "as_jsonl", is_flag=True,
              help="Stream one JSON line per log (input order) as logs finish; memory stays flat. With --follow: "
                   "JSON-lines events on a terminal too.")
@click.option("-j", "--jobs", default=1, show_default=True, type=click.IntRange(min=1),
              help="Worker processes scoring logs in parallel (output order never changes).")
@scheduler_option
@click.option("--follow", "follow", metavar="SOURCE", default=None,
              help="Live: score SOURCE while it is recorded (a growing .mcap, '-' for an MCAP stream on stdin, "
                   "or ws://HOST:PORT, a Foxglove WebSocket server); JSON-lines events on stdout (a line of "
                   "text each on a terminal; --jsonl keeps JSON lines there too).")
@click.option("--until", type=FiniteFloatRange(min=0.0), default=None, metavar="SECONDS",
              help="With --follow: end at this log time (s from the first sample).")
@click.option("--idle", type=FiniteFloatRange(min=0.0, min_open=True), default=10.0, show_default=True,
              metavar="SECONDS", help="With --follow: end after this long without new data.")
@click.option("--topic", default=None, help="With --follow: the pose topic [default: as record replay].")
@click.option("--fiducials", "fiducials_path", default=None, type=click.Path(dir_okay=False),
              help="With --follow: the scene's fiducial file, for a log or server without /tf.")
@click.pass_context
def recognise(ctx: click.Context, logs: tuple[Path, ...], logs_from: str | None, model_args: tuple[Path, ...],
              threshold: float | None, stretch: bool, as_json: bool, as_jsonl: bool, jobs: int, scheduler: str | None,
              follow: str | None, until: float | None, idle: float, topic: str | None,
              fiducials_path: str | None) -> None:
    """Score LOG files against behaviour models by log-likelihood and name the behaviour of each.

    A LOG of '-' reads the paths of the logs from stdin, one a line:

    \b
      find logs -name '*.mcap' | ripcli recognise - -m models/ --jsonl

    With --follow SOURCE, one log is scored while it is recorded, from its start: a .mcap file
    still being written (canonical or a log `record replay` reads; it ends at its footer), '-' (an
    MCAP stream on stdin) or ws://HOST:PORT (a Foxglove WebSocket server such as foxglove_bridge;
    needs `pip install 'ripcli[live]'`). It ends at the footer, --until, --idle or Ctrl-C (exit
    130 after the final events). Events, one JSON object a line (docs/events.schema.json):
    rip (a RIP passed, in order), progress (at most 2 a second per model), verdict (a model's
    verdict on the log so far, whenever it changes; final: true once the log is complete),
    ranking (the models, best first, whenever the order changes), error, end. The final verdict
    is the one `recognise` gives the completed log. On a terminal each event is a line of text
    instead; --jsonl keeps the JSON lines there too (--json is not for --follow).
    """
    st = state()
    if follow is not None:
        if logs or logs_from or as_json or jobs != 1 or scheduler:
            raise click.UsageError("--follow scores one live SOURCE: give no LOG, --logs-from, --json, --jobs "
                                   "or --scheduler with it")
        from ripcli.cli.live import follow_command

        ctx.exit(follow_command(st, follow, model_args, threshold, until=until, idle=idle, topic=topic,
                                fiducials_path=fiducials_path, stretch=stretch, as_jsonl=as_jsonl))
    if until is not None or topic is not None or fiducials_path is not None:
        raise click.UsageError("--until, --topic and --fiducials apply to --follow")
    if as_json and as_jsonl:
        raise click.UsageError("--json and --jsonl are exclusive: choose one document or one line per log")
    names = gather_logs(logs, logs_from)
    recogniser = load_recogniser(model_args, threshold, warn=st.warn, stretch=stretch)
    outcomes, code, skipped = [], EXIT_OK, 0
    with _progress(st, len(names)) as advance:
        for outcome in recogniser.score(names, jobs=jobs, scheduler=scheduler, render=as_json, on_done=advance):
            for message in outcome["warnings"]:
                st.warn(message)
            for error in outcome["errors"]:
                st.error(error['message'])
            code = _worse(code, exit_code([outcome]))
            skipped += len(outcome.get("not_applicable", []))
            if as_jsonl:  # one line per log, flushed as it is ready; nothing is kept
                click.echo(json_text(outcome_json(outcome)))
            else:
                outcomes.append(outcome)
    if skipped and not st.quiet:
        st.stderr.print(f"ripcli: note: {skipped} (log, model) pair(s) skipped: the log is of another kind "
                        f"(dimensions, or a fiducial the model needs){'; --json lists them' if not as_json else ''}")
    if as_json:
        click.echo(recogniser.document_text(outcomes, code))
    elif not as_jsonl:
        st.stdout.print(decision_table(outcomes))
    ctx.exit(code)


def _worse(code: int, other: int) -> int:
    """The exit code that says more: an error over "not recognised" over ok."""
    order = (EXIT_OK, EXIT_NOT_RECOGNISED, EXIT_ERROR)
    return max(code, other, key=order.index)


def exit_code(outcomes: Sequence[dict[str, Any]]) -> int:
    """1 if anything failed, else 3 if some log is recognised by no model, else 0."""
    if any(outcome["errors"] for outcome in outcomes):
        return EXIT_ERROR
    if any(outcome["decision"] is None or not outcome["decision"]["recognised"] for outcome in outcomes):
        return EXIT_NOT_RECOGNISED
    return EXIT_OK


# ---------------------------------------------------------------------------------------------- rendering

def decision_table(outcomes: Sequence[dict[str, Any]]) -> Table:
    """One row per log: the best model, its score and threshold, the verdict, and why."""
    from rich.table import Table

    shown = model_labels(outcomes)
    table = Table(title="Recognition", title_justify="left")
    for column, justify in [("log", "left"), ("best model", "left"), ("log-likelihood", "right"),
                            ("threshold", "right"), ("verdict", "left"), ("diagnosis", "left")]:
        table.add_column(column, justify=justify)
    for outcome in outcomes:
        decision = outcome["decision"]
        if decision is None or not decision["ranking"]:
            message = outcome["errors"][0]["message"] if outcome["errors"] else "no model could score it"
            table.add_row(outcome["log"], "-", "-", "-", "error", message)
            continue
        best = next(r for r in outcome["results"] if r["model"] == decision["ranking"][0])
        verdict = "recognised" if decision["recognised"] else "unknown"
        diagnosis = "-" if decision["recognised"] else "; ".join(best["diagnosis"][:2]) or decision["reason"]
        table.add_row(outcome["log"], shown[best["model"]], _fixed(best["log_likelihood"]),
                      _fixed(best["threshold"]), verdict, diagnosis)
    return table


def model_labels(outcomes: Sequence[dict[str, Any]]) -> dict[str, str]:
    """Each model path's label in the table: its behaviour name, or, where two models of the run share
    one (`a/model.json` and `b/model.json`, both named "model"), the name with its path."""
    paths_of: dict[str, set[str]] = {}
    for outcome in outcomes:
        for result in outcome["results"]:
            paths_of.setdefault(result["model_name"], set()).add(result["model"])
    return {path: name if len(paths) == 1 else f"{name} ({path})"
            for name, paths in paths_of.items() for path in paths}


def _fixed(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


class _progress:
    """A progress bar over logs on stderr, only when stderr is a terminal; ``advance()`` per log."""

    def __init__(self, st: Any, total: int) -> None:
        self.bar = None
        if st.show_progress:  # rich.progress only then: 0.06 s of a batch job's start
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            columns = (TextColumn("recognise"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                       TimeElapsedColumn())
            self.bar = Progress(*columns, console=st.stderr, transient=True)
        self.total = total

    def __enter__(self) -> Any:
        if self.bar is None:
            return lambda: None
        self.bar.__enter__()
        task = self.bar.add_task("recognise", total=self.total)
        return lambda: self.bar.advance(task)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)
