"""Fleets of logs: ``recognise`` over ``--logs-from`` / ``-`` lists, ``--jsonl``, and ``--scheduler`` on a
real Dask cluster (a scheduler and two workers on 127.0.0.1, see tests/support/dask_cluster.py)."""

from __future__ import annotations

import gc
import io
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ripcli.api import fleet
from ripcli.cli import cli
from ripcli.errors import InputError
from ripcli.io import manifest
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import save_model
from ripcli.simulate import scenarios
from tests.support.dask_cluster import dask_cluster, peak_rss_mib
from tests.support.line_drawing import calibrated_line_drawing
from tests.support.seed import SEED

RIPCLI = [sys.executable, "-m", "ripcli"]
VARIANTS = ("correct", "skip-dip", "correct", "line-elsewhere", "reversed", "correct")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A calibrated model, distinct logs of every variant, damaged logs, and 10-Hz "tiny" logs."""
    root = tmp_path_factory.mktemp("fleet")
    rng = np.random.default_rng(SEED)
    save_model(root / "m.json", calibrated_line_drawing(rng)[1])
    (root / "logs").mkdir()
    for i, variant in enumerate(VARIANTS):
        demo = scenarios.synthesise(rng=rng, variant=variant, rate=100.0)
        mcap_io.write_demonstration(root / "logs" / f"{i}-{variant}.mcap", demo)
    good = (root / "logs" / "0-correct.mcap").read_bytes()
    (root / "damaged").mkdir()
    (root / "damaged" / "garbage.mcap").write_bytes(b"not an mcap file at all")
    (root / "damaged" / "cut.mcap").write_bytes(good[: len(good) // 2])
    (root / "tiny").mkdir()
    for i in range(4):
        mcap_io.write_demonstration(root / "tiny" / f"{i}.mcap", scenarios.synthesise(rng=rng, rate=10.0))
    return root


def good_logs() -> list[str]:
    return [f"logs/{i}-{variant}.mcap" for i, variant in enumerate(VARIANTS)]


def copies(data: Path, source: str, n: int, name: str) -> list[str]:
    """``n`` hard links of a few logs under ``data/name`` (distinct paths, no synthesis cost)."""
    folder = data / name
    if not folder.exists():
        folder.mkdir()
        sources = sorted((data / source).glob("*.mcap"))
        for i in range(n):
            os.link(sources[i % len(sources)], folder / f"{i:05d}.mcap")
    return [f"{name}/{i:05d}.mcap" for i in range(n)]


def run(data: Path, *args: str, stdin: str | None = None, env: dict | None = None):
    """The command in-process, from ``data`` (so log paths are relative, as users give them)."""
    cwd = os.getcwd()
    os.chdir(data)
    try:
        return CliRunner().invoke(cli, ["recognise", *args], input=stdin, env=env)
    finally:
        os.chdir(cwd)


# ----------------------------------------------------------------------------------- lists of logs

def test_read_log_list_keeps_paths_exactly_and_skips_blanks_and_comments() -> None:
    text = b"a.mcap\n\n  # a comment\n#another\n dir/with space.mcap \r\n./#hash.mcap\nlast.mcap"
    assert manifest.read_log_list(io.BytesIO(text), "list.txt") == [
        "a.mcap", " dir/with space.mcap ", "./#hash.mcap", "last.mcap"]
    assert manifest.read_log_list(io.BytesIO(b"caf\xe9.mcap\n"), "x") == [os.fsdecode(b"caf\xe9.mcap")]
    with pytest.raises(InputError, match=r"^find0: line 1 holds a NUL byte; .*-print0"):
        manifest.read_log_list(io.BytesIO(b"a.mcap\0b.mcap\0"), "find0")


def test_logs_from_a_file_and_dash_on_stdin_equal_the_argv_form(data: Path) -> None:
    logs = good_logs()
    (data / "list.txt").write_text("# tonight's logs\n" + "\n".join(logs[:3]) + "\n\n" + "\n".join(logs[3:]) + "\n")
    direct = run(data, *logs, "-m", "m.json", "--json")
    assert direct.exit_code == 3, direct.output
    from_file = run(data, "--logs-from", "list.txt", "-m", "m.json", "--json")
    from_stdin = run(data, "--logs-from", "-", "-m", "m.json", "--json", stdin="\n".join(logs))
    dash = run(data, "-", "-m", "m.json", "--json", stdin="\n".join(logs))
    assert from_file.stdout == from_stdin.stdout == dash.stdout == direct.stdout
    # '-' stands where it is; --logs-from comes after the named logs
    mixed = run(data, logs[0], "-", logs[5], "--logs-from", "list.txt", "-m", "m.json", "--json",
                stdin="\n".join(logs[1:5]))
    decided = [d["log"] for d in json.loads(mixed.stdout)["decisions"]]
    assert decided == logs + logs


@pytest.mark.parametrize(("args", "stdin", "message"), [
    (["-", "--logs-from", "-"], "a.mcap\n", "stdin can be read once"),
    (["-", "-"], "a.mcap\n", "'-' (the log list on stdin) can be given once"),
    (["--logs-from", "-"], "# nothing\n\n", "no logs given (the list was empty)"),
    ([], None, "no logs given: name LOG files, '-' or --logs-from FILE"),
    (["logs/0-correct.mcap", "--json", "--jsonl"], None, "--json and --jsonl are exclusive"),
])
def test_log_list_usage_errors_exit_2(data: Path, args: list[str], stdin: str | None, message: str) -> None:
    result = run(data, *args, "-m", "m.json", stdin=stdin)
    assert result.exit_code == 2
    assert message in result.stderr


def test_missing_list_file_is_one_line_exit_1(data: Path) -> None:
    result = run(data, "--logs-from", "nowhere.txt", "-m", "m.json")
    assert result.exit_code == 1
    assert result.stderr.strip() == "ripcli: error: nowhere.txt: no such log list"


def test_shell_pipeline_find_into_logs_from_dash_into_json_tool(data: Path) -> None:
    script = ("set -o pipefail; find logs -name '*.mcap' | sort | "
              f"{' '.join(RIPCLI)} recognise --logs-from - --model m.json --json | {sys.executable} -m json.tool")
    process = subprocess.run(["bash", "-c", script], cwd=data, capture_output=True, text=True, timeout=300)
    assert process.returncode == 3, process.stderr  # some variants are wrong: "not recognised" comes through
    document = json.loads(process.stdout)
    assert [d["log"] for d in document["decisions"]] == sorted(good_logs())
    assert document["exit_code"] == 3 and document["errors"] == []


# ------------------------------------------------------------------------------------------- --jsonl

def test_jsonl_is_one_line_per_log_in_input_order_matching_json(data: Path) -> None:
    logs = [*good_logs(), "damaged/garbage.mcap"]
    document = json.loads(run(data, *logs, "-m", "m.json", "--json").stdout)
    for jobs in ("1", "2"):
        streamed = run(data, *logs, "-m", "m.json", "--jsonl", "--jobs", jobs)
        assert streamed.exit_code == 1
        lines = [json.loads(line) for line in streamed.stdout.splitlines()]
        assert [line["log"] for line in lines] == logs
        assert [line["decision"] for line in lines] == document["decisions"]
        assert [r for line in lines for r in line["results"]] == document["results"]
        assert [e for line in lines for e in line["errors"]] == document["errors"]
        assert lines[-1]["decision"]["label"] == "error"


def test_jsonl_memory_stays_flat_from_100_to_600_logs(data: Path) -> None:
    peaks = {}
    for n in (100, 600):
        listing = data / f"tiny-{n}.txt"
        listing.write_text("\n".join(copies(data, "tiny", 600, "tiny-many")[:n]) + "\n")
        code, peaks[n], stdout = peak_rss_mib([*RIPCLI, "recognise", "--logs-from", listing.name, "-m", "m.json",
                                               "--jsonl"], cwd=data)
        assert code in (0, 3)
        assert len(stdout.splitlines()) == n
    # an outcome is 7.3 KiB of dicts (tracemalloc): 500 more kept would be 3.6 MiB; streamed, none is kept
    assert peaks[600] - peaks[100] < 2.0, peaks


# ---------------------------------------------------------------------------------- a real cluster

def test_scheduler_output_equals_local_output_byte_for_byte(data: Path, cluster) -> None:
    """Relative paths, workers in another directory, a damaged and a missing log among good ones."""
    logs = [*good_logs(), "damaged/garbage.mcap", "damaged/cut.mcap", "logs/missing.mcap", good_logs()[0]]
    for form in (["--json"], ["--jsonl"], []):
        local = run(data, *logs, "-m", "m.json", *form, env={"COLUMNS": "300"})
        remote = run(data, *logs, "-m", "m.json", *form, "--scheduler", cluster.address, env={"COLUMNS": "300"})
        assert local.exit_code == remote.exit_code == 1
        assert remote.stdout == local.stdout
        assert remote.stderr == local.stderr
    document = json.loads(run(data, *logs, "-m", "m.json", "--json").stdout)
    decisions = document["decisions"]
    assert [d["log"] for d in decisions] == logs
    assert [d["label"] for d in decisions[6:9]] == ["error"] * 3  # the damaged and missing logs ...
    assert decisions[6]["reason"].startswith("damaged/garbage.mcap: not an MCAP file")
    assert decisions[8]["reason"] == "logs/missing.mcap: no such file"
    assert all(d["ranking"] == ["m.json"] for d in decisions[:6] + decisions[9:])  # ... the rest scored
    assert len(document["results"]) == 7


def test_scheduler_from_the_environment_variable(data: Path, cluster) -> None:
    local = run(data, *good_logs()[:2], "-m", "m.json", "--json")
    remote = run(data, *good_logs()[:2], "-m", "m.json", "--json", env={"RIPCLI_SCHEDULER": cluster.address})
    assert remote.exit_code == local.exit_code and remote.stdout == local.stdout


def test_models_are_scattered_once_and_no_task_is_left_behind(data: Path, cluster) -> None:
    result = run(data, *copies(data, "logs", 24, "two-dozen"), "-m", "m.json", "--jsonl",
                 "--scheduler", cluster.address)
    assert result.exit_code in (0, 3) and len(result.stdout.splitlines()) == 24
    deadline = time.monotonic() + 10
    while cluster.tasks() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert cluster.tasks() == []  # released: the client let go of its futures and the scattered models


def test_ctrl_c_cancels_the_futures_and_exits_130(data: Path, cluster) -> None:
    listing = data / "interrupt.txt"
    # enough logs that a loaded machine cannot finish them between the first line and the signal
    listing.write_text("\n".join(copies(data, "logs", 5000, "five-thousand")) + "\n")
    # as a shell's foreground job gets it: SIGINT at its default action. A test run started in the
    # background of a non-interactive shell inherits SIGINT ignored, and Python keeps it ignored
    restore_sigint = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
                      "os.execv(sys.argv[1], sys.argv[1:])")
    process = subprocess.Popen([sys.executable, "-c", restore_sigint, *RIPCLI, "recognise", "--logs-from", listing.name,
                                "-m", "m.json", "--jsonl", "--scheduler", cluster.address], cwd=data,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = process.stdout.readline()  # the run is under way
    assert json.loads(first)["log"] == "five-thousand/00000.mcap"
    assert cluster.tasks()  # ... with tasks on the cluster
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.stdout.read(), process.stderr.read()
    process.wait(timeout=60)
    assert process.returncode == 130
    assert stderr.strip().splitlines()[-1] == "ripcli: interrupted"
    assert len(stdout.splitlines()) < 4999
    deadline = time.monotonic() + 20
    while cluster.tasks() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert cluster.tasks() == []


def test_killing_a_worker_mid_run_still_gives_every_result_once(data: Path, tmp_path: Path) -> None:
    logs = copies(data, "logs", 90, "ninety")
    listing = data / "kill.txt"
    listing.write_text("\n".join(logs) + "\n")
    expected = run(data, "--logs-from", listing.name, "-m", "m.json", "--jsonl")
    with dask_cluster(tmp_path / "cluster") as own:
        process = subprocess.Popen([*RIPCLI, "recognise", "--logs-from", listing.name, "-m", "m.json", "--jsonl",
                                    "--scheduler", own.address], cwd=data, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE)
        head = [process.stdout.readline() for _ in range(10)]
        victim = own.workers[0]
        assert own.processing()["w0"] > 0  # it holds tasks, which must be run again elsewhere
        victim.kill()
        victim.wait()
        # read on through the same buffered pipe: communicate() would skip what readline() buffered
        rest, stderr = process.stdout.read(), process.stderr.read()
        process.wait(timeout=300)
        assert own.processing().keys() == {"w1"}
    assert process.returncode == expected.exit_code, stderr
    # only ripcli's own lines reach stderr: the Dask client's log of the lost worker is not noise here
    noise = [line for line in stderr.decode(errors="replace").splitlines() if line.strip()
             and not line.startswith("ripcli: ")]
    assert noise == [], noise[:5]
    stdout = b"".join(head) + rest
    bad = [line for line in stdout.splitlines() if not line.startswith(b'{"log": ')]
    assert bad == [], bad[:3]
    assert [json.loads(line)["log"] for line in stdout.splitlines()] == logs  # every log once, in order
    assert stdout == expected.stdout_bytes


@contextmanager
def fake_server(reply: bytes | None) -> Iterator[str]:
    """A server on 127.0.0.1 that is not Dask's: it sends ``reply`` and closes, or (None) accepts and
    never answers. Yields its tcp:// address."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    held: list[socket.socket] = []

    def serve() -> None:
        with suppress(OSError):  # the listener closed: the test is over
            while True:
                connection, _ = listener.accept()
                if reply is None:
                    held.append(connection)
                else:
                    connection.sendall(reply)
                    connection.close()

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        listener.close()
        for connection in held:
            connection.close()


