"""The shell conventions, through the installed ``ripcli`` in real pipes: ``-`` is stdin for inputs and
stdout for text outputs, and every ``--json`` is one strict JSON document on stdout (chatter on stderr)
whose keys are the ones docs/cli.md documents."""

from __future__ import annotations

import codecs
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from ripcli.cli import cli
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model
from tests.support.environment import RIPCLI, ripcli_bin

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
DEMOS = sorted(str(p) for p in (FIXTURES / "line-drawing").glob("demo-*.mcap"))
SCENE = FIXTURES / "scenes" / "line-drawing-new.json"
FAST = ["--iterations", "2", "--em-iterations", "40", "--seed", "3"]
POINTS = ["--points", "10"]  # a coarse path: these tests are about where the bytes go, not the path


def ripcli(*args: object, stdin: bytes | str | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The command in-process (click's runner: its own stdin, stdout and stderr), as a CompletedProcess."""
    data = stdin.encode() if isinstance(stdin, str) else stdin
    previous = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with warnings.catch_warnings():  # as outside pytest: its "always" filters on library warnings
            warnings.simplefilter("ignore")  # make the CLI's warning display record its own output
            result = CliRunner().invoke(cli, [str(a) for a in args], input=data)
    finally:
        os.chdir(previous)
    return subprocess.CompletedProcess(args, result.exit_code, result.stdout_bytes, result.stderr_bytes)


def ripcli_process(*args: object) -> subprocess.CompletedProcess:
    """The installed command in its own process (characterise: a warning raised in-process by a
    library would meet pytest's warning filters, which the CLI does not run under)."""
    return subprocess.run([*RIPCLI, *map(str, args)], capture_output=True, timeout=300)


def pipeline(command: str, cwd: Path) -> subprocess.CompletedProcess:
    """A real shell pipeline with the installed ripcli first on PATH."""
    env = {**os.environ, "PATH": f"{ripcli_bin()}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run(["bash", "-o", "pipefail", "-c", command], capture_output=True, timeout=300, cwd=cwd,
                          env=env)


def strict_json(data: bytes) -> Any:
    """Exactly one JSON document, no NaN/Infinity (what `python -m json.tool` and jq accept)."""
    def refuse(name: str) -> None:
        raise ValueError(f"{name} in --json output")
    return json.loads(data.decode("utf-8"), parse_constant=refuse)


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("shell")
    done = ripcli_process("-q", "characterise", *DEMOS, "-o", "-", *FAST)
    assert done.returncode == 0, done.stderr
    path = folder / "m.json"
    path.write_bytes(done.stdout)
    return path


def test_characterise_dash_o_writes_the_model_to_stdout_byte_identical_to_the_file(model: Path,
                                                                                   tmp_path: Path) -> None:
    written = tmp_path / "behaviour.json"
    done = ripcli_process("-q", "characterise", *DEMOS, "-o", written, *FAST)
    assert done.returncode == 0 and done.stdout == b""
    assert model.read_bytes() == written.read_bytes()  # the name defaults to "behaviour" either way
    assert load_model(model).name == "behaviour"
    clash = ripcli("characterise", *DEMOS, "-o", "-", "--json", *FAST)
    assert clash.returncode == 2 and b"choose one" in clash.stderr and clash.stdout == b""


def test_inspect_dash_reads_the_model_from_stdin(model: Path) -> None:
    from_file = ripcli("inspect", model, "--json")
    from_stdin = ripcli("inspect", "-", "--json", stdin=model.read_bytes())
    assert from_stdin.returncode == 0, from_stdin.stderr
    assert strict_json(from_stdin.stdout) == strict_json(from_file.stdout)
    verify = ripcli("inspect", "-", "--verify", stdin=model.read_bytes())
    assert verify.returncode == 0 and verify.stdout.decode().startswith("-: ok (sha256:")
    bad = ripcli("inspect", "-", stdin=b"{nope")
    assert bad.returncode == 1 and bad.stderr.decode().startswith("ripcli: error: -: not valid JSON")


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_reproduce_dash_o_writes_the_path_to_stdout_as_the_file_holds_it(model: Path, tmp_path: Path,
                                                                        fmt: str) -> None:
    to_file = tmp_path / f"path.{fmt}"
    assert ripcli("-q", "reproduce", model, "--fiducials", SCENE, "-o", to_file, *POINTS).returncode == 0
    piped = ripcli("-q", "reproduce", "-", "--fiducials", SCENE, "-o", "-", "--format", fmt, *POINTS,
                   stdin=model.read_bytes())
    assert piped.returncode == 0, piped.stderr
    assert piped.stdout == to_file.read_bytes()
    scene_piped = ripcli("-q", "reproduce", model, "--fiducials", "-", "-o", "-", "--format", fmt, *POINTS,
                         stdin=SCENE.read_bytes())
    assert scene_piped.stdout == to_file.read_bytes()


@pytest.mark.parametrize(("args", "message"), [
    (["-o", "-"], "-o - needs --format csv or --format json"),
    (["-o", "-", "--format", "mcap"], "MCAP is binary"),
    (["-o", "-", "--format", "csv", "--json"], "choose one"),
    (["-o", "p.csv", "--format", "json"], "--format json but p.csv ends in .csv"),
])
def test_reproduce_stdout_usage_errors(model: Path, tmp_path: Path, args: list[str], message: str) -> None:
    done = ripcli("reproduce", model, "--fiducials", SCENE, *args, cwd=tmp_path)
    assert done.returncode == 2 and message in done.stderr.decode() and done.stdout == b""
    assert list(tmp_path.iterdir()) == []


def test_both_inputs_from_stdin_is_a_usage_error(model: Path) -> None:
    done = ripcli("reproduce", "-", "--fiducials", "-", "-o", "-", "--format", "csv", stdin=b"{}")
    assert done.returncode == 2 and b"only one input can be - (stdin)" in done.stderr


def test_record_replay_reads_a_csv_and_fiducials_from_stdin(tmp_path: Path) -> None:
    trace = (FIXTURES / "trace.csv").read_text()
    out = tmp_path / "piped.mcap"
    done = ripcli("record", "replay", "-", "-o", out, "--fiducials", FIXTURES / "trace.fiducials.json",
                  stdin=trace)
    assert done.returncode == 0, done.stderr
    direct = mcap_io.read_demonstration(FIXTURES / "trace.mcap")
    piped = mcap_io.read_demonstration(out)
    assert piped.positions.tobytes() == direct.positions.tobytes() and piped.start_ns == direct.start_ns
    assert piped.metadata["input"] == "-"
    fiducials = (FIXTURES / "trace.fiducials.json").read_text()
    done = ripcli("record", "replay", FIXTURES / "trace.csv", "--fiducials", "-", "-o", tmp_path / "f.mcap",
                  stdin=fiducials)
    assert done.returncode == 0, done.stderr
    assert mcap_io.read_demonstration(tmp_path / "f.mcap").fiducials.keys() == direct.fiducials.keys()
    binary = ripcli("record", "replay", "-", "-o", tmp_path / "b.mcap",
                    stdin=(FIXTURES / "trace.mcap").read_bytes())
    assert binary.returncode == 1 and b"-: stdin holds a binary log" in binary.stderr


def with_bom(path: Path, target: Path) -> Path:
    """A copy of ``path`` with a UTF-8 BOM before its text, as Windows editors save it."""
    target.write_bytes(codecs.BOM_UTF8 + path.read_bytes())
    return target


def test_a_utf8_bom_is_accepted_in_model_scene_and_log_list_files(model: Path, tmp_path: Path) -> None:
    """CSV traces took a BOM, models and scene files were "not JSON (Unexpected UTF-8 BOM ...)", and a
    --logs-from list's first path was "no such file" behind its invisible U+FEFF."""
    verify = ripcli("inspect", with_bom(model, tmp_path / "bom.json"), "--verify")
    assert verify.returncode == 0, verify.stderr
    digest = ripcli("inspect", model, "--verify").stdout.decode().split(": ok ")[1]
    assert verify.stdout.decode() == f"{tmp_path / 'bom.json'}: ok {digest}"  # the same numbers verified
    edited = json.loads(model.read_text())
    edited["rips"][0]["spread"] *= 1.0000001
    (tmp_path / "edited.json").write_text(json.dumps(edited))
    refused = ripcli("inspect", with_bom(tmp_path / "edited.json", tmp_path / "edited-bom.json"), "--verify")
    assert refused.returncode == 1 and b"digest mismatch" in refused.stderr  # a BOM hides no edit
    path = ripcli("-q", "reproduce", model, "--fiducials", SCENE, "-o", "-", "--format", "csv", *POINTS)
    bommed = ripcli("-q", "reproduce", tmp_path / "bom.json", "--fiducials", with_bom(SCENE, tmp_path / "s.json"),
                    "-o", "-", "--format", "csv", *POINTS)
    assert bommed.returncode == 0, bommed.stderr
    assert bommed.stdout == path.stdout
    (tmp_path / "logs.txt").write_text(f"{DEMOS[0]}\n{DEMOS[1]}\n")
    direct = ripcli("recognise", DEMOS[0], DEMOS[1], "-m", model, "--json")
    for listed in (["--logs-from", with_bom(tmp_path / "logs.txt", tmp_path / "bom.txt")], ["-"]):
        done = ripcli("recognise", *listed, "-m", model, "--json", stdin=(tmp_path / "bom.txt").read_bytes())
        assert done.returncode == direct.returncode, done.stderr
        assert strict_json(done.stdout) == strict_json(direct.stdout)


def test_negative_csv_times_move_the_origin_with_a_warning(tmp_path: Path) -> None:
    out = tmp_path / "rel.mcap"
    done = ripcli("record", "replay", "-", "-o", out, stdin='"t","x","y"\n"-2.5","0","0"\n"-2","0.1","0"\n')
    assert done.returncode == 0, done.stderr
    assert b"ripcli: warning: -: t starts at -2.5 s, before 0" in done.stderr
    demo = mcap_io.read_demonstration(out)
    assert demo.start_ns == 0 and demo.times.tolist() == [0.0, 0.5]
    assert demo.metadata["clock_origin_ns"] == -2_500_000_000


def keys(document: Any) -> set[str]:
    """Every key at any depth (the documented shapes name nested keys too, e.g. logs[].path)."""
    if isinstance(document, dict):
        return set(document).union(*(keys(v) for v in document.values()))
    if isinstance(document, list):
        return set().union(*(keys(v) for v in document))
    return set()


def documented_keys(command: str) -> set[str]:
    """The keys docs/cli.md lists for ``command --json`` (the line ``--json`` ... `{"a", "b", ...}`)."""
    text = (ROOT / "docs" / "cli.md").read_text()
    section = text.split(f"## `ripcli {command}`", 1)[1].split("\n## ", 1)[0]
    match = re.search(r"`--json`[^\n]*?: `\{([^`]*)\}`", section)
    assert match, f"docs/cli.md documents no --json shape for {command}"
    return set(re.findall(r'"(\w+)"', match.group(1)))


def test_every_json_output_parses_strictly_and_has_its_documented_keys(model: Path, tmp_path: Path) -> None:
    outputs = {
        "record synth": ripcli("record", "synth", "--demos", "1", "--seed", "1", "--rate", "50", "-o",
                               tmp_path / "syn", "--json"),
        "record replay": ripcli("record", "replay", FIXTURES / "trace.csv", "-o", tmp_path / "r.mcap", "--json"),
        "characterise": ripcli_process("characterise", *DEMOS, "-o", tmp_path / "c.json", "--json", *FAST),
        "inspect": ripcli("inspect", model, "--json"),
        "reproduce": ripcli("reproduce", model, "--fiducials", SCENE, "-o", tmp_path / "p.csv", "--json",
                            *POINTS),
        "recognise": ripcli("recognise", DEMOS[0], "--model", model, "--json"),
        "plot": ripcli("plot", "--kind", "demos", DEMOS[0], "-o", tmp_path / "f.svg", "--json"),
    }
    for command, done in outputs.items():
        assert done.returncode in (0, 3), (command, done.stderr)
        document = strict_json(done.stdout)
        assert documented_keys(command) <= keys(document), command
    assert strict_json(outputs["record synth"].stdout)["logs"][0]["path"].endswith("demo-000.mcap")
    assert strict_json(outputs["plot"].stdout)["figure"].endswith("f.svg")


def test_real_pipelines(model: Path, tmp_path: Path) -> None:
    """Through bash and the installed entry point: characterise -o - | inspect -, and a scene piped
    into reproduce -o - whose CSV goes on down the pipe."""
    demos = " ".join(DEMOS)
    done = pipeline(f"ripcli -q characterise {demos} -o - {' '.join(FAST)} | ripcli inspect - --json "
                    f"| {sys.executable} -m json.tool", tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["digest"] == strict_json(ripcli("inspect", model, "--json").stdout)["digest"]
    done = pipeline(f"cat {SCENE} | ripcli -q reproduce {model} --fiducials - -o - --format csv --points 10 "
                    f"| head -n 3", tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.decode().splitlines()
    assert lines[0] == "t,x,y,z" and len(lines) == 3 and lines[1].startswith("0.0,")


MANY = DEMOS * 20  # a --json document of several pipe buffers; --jsonl lines long after the first is read


@pytest.mark.parametrize(("args", "take", "unbuffered"), [
    (["inspect", "MODEL"], 0, False),  # rich's tables
    (["inspect", "MODEL", "--json"], 0, False),
    (["-q", "recognise", *MANY, "-m", "MODEL", "--jsonl"], "line", False),  # `| head -1`, pool running
    (["-q", "recognise", *MANY, "-m", "MODEL", "--json"], 10, True),  # `| head -c 10`, PYTHONUNBUFFERED=1
], ids=["inspect", "inspect-json", "recognise-jsonl", "recognise-json-unbuffered"])
def test_stdout_closed_early_exits_141_quietly(model: Path, args: list[str], take: int | str,
                                               unbuffered: bool) -> None:
    """The reader of stdout goes away before the output is all written: 128 + SIGPIPE, as for any
    command killed by SIGPIPE, so `set -o pipefail` sees that not every result arrived."""
    env = {key: value for key, value in os.environ.items() if key != "PYTHONUNBUFFERED"}
    if unbuffered:
        env["PYTHONUNBUFFERED"] = "1"
    command = [*RIPCLI, *(str(model) if a == "MODEL" else a for a in args)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    assert process.stdout is not None
    if take == "line":
        assert process.stdout.readline().startswith(b'{"log": ')
    elif take:
        assert len(process.stdout.read(take)) == take
    process.stdout.close()
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 141, stderr
    assert stderr == b""
