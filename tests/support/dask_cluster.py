"""A real Dask cluster on 127.0.0.1 for tests: ``dask scheduler`` and ``dask worker`` processes.

Workers run without a nanny, so killing one is final (as when a machine dies), and in a directory of
their own, so a relative log path only works if ripcli resolves it against the client's directory.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from tests.support.processes import measured_run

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


def peak_rss_mib(command: list[str], *, cwd: Path | None = None) -> tuple[int, float, bytes]:
    """Run ``command``; its exit code, its own peak resident memory in MiB (tests.support.processes), stdout."""
    run = measured_run(command, cwd=cwd, timeout=600.0)
    return run.code, run.peak_rss / 1024**2, run.stdout