def test_a_refused_connection_is_one_line_exit_1_at_once(data: Path) -> None:
    with socket.socket() as bound:  # bound, not listening: connecting is refused
        bound.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{bound.getsockname()[1]}"
        start, cpu = time.monotonic(), time.process_time()
        result = run(data, good_logs()[0], "-m", "m.json", "--scheduler", address)
        waited = (time.monotonic() - start) - (time.process_time() - cpu)
    # not distributed's retries for the whole 10-s timeout: those wait (little CPU); the time not spent
    # computing, so a loaded machine's slower computing does not count
    assert waited < fleet.CONNECT_TIMEOUT / 2, waited
    assert result.exit_code == 1
    assert result.stderr == (f"ripcli: error: {address}: cannot reach a Dask scheduler (connection refused); "
                             "check the address (tcp://host:8786) and that the scheduler runs\n")


def test_a_port_that_accepts_but_never_answers_is_unreachable_within_the_timeout(data: Path) -> None:
    # its own process: before the fix the client waited for the handshake forever
    code = ("import sys; from ripcli.api import fleet; fleet.CONNECT_TIMEOUT = 1.0\n"
            "from ripcli.cli import main; sys.argv = ['ripcli'] + sys.argv[1:]; main()")
    with fake_server(None) as address:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        # timeout=30: before the fix the client waited for the handshake forever
        process = subprocess.run([sys.executable, "-c", code, "recognise", good_logs()[0], "-m", "m.json",
                                  "--scheduler", address], cwd=data, capture_output=True, text=True, timeout=30)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    assert process.returncode == 1
    assert process.stderr == (f"ripcli: error: {address}: cannot reach a Dask scheduler (it accepts connections "
                              "but sent no Dask handshake within 1 s); check the address (tcp://host:8786) and "
                              "that the scheduler runs\n")
    assert cpu < 15  # the child's CPU time: it gave up at its 1-s timeout instead of working on


