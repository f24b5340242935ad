"""Read-only output directories, for a user and for root."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest


def read_only(directory: Path) -> list[str]:
    """A command prefix under which ``directory`` is read-only: its permission bits for a user; for root,
    whom permission bits do not stop, a read-only mount over it in a private mount namespace."""
    if os.geteuid() != 0:
        directory.chmod(0o555)
        return []
    prefix = ["unshare", "-m", "sh", "-c", 'mount -t tmpfs -o ro tmpfs "$0" && exec "$@"', str(directory)]
    if shutil.which("unshare") is None or subprocess.run([*prefix, "true"], capture_output=True).returncode:
        pytest.skip("running as root without unshare -m: no way to make a directory read-only")
    return prefix
