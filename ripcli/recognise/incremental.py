r"""Live recognition: the rule of ``scoring`` applied to a log while it is recorded (paper sections 2.1, 4).

``LiveRecogniser`` consumes samples in blocks (``feed``) and says what the offline rule would say of the
log so far: milestones (``rip``: a RIP the trace has passed, in the model's order), ``progress`` (the
segment the trace is in and its running score) and a ``verdict`` per model and a ``ranking`` whenever
either changes. ``finish`` states the final verdict, which is the offline rule on the completed log:
``ripcli.recognise.batch.score_demonstrations`` then ``decision.evaluate`` and ``decide``, the functions
``ripcli recognise`` calls, so score and verdict equal it exactly (tests hold them to 1e-9).

Why the live verdicts are provisional (docs/design.md, "Live recognition"): the rule matches RIPs by
a global dynamic programme whose time prior uses t / T, T the whole log's duration, and it averages
the per-sample density over the whole log. A continuation can therefore change any verdict: a later
pass over a missed RIP re-matches it (a redo rescues a bad start), and a long tail off the model
spoils a good one. No verdict of the offline rule is decided before the log ends, so every verdict
before ``finish`` is ``final: false`` -- the offline verdict of the log as it stands -- and carries
the log time at which it was reached; ``finish`` gives the one ``final: true``.

Each provisional evaluation is the offline rule on the prefix (O(n) per evaluation), made at the end
of a block once ``interval`` s of log time have passed since the last one (at most once a block, so
a burst of samples costs one evaluation). Only the final events are independent of the blocking. An
evaluation costs O(n) (0.07 s for 30 models at 1000 samples, 0.23 s at 6500 on the benchmark
machine), so on a live source ``budget`` spaces them by their cost to keep up (bench/bench_live.py).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.errors import NotApplicableError, RipcliError
from ripcli.model import BehaviourModel
from ripcli.recognise.batch import score_demonstrations
from ripcli.recognise.decision import Decision, ModelResult, decide, evaluate
from ripcli.recognise.diagnosis import MISSED_SPREADS
from ripcli.recognise.fast import rip_positions, score_demonstration
from ripcli.recognise.matching import check_log, rip_tolerances

EVALUATION_INTERVAL = 0.1  # s of log time between provisional evaluations (10 per second)
PROGRESS_RATE = 2.0        # progress events per model per second of log time, at most


@dataclass
class _ModelState:
    reported_rips: int = 0              # RIPs passed in order so far (``_passages``)
    checked: int = 0                    # samples the passage search has seen
    inside: bool = False                # the trace is within MISSED_SPREADS tolerances of the next RIP
    best: tuple[float, float] = (np.inf, 0.0)  # its closest approach there so far: (distance m, time s)
    recognised: bool | None = None      # the last verdict reported
    last_progress: float = -np.inf      # log time of the last progress event
    error: str | None = None            # why the model cannot score this log (reported once)


@dataclass
class LiveOutcome:
    """The final state: the offline decision of the completed log (None when no model could score it)."""

    decision: Decision | None
    results: tuple[ModelResult, ...]
    errors: dict[int, str] = field(default_factory=dict)
    n_samples: int = 0


class LiveRecogniser:
    """Score a log under several models while its samples arrive.

    models : the behaviour models; labels : what events call them (default: their names)
    thresholds : per model, or None for each model's calibrated default (``decision.evaluate``)
    n_dims : 2 or 3; fiducials : the scene's tracks (``set_fiducials`` replaces them as they arrive)
    interval : s of log time between provisional evaluations; progress_rate : progress events per s
    budget : with a value b, the next evaluation also waits (its cost) / b s of log time, so evaluating
             takes at most about b of real time on a live source (the events then depend on the machine)
    """

    def __init__(self, models: Sequence[BehaviourModel], *, n_dims: int,
                 fiducials: Mapping[str, FiducialTrack] | None = None,
                 thresholds: Sequence[float | None] | None = None, labels: Sequence[str] | None = None,
                 interval: float = EVALUATION_INTERVAL, progress_rate: float = PROGRESS_RATE,
                 start_ns: int = 0, metadata: Mapping[str, Any] | None = None, budget: float | None = None) -> None:
        self.models = tuple(models)
        self.labels = tuple(labels) if labels is not None else tuple(model.name for model in self.models)
        self.thresholds = [None] * len(self.models) if thresholds is None else list(thresholds)
        if len(self.thresholds) != len(self.models) or len(self.labels) != len(self.models):
            raise ValueError("one threshold and one label per model")
        self.n_dims = int(n_dims)
        self.fiducials: dict[str, FiducialTrack] = dict(fiducials or {})
        self.interval, self.progress_rate = float(interval), float(progress_rate)
        self.budget = budget  # share of wall time evaluations may take (None: every interval, deterministic)
        self.evaluation_seconds = 0.0  # wall time of the last evaluation
        self.evaluations = 0           # provisional evaluations made
        self.start_ns, self.metadata = int(start_ns), dict(metadata or {})
        self._times = np.empty(1024)
        self._positions = np.empty((1024, self.n_dims))
        self._n = 0
        self._next_evaluation = 0.0
        self._states = [_ModelState() for _ in self.models]
        self._ranking: tuple[int, ...] | None = None
        self._label: str | None = None
        self.finished: LiveOutcome | None = None

    # ------------------------------------------------------------------------------------------ input

    @property
    def n_samples(self) -> int:
        return self._n

    @property
    def last_time(self) -> float:
        return float(self._times[self._n - 1]) if self._n else 0.0

    def set_fiducials(self, fiducials: Mapping[str, FiducialTrack]) -> None:
        """The scene as known now (from a log's metadata or /tf as it arrives)."""
        self.fiducials = dict(fiducials)

    def feed(self, times: FloatArray, positions: FloatArray) -> list[dict[str, Any]]:
        """Append samples (s from the log's first sample, strictly increasing; m) and return the events."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        positions = np.asarray(positions, dtype=np.float64).reshape(len(times), self.n_dims)
        if self.finished is not None:
            raise RuntimeError("feed after finish")
        if not len(times):
            return []
        if self._n and times[0] <= self._times[self._n - 1] or np.any(np.diff(times) <= 0):
            raise ValueError("sample times must increase strictly")
        self._append(times, positions)
        if self.last_time < self._next_evaluation:
            return []
        started = time.perf_counter()
        events = self._evaluate(final=False)  # at most one evaluation a block, on all of it
        self.evaluation_seconds = time.perf_counter() - started
        self.evaluations += 1
        wait = self.interval if self.budget is None else max(self.interval, self.evaluation_seconds / self.budget)
        self._next_evaluation = self.last_time + wait
        return events

    def _append(self, times: FloatArray, positions: FloatArray) -> None:
        need = self._n + len(times)
        if need > len(self._times):
            size = max(need, 2 * len(self._times))
            self._times = np.resize(self._times, size)
            grown = np.empty((size, self.n_dims))
            grown[:self._n] = self._positions[:self._n]
            self._positions = grown
        self._times[self._n:need] = times
        self._positions[self._n:need] = positions
        self._n = need

    def demonstration(self) -> Demonstration | None:
        """The log so far as a Demonstration (None before two samples)."""
        if self._n < 2:
            return None
        return Demonstration(times=self._times[:self._n].copy(), positions=self._positions[:self._n].copy(),
                             fiducials=self.fiducials, start_ns=self.start_ns, metadata=self.metadata)

    # -------------------------------------------------------------------------------------- the rule

    def score(self, demo: Demonstration) -> tuple[list[ModelResult], dict[int, str]]:
        """What ``ripcli recognise`` does with one log (ripcli.api.recognise.score_log): every model that
        applies scored in one batch, each on its own if the batch fails; evaluated against its threshold."""
        applicable, errors = [], {}
        for index, model in enumerate(self.models):
            try:
                check_log(model, demo)
                applicable.append(index)
            except NotApplicableError as exc:
                errors[index] = str(exc)
            except RipcliError:
                applicable.append(index)
        try:
            scores = dict(zip(applicable, score_demonstrations([self.models[i] for i in applicable], demo),
                              strict=True))
        except RipcliError:
            scores = {}
        results = []
        for index in applicable:
            try:
                score = scores[index] if index in scores else score_demonstration(self.models[index], demo)
                results.append(evaluate(self.models[index], score, self.thresholds[index], index))
            except RipcliError as exc:
                errors[index] = str(exc)
        return results, errors

    def finish(self, reason: str = "end") -> list[dict[str, Any]]:
        """The log is complete: the final verdict of every model (the offline rule), the ranking, ``end``."""
        if self.finished is not None:
            return []
        events = self._evaluate(final=True)
        events.append({"event": "end", "final": True, "reason": reason, "time": self.last_time, "n_samples": self._n,
                       "label": self._label or "unknown"})
        return events

    def _evaluate(self, *, final: bool) -> list[dict[str, Any]]:
        demo = self.demonstration()
        now = self.last_time
        if demo is None:
            if final:
                self.finished = LiveOutcome(None, (), {}, self._n)
            return []
        results, errors = self.score(demo)
        events: list[dict[str, Any]] = []
        for index, message in errors.items():
            state = self._states[index]
            transient = message.startswith("log has") and not final  # too few samples yet for its RIPs
            if not transient and (final or state.error != message):
                events.append({"event": "error", "model": self.labels[index], "time": now,
                               "message": message, "final": final})
                state.error = message
        decision = decide(results) if results else None
        for result in results:
            events += self._model_events(demo, result, final)
        if decision is not None:
            ranking = tuple(result.model_index for result in decision.results)
            if final or ranking != self._ranking or decision.label != self._label:
                events.append({"event": "ranking", "time": now, "final": final, "label": decision.label,
                               "recognised": decision.winner is not None, "reason": decision.reason,
                               "ranking": [self.labels[i] for i in ranking]})
                self._ranking, self._label = ranking, decision.label
        if final:
            self.finished = LiveOutcome(decision, tuple(results), errors, self._n)
        return events

    def _model_events(self, demo: Demonstration, result: ModelResult, final: bool) -> list[dict[str, Any]]:
        index = result.model_index
        model, state, label = self.models[index], self._states[index], self.labels[index]
        score, now = result.score, float(demo.times[-1])
        events: list[dict[str, Any]] = []
        tolerances = rip_tolerances(model)
        if final:  # the offline rule's matches, every RIP
            for match in score.rip_matches:
                events.append(self._rip_event(index, match.rip, match.spreads <= MISSED_SPREADS, match.time,
                                              match.distance, tolerances[match.rip], final=True))
        else:
            events += self._passages(index, demo, tolerances)
        if final or now - state.last_progress >= 1.0 / self.progress_rate:
            segment = state.reported_rips if not final else sum(m.spreads <= MISSED_SPREADS for m in score.rip_matches)
            events.append({"event": "progress", "model": label, "time": now, "n_samples": demo.n_samples,
                           "segment": min(segment, len(model.segments) - 1),
                           "log_likelihood": score.log_likelihood, "final": final})
            state.last_progress = now
        if final or result.recognised != state.recognised:
            why = (f"clears its threshold by {result.margin:.1f} LOO spreads" if result.recognised else
                   score.diagnosis[0] if score.diagnosis else
                   f"log-likelihood {score.log_likelihood:.2f} below threshold {result.threshold:.2f}")
            events.append({"event": "verdict", "model": label, "time": now, "final": final,
                           "recognised": result.recognised, "log_likelihood": score.log_likelihood,
                           "threshold": result.threshold, "margin": result.margin, "reason": why})
            state.recognised = result.recognised
        return events

    def _rip_event(self, index: int, r: int, reached: bool, time: float, distance: float, tolerance: float, *,
                   final: bool) -> dict[str, Any]:
        return {"event": "rip", "model": self.labels[index], "rip": r, "label": self.models[index].rips[r].label,
                "reached": bool(reached), "time": float(time), "distance_mm": float(distance) * 1000.0,
                "spreads": float(distance) / tolerance, "tolerance_mm": tolerance * 1000.0, "final": final}

    def _passages(self, index: int, demo: Demonstration, tolerances: Sequence[float]) -> list[dict[str, Any]]:
        """Milestones while the log is recorded: the trace passes the model's next RIP in order when it enters
        the ball of MISSED_SPREADS tolerances round it and leaves it again; the event gives the closest
        approach inside. Geometry only (no time prior: the log's duration is not known yet), so a RIP the
        trace misses is not reported until ``finish``, which gives the offline rule's match of every RIP."""
        model, state = self.models[index], self._states[index]
        events: list[dict[str, Any]] = []
        n = demo.n_samples
        placed = rip_positions(model, demo)
        i = state.checked
        while i < n and state.reported_rips < len(model.rips):
            r = state.reported_rips
            ball = MISSED_SPREADS * tolerances[r]
            distances = np.linalg.norm(demo.positions[i:] - placed[r, i:], axis=1)
            if not state.inside:
                entered = np.flatnonzero(distances <= ball)
                if not len(entered):
                    i = n
                    break
                i += int(entered[0])
                distances = distances[int(entered[0]):]
                state.inside = True
            left = np.flatnonzero(distances > ball)
            stop = int(left[0]) if len(left) else len(distances)
            if stop:
                k = int(np.argmin(distances[:stop]))
                if distances[k] < state.best[0]:
                    state.best = (float(distances[k]), float(demo.times[i + k]))
            if not len(left):
                i = n
                break
            distance, time = state.best
            events.append(self._rip_event(index, r, True, time, distance, tolerances[r], final=False))
            state.reported_rips += 1
            state.inside, state.best = False, (np.inf, 0.0)
            i += stop
        state.checked = i
        return events
