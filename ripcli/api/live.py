"""Live recognition from a growing source: ``follow_recognise`` (paper section 4; docs/cli.md, "Live recognition").

A source is an MCAP log still being written (canonical, or a foreign log ripcli replays: a ROS 2 bag
MCAP, Foxglove JSON or protobuf), ``-`` for an MCAP stream on stdin, or ``ws://HOST:PORT``, a Foxglove
WebSocket server (``ripcli.io.live``), which is recorded (with the server's schemas) to an MCAP in a
private temporary directory and followed like a file. ``ripcli.io.mcap.follow`` keeps the complete
records so far as a valid MCAP prefix. A canonical log is read as it grows, the new records only
(``ripcli.io.mcap.growing.GrowingLog``, which gives what ``read_snapshot`` gives for the same prefix);
any other, or one that turns out not to be canonical, is re-read by the ordinary readers each time
records come (so units, time source and fiducials are the offline ones: ``record replay``'s for a
foreign log). The new samples go to ``ripcli.recognise.incremental``; the final verdict is the
offline rule on the log the follower ended with.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ripcli.core.demonstration import Demonstration
from ripcli.errors import LogError, RipcliError
from ripcli.io import mcap as mcap_io
from ripcli.io.mcap.follow import McapFollower
from ripcli.io.mcap.growing import GrowingLog
from ripcli.model import BehaviourModel
from ripcli.recognise.incremental import EVALUATION_INTERVAL, PROGRESS_RATE, LiveOutcome, LiveRecogniser

Emit = Callable[[dict[str, Any]], None]
LIVE_BUDGET = 0.5  # evaluations take at most about half of real time (recognise.incremental's budget)
READ_SPACED = 1 << 17  # samples: past this (a long log) a re-read of the prefix puts the next off by cost / budget


@dataclass(frozen=True)
class LiveOptions:
    """How a source is followed and read. until : s of log time; idle : s without new data."""

    topic: str | None = None
    fiducials_path: str | None = None
    until: float | None = None
    idle: float | None = 10.0
    interval: float = EVALUATION_INTERVAL
    progress_rate: float = PROGRESS_RATE
    thresholds: Sequence[float | None] | None = None
    budget: float | None = LIVE_BUDGET


def is_websocket(source: str) -> bool:
    return source.startswith(("ws://", "wss://"))


def read_snapshot(path: Path, source: str, options: LiveOptions) -> Demonstration:
    """The log in ``path`` (an MCAP prefix of ``source``) as a Demonstration: a canonical log as
    ``recognise`` reads it, salvaged up to its last complete record; any other as ``record replay``."""
    from ripcli.api.record import fiducial_source, replay  # the api layer's replay: units, fiducial files

    with warnings.catch_warnings():  # a prefix has no footer: the salvage warning says nothing here
        warnings.simplefilter("ignore")
        log = mcap_io.read_pose_log(path, topic=options.topic, salvage=True)
        if log.topic == mcap_io.POSE_TOPIC and log.metadata and options.fiducials_path is None:
            n_dims = log.metadata.get("n_dims", 3)
            return mcap_io.pose_log_to_demonstration(path, log, n_dims=int(n_dims) if n_dims in (2, 3) else 3)
        fiducials = options.fiducials_path
        if fiducials is None and source != "-" and not is_websocket(source):
            found = fiducial_source(source, None)
            fiducials = None if found is None else str(found)
        return replay(path, fiducials_path=fiducials, topic=options.topic)


def follow_recognise(source: str, models: Sequence[BehaviourModel], labels: Sequence[str], emit: Emit,
                     options: LiveOptions = LiveOptions(), *, note: Callable[[str], None] = lambda _: None,
                     stop: Callable[[], bool] = lambda: False) -> LiveOutcome:
    """Follow ``source`` and score it under ``models``, calling ``emit(event)`` as events come; returns
    the final outcome (the offline rule on the completed log). ``note`` gets one-line remarks for
    stderr (how the log ended); KeyboardInterrupt ends the log (reason ``interrupt``) and is re-raised
    after the final events."""
    if is_websocket(source):
        from ripcli.io.live import websocket_to_mcap  # optional extra: websockets

        with websocket_to_mcap(source, topic=options.topic, note=note) as (path, session):
            return _follow(str(path), source, models, labels, emit, options, note, stop,
                           abort=lambda: session.failure, tf_seen=lambda: session.tf_seen)
    return _follow(source, source, models, labels, emit, options, note, stop)


def _follow(path: str, source: str, models: Sequence[BehaviourModel], labels: Sequence[str], emit: Emit,
            options: LiveOptions, note: Callable[[str], None], stop: Callable[[], bool],
            abort: Callable[[], str | None] = lambda: None,
            tf_seen: Callable[[], bool] | None = None) -> LiveOutcome:
    live: LiveRecogniser | None = None
    demo: Demonstration | None = None
    reason, interrupted = "footer", False
    next_read = 0.0  # monotonic time of the next re-read of the prefix (spaced by its cost under a budget)
    pending = False  # records came that are not read yet (put off to next_read)
    # a canonical log is read record by record as it comes (O(new) per update); any other, or one that
    # turns out not to be canonical (growing.fallback), by re-reading the prefix
    growing = GrowingLog(Path(path)) if options.topic is None and options.fiducials_path is None else None
    with McapFollower(path, idle=options.idle, keep_new=growing is not None) as follower:
        if is_websocket(source):
            follower.name = follower.display = source
        try:
            def due() -> bool:
                return pending and time.monotonic() >= next_read

            for update in follower.updates(abort, due):
                pending = pending or update.records > 0
                if growing is not None:
                    growing.feed(follower.take_new())  # every batch, read or not: the records are held once
                if pending and time.monotonic() >= next_read:
                    pending = False
                    if demo is None and tf_seen is not None and options.fiducials_path is None and not tf_seen():
                        note(f"{source}: no /tf or /tf_static advertised and no --fiducials: the log's only "
                             f"fiducial is 'start' (models needing others cannot score it)")
                        tf_seen = None
                    beyond = False
                    if growing is not None and growing.fallback is None and (live is None or live.n_samples
                                                                             == growing.n_samples):
                        live, beyond = _advance_growing(growing, models, labels, emit, options, live)
                    if growing is None or growing.fallback is not None:
                        started = time.monotonic()
                        demo, live, beyond = _advance(follower.prefix_path, source, models, labels, emit, options,
                                                      demo, live)
                        cost = time.monotonic() - started
                        if options.budget is not None and live is not None and live.n_samples > READ_SPACED:
                            next_read = time.monotonic() + cost / options.budget  # re-reading costs O(log)
                    if beyond:
                        reason = "until"
                        break
                if update.ended:
                    reason = update.ended
                    break
                if stop():
                    reason = "stopped"
                    break
        except KeyboardInterrupt:
            reason, interrupted = "interrupt", True
        message = follower.end_message(reason)
        if message:
            note(message)
        final = demo if demo is not None or live is None else live.demonstration()
        if follower.bytes_complete and reason not in ("until", "interrupt"):
            try:
                final = _trimmed(read_snapshot(follower.prefix_path, source, options), options.until)
            except LogError as exc:
                if final is None:
                    raise LogError(f"{follower.name}: {_strip(str(exc), follower.prefix_path)}") from None
    if final is None:
        raise LogError(f"{follower.name}: the log ended ({reason}) before any pose sample")
    live = _caught_up(final, models, labels, options, live)
    for event in live.finish(reason):
        emit(event)
    assert live.finished is not None
    if interrupted:
        raise KeyboardInterrupt
    return live.finished


def _advance_growing(growing: GrowingLog, models: Sequence[BehaviourModel], labels: Sequence[str], emit: Emit,
                     options: LiveOptions, live: LiveRecogniser | None) -> tuple[LiveRecogniser | None, bool]:
    """Feed the samples that came (``GrowingLog.take``); also whether the log is past --until."""
    samples = growing.take(options.until)
    if samples is None:
        return live, False
    if live is None:
        live = _recogniser(models, labels, options, samples.n_dims, samples.fiducials, samples.start_ns,
                           samples.metadata)
    live.set_fiducials(samples.fiducials)
    if len(samples.times):
        for event in live.feed(samples.times, samples.positions):
            emit(event)
    return live, samples.beyond


def _strip(message: str, prefix: Path) -> str:
    return message.replace(f"{prefix}: ", "").replace(str(prefix), "the log")


def _trimmed(demo: Demonstration, until: float | None) -> Demonstration:
    if until is None or demo.times[-1] <= until:
        return demo
    n = max(int(np.searchsorted(demo.times, until, side="right")), 2)
    return Demonstration(times=demo.times[:n], positions=demo.positions[:n], fiducials=demo.fiducials,
                         start_ns=demo.start_ns, metadata=demo.metadata, orientations=None if
                         demo.orientations is None else demo.orientations[:n])


def _advance(prefix: Path, source: str, models: Sequence[BehaviourModel], labels: Sequence[str], emit: Emit,
             options: LiveOptions, demo: Demonstration | None,
             live: LiveRecogniser | None) -> tuple[Demonstration | None, LiveRecogniser | None, bool]:
    """Read the prefix again and feed the samples that are new; also whether the log is past --until."""
    try:
        whole = read_snapshot(prefix, source, options)
    except RipcliError:
        return demo, live, False  # no complete pose sample yet (a header, the schemas): wait for more
    snapshot = _trimmed(whole, options.until)
    live = _caught_up(snapshot, models, labels, options, live, emit)
    return snapshot, live, snapshot is not whole


def _caught_up(demo: Demonstration, models: Sequence[BehaviourModel], labels: Sequence[str],
               options: LiveOptions, live: LiveRecogniser | None, emit: Emit | None = None) -> LiveRecogniser:
    """``live`` fed up to the end of ``demo`` (a new one when the samples fed so far are not a prefix of it)."""
    n = 0 if live is None else live.n_samples
    if live is not None and not live.agrees(demo.times, demo.positions):  # a bounded check, not every sample
        live, n = None, 0  # the reader saw the log differently (its time source): start again, quietly
        emit = None
    if live is None:
        live = _recogniser(models, labels, options, demo.n_dims, demo.fiducials, demo.start_ns, demo.metadata)
    live.set_fiducials(demo.fiducials)
    if demo.n_samples > n:
        events = live.feed(demo.times[n:], demo.positions[n:])
        if emit is not None:
            for event in events:
                emit(event)
    return live


def _recogniser(models: Sequence[BehaviourModel], labels: Sequence[str], options: LiveOptions, n_dims: int,
                fiducials: Any, start_ns: int, metadata: Any) -> LiveRecogniser:
    return LiveRecogniser(models, n_dims=n_dims, fiducials=fiducials, labels=labels, thresholds=options.thresholds,
                          interval=options.interval, progress_rate=options.progress_rate, start_ns=start_ns,
                          metadata=metadata, budget=options.budget)


def source_name(source: str) -> str:
    return "stdin" if source == "-" else source if is_websocket(source) else os.fspath(source)


def record_live(source: str, *, duration: float | None, idle: float | None = 10.0, topic: str | None = None,
                fiducials_path: str | None = None, note: Callable[[str], None] = lambda _: None) -> Demonstration:
    """``record replay`` of a live source: a Foxglove WebSocket server for ``duration`` s of log time (or
    until ``idle`` s pass without data), or a growing MCAP until its footer, ``duration`` or ``idle``;
    the Demonstration ``replay`` makes of what came, cut at ``duration``."""
    options = LiveOptions(topic=topic, fiducials_path=fiducials_path, until=duration, idle=idle)
    if is_websocket(source):
        from ripcli.io.live import websocket_to_mcap

        with websocket_to_mcap(source, topic=topic, note=note) as (path, session):
            return _record(str(path), source, options, note, abort=lambda: session.failure)
    return _record(source, source, options, note)


def _record(path: str, source: str, options: LiveOptions, note: Callable[[str], None],
            abort: Callable[[], str | None] = lambda: None) -> Demonstration:
    demo: Demonstration | None = None
    with McapFollower(path, idle=options.idle) as follower:
        if is_websocket(source):
            follower.name = follower.display = source
        reason = "footer"
        for update in follower.updates(abort):
            if update.records and options.until is not None:
                try:
                    demo = read_snapshot(follower.prefix_path, source, options)
                except RipcliError:
                    demo = None
                if demo is not None and demo.times[-1] >= options.until:
                    reason = "until"
                    break
            if update.ended:
                reason = update.ended
                break
        message = follower.end_message(reason)
        if message and not (is_websocket(source) and reason == "idle" and options.until is None):
            note(message)
        try:
            demo = read_snapshot(follower.prefix_path, source, options)
        except LogError as exc:
            raise LogError(f"{follower.name}: {_strip(str(exc), follower.prefix_path)}") from None
    return _trimmed(demo, options.until)
