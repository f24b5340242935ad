"""Under CI=1 an environment skip fails (tests/conftest.py's hook); outside CI it skips."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CASES = '''
import pytest

def test_a_missing_tool():
    pytest.skip("jq is not installed")

@pytest.mark.skipif(True, reason="needs a tool")
def test_a_skip_marker():
    pass

@pytest.mark.may_skip_in_ci("not the environment's")
def test_an_allowed_skip():
    pytest.skip("a documented reason")
'''


def run(tmp_path: Path, ci: str | None) -> str:
    (tmp_path / "test_cases.py").write_text(CASES)
    env = {k: v for k, v in os.environ.items() if k != "CI"} | ({"CI": ci} if ci is not None else {})
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.conftest",
                           "-o", "markers=may_skip_in_ci(reason): allowed", "--rootdir", str(tmp_path),
                           str(tmp_path / "test_cases.py")], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    return done.stdout.strip().splitlines()[-1]


def test_under_ci_an_environment_skip_fails(tmp_path: Path) -> None:
    # the skip() call fails, the skipif marker errors (at setup), the marked one still skips
    assert run(tmp_path, "1").startswith("1 failed, 1 skipped, 1 error in ")


def test_outside_ci_it_skips(tmp_path: Path) -> None:
    assert run(tmp_path, None).startswith("3 skipped")
