"""Recognition results as JSON: ``ripcli recognise --json`` and ``--jsonl`` documents (bytes pinned).

Boundary module (no click, no rich). A log's *outcome* (``ripcli.api.recognise.score_log``) is a
JSON-ready dict: its results, decision, errors and warnings. ``json_document`` is the --json
document as a value, ``json_document_text`` its text as ``json.dumps(..., indent=2)`` writes it,
with the results spliced in as the workers rendered them (``result_text``); ``indented_json`` is
that encoder, a third of the time of json.dumps' pure-Python indenting one (tests check the bytes).
JSON has no infinities: a non-finite number is null.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from json.encoder import encode_basestring_ascii
from pathlib import Path
from typing import Any

import numpy as np

from ripcli import recognise as recognition
from ripcli.model import BehaviourModel

JSON_INDENT = 2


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
        **_stretch_fields(result),
        "n_samples": score.n_samples,
        "segments": [{"index": s, "start_rip": segment.start_rip, "end_rip": segment.end_rip,
                      "log_likelihood": _number(score.segment_scores[s]),
                      "duration": _number(score.segment_durations[s]),
                      "off_model": _number(score.segment_off_model[s])}
                     for s, segment in enumerate(model.segments)],
        "rips": [{"index": m.rip, "label": model.rips[m.rip].label, "sample": m.sample, "time": m.time,
                  "distance": _number(m.distance), "spreads": _number(m.spreads),
                  "log_likelihood": _number(m.log_likelihood), **_orientation_error(score, m.rip)}
                 for m in score.rip_matches],
        "diagnosis": list(score.diagnosis),
    }


def _stretch_fields(result: recognition.ModelResult) -> dict[str, Any]:
    """The worst-stretch rule's fields (issue 27) for a model with aligned segments, else nothing (so
    an unaligned model's result keeps its bytes): the worst stretch (nats/sample), its segment and the
    log time it begins (s), and the threshold it is held to (null: the rule is off)."""
    score = result.score
    if score.segment_stretches is None:
        return {}
    s = score.worst_segment
    return {"worst_stretch": _number(score.worst_stretch), "worst_stretch_segment": s,
            "worst_stretch_time": None if s is None or score.segment_stretch_times is None
            else _number(float(score.segment_stretch_times[s])),
            "stretch_threshold": None if result.stretch_threshold is None else _number(result.stretch_threshold)}


def _orientation_error(score: recognition.Score, rip: int) -> dict[str, Any]:
    """``{"orientation_error_degrees": ...}`` for a RIP whose orientation the log was held to (issue 30),
    else nothing (so a position-only result keeps its bytes)."""
    errors = score.rip_orientation_errors
    if rip >= len(errors) or errors[rip] is None:
        return {}
    return {"orientation_error_degrees": _number(float(np.degrees(errors[rip])))}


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
            f'{pad3}"spreads": {number(m.spreads)},{pad3}"log_likelihood": {number(m.log_likelihood)}'
            + "".join(f',{pad3}"{key}": {number(value)}' for key, value in _orientation_error(score, m.rip).items())
            + close for m in score.rip_matches]
    fields = [f'"log": {text(log)}', f'"model": {text(path)}', f'"model_name": {text(result.model_name)}',
              f'"log_likelihood": {number(score.log_likelihood)}',
              f'"sample_log_likelihood": {number(score.sample_log_likelihood)}',
              f'"rip_log_likelihood": {number(score.rip_log_likelihood)}',
              f'"threshold": {number(result.threshold)}', f'"margin": {number(result.margin)}',
              f'"recognised": {"true" if result.recognised else "false"}',
              *(f'"{key}": {"null" if value is None else _int_text(value) if isinstance(value, int) else number(value)}'
                for key, value in _stretch_fields(result).items()),
              f'"n_samples": {score.n_samples}',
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
