"""``ripcli recognise``: score logs against behaviour models; name each log's behaviour, or "unknown"."""

from __future__ import annotations

import math
import os
import warnings
import weakref
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from json.encoder import encode_basestring_ascii
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ripcli import recognise as recognition
from ripcli.api import fleet
from ripcli.cli.common import EXIT_ERROR, EXIT_NOT_RECOGNISED, EXIT_OK, finite_float, json_text, state
from ripcli.cli.many import gather_logs, logs_from_option, scheduler_option
from ripcli.errors import ModelFileError, NotApplicableError, RipcliError, RipcliWarning
from ripcli.io import manifest
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model
from ripcli.model import BehaviourModel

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
--threshold sets one for every model. Per log, the models whose threshold it clears
are ranked by log-likelihood and the best wins; the others follow by their margin
below their threshold (in leave-one-out spreads), the closest giving the reason."""


@click.command(epilog=EPILOG)
@click.argument("logs", nargs=-1, required=False, metavar="LOG...",
                type=click.Path(dir_okay=False, path_type=Path))
@logs_from_option
@click.option("-m", "--model", "model_args", multiple=True, required=True, metavar="MODEL",
              type=click.Path(path_type=Path),
              help="A model file, or a directory of model files (*.json); repeatable.")
@click.option("--threshold", type=float, default=None, callback=finite_float,
              help="Per-sample log-likelihood threshold for every model [default: each model's calibration].")
@click.option("--json", "as_json", is_flag=True,
              help="Print every score, decision and diagnosis as JSON on stdout.")
@click.option("--jsonl", "as_jsonl", is_flag=True,
              help="Stream one JSON line per log (input order) as logs finish; memory stays flat.")
@click.option("-j", "--jobs", default=1, show_default=True, type=click.IntRange(min=1),
              help="Worker processes scoring logs in parallel (output order never changes).")
@scheduler_option
@click.pass_context
def recognise(ctx: click.Context, logs: tuple[Path, ...], logs_from: str | None, model_args: tuple[Path, ...],
              threshold: float | None, as_json: bool, as_jsonl: bool, jobs: int, scheduler: str | None) -> None:
    """Score LOG files against behaviour models by log-likelihood and name the behaviour of each.

    A LOG of '-' reads the paths of the logs from stdin, one a line:

    \b
      find logs -name '*.mcap' | ripcli recognise - -m models/ --jsonl
    """
    st = state()
    if as_json and as_jsonl:
        raise click.UsageError("--json and --jsonl are exclusive: choose one document or one line per log")
    names = gather_logs(logs, logs_from)
    paths = model_paths(model_args)
    models = [load_model(path) for path in paths]
    for path, model in zip(paths, models, strict=True):
        if threshold is None and model.calibration is None:
            raise ModelFileError(f"{path}: model has no calibration to set a threshold from "
                                 "(pass --threshold, or re-run characterise).")
    outcomes, code, skipped = [], EXIT_OK, 0
    for outcome in score_logs(names, [str(p) for p in paths], models, threshold, jobs, st, scheduler,
                              render=as_json):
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
        click.echo(json_document_text(outcomes, paths, models, threshold, code))
    elif not as_jsonl:
        st.stdout.print(decision_table(outcomes))
    ctx.exit(code)


def model_paths(args: Sequence[Path]) -> list[Path]:
    """Files as given; directories expand to their *.json files, sorted by name; a file reached twice
    (``-m lib -m lib/a.json``) is kept once, where it first appears (scored twice it would only repeat
    its rows)."""
    paths: list[Path] = []
    for arg in args:
        if arg.is_dir():
            found = sorted(p for p in arg.glob("*.json") if p.is_file())
            if not found:
                raise ModelFileError(f"{arg}: no model files (*.json) in this directory "
                                     "(give model files, or a directory that has some).")
            paths.extend(found)
        else:
            paths.append(arg)
    first: dict[Path, Path] = {}
    for path in paths:
        first.setdefault(path.resolve(), path)
    return list(first.values())


# ------------------------------------------------------------------------------- scoring, maybe in workers

@dataclass(frozen=True)
class Scoring:
    """What every task shares: sent once per worker (scattered on a cluster), not once per log."""

    paths: tuple[str, ...]
    models: tuple[BehaviourModel, ...]
    threshold: float | None
    cwd: str  # the client's: relative log paths are read from here, wherever the worker runs
    render: bool = False  # --json: results travel as their text in the document (``results_json``)


def score_task(log: str, scoring: Scoring) -> dict[str, Any]:
    """One log's outcome, the same function in this process, a --jobs worker or a Dask worker.

    With ``render`` the results come back as their --json text instead of dicts: rendering the
    document's results was the client's largest serial cost (10 MB for 100 logs x 30 models), so
    the workers do it, in parallel, and send less."""
    return score_log(log, scoring.paths, scoring.models, scoring.threshold,
                     source=manifest.resolve(log, scoring.cwd), render=scoring.render)


def score_logs(logs: Sequence[str], paths: Sequence[str], models: Sequence[BehaviourModel],
               threshold: float | None, jobs: int, st: Any, scheduler: str | None = None,
               *, render: bool = False) -> Iterator[dict[str, Any]]:
    """One outcome per log, in input order, as they are ready: here, in ``jobs`` local processes, or
    on the Dask cluster at ``scheduler``. The models reach each worker once. ``render``: see
    ``score_task``."""
    scoring = Scoring(tuple(paths), tuple(models), threshold, os.getcwd(), render)
    with _progress(st, len(logs)) as advance, fleet.open_pool(min(jobs, len(logs)), scheduler) as pool:
        yield from pool.map(score_task, logs, scoring, on_done=lambda index, outcome: advance(),
                            on_error=failed_outcome)


def failed_outcome(log: str, exc: BaseException) -> dict[str, Any]:
    """A log whose task raised instead of returning: that log's error, the other logs still count."""
    if fleet.is_killed_worker(exc):
        message = f"{log}: every Dask worker that scored it died ({exc.args[2] + 1} tries); the log may crash them"
    else:
        text = (str(exc).strip().splitlines() or [""])[0][:200]
        message = f"{log}: internal error ({type(exc).__name__}: {text}) - this is a bug in ripcli; please report it"
    return {"log": log, "results": [], "errors": [{"log": log, "model": None, "message": message}],
            "warnings": [], "decision": None}


