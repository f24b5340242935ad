"""``ripcli recognise --follow``: a log written by the ``mcap`` writer in another process at its own rate, chunked
and unchunked, from a file and from stdin; its final verdict is offline ``recognise``'s on the completed log;
the faults (a crashed writer, a record cut short, a stall, Ctrl-C, not an MCAP file) end with one line."""

from __future__ import annotations

import hashlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from ripcli import recognise as recognition
from ripcli.core.demonstration import Demonstration
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "line-drawing" / "demo-001.mcap"
MODELS = [ROOT / "fixtures" / "models" / name for name in ("line-drawing-1.2.json", "line-drawing-1.5.json")]
SCHEMA = json.loads((ROOT / "docs" / "events.schema.json").read_text())
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
RIPCLI = [sys.executable, "-m", "ripcli"]


def writer(target: Path, *options: str, source: Path = DEMO, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tests.support.live_writer", str(source), str(target), *options],
                            env=ENV, cwd=ROOT, **kwargs)


def follow(source: str, *options: str, stdin=None, timeout: float = 120) -> subprocess.CompletedProcess:
    models = [arg for path in MODELS for arg in ("-m", str(path))]
    return subprocess.run([*RIPCLI, "recognise", "--follow", source, *models, *options], env=ENV, cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, stdin=stdin)


def events_of(result: subprocess.CompletedProcess) -> list[dict]:
    events = [json.loads(line) for line in result.stdout.splitlines()]
    for event in events:
        jsonschema.validate(event, SCHEMA)
    return events


