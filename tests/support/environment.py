"""The test environment: the ripcli command the subprocess tests run, and skips that CI refuses.

Subprocess tests run ``python -m ripcli`` with the interpreter running the tests (tests/conftest.py
puts this tree first on PYTHONPATH, so a child imports the code under test, never another install);
a test that needs an executable named ``ripcli`` on PATH gets a shim from :func:`ripcli_bin`.
"""

from __future__ import annotations

import functools
import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RIPCLI = [sys.executable, "-m", "ripcli"]


@functools.cache
def ripcli_bin() -> Path:
    """A directory (one per session) holding an executable ``ripcli`` that execs ``python -m ripcli``,
    to put first on PATH."""
    directory = Path(tempfile.mkdtemp(prefix="ripcli-bin-"))
    shim = directory / "ripcli"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m ripcli "$@"\n')
    shim.chmod(0o755)
    return directory


def in_ci() -> bool:
    return os.environ.get("CI", "") not in ("", "0", "false")


def environment_skip(reason: str) -> None:
    """Skip for a missing tool or package; under CI=1 the conftest hook turns it into a failure."""
    pytest.skip(reason)