def score_log(log: str, paths: Sequence[str], models: Sequence[BehaviourModel],
              threshold: float | None, *, source: str | None = None, render: bool = False) -> dict[str, Any]:
    """Every model's score for one log, its decision, and the errors met (JSON-ready); with
    ``render`` the results as their --json text (``results_json``), not dicts.

    ``source`` is where to read the log when that is not ``log`` itself (a worker in another
    directory); the outcome and its messages still name ``log``, so they do not depend on where it ran.
    """
    source = log if source is None else source
    outcome: dict[str, Any] = {"log": log, "results": [], "errors": [], "warnings": [], "decision": None,
                               "not_applicable": []}
    with warnings.catch_warnings(record=True) as caught:  # shown by the parent, also from a worker
        warnings.simplefilter("always", RipcliWarning)
        try:
            demo = mcap_io.read_demonstration(source)
        except RipcliError as exc:
            demo = None
            outcome["errors"].append({"log": log, "model": None, "message": str(exc).replace(source, log)})
    outcome["warnings"] = [str(item.message).replace(source, log)
                           for item in caught if issubclass(item.category, RipcliWarning)]
    if demo is None:
        return outcome
    applicable = []
    for index, (path, model) in enumerate(zip(paths, models, strict=True)):
        try:
            recognition.check_log(model, demo)
            applicable.append(index)
        except NotApplicableError as exc:  # a library's model of another task: skipped, said why
            outcome["not_applicable"].append({"log": log, "model": path, "message": f"{log} vs {path}: {exc}"})
        except RipcliError:
            applicable.append(index)  # scored on its own below, which reports the error
    try:  # every applicable model in one batch
        scores = dict(zip(applicable, recognition.score_demonstrations([models[i] for i in applicable], demo),
                          strict=True))
    except RipcliError:
        scores = {}  # some pair cannot be scored: each on its own, so the others still count
    results = []
    for index in applicable:
        path, model = paths[index], models[index]
        try:
            score = scores[index] if index in scores else recognition.score_demonstration(model, demo)
            results.append(recognition.evaluate(model, score, threshold, index))
        except RipcliError as exc:
            outcome["errors"].append({"log": log, "model": path, "message": f"{log} vs {path}: {exc}"})
    if not results:  # every pair failed or none applies: no decision, the errors say why
        outcome["errors"].extend(outcome["not_applicable"])
        outcome["not_applicable"] = []
        return outcome
    decision = recognition.decide(results)
    by_index = {result.model_index: result for result in results}
    if render:
        outcome["results_json"] = [result_text(log, paths[i], models[i], by_index[i]) for i in sorted(by_index)]
    else:
        outcome["results"] = [result_json(log, paths[i], models[i], by_index[i]) for i in sorted(by_index)]
    outcome["decision"] = {
        "log": log,
        "recognised": decision.winner is not None,
        "model": None if decision.winner is None else paths[decision.winner],
        "label": decision.label,
        "reason": decision.reason,
        "ranking": [paths[result.model_index] for result in decision.results],
    }
    return outcome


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

