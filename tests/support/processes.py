"""A command measured on its own: exit code, output, CPU time and peak resident memory of the child alone.

On Linux a child's ``ru_maxrss`` starts at the RSS its parent had when it forked (the kernel carries the
pre-exec high-water mark over), so measured straight from pytest (150-350 MiB, growing with the tests run
before) it reports pytest, not the command. A ~10 MiB launcher runs the command and reports its usage:
the one way every test here measures a command (``measured_run``), and the address-space caps beside it.
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

_LAUNCHER = """
import os, resource, subprocess, sys
limit = int(sys.argv[2])
cap = (lambda: resource.setrlimit(resource.RLIMIT_AS, (limit, limit))) if limit else None
process = subprocess.Popen(sys.argv[3:], preexec_fn=cap)
_, status, usage = os.wait4(process.pid, 0)
with open(sys.argv[1], "w") as out:
    out.write(f"{usage.ru_utime + usage.ru_stime} {usage.ru_maxrss}")
sys.exit(os.waitstatus_to_exitcode(status))
"""


@dataclass(frozen=True)
class Measured:
    code: int
    stdout: bytes
    stderr: bytes
    cpu_seconds: float   # user + system of the command alone
    peak_rss: int        # bytes, of the command alone


class StillRunning(Exception):
    """The command ran past its timeout (it and its children were killed)."""


def measured_run(command: Sequence[object], *, env: dict[str, str] | None = None, cwd: Path | None = None,
                 address_space: int | None = None, timeout: float = 120.0) -> Measured:
    """Run ``command`` through the launcher (``address_space``: an RLIMIT_AS cap on the command, bytes)."""
    with tempfile.TemporaryDirectory(prefix="measured-") as tmp:
        report, out, err = Path(tmp) / "usage", Path(tmp) / "out", Path(tmp) / "err"
        with out.open("wb") as stdout, err.open("wb") as stderr:
            process = subprocess.Popen([sys.executable, "-c", _LAUNCHER, str(report), str(address_space or 0),
                                        *map(str, command)], stdout=stdout, stderr=stderr, cwd=cwd, env=env,
                                       start_new_session=True)
            try:
                process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
                raise StillRunning(f"{' '.join(map(str, command))} still running after {timeout:.0f} s") from None
        cpu_seconds, max_rss = report.read_text().split()
        return Measured(process.returncode, out.read_bytes(), err.read_bytes(), float(cpu_seconds),
                        int(max_rss) * 1024)


@contextlib.contextmanager
def memory_cap(extra: int = 1536 * 1024**2) -> Iterator[None]:
    """Cap this process's address space at its current size + ``extra`` for the duration: a regression
    raises MemoryError here instead of taking the machine (one did, at 24 GB)."""
    size = next(int(line.split()[1]) * 1024 for line in Path("/proc/self/status").read_text().splitlines()
                if line.startswith("VmSize:"))
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (size + extra, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