def test_a_server_of_another_protocol_is_not_a_dask_scheduler(data: Path) -> None:
    reply = b"HTTP/1.1 400 Bad Request\r\nconnection: close\r\ncontent-length: 0\r\n\r\n"
    with fake_server(reply) as address:
        result = run(data, good_logs()[0], "-m", "m.json", "--scheduler", address)
    assert result.exit_code == 1
    assert result.stderr == (f"ripcli: error: {address} is not a Dask scheduler (it answered in another protocol); "
                             "give the scheduler's port (tcp://host:8786), not its dashboard's (8787) or another "
                             "server's\n")


@pytest.mark.parametrize("address", ["foo", "http://127.0.0.1:8786"])
def test_an_address_dask_cannot_use_is_one_line_exit_1(data: Path, address: str) -> None:
    result = run(data, good_logs()[0], "-m", "m.json", "--scheduler", address)
    assert result.exit_code == 1
    assert result.stderr.startswith(f"ripcli: error: {address}: not a Dask scheduler address (")
    assert result.stderr.endswith("); give tcp://host:8786\n") and result.stderr.count("\n") == 1


def test_without_distributed_scheduler_says_how_to_install_it(data: Path) -> None:
    code = ("import sys; sys.modules['distributed'] = None\n"  # as if the extra were not installed
            "from ripcli.cli import main; sys.argv = ['ripcli'] + sys.argv[1:]; main()")
    process = subprocess.run([sys.executable, "-c", code, "recognise", good_logs()[0], "-m", "m.json",
                              "--scheduler", "tcp://127.0.0.1:8786"], cwd=data, capture_output=True, text=True,
                             timeout=120)
    assert process.returncode == 1
    assert process.stderr == ("ripcli: error: --scheduler needs Dask's distributed package, which is not "
                              "installed (pip install 'ripcli[dask]')\n")


