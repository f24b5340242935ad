"""``ripcli recognise``: score logs against behaviour models; name each log's behaviour, or "unknown"."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import click
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from ripcli import mcap_io, recognition
from ripcli.cli.common import EXIT_ERROR, EXIT_NOT_RECOGNISED, EXIT_OK, finite_float, json_text, state
from ripcli.errors import ModelFileError, RipcliError, RipcliWarning
from ripcli.model import BehaviourModel
from ripcli.model_file import load_model

EPILOG = f"""\b
Exit codes:
  0  every log is recognised by some model
  1  error: an unreadable log or model, an empty model directory, a log whose
     dimensions differ from a model's or that lacks a fiducial a model needs
     (reported per log and model; the other pairs are still scored)
  2  usage error
  3  at least one log is recognised by no model ("unknown")

A log is recognised by a model when its per-sample log-likelihood reaches the
model's threshold: by default min(leave-one-out scores) - {recognition.THRESHOLD_MARGIN:g} x
max(their std, {recognition.SCALE_FLOOR:g}), from the calibration characterise stores;
--threshold sets one for every model. Per log, the models whose threshold it clears
are ranked by log-likelihood and the best wins; the others follow by their margin
below their threshold (in leave-one-out spreads), the closest giving the reason."""


@click.command(epilog=EPILOG)
@click.argument("logs", nargs=-1, required=True, metavar="LOG...",
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("-m", "--model", "model_args", multiple=True, required=True, metavar="MODEL",
              type=click.Path(path_type=Path),
              help="A model file, or a directory of model files (*.json); repeatable.")
@click.option("--threshold", type=float, default=None, callback=finite_float,
              help="Per-sample log-likelihood threshold for every model [default: each model's calibration].")
@click.option("--json", "as_json", is_flag=True,
              help="Print every score, decision and diagnosis as JSON on stdout.")
@click.option("-j", "--jobs", default=1, show_default=True, type=click.IntRange(min=1),
              help="Worker processes scoring logs in parallel (output order never changes).")
@click.pass_context
def recognise(ctx: click.Context, logs: tuple[Path, ...], model_args: tuple[Path, ...],
              threshold: float | None, as_json: bool, jobs: int) -> None:
    """Score LOG files against behaviour models by log-likelihood and name the behaviour of each."""
    st = state()
    paths = model_paths(model_args)
    models = [load_model(path) for path in paths]
    for path, model in zip(paths, models, strict=True):
        if threshold is None and model.calibration is None:
            raise ModelFileError(f"{path}: model has no calibration to set a threshold from "
                                 "(pass --threshold, or re-run characterise).")
    outcomes = score_logs([str(log) for log in logs], [str(p) for p in paths], models, threshold, jobs, st)
    for outcome in outcomes:
        for message in outcome["warnings"]:
            st.warn(message)
        for error in outcome["errors"]:
            st.stderr.print(f"ripcli: error: {error['message']}")
    code = exit_code(outcomes)
    if as_json:
        click.echo(json_text(json_document(outcomes, paths, models, threshold, code), indent=2))
    else:
        st.stdout.print(decision_table(outcomes))
    ctx.exit(code)


def model_paths(args: Sequence[Path]) -> list[Path]:
    """Files as given; directories expand to their *.json files, sorted by name."""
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
    return paths


# ------------------------------------------------------------------------------- scoring, maybe in workers

_WORKER: dict[str, Any] = {}


def _init_worker(paths: Sequence[str], threshold: float | None) -> None:
    with warnings.catch_warnings():  # the parent has already shown the models' warnings
        warnings.simplefilter("ignore")
        _WORKER["models"] = [load_model(path) for path in paths]
    _WORKER["paths"], _WORKER["threshold"] = list(paths), threshold


def _score_in_worker(log: str) -> dict[str, Any]:
    return score_log(log, _WORKER["paths"], _WORKER["models"], _WORKER["threshold"])


def score_logs(logs: Sequence[str], paths: Sequence[str], models: Sequence[BehaviourModel],
               threshold: float | None, jobs: int, st: Any) -> list[dict[str, Any]]:
    """One outcome per log, in input order; in a process pool of ``jobs`` workers when jobs > 1.

    Workers receive paths, not models: each loads the model files once when it starts.
    """
    outcomes: list[dict[str, Any] | None] = [None] * len(logs)
    with _progress(st, len(logs)) as advance:
        if jobs == 1 or len(logs) == 1:
            for i, log in enumerate(logs):
                outcomes[i] = score_log(log, paths, models, threshold)
                advance()
        else:
            with ProcessPoolExecutor(max_workers=min(jobs, len(logs)), initializer=_init_worker,
                                     initargs=(list(paths), threshold)) as pool:
                futures = {pool.submit(_score_in_worker, log): i for i, log in enumerate(logs)}
                for future in as_completed(futures):
                    outcomes[futures[future]] = future.result()
                    advance()
    return [outcome for outcome in outcomes if outcome is not None]


def score_log(log: str, paths: Sequence[str], models: Sequence[BehaviourModel],
              threshold: float | None) -> dict[str, Any]:
    """Every model's score for one log, its decision, and the errors met (JSON-ready)."""
    outcome: dict[str, Any] = {"log": log, "results": [], "errors": [], "warnings": [], "decision": None}
    with warnings.catch_warnings(record=True) as caught:  # shown by the parent, also from a worker
        warnings.simplefilter("always", RipcliWarning)
        try:
            demo = mcap_io.read_demonstration(log)
        except RipcliError as exc:
            demo = None
            outcome["errors"].append({"log": log, "model": None, "message": str(exc)})
    outcome["warnings"] = [str(item.message) for item in caught if issubclass(item.category, RipcliWarning)]
    if demo is None:
        return outcome
    results = []
    for index, (path, model) in enumerate(zip(paths, models, strict=True)):
        try:
            score = recognition.score_demonstration(model, demo)
            results.append(recognition.evaluate(model, score, threshold, index))
        except RipcliError as exc:
            outcome["errors"].append({"log": log, "model": path, "message": f"{log} vs {path}: {exc}"})
    if not results:  # every pair failed: no decision, the errors say why
        return outcome
    decision = recognition.decide(results)
    by_index = {result.model_index: result for result in results}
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
        "decisions": [outcome["decision"] or {"log": outcome["log"], "recognised": False, "model": None,
                                              "label": "error", "reason": outcome["errors"][0]["message"],
                                              "ranking": []} for outcome in outcomes],
        "errors": [error for outcome in outcomes for error in outcome["errors"]],
        "exit_code": code,
    }


def decision_table(outcomes: Sequence[dict[str, Any]]) -> Table:
    """One row per log: the best model, its score and threshold, the verdict, and why."""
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
        columns = (TextColumn("recognise"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeElapsedColumn())
        self.bar = Progress(*columns, console=st.stderr, transient=True) if st.show_progress else None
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
