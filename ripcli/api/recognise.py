"""Recognition from files: score logs (MCAP paths) against model files, one outcome per log (paper section 4).

Library front door of ``ripcli recognise`` (no click, no rich): ``load_recogniser`` reads the model
files (a directory stands for its *.json files) and checks each can set a threshold;
``Recogniser.score`` scores logs against them, here or in a pool of workers (``ripcli.api.fleet``),
yielding one JSON-ready outcome per log in input order (``score_log``: every model's result, the
decision, the errors and warnings met); ``Recogniser.document_text`` renders the --json document
(``ripcli.io.results``). The scoring itself is ``ripcli.recognise``: the paper's "the model can
also be used in behaviour recognition".
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ripcli import recognise as recognition
from ripcli.api import fleet
from ripcli.errors import ModelFileError, NotApplicableError, RipcliError, RipcliWarning
from ripcli.io import manifest
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import NotAModelError, load_model
from ripcli.io.results import json_document_text, result_json, result_text
from ripcli.model import BehaviourModel


@dataclass(frozen=True)
class Recogniser:
    """Models read for recognition (``load_recogniser``), in the order given.

    paths : the model files, directories expanded (``model_paths``)
    models : the model of each path
    threshold : nats/sample, one threshold for every model; None: each model's from its calibration
    """

    paths: tuple[Path, ...]
    models: tuple[BehaviourModel, ...]
    threshold: float | None = None

    def score(self, logs: Sequence[str], *, jobs: int = 1, scheduler: str | None = None, render: bool = False,
              on_done: Callable[[], None] | None = None) -> Iterator[dict[str, Any]]:
        """Each log's outcome, in input order, as they are ready (``score_logs``)."""
        return score_logs(logs, [str(path) for path in self.paths], self.models, self.threshold, jobs=jobs,
                          scheduler=scheduler, render=render, on_done=on_done)

    def document_text(self, outcomes: Sequence[dict[str, Any]], code: int) -> str:
        """The --json document of these outcomes, ending with the run's exit ``code``."""
        return json_document_text(outcomes, self.paths, self.models, self.threshold, code)


def load_recogniser(model_args: Sequence[Path], threshold: float | None = None,
                    warn: Callable[[str], None] | None = None, *, stretch: bool = True) -> Recogniser:
    """The models of ``model_args`` (files, or directories of *.json model files); ModelFileError when
    one cannot be read, or has no calibration to set a threshold from and ``threshold`` is None.

    A directory's *.json file that is not a ripcli model document at all (a results file, a manifest:
    JSON without the model's ``"format"``) is skipped, with one ``warn`` each (default: a
    RipcliWarning); one that claims to be a model and fails to load is an error, as a file named
    with ``-m`` is; a directory left with no model is an error. ``stretch=False`` (``--no-stretch``) drops
    each model's worst-stretch calibration (``Calibration.loo_stretches``), so the paper's score and the
    RIP rule alone decide (``recognise.evaluate``)."""
    warn = warn or _warning
    paths, models = [], []
    for path, listed in _model_paths(model_args):
        try:
            model = load_model(path)
        except NotAModelError as exc:
            if not listed:
                raise
            warn(f"{exc} - skipped (a models directory's other files are ignored)")
            continue
        if not stretch and model.calibration is not None and model.calibration.loo_stretches is not None:
            model = replace(model, calibration=replace(model.calibration, loo_stretches=None))
        paths.append(path)
        models.append(model)
    for arg in model_args:
        if arg.is_dir() and not any(arg.resolve() in p.resolve().parents for p in paths):
            raise ModelFileError(f"{arg}: no ripcli model among its *.json files (give model files, or a "
                                 "directory that has some).")
    for path, model in zip(paths, models, strict=True):
        if threshold is None and model.calibration is None:
            raise ModelFileError(f"{path}: model has no calibration to set a threshold from "
                                 "(pass --threshold, or re-run characterise).")
    return Recogniser(tuple(paths), tuple(models), threshold)


def model_paths(args: Sequence[Path]) -> list[Path]:
    """Files as given; directories expand to their *.json files, sorted by name; a file reached twice
    (``-m lib -m lib/a.json``) is kept once, where it first appears (scored twice it would only repeat
    its rows)."""
    return [path for path, _ in _model_paths(args)]


def _model_paths(args: Sequence[Path]) -> list[tuple[Path, bool]]:
    """model_paths, each with True when a directory listed it (rather than ``-m`` naming it)."""
    paths: list[tuple[Path, bool]] = []
    for arg in args:
        if arg.is_dir():
            found = sorted(p for p in arg.glob("*.json") if p.is_file())
            if not found:
                raise ModelFileError(f"{arg}: no model files (*.json) in this directory "
                                     "(give model files, or a directory that has some).")
            paths.extend((p, True) for p in found)
        else:
            paths.append((arg, False))
    first: dict[Path, tuple[Path, bool]] = {}
    for path, listed in paths:
        first.setdefault(path.resolve(), (path, listed))
    return list(first.values())


def _warning(message: str) -> None:
    warnings.warn(message, RipcliWarning, stacklevel=3)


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
               threshold: float | None, *, jobs: int = 1, scheduler: str | None = None, render: bool = False,
               on_done: Callable[[], None] | None = None) -> Iterator[dict[str, Any]]:
    """One outcome per log, in input order, as they are ready: here, in ``jobs`` local processes, or
    on the Dask cluster at ``scheduler``. The models reach each worker once. ``render``: see
    ``score_task``; ``on_done()`` is called as each log finishes (in any order)."""
    scoring = Scoring(tuple(paths), tuple(models), threshold, os.getcwd(), render)
    advance = (lambda: None) if on_done is None else on_done
    with fleet.open_pool(min(jobs, len(logs)), scheduler) as pool:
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
    ``render`` the results as their --json text (``ripcli.io.results.result_text``), not dicts.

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
