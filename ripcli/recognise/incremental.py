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

Each provisional evaluation is the offline rule on a bounded view of the prefix, made at the end of a
block once ``interval`` s of log time have passed since the last one (at most once a block, so a
burst of samples costs one evaluation). The view is the prefix itself while it has at most
VIEW_SAMPLES samples (16 s at 1 kHz: a whole demonstration, so there the provisional verdict is the
rule on the prefix exactly); past that, every ``stride``-th sample and the last one, the stride a
power of two doubled whenever the view would pass VIEW_SAMPLES (so it keeps between VIEW_SAMPLES / 2
and VIEW_SAMPLES + 1 samples, is kept up to date as samples come, and the score stays the rule's
time-weighted mean on a coarser grid). An evaluation thus costs at most the rule on VIEW_SAMPLES
samples however long the log (about 0.2 s for 30 models, 0.01 s for one; docs/design.md, "Live
recognition"), and on a live source ``budget`` spaces evaluations by their cost to keep up. The
milestones (``rip``) are found on every sample as it comes, and ``finish`` scores the whole log.
Only the final events are independent of the blocking and of the view.

The samples are kept in float64 chunks of CHUNK samples (8 (d + 1) bytes a sample, nothing else per
sample); ``demonstration`` joins them (the final evaluation only).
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

VIEW_SAMPLES = 1 << 14    # samples a provisional evaluation scores at most (+1: the last sample)
CHUNK = 1 << 16           # samples a storage chunk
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
        self.evaluation_cpu = 0.0      # CPU time (time.process_time) of the last evaluation
        self.scored_samples = 0        # samples the last evaluation scored (the view's)
        self.start_ns, self.metadata = int(start_ns), dict(metadata or {})
        self._chunks: list[np.ndarray] = []  # (CHUNK, 1 + d) each: time, position; the last one filling
        self._n = 0
        self._last = np.zeros(1 + self.n_dims)  # the last sample (time, position)
        self._stride = 1                       # the view: samples whose index is a multiple of this
        self._view = np.empty((VIEW_SAMPLES + 1, 1 + self.n_dims))
        self._view_n = 0
        self._joined: tuple[FloatArray, FloatArray] | None = None  # the samples once ``finish`` joined them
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
        return float(self._last[0]) if self._n else 0.0

    @property
    def stride(self) -> int:
        """The view's stride: 1 while provisional evaluations score every sample."""
        return self._stride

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
        if self._n and times[0] <= self._last[0] or np.any(np.diff(times) <= 0):
            raise ValueError("sample times must increase strictly")
        self._append(times, positions)
        if self.last_time < self._next_evaluation:
            return []
        started, cpu = time.perf_counter(), time.process_time()
        events = self._evaluate(final=False)  # at most one evaluation a block, on all of it
        self.evaluation_seconds = time.perf_counter() - started
        self.evaluation_cpu = time.process_time() - cpu
        self.evaluations += 1
        wait = self.interval if self.budget is None else max(self.interval, self.evaluation_seconds / self.budget)
        self._next_evaluation = self.last_time + wait
        return events

    def _append(self, times: FloatArray, positions: FloatArray) -> None:
        n0, count = self._n, len(times)
        done = 0
        while done < count:  # into the chunks
            at = self._n % CHUNK
            if at == 0:
                self._chunks.append(np.empty((CHUNK, 1 + self.n_dims)))
            take = min(CHUNK - at, count - done)
            chunk = self._chunks[-1]
            chunk[at:at + take, 0] = times[done:done + take]
            chunk[at:at + take, 1:] = positions[done:done + take]
            self._n += take
            done += take
        self._last[0], self._last[1:] = times[-1], positions[-1]
        while True:  # into the view: indices n0 .. n0 + count - 1 that are multiples of the stride
            first = (-n0) % self._stride
            selected = 0 if first >= count else (count - 1 - first) // self._stride + 1
            if self._view_n + selected <= VIEW_SAMPLES:
                break
            kept = (self._view_n + 1) // 2  # double the stride: keep the even view positions
            self._view[:kept] = self._view[0:self._view_n:2]
            self._view_n, self._stride = kept, 2 * self._stride
        if selected:
            rows = slice(self._view_n, self._view_n + selected)
            self._view[rows, 0] = times[first::self._stride]
            self._view[rows, 1:] = positions[first::self._stride]
            self._view_n += selected

    def samples(self, lo: int, hi: int) -> tuple[FloatArray, FloatArray]:
        """Samples lo .. hi - 1 fed so far: (times (m,), positions (m, d)), copied out of the chunks."""
        hi = min(hi, self._n)
        lo = min(max(lo, 0), hi)
        parts = [self._chunks[c][max(lo - c * CHUNK, 0):min(hi - c * CHUNK, CHUNK)]
                 for c in range(lo // CHUNK, (hi - 1) // CHUNK + 1)] if hi > lo else []
        rows = np.concatenate(parts) if parts else np.empty((0, 1 + self.n_dims))
        return rows[:, 0].copy(), rows[:, 1:].copy()

    def agrees(self, times: FloatArray, positions: FloatArray) -> bool:
        """Whether the samples fed so far are a prefix of ``times``, ``positions``, checked at the view's
        samples and the last one (a bounded number: the follower's guard against a reader that sees the
        log differently, e.g. another time source)."""
        n = self._n
        if n == 0:
            return True
        if len(times) < n:
            return False
        index = np.append(np.arange(self._view_n) * self._stride, n - 1)
        fed = np.vstack([self._view[:self._view_n], self._last[None, :]])
        return bool(np.array_equal(fed[:, 0], np.asarray(times)[index])
                    and np.array_equal(fed[:, 1:], np.asarray(positions)[index]))

    def demonstration(self, *, release: bool = False) -> Demonstration | None:
        """The log so far as a Demonstration (None before two samples). ``release`` (the final evaluation):
        the chunks are joined into the Demonstration's arrays and freed one by one as they are copied, so
        the samples are held about once, not twice, at the end of a long log."""
        if self._n < 2:
            return None
        if release and self._joined is None and len(self._chunks) > 1:
            times, positions = np.empty(self._n), np.empty((self._n, self.n_dims))
            for c in range(len(self._chunks)):
                lo, hi = c * CHUNK, min((c + 1) * CHUNK, self._n)
                times[lo:hi], positions[lo:hi] = self._chunks[c][:hi - lo, 0], self._chunks[c][:hi - lo, 1:]
                self._chunks[c] = np.empty((0, 1 + self.n_dims))
            self._joined = (times, positions)
        if self._joined is not None:
            times, positions = self._joined
        else:
            times, positions = self.samples(0, self._n)
        demo = Demonstration(times=times, positions=positions, fiducials=self.fiducials, start_ns=self.start_ns,
                             metadata=self.metadata)
        if self._joined is not None:  # keep the Demonstration's (read-only) copies, not a second set
            self._joined = (demo.times, demo.positions)
        return demo

    def view(self) -> Demonstration | None:
        """What a provisional evaluation scores: the log so far while it has at most VIEW_SAMPLES samples,
        else every ``stride``-th sample and the last (None before two samples)."""
        if self._n < 2:
            return None
        rows = self._view[:self._view_n]
        if (self._n - 1) % self._stride:
            rows = np.vstack([rows, self._last[None, :]])
        return Demonstration(times=rows[:, 0].copy(), positions=rows[:, 1:].copy(), fiducials=self.fiducials,
                             start_ns=self.start_ns, metadata=self.metadata)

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
        demo = self.demonstration(release=True) if final else self.view()
        now = self.last_time
        if demo is None:
            if final:
                self.finished = LiveOutcome(None, (), {}, self._n)
            return []
        results, errors = self.score(demo)
        self.scored_samples = demo.n_samples
        events: list[dict[str, Any]] = []
        for index, message in errors.items():
            state = self._states[index]
            transient = message.startswith("log has") and not final  # too few samples yet for its RIPs
            if not transient and (final or state.error != message):
                events.append({"event": "error", "model": self.labels[index], "time": now,
                               "message": message, "final": final})
                state.error = message
        decision = decide(results) if results else None
        block = None if final else self._new_samples()
        for result in results:
            events += self._model_events(result, final, block)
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

    def _new_samples(self) -> tuple[int, Demonstration] | None:
        """The samples the passage search has not seen (since the last evaluation: a bounded number), from
        one before them (a Demonstration needs two), as (index of its first sample, Demonstration)."""
        pending = [state.checked for state, model in zip(self._states, self.models, strict=True)
                   if state.reported_rips < len(model.rips)]
        if not pending or min(pending) >= self._n:
            return None
        lo = max(min(min(pending), self._n - 2), 0)
        times, positions = self.samples(lo, self._n)
        return lo, Demonstration(times=times, positions=positions, fiducials=self.fiducials, start_ns=self.start_ns)

    def _model_events(self, result: ModelResult, final: bool,
                      block: tuple[int, Demonstration] | None) -> list[dict[str, Any]]:
        index = result.model_index
        model, state, label = self.models[index], self._states[index], self.labels[index]
        score, now = result.score, self.last_time
        events: list[dict[str, Any]] = []
        tolerances = rip_tolerances(model)
        if final:  # the offline rule's matches, every RIP
            for match in score.rip_matches:
                events.append(self._rip_event(index, match.rip, match.spreads <= MISSED_SPREADS, match.time,
                                              match.distance, tolerances[match.rip], final=True))
        elif block is not None:
            events += self._passages(index, block, tolerances)
        extra = {} if final else {"stride": self._stride}
        if final or now - state.last_progress >= 1.0 / self.progress_rate:
            segment = state.reported_rips if not final else sum(m.spreads <= MISSED_SPREADS for m in score.rip_matches)
            events.append({"event": "progress", "model": label, "time": now, "n_samples": self._n,
                           "segment": min(segment, len(model.segments) - 1),
                           "log_likelihood": score.log_likelihood, "final": final, **extra})
            state.last_progress = now
        if final or result.recognised != state.recognised:
            why = (f"clears its threshold by {result.margin:.1f} LOO spreads" if result.recognised else
                   score.diagnosis[0] if score.diagnosis else
                   f"log-likelihood {score.log_likelihood:.2f} below threshold {result.threshold:.2f}")
            events.append({"event": "verdict", "model": label, "time": now, "final": final,
                           "recognised": result.recognised, "log_likelihood": score.log_likelihood,
                           "threshold": result.threshold, "margin": result.margin, "reason": why, **extra})
            state.recognised = result.recognised
        return events

    def _rip_event(self, index: int, r: int, reached: bool, time: float, distance: float, tolerance: float, *,
                   final: bool) -> dict[str, Any]:
        return {"event": "rip", "model": self.labels[index], "rip": r, "label": self.models[index].rips[r].label,
                "reached": bool(reached), "time": float(time), "distance_mm": float(distance) * 1000.0,
                "spreads": float(distance) / tolerance, "tolerance_mm": tolerance * 1000.0, "final": final}

    def _passages(self, index: int, block: tuple[int, Demonstration],
                  tolerances: Sequence[float]) -> list[dict[str, Any]]:
        """Milestones while the log is recorded: the trace passes the model's next RIP in order when it enters
        the ball of MISSED_SPREADS tolerances round it and leaves it again; the event gives the closest
        approach inside. Geometry only (no time prior: the log's duration is not known yet), so a RIP the
        trace misses is not reported until ``finish``, which gives the offline rule's match of every RIP.
        Every sample is seen once, as it comes (``block``: the samples from index lo on)."""
        model, state = self.models[index], self._states[index]
        events: list[dict[str, Any]] = []
        lo, demo = block
        n = lo + demo.n_samples
        placed = rip_positions(model, demo)
        i = max(state.checked, lo)
        while i < n and state.reported_rips < len(model.rips):
            r = state.reported_rips
            ball = MISSED_SPREADS * tolerances[r]
            distances = np.linalg.norm(demo.positions[i - lo:] - placed[r, i - lo:], axis=1)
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
                    state.best = (float(distances[k]), float(demo.times[i - lo + k]))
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
