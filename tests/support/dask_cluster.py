"""A real Dask cluster on 127.0.0.1 for tests: ``dask scheduler`` and ``dask worker`` processes.

Workers run without a nanny, so killing one is final (as when a machine dies), and in a directory of
their own, so a relative log path only works if ripcli resolves it against the client's directory.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen]

    def tasks(self) -> list[str]:
        """The keys of every task the scheduler still holds."""
        with client(self.address) as c:
            return c.run_on_scheduler(lambda dask_scheduler: [str(k) for k in dask_scheduler.tasks])

    def processing(self) -> dict[str, int]:
        """Tasks each worker (by name) is running or holds queued."""
        with client(self.address) as c:
            return c.run_on_scheduler(lambda dask_scheduler: {
                str(ws.name): len(ws.processing) for ws in dask_scheduler.workers.values()})


@contextmanager
def client(address: str) -> Iterator[object]:
    import distributed

    c = distributed.Client(address, timeout=30, set_as_default=False)
    try:
        yield c
    finally:
        c.close()


@contextmanager
def dask_cluster(root: Path, n_workers: int = 2) -> Iterator[Cluster]:
    """A scheduler and ``n_workers`` single-threaded workers; every process stopped on exit."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "workers").mkdir(exist_ok=True)
    scheduler_file = root / "scheduler.json"
    log = (root / "cluster.log").open("ab")
    common = {"stdout": log, "stderr": subprocess.STDOUT, "start_new_session": True}
    scheduler = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                  "--scheduler-file", str(scheduler_file)], cwd=root, **common)
    workers: list[subprocess.Popen] = []
    try:
        address = _address(scheduler_file, scheduler)
        for i in range(n_workers):
            workers.append(subprocess.Popen(
                [DASK, "worker", address, "--name", f"w{i}", "--nthreads", "1", "--no-nanny", "--no-dashboard",
                 "--host", "127.0.0.1"], cwd=root / "workers", **common))
        with client(address) as c:
            c.wait_for_workers(n_workers, timeout=60)
        yield Cluster(address, scheduler, workers)
    finally:
        for process in [*workers, scheduler]:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in [*workers, scheduler]:
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        log.close()


def _address(scheduler_file: Path, scheduler: subprocess.Popen) -> str:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if scheduler.poll() is not None:
            raise RuntimeError(f"dask scheduler exited with {scheduler.returncode}")
        try:
            return json.loads(scheduler_file.read_text())["address"]
        except (OSError, ValueError, KeyError):
            time.sleep(0.1)
    raise RuntimeError("dask scheduler did not write its address within 60 s")


# Runs the command and writes its peak RSS (KiB) to the file named first. A child's ru_maxrss starts at
# the RSS its parent had when it exec'd the command (the kernel carries the pre-exec high-water mark
# over), so measured straight from pytest (~150 MiB and growing) it reports pytest, not the command.
# This launcher is ~10 MiB, below any ripcli process, so the figure it reports is the command's own.
_LAUNCHER = """
import os, subprocess, sys
process = subprocess.Popen(sys.argv[2:])
_, status, usage = os.wait4(process.pid, 0)
with open(sys.argv[1], "w") as out:
    out.write(str(usage.ru_maxrss))
sys.exit(os.waitstatus_to_exitcode(status))
"""


def peak_rss_mib(command: list[str], **kwargs: object) -> tuple[int, float, bytes]:
    """Run ``command``; its exit code, its own peak resident memory in MiB, and stdout."""
    with tempfile.TemporaryDirectory(prefix="peak-rss-") as tmp, open(os.devnull, "wb") as sink:
        report = Path(tmp) / "maxrss"
        process = subprocess.run([sys.executable, "-c", _LAUNCHER, str(report), *command], stdout=subprocess.PIPE,
                                 stderr=sink, check=False, **kwargs)
        return process.returncode, int(report.read_text()) / 1024, process.stdout
