"""Interrupted writes: a killed writer leaves its target absent or complete, never half-written.

Every output (logs, models, paths, figures) goes through ripcli.io.files: a temporary file beside the
target, fsync, rename. Two ways to interrupt at random moments, the moments drawn from a seeded
numpy Generator:

- a forked child of this process writes one target over and over through the real library call
  (``write_demonstration``, ``save_model``, ``path_io.write_path``, ``plotting.save_figure``)
  and is sent SIGKILL after a random delay; cheap, so most kills land mid-write;
- the installed ``ripcli`` runs a real command in a subprocess and is sent SIGKILL after a random
  delay around the moment it writes.

After each kill the target is absent or byte-identical to one complete output and loads with
ripcli's reader; the only other files allowed in the directory are the killed writer's hidden
``.<target>.<random>.part`` temporaries, which never shadow the target (docs/reliability.md).
Two writers on one target leave one complete file; SIGTERM (a cancelled CI job) removes the
temporary file and exits 143.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader

from ripcli.cli import cli
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.errors import RipcliError
from ripcli.io import csv_trace as csv_io
from ripcli.io import mcap as mcap_io
from ripcli.io import path_file as path_io
from ripcli.io.model_file import dumps_model, load_model, save_model
from ripcli.io.scene import read_scene
from ripcli.reproduce import check_scene_fiducials, reproduce
from tests.support.environment import RIPCLI
from tests.support.seed import SEED

ROOT = Path(__file__).resolve().parents[2]
FIXTURE_LOGS = sorted((ROOT / "fixtures" / "line-drawing").glob("demo-*.mcap"))
SCENE = ROOT / "fixtures" / "scenes" / "line-drawing-new.json"


# ------------------------------------------------------------------------------------- the writers
@dataclass(frozen=True)
class Writer:
    """One kind of output: how to write version i of it, its complete versions, how to load it."""

    suffix: str
    write: Callable[[Path, int], None]   # target, version index (i % len(versions))
    versions: tuple[bytes, ...]           # every complete output the writer can leave
    load: Callable[[Path], object]        # ripcli's reader (raises on anything incomplete)


def big_demo(rng: np.random.Generator, n: int) -> Demonstration:
    """A long random walk: its log takes long enough to write that a kill lands inside it."""
    return Demonstration(times=np.arange(n) / 1000.0, positions=np.cumsum(rng.normal(scale=1e-4, size=(n, 3)), 0),
                         fiducials={"start": FiducialTrack.fixed([0.0, 0.0, 0.0])},
                         start_ns=1_700_000_000_000_000_000)


def read_mcap_strictly(path: Path) -> int:
    with path.open("rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        return sum(1 for _ in reader.iter_messages())


@pytest.fixture(scope="module")
def writers(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Writer]:
    root = tmp_path_factory.mktemp("references")
    rng = np.random.default_rng(SEED)
    demos = (big_demo(rng, 40_000), big_demo(rng, 25_000))
    made = CliRunner().invoke(cli, ["-q", "characterise", *map(str, FIXTURE_LOGS), "-o", str(root / "m.json"),
                                    "--iterations", "5", "--em-iterations", "50"])
    assert made.exit_code == 0, made.output
    model = load_model(root / "m.json")
    models = (model, _renamed(model, "other"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fiducials = check_scene_fiducials(model, read_scene(SCENE).fiducials, source="scene")
        result = reproduce(model, fiducials)
    found = {
        "log": Writer(".mcap", lambda path, i: mcap_io.write_demonstration(path, demos[i % 2]),
                      tuple(mcap_io.demonstration_bytes(d) for d in demos), mcap_io.read_demonstration),
        "model": Writer(".json", lambda path, i: save_model(path, models[i % 2]),
                        tuple(dumps_model(m).encode() for m in models), load_model),
    }
    for suffix, load in ((".csv", csv_io.read_trace_csv), (".json", lambda p: json.loads(p.read_text())["spline"]),
                         (".mcap", read_mcap_strictly)):
        def write(path: Path, i: int) -> None:
            path_io.write_path(path, result, model, rate=(100.0, 250.0)[i % 2], fiducials=fiducials)
        versions = []
        for i in range(2):
            write(root / f"p{i}{suffix}", i)
            versions.append((root / f"p{i}{suffix}").read_bytes())
        found[f"path{suffix}"] = Writer(suffix, write, tuple(versions), load)
    from ripcli.io import figures as plotting

    try:
        plotting.require_matplotlib()
    except RipcliError:  # matplotlib is not installed (only that): the figure test skips, CI=1 fails it
        return found
    first = mcap_io.read_demonstration(FIXTURE_LOGS[0])

    def draw(path: Path, i: int) -> None:  # a new figure each time: a saved Figure's next save differs
        figure = plotting.demos_figure([first], ["a"]) if i % 2 else plotting.rips_figure(model, [first], ["b"])
        plotting.save_figure(figure, path)

    pngs = []
    for i in range(2):
        draw(root / f"f{i}.png", i)
        pngs.append((root / f"f{i}.png").read_bytes())
    found["figure"] = Writer(".png", draw, tuple(pngs), _load_png)
    return found


def _renamed(model: object, name: str) -> object:
    from dataclasses import replace

    return replace(model, name=name)


def _load_png(path: Path) -> object:
    from matplotlib.image import imread

    return imread(path)


def time_one_write(writer: Writer, folder: Path) -> float:
    started = time.perf_counter()
    writer.write(folder / f"timing{writer.suffix}", 0)
    (folder / f"timing{writer.suffix}").unlink()
    return time.perf_counter() - started


# ------------------------------------------------------------------------------- kill and check
def check_folder(folder: Path, expected: dict[str, tuple[tuple[bytes, ...], Callable[[Path], object]]]) -> str:
    """Every file in ``folder`` is an expected target, complete (one of its versions, and it loads),
    or a hidden ``.<target>.<random>.part`` temporary of one. Returns 'absent', 'absent+part', 'complete'
    or 'complete+part' for the first target; the temporaries are then removed."""
    strays = [p for p in folder.iterdir() if p.name not in expected]
    assert all(p.name.endswith(".part") and any(p.name.startswith(f".{name}.") for name in expected)
               for p in strays), strays
    for stray in strays:
        stray.unlink()
    for name, (versions, load) in expected.items():
        if (folder / name).exists():
            assert (folder / name).read_bytes() in versions, f"{folder / name} is not one complete output"
            load(folder / name)
    first = folder / next(iter(expected))
    state = "complete" if first.exists() else "absent"
    return f"{state}+part" if strays else state


def fork_and_kill(write: Callable[[int], None], delay: float) -> None:
    """A child that writes version 0, 1, 2, ... until SIGKILL arrives ``delay`` s after it starts."""
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for i in range(10**9):
                    write(i)
        finally:
            os._exit(0)
    time.sleep(delay)
    os.kill(pid, signal.SIGKILL)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, "the writer ended by itself"


def kill_writers(writer: Writer, folder: Path, rng: np.random.Generator, kills: int) -> dict[str, int]:
    folder.mkdir()
    period = time_one_write(writer, folder)
    target = folder / f"target{writer.suffix}"
    outcomes = dict.fromkeys(OUTCOMES, 0)
    for delay in rng.uniform(0.0, 3.0 * period, size=kills):
        fork_and_kill(lambda i: writer.write(target, i), float(delay))
        outcomes[check_folder(folder, {target.name: (writer.versions, writer.load)})] += 1
        if target.exists() and rng.random() < 0.5:
            target.unlink()  # half the time the next writer starts from nothing again
    return outcomes


KINDS = ["log", "model", "path.csv", "path.json", "path.mcap", "figure"]
OUTCOMES = ("absent", "absent+part", "complete", "complete+part")


@pytest.mark.parametrize("kind", KINDS)
def test_sigkill_leaves_the_target_absent_or_complete(writers: dict[str, Writer], tmp_path: Path,
                                                      kind: str) -> None:
    if kind not in writers:
        pytest.skip("matplotlib is not installed")
    # three kills at random moments: whatever they hit, check_folder asserts absent-or-complete
    kill_writers(writers[kind], tmp_path / kind, np.random.default_rng([SEED, KINDS.index(kind)]), 3)


def test_sigkill_mid_write_leaves_no_partial_target(writers: dict[str, Writer], tmp_path: Path) -> None:
    """SIGKILL sent as soon as the log writer's temporary file is seen on disk: the kill lands inside a
    write (its temporary is left, shorter than any complete log), and the target is absent or complete."""
    writer = writers["log"]
    folder = tmp_path / "log"
    folder.mkdir()
    target = folder / f"target{writer.suffix}"
    mid_write = 0
    for attempt in range(10):
        pid = os.fork()
        if pid == 0:  # the child: never returns into pytest
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    for i in range(10**9):
                        writer.write(target, attempt + i)
            finally:
                os._exit(0)
        deadline = time.monotonic() + 60
        while not any(p.name.endswith(".part") for p in folder.iterdir()):
            assert time.monotonic() < deadline, "the writer never made its temporary file"
            time.sleep(0.001)
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
        parts = [p for p in folder.iterdir() if p.name.endswith(".part")]
        if parts:
            assert all(len(p.read_bytes()) < min(map(len, writer.versions)) for p in parts), "a complete .part"
        outcome = check_folder(folder, {target.name: (writer.versions, writer.load)})
        assert outcome in OUTCOMES
        mid_write += outcome.endswith("+part")
        if mid_write:
            break
    assert mid_write == 1, "no SIGKILL landed inside a write in 10 attempts"


@pytest.mark.slow
def test_sigkill_at_many_moments(writers: dict[str, Writer], tmp_path: Path) -> None:
    """40 kills per kind of output: most land mid-write, and every target is absent or complete."""
    totals = dict.fromkeys(OUTCOMES, 0)
    for index, kind in enumerate(KINDS):
        if kind not in writers:
            continue
        outcomes = kill_writers(writers[kind], tmp_path / kind, np.random.default_rng([SEED, 100 + index]), 40)
        for key, count in outcomes.items():
            totals[key] += count
    assert sum(totals.values()) >= 200
    # kills that left a temporary file were inside a write; a healthy share proves the moments vary
    assert totals["complete+part"] + totals["absent+part"] + totals["absent"] > 0.2 * sum(totals.values()), totals


def test_two_writers_on_one_target_leave_one_complete_file(writers: dict[str, Writer], tmp_path: Path) -> None:
    """Two children write different versions of one model (and one log) at once, 20 times each."""
    for kind in ("model", "log"):
        writer = writers[kind]
        target = tmp_path / f"shared{writer.suffix}"
        children = []
        for parity in (0, 1):
            pid = os.fork()
            if pid == 0:
                try:
                    for _ in range(20 if kind == "model" else 4):
                        writer.write(target, parity)
                finally:
                    os._exit(0)
            children.append(pid)
        for pid in children:
            _, status = os.waitpid(pid, 0)
            assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
        assert [p.name for p in tmp_path.iterdir() if p.suffix == writer.suffix or ".part" in p.name] == [
            target.name]
        assert target.read_bytes() in writer.versions
        writer.load(target)


# --------------------------------------------------------------------------------- the real CLI
def run_reference(args: list[str], cwd: Path) -> float:
    started = time.perf_counter()
    done = subprocess.run([*RIPCLI, "-q", *args], cwd=cwd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return time.perf_counter() - started


def kill_cli(args: list[str], cwd: Path, delay: float) -> tuple[int, float | None]:
    """The exit code of a run sent SIGKILL ``delay`` seconds after its start, and its running time if it
    finished before that (None if it was killed)."""
    started = time.perf_counter()
    process = subprocess.Popen([*RIPCLI, "-q", *args], cwd=cwd, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        code = process.wait(timeout=delay)
        return code, time.perf_counter() - started
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGKILL)
        return process.wait(timeout=60), None


def cli_kills(command: str, folder: Path, rng: np.random.Generator, kills: int) -> int:
    """Run ``command`` twice for the reference outputs and its (warm) running time, then ``kills`` times
    with a SIGKILL at a random moment between 30% and 110% of the shortest running time seen so far;
    each output absent or complete."""
    folder.mkdir()
    for log in FIXTURE_LOGS:
        (folder / log.name).write_bytes(log.read_bytes())
    (folder / "scene.json").write_bytes(SCENE.read_bytes())
    logs = [log.name for log in FIXTURE_LOGS]
    fast = ["--iterations", "5", "--em-iterations", "50"]
    if command in ("reproduce", "plot"):
        run_reference(["characterise", *logs, "-o", "model.json", *fast], folder)  # what they read
    args, outputs, load = {
        "synth": (["record", "synth", "--demos", "2", "--seed", "3", "--rate", "1000", "-o", "out"],
                  ["demo-000.mcap", "demo-001.mcap"], mcap_io.read_demonstration),
        "characterise": (["characterise", *logs, "-o", "out/model.json", *fast], ["model.json"], load_model),
        "reproduce": (["reproduce", "model.json", "--fiducials", "scene.json", "-o", "out/path.mcap", "--simulate"],
                      ["path.mcap"], read_mcap_strictly),
        "plot": (["plot", "model.json", *logs, "--kind", "rips", "-o", "out/rips.png"], ["rips.png"], _load_png),
    }[command]
    out = folder / "out"
    out.mkdir()
    run_reference(args, folder)  # cold: imports compiled, files read for the first time ...
    elapsed = run_reference(args, folder)  # ... so the kill moments come from a warm run like the killed ones
    expected = {name: ((out / name).read_bytes(), load) for name in outputs}
    expected = {name: ((content,), load) for name, (content, load) in expected.items()}
    interrupted = 0
    for fraction in rng.uniform(0.3, 1.1, size=kills):
        for name in outputs:
            (out / name).unlink(missing_ok=True)
        code, finished = kill_cli(args, folder, float(fraction * elapsed))
        interrupted += code == -signal.SIGKILL
        if finished is not None:  # a run faster than the reference: later kills aim within its time
            elapsed = min(elapsed, finished)
        check_folder(out, expected)
    return interrupted


def test_sigkill_of_the_real_cli(tmp_path: Path) -> None:
    cli_kills("synth", tmp_path / "synth", np.random.default_rng([SEED, 7]), 2)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["synth", "characterise", "reproduce", "plot"])
def test_sigkill_of_the_real_cli_at_many_moments(tmp_path: Path, command: str) -> None:
    interrupted = cli_kills(command, tmp_path / command, np.random.default_rng([SEED, 8, len(command)]), 10)
    assert interrupted >= 5  # most runs were really killed, not finished before the signal


def test_two_cli_runs_on_one_output(tmp_path: Path) -> None:
    """Two `record synth` runs with different seeds into one directory at once: every file is one
    run's complete file, and neither run fails."""
    references = {}
    for seed in (1, 2):
        run_reference(["record", "synth", "--demos", "2", "--seed", str(seed), "--rate", "200", "-o", f"ref{seed}"],
                      tmp_path)
        references[seed] = {p.name: p.read_bytes() for p in (tmp_path / f"ref{seed}").iterdir()}
    processes = [subprocess.Popen([*RIPCLI, "-q", "record", "synth", "--demos", "2", "--seed", str(seed),
                                   "--rate", "200", "-o", "shared"], cwd=tmp_path, stderr=subprocess.PIPE)
                 for seed in (1, 2)]
    for process in processes:
        assert process.wait(timeout=120) == 0, process.stderr.read()
    shared = tmp_path / "shared"
    assert sorted(p.name for p in shared.iterdir()) == ["demo-000.mcap", "demo-001.mcap"]
    for path in shared.iterdir():
        assert path.read_bytes() in (references[1][path.name], references[2][path.name])
        mcap_io.read_demonstration(path)