def _number(value: float) -> float | None:
    """JSON has no infinities: a non-finite score becomes null."""
    return float(value) if math.isfinite(value) else None


def result_json(log: str, path: str, model: BehaviourModel,
                result: recognition.ModelResult) -> dict[str, Any]:
    score = result.score
    return {
        "log": log,
        "model": path,
        "model_name": result.model_name,
        "log_likelihood": _number(score.log_likelihood),
        "sample_log_likelihood": _number(score.sample_log_likelihood),
        "rip_log_likelihood": _number(score.rip_log_likelihood),
        "threshold": _number(result.threshold),
        "margin": _number(result.margin),
        "recognised": result.recognised,
        "n_samples": score.n_samples,
        "segments": [{"index": s, "start_rip": segment.start_rip, "end_rip": segment.end_rip,
                      "log_likelihood": _number(score.segment_scores[s]),
                      "duration": _number(score.segment_durations[s]),
                      "off_model": _number(score.segment_off_model[s])}
                     for s, segment in enumerate(model.segments)],
        "rips": [{"index": m.rip, "label": model.rips[m.rip].label, "sample": m.sample, "time": m.time,
                  "distance": _number(m.distance), "spreads": _number(m.spreads),
                  "log_likelihood": _number(m.log_likelihood)} for m in score.rip_matches],
        "diagnosis": list(score.diagnosis),
    }


def result_text(log: str, path: str, model: BehaviourModel, result: recognition.ModelResult,
                level: int = 2) -> str:
    """``indented_json(result_json(...), level)`` written out directly: the same bytes (tested), in
    a fraction of the time, for the 10 MB of a large --json run."""
    score = result.score
    pad1, pad2, pad3 = ("\n" + " " * (JSON_INDENT * (level + j)) for j in (1, 2, 3))
    number, text = _number_text, encode_basestring_ascii
    segment_heads, rip_heads = _model_texts(model, level)
    duration, off_model, close = f',{pad3}"duration": ', f',{pad3}"off_model": ', pad2 + "}"
    segments = [head + number(value) + duration + number(length) + off_model + number(off) + close
                for head, value, length, off in zip(segment_heads, score.segment_scores.tolist(),
                                                    score.segment_durations.tolist(),
                                                    score.segment_off_model.tolist(), strict=True)]
    rips = [rip_heads[m.rip] + f'{m.sample},{pad3}"time": {number(m.time)},{pad3}"distance": {number(m.distance)},'
            f'{pad3}"spreads": {number(m.spreads)},{pad3}"log_likelihood": {number(m.log_likelihood)}' + close
            for m in score.rip_matches]
    fields = [f'"log": {text(log)}', f'"model": {text(path)}', f'"model_name": {text(result.model_name)}',
              f'"log_likelihood": {number(score.log_likelihood)}',
              f'"sample_log_likelihood": {number(score.sample_log_likelihood)}',
              f'"rip_log_likelihood": {number(score.rip_log_likelihood)}',
              f'"threshold": {number(result.threshold)}', f'"margin": {number(result.margin)}',
              f'"recognised": {"true" if result.recognised else "false"}', f'"n_samples": {score.n_samples}',
              '"segments": ' + _list_text(segments, pad1, pad2), '"rips": ' + _list_text(rips, pad1, pad2),
              '"diagnosis": ' + _list_text([text(reason) for reason in score.diagnosis], pad1, pad2)]
    return "{" + pad1 + ("," + pad1).join(fields) + "\n" + " " * (JSON_INDENT * level) + "}"


_MODEL_TEXTS: weakref.WeakKeyDictionary[BehaviourModel, dict[int, tuple[list[str], list[str]]]] = (
    weakref.WeakKeyDictionary())


def _model_texts(model: BehaviourModel, level: int) -> tuple[list[str], list[str]]:
    """What ``result_text`` writes of a model whatever the log: each segment's text up to its
    log-likelihood, each RIP's up to its sample; made once per model, not once per result."""
    known = _MODEL_TEXTS.setdefault(model, {})
    if level not in known:
        pad3 = "\n" + " " * (JSON_INDENT * (level + 3))
        segments = ["{" + pad3 + f'"index": {s},' + pad3 + f'"start_rip": {_int_text(segment.start_rip)},' + pad3
                    + f'"end_rip": {_int_text(segment.end_rip)},' + pad3 + '"log_likelihood": '
                    for s, segment in enumerate(model.segments)]
        rips = ["{" + pad3 + f'"index": {r},' + pad3 + f'"label": {encode_basestring_ascii(rip.label)},' + pad3
                + '"sample": ' for r, rip in enumerate(model.rips)]
        known[level] = (segments, rips)
    return known[level]