# flat: under 1 KiB a log more, a seventh of an outcome kept (the 9,000 more paths alone are ~0.1 KiB each)
PEAK_GROWTH_MIB = 9000 * 1.0 / 1024


def peaks_at_1000_and_10000(data: Path, extra: list[str]) -> dict[int, float]:
    peaks = {}
    for n in (1000, 10000):
        listing = data / f"tiny-{n}.txt"
        listing.write_text("\n".join(copies(data, "tiny", 10000, "tiny-lots")[:n]) + "\n")
        code, peaks[n], stdout = peak_rss_mib(
            [*RIPCLI, "recognise", "--logs-from", listing.name, "-m", "m.json", "--jsonl", *extra], cwd=data)
        assert code in (0, 3) and len(stdout.splitlines()) == n
    print("peak RSS MiB:", peaks)
    return peaks


@pytest.mark.slow
def test_jsonl_peak_rss_at_1000_and_10000_logs_locally(data: Path) -> None:
    peaks = peaks_at_1000_and_10000(data, [])
    assert peaks[10000] - peaks[1000] < PEAK_GROWTH_MIB, peaks  # measured 77.1 -> 79.4 MiB; 9000 outcomes kept: 63 MiB


@pytest.mark.slow
def test_jsonl_peak_rss_at_1000_and_10000_logs_on_the_cluster(data: Path, cluster) -> None:
    peaks = peaks_at_1000_and_10000(data, ["--scheduler", cluster.address])
    assert peaks[10000] - peaks[1000] < PEAK_GROWTH_MIB, peaks  # measured 98.9 -> 103.7 MiB


def test_the_dask_client_holds_nothing_per_task(cluster) -> None:
    """The client's own memory, in allocator blocks (exact, no tracing cost), over trivial tasks: the
    most messages a second, the worst case. distributed's log of the client's last 1000 message
    batches held 10-20 blocks a task until it was full (some 10^4 tasks); ripcli keeps 16 batches."""
    with fleet.DaskPool(cluster.address) as pool:
        def blocks_after(first: int, last: int) -> int:
            assert list(pool.map(max, range(first, last), 0)) == list(range(first, last))  # in order
            gc.collect()
            return sys.getallocatedblocks()

        start = blocks_after(0, 300)  # connected, scattered, the window and the log filled
        end = blocks_after(300, 1800)
    assert (end - start) / 1500 < 1.0, (start, end)  # 30 a task with distributed's default log