def offline(log: Path) -> dict:
    models = [arg for path in MODELS for arg in ("-m", str(path))]
    result = subprocess.run([*RIPCLI, "recognise", str(log), *models, "--json"], env=ENV, cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    return json.loads(result.stdout)


def assert_final_equals(events: list[dict], document: dict) -> None:
    finals = {e["model"]: e for e in events if e["event"] == "verdict" and e["final"]}
    results = document["logs"][0]["results"] if "logs" in document else document["results"]
    assert len(finals) == len(results) == len(MODELS)
    for result in results:
        assert finals[result["model"]]["log_likelihood"] == pytest.approx(result["log_likelihood"], abs=1e-9)
        assert finals[result["model"]]["recognised"] == result["recognised"]


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("chunking", [(), ("--unchunked",)], ids=["chunked", "unchunked"])
def test_a_log_written_at_its_rate_ends_with_offline_recognises_verdict(tmp_path: Path, chunking) -> None:
    target = tmp_path / "live.mcap"
    recorder = writer(target, "--speed", "3", *chunking)
    result = follow(str(target))
    assert recorder.wait(30) == 0
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    events = events_of(result)
    assert events[-1]["event"] == "end" and events[-1]["reason"] == "footer"
    assert_final_equals(events, offline(target))
    live_rips = [e for e in events if e["event"] == "rip" and not e["final"]]
    assert {e["rip"] for e in live_rips} == set(range(6))  # every RIP passed, during the log
    verdicts = [e for e in events if e["event"] == "verdict" and not e["final"]]
    assert verdicts and verdicts[-1]["time"] < events[-1]["time"]  # decided before the end (on the log so far)


def test_stdin_stream(tmp_path: Path) -> None:
    recorder = writer(tmp_path / "unused.mcap", "--speed", "6", "--stdout", stdout=subprocess.PIPE)
    result = follow("-", stdin=recorder.stdout)
    assert recorder.wait(30) == 0
    assert result.returncode == 0, result.stderr
    events = events_of(result)
    assert events[-1]["reason"] == "footer"
    assert_final_equals(events, offline(DEMO))  # the same messages: the fixture's verdict


def test_until_stops_at_that_log_time(tmp_path: Path) -> None:
    target = tmp_path / "live.mcap"
    recorder = writer(target, "--speed", "4")
    result = follow(str(target), "--until", "3")
    recorder.wait(30)
    events = events_of(result)
    assert events[-1]["reason"] == "until"
    demo = mcap_io.read_demonstration(DEMO)
    n = int(np.searchsorted(demo.times, 3.0, side="right"))
    assert events[-1]["n_samples"] == n
    prefix = Demonstration(times=demo.times[:n], positions=demo.positions[:n], fiducials=demo.fiducials)
    scores = recognition.score_demonstrations([load_model(p) for p in MODELS], prefix)
    finals = [e for e in events if e["event"] == "verdict" and e["final"]]
    assert [e["log_likelihood"] for e in finals] == pytest.approx([s.log_likelihood for s in scores], abs=1e-9)


@pytest.mark.parametrize("fault, expected", [
    (("--crash-after", "300"), "before the log's footer (the writer stopped or crashed); scored"),
    (("--cut-after", "300", "--unchunked"), "record cut short"),
])
def test_a_writer_that_dies_ends_with_one_line(tmp_path: Path, fault, expected: str) -> None:
    target = tmp_path / "live.mcap"
    recorder = writer(target, "--speed", "6", *fault)
    result = follow(str(target), "--idle", "1")
    recorder.wait(30)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ripcli: note: ") and expected in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert result.returncode in (0, 3)
    events = events_of(result)
    assert events[-1]["reason"] == "idle" and 0 < events[-1]["n_samples"] < 300
    before = sha(target)
    again = follow(str(target), "--idle", "0.5")  # the file is only read
    assert sha(target) == before
    assert [e for e in events_of(again) if e["final"]] == [e for e in events if e["final"]]


@pytest.mark.slow
def test_a_stall_longer_than_idle_ends_the_log(tmp_path: Path) -> None:
    target = tmp_path / "live.mcap"
    recorder = writer(target, "--speed", "6", "--unchunked", "--stall-after", "200", "--stall", "4")
    started = time.monotonic()
    result = follow(str(target), "--idle", "1.5")
    assert time.monotonic() - started < 4 + 10
    recorder.wait(30)
    assert "no new data for 1.5 s before the log's footer" in result.stderr
    assert events_of(result)[-1]["n_samples"] <= 200


def test_ctrl_c_gives_the_final_events_and_exit_130(tmp_path: Path) -> None:
    target = tmp_path / "live.mcap"
    recorder = writer(target, "--speed", "1", "--unchunked")
    models = [arg for path in MODELS for arg in ("-m", str(path))]
    process = subprocess.Popen([*RIPCLI, "recognise", "--follow", str(target), *models], env=ENV, cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([process.stdout], [], [], 60.0)  # interrupt once it follows: an event came,
    assert ready, "no event within 60 s"                            # not at a fixed time (a loaded machine
    first = process.stdout.readline()                               # may still be importing after 3 s)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    out = first + out
    recorder.kill()
    recorder.wait()
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    events = [json.loads(line) for line in out.splitlines()]
    assert events[-1]["event"] == "end" and events[-1]["reason"] == "interrupt"
    assert len([e for e in events if e["event"] == "verdict" and e["final"]]) == len(MODELS)


def test_not_an_mcap_file_and_a_file_that_never_appears(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello, this is not a log at all")
    result = follow(str(junk))
    assert result.returncode == 1 and result.stdout == ""
    assert result.stderr.strip() == (f"ripcli: error: {junk}: not an MCAP file (starts with b'hello, t', "
                                     "not the MCAP magic)")
    missing = follow(str(tmp_path / "never.mcap"), "--idle", "0.5")
    assert missing.returncode == 1 and "never appeared" in missing.stderr and "Traceback" not in missing.stderr


def test_usage_errors() -> None:
    result = follow(str(DEMO), "--jobs", "2")
    assert result.returncode == 2 and "--follow scores one live SOURCE" in result.stderr
    result = subprocess.run([*RIPCLI, "recognise", str(DEMO), "-m", str(MODELS[0]), "--until", "3"], env=ENV,
                            capture_output=True, text=True)
    assert result.returncode == 2 and "apply to --follow" in result.stderr


@pytest.mark.slow
def test_a_foreign_ros2_log_is_read_as_record_replay_reads_it(tmp_path: Path) -> None:
    bag = ROOT / "fixtures" / "geomagic-bag.mcap"
    target = tmp_path / "bag.mcap"
    recorder = writer(target, "--speed", "20", source=bag)
    result = follow(str(target), "--idle", "2")
    recorder.wait(30)
    replayed = tmp_path / "replayed.mcap"
    subprocess.run([*RIPCLI, "record", "replay", str(bag), "-o", str(replayed)], env=ENV, check=True,
                   capture_output=True)
    expected = offline(replayed)
    events = events_of(result)
    assert events[-1]["reason"] == "footer"
    errors = sorted(e["message"].split(": ", 1)[-1] for e in events if e["event"] == "error" and e["final"])
    offline_errors = sorted(e["message"].split(": ", 2)[-1] for e in expected.get("errors", []) + [
        e for log in expected.get("logs", []) for e in log.get("errors", []) + log.get("not_applicable", [])])
    assert errors == offline_errors
