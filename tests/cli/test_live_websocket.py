"""``ws://HOST:PORT``: a Foxglove SDK WebSocket server in another process publishing a log's poses (JSON, CDR or
protobuf, the SDK's own typed channels) at its rate, followed by ``recognise --follow`` (also across a server
restart) and recorded by ``record replay``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ripcli.io import mcap as mcap_io

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "line-drawing" / "demo-001.mcap"
MODEL = ROOT / "fixtures" / "models" / "line-drawing-1.2.json"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
RIPCLI = [sys.executable, "-m", "ripcli"]


class Server:
    def __init__(self, *options: str) -> None:
        self.process = subprocess.Popen([sys.executable, "-m", "tests.support.foxglove_server", str(DEMO), *options],
                                        env=ENV, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.url = f"ws://127.0.0.1:{int(self.process.stdout.readline())}"

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.process.kill()
        self.process.wait()


def ripcli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RIPCLI, *args], env=ENV, cwd=ROOT, capture_output=True, text=True, timeout=120)


def offline_score() -> float:
    document = json.loads(ripcli("recognise", str(DEMO), "-m", str(MODEL), "--json").stdout)
    results = document["logs"][0]["results"] if "logs" in document else document["results"]
    return results[0]["log_likelihood"]


def final_verdict(stdout: str) -> dict:
    events = [json.loads(line) for line in stdout.splitlines()]
    return next(e for e in events if e["event"] == "verdict" and e["final"])


@pytest.mark.parametrize("encoding", ["json", "cdr", pytest.param("protobuf", marks=pytest.mark.slow)])
def test_a_server_publishing_poses_is_recognised_as_offline(encoding: str) -> None:
    with Server("--encoding", encoding, "--speed", "4") as server:
        result = ripcli("recognise", "--follow", server.url, "-m", str(MODEL), "--idle", "1.5")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    verdict = final_verdict(result.stdout)
    assert verdict["recognised"] and verdict["log_likelihood"] == pytest.approx(offline_score(), abs=1e-9)


@pytest.mark.slow
def test_a_server_restart_mid_stream_is_reconnected_and_nothing_is_lost() -> None:
    with Server("--encoding", "cdr", "--speed", "4", "--restart-after", "300", "--down", "1.0") as server:
        result = ripcli("recognise", "--follow", server.url, "-m", str(MODEL), "--idle", "3")
    assert result.returncode == 0, result.stderr
    assert "connection lost" in result.stderr and "reconnecting in" in result.stderr and "reconnected" in result.stderr
    assert "Traceback" not in result.stderr
    events = [json.loads(line) for line in result.stdout.splitlines()]
    assert events[-1]["n_samples"] == mcap_io.read_demonstration(DEMO).n_samples
    assert final_verdict(result.stdout)["log_likelihood"] == pytest.approx(offline_score(), abs=1e-9)


def test_record_replay_of_a_server_writes_the_canonical_log(tmp_path: Path) -> None:
    target = tmp_path / "demo.mcap"
    with Server("--encoding", "json", "--speed", "4") as server:
        result = ripcli("record", "replay", server.url, "--duration", "2", "-o", str(target))
    assert result.returncode == 0, result.stderr
    recorded, original = mcap_io.read_demonstration(target), mcap_io.read_demonstration(DEMO)
    n = int(np.searchsorted(original.times, 2.0, side="right"))
    assert recorded.n_samples == n
    np.testing.assert_array_equal(recorded.positions, original.positions[:n])
    np.testing.assert_allclose(recorded.times, original.times[:n], atol=1e-9)
    assert sorted(recorded.fiducials) == sorted(original.fiducials)


@pytest.mark.slow
def test_a_topic_not_advertised_and_fiducials_that_never_appear() -> None:
    with Server("--encoding", "json", "--speed", "4") as server:
        result = ripcli("recognise", "--follow", server.url, "-m", str(MODEL), "--topic", "/nope")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines()[-1] == (
        f"ripcli: error: {server.url}: topic /nope is not advertised (advertised: /robot/pose, /tf_static)")
    with Server("--encoding", "json", "--speed", "8", "--no-tf") as server:
        result = ripcli("recognise", "--follow", server.url, "-m", str(MODEL), "--idle", "1")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "no /tf or /tf_static advertised and no --fiducials" in result.stderr
    errors = [json.loads(line) for line in result.stdout.splitlines() if '"error"' in line]
    assert errors and "lacks fiducial(s)" in errors[-1]["message"]


def test_no_server() -> None:
    result = ripcli("recognise", "--follow", "ws://127.0.0.1:9", "-m", str(MODEL))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ripcli: error: ws://127.0.0.1:9: cannot connect (")
