"""``ripcli recognise --follow`` on a terminal: a real process whose stdout is a pseudo-terminal (``pty``) prints a
line of text per event; ``--jsonl`` keeps the JSON lines there; both end with offline ``recognise``'s verdict."""

from __future__ import annotations

import functools
import json
import os
import pty
import re
import subprocess
import sys
from pathlib import Path

import jsonschema

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "line-drawing" / "demo-001.mcap"
MODELS = [ROOT / "fixtures" / "models" / name for name in ("line-drawing-1.2.json", "line-drawing-1.5.json")]
SCHEMA = json.loads((ROOT / "docs" / "events.schema.json").read_text())
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
MODEL_ARGS = [arg for path in MODELS for arg in ("-m", str(path))]


def on_a_terminal(*options: str) -> tuple[int, list[str]]:
    """Run ``recognise --follow DEMO`` with stdout on a pty; (exit code, the lines it printed)."""
    main, secondary = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "ripcli", "recognise", "--follow", str(DEMO), *MODEL_ARGS,
                                *options], stdout=secondary, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
                               env=ENV, cwd=ROOT)
    os.close(secondary)
    chunks = []
    while True:
        try:
            data = os.read(main, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(main)
    code = process.wait(timeout=120)
    return code, b"".join(chunks).decode().replace("\r\n", "\n").splitlines()


@functools.cache
def offline() -> dict:
    result = subprocess.run([sys.executable, "-m", "ripcli", "recognise", str(DEMO), *MODEL_ARGS, "--json"], env=ENV,
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    return json.loads(result.stdout)  # one log: its results and its decision


def test_a_terminal_gets_a_line_of_text_per_event_ending_with_the_offline_verdict() -> None:
    code, lines = on_a_terminal()
    document = offline()
    assert lines and not any(line.lstrip().startswith("{") for line in lines)
    at = r"^\s*\d+\.\d{3} s  "
    rip = re.compile(at + r"(?P<model>\S+): RIP (?P<rip>\d+) \(.*\) (reached|missed), "
                     r"\d+\.\d\d mm = \d+\.\d\d tolerances")
    assert any(rip.match(line) for line in lines)
    for result in document["results"]:
        verdict = "RECOGNISED" if result["recognised"] else "not recognised"
        final = [line for line in lines if re.match(at + re.escape(result["model"]) + r": " + verdict +
                                                    r" \(final\), -?\d+\.\d\d vs -?\d+\.\d\d: .+", line)]
        assert len(final) == 1, (result["model"], lines)
        assert f"{result['log_likelihood']:.2f} vs" in final[0]
    label = document["decisions"][0]["label"]
    assert re.match(at + r"ranking \(final\): .+ -> " + re.escape(label) + "$", lines[-2])
    assert re.match(at + r"end \(footer\): \d+ samples, " + re.escape(label) + "$", lines[-1])
    assert code == (0 if document["decisions"][0]["recognised"] else 3)


def test_jsonl_keeps_json_lines_on_a_terminal() -> None:
    code, lines = on_a_terminal("--jsonl")
    events = [json.loads(line) for line in lines]
    for event in events:
        jsonschema.validate(event, SCHEMA)
    document = offline()
    finals = {e["model"]: e for e in events if e["event"] == "verdict" and e["final"]}
    assert sorted(finals) == sorted(r["model"] for r in document["results"])
    for result in document["results"]:
        assert abs(finals[result["model"]]["log_likelihood"] - result["log_likelihood"]) <= 1e-9
    assert events[-1]["event"] == "end" and events[-1]["label"] == document["decisions"][0]["label"]
    assert code == (0 if document["decisions"][0]["recognised"] else 3)