def _number_text(value: float) -> str:
    return float.__repr__(float(value)) if math.isfinite(value) else "null"


def _int_text(value: int | None) -> str:
    return "null" if value is None else int.__repr__(value)


def _list_text(items: list[str], outer: str, inner: str, brackets: str = "[]") -> str:
    """JSON's indented array (or, with brackets "{}", object) of already rendered ``items``."""
    return brackets[0] + inner + ("," + inner).join(items) + outer + brackets[1] if items else brackets


def json_document(outcomes: Sequence[dict[str, Any]], paths: Sequence[Path], models: Sequence[BehaviourModel],
                  threshold: float | None, code: int) -> dict[str, Any]:
    model_rows = []
    for path, model in zip(paths, models, strict=True):
        calibration = model.calibration
        model_rows.append({
            "model": str(path), "name": model.name,
            "threshold": threshold if threshold is not None else recognition.default_threshold(calibration),
            "threshold_source": "--threshold" if threshold is not None else "calibration",
            "scale": (recognition.SCALE_FLOOR if calibration is None
                      else recognition.threshold_scale(calibration)),
        })
    return {
        "models": model_rows,
        "results": [result for outcome in outcomes for result in outcome["results"]],
        "decisions": [_decision(outcome) for outcome in outcomes],
        "errors": [error for outcome in outcomes for error in outcome["errors"]],
        "not_applicable": [pair for outcome in outcomes for pair in outcome.get("not_applicable", [])],
        "exit_code": code,
    }


JSON_INDENT = 2


def json_document_text(outcomes: Sequence[dict[str, Any]], paths: Sequence[Path],
                       models: Sequence[BehaviourModel], threshold: float | None, code: int) -> str:
    """``json_text(json_document(...), indent=2)``, the results spliced in as the workers rendered
    them (``score_task``); outcomes whose results are dicts are rendered here."""
    results = [text for outcome in outcomes for text in outcome.get("results_json") or
               [indented_json(result, 2) for result in outcome["results"]]]
    document = json_document(outcomes, paths, models, threshold, code)
    document["results"] = []
    text = indented_json(document)
    if not results:
        return text
    pad = " " * JSON_INDENT
    empty = f'\n{pad}"results": [],\n'  # the top level's key: nested keys are indented deeper
    filled = f'\n{pad}"results": [\n{pad * 2}' + f",\n{pad * 2}".join(results) + f"\n{pad}],\n"
    return text.replace(empty, filled, 1)


def indented_json(value: Any, level: int = 0) -> str:
    """``json_text(value, indent=2)`` as it reads nested ``level`` deep in a document.

    The same bytes (tested against json.dumps): strings escaped to ASCII by json's own encoder,
    floats by float.__repr__, non-finite numbers as null; a third of the time of json.dumps'
    pure-Python indenting encoder, which was most of the cost of rendering the results."""
    if isinstance(value, str):
        return encode_basestring_ascii(value)
    if value is None or value is True or value is False:
        return "null" if value is None else ("true" if value else "false")
    if isinstance(value, float):
        return float.__repr__(value) if math.isfinite(value) else "null"
    if isinstance(value, int):
        return int.__repr__(value)
    outer, inner = ("\n" + " " * (JSON_INDENT * (level + j)) for j in (0, 1))
    if isinstance(value, dict):
        items = [encode_basestring_ascii(key) + ": " + indented_json(item, level + 1) for key, item in value.items()]
        return _list_text(items, outer, inner, "{}")
    if isinstance(value, list | tuple):
        return _list_text([indented_json(item, level + 1) for item in value], outer, inner)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _decision(outcome: dict[str, Any]) -> dict[str, Any]:
    return outcome["decision"] or {"log": outcome["log"], "recognised": False, "model": None, "label": "error",
                                   "reason": outcome["errors"][0]["message"], "ranking": []}


def outcome_json(outcome: dict[str, Any]) -> dict[str, Any]:
    """One --jsonl line: a log's decision, its results and errors, as in the --json document."""
    return {"log": outcome["log"], "decision": _decision(outcome), "results": outcome["results"],
            "errors": outcome["errors"], "not_applicable": outcome.get("not_applicable", [])}


def decision_table(outcomes: Sequence[dict[str, Any]]) -> Table:
    """One row per log: the best model, its score and threshold, the verdict, and why."""
    from rich.table import Table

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
        table.add_row(outcome["log"], best["model_name"], _fixed(best["log_likelihood"]),
                      _fixed(best["threshold"]), verdict, diagnosis)
    return table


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