def test_sigterm_mid_write_removes_the_temporary_and_exits_143(writers: dict[str, Writer], tmp_path: Path) -> None:
    """SIGTERM sent as soon as the output's temporary file appears: no output, no temporary.

    On a loaded machine the writer can finish (or rename) between seeing its temporary and the
    signal; such a run must then have left one complete file, and the test tries again (up to 5 times).
    """
    source = tmp_path / "long.mcap"
    source.write_bytes(writers["log"].versions[0])  # 40 000 samples: writing the copy takes a while
    interrupted = 0
    for attempt in range(5):
        out = tmp_path / f"out{attempt}"
        out.mkdir()
        process = subprocess.Popen([*RIPCLI, "record", "replay", str(source), "-o", str(out / "copy.mcap")],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while process.poll() is None and not any(p.name.endswith(".part") for p in out.iterdir()):
            assert time.monotonic() < deadline
            time.sleep(0.002)
        process.send_signal(signal.SIGTERM)
        code = process.wait(timeout=60)
        stderr = process.stderr.read()
        if code == 0:  # finished first: one complete file, no temporary
            assert [p.name for p in out.iterdir()] == ["copy.mcap"]
            mcap_io.read_demonstration(out / "copy.mcap")
            continue
        assert code == 143, stderr
        assert stderr.strip().splitlines()[-1] == "ripcli: terminated"
        left = [p.name for p in out.iterdir()]
        if left:  # the signal came after the rename: the copy is complete, and nothing else is there
            assert left == ["copy.mcap"]
            mcap_io.read_demonstration(out / "copy.mcap")
            continue
        interrupted += 1
        break
    assert interrupted == 1, "the writer finished before the signal in every attempt"


def test_leftover_temporary_files_never_shadow_the_target(writers: dict[str, Writer], tmp_path: Path) -> None:
    """A killed writer's .part stays; readers and the next writer ignore it."""
    writer = writers["model"]
    target = tmp_path / "m.json"
    stale = tmp_path / ".m.json.abc123.part"
    stale.write_bytes(writer.versions[1][: len(writer.versions[1]) // 2])
    writer.write(target, 0)
    assert target.read_bytes() == writer.versions[0] and stale.exists()
    load_model(target)
    result = CliRunner().invoke(cli, ["inspect", "--verify", str(target)])
    assert result.exit_code == 0 and ".part" not in result.output
