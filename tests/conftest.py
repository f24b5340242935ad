"""Shared fixtures: a seeded generator per test and a deterministic hypothesis profile in CI.

Subprocesses run this tree's ripcli (the tree goes first on PYTHONPATH). Under CI=1 a skipped test
fails instead (a missing tool, package or executable is the environment's defect, not the code's
pass), unless it is marked ``may_skip_in_ci`` with the reason the skip is not the environment's.
"""

from __future__ import annotations

import builtins
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from tests.support.environment import ROOT, in_ci
from tests.support.seed import SEED

os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])

settings.register_profile(
    "ci", derandomize=True, database=None, deadline=None, max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("fuzz", deadline=None, max_examples=5000, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_report_header(config: pytest.Config) -> str:
    return f"ripcli test seed: {SEED} (set RIPCLI_TEST_SEED to change)" + \
        ("; CI=1: skips fail" if in_ci() else "")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    report = outcome.get_result()
    if not (in_ci() and report.skipped) or hasattr(report, "wasxfail") or item.get_closest_marker("may_skip_in_ci"):
        return
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    report.outcome = "failed"
    report.longrepr = f"CI=1: a test may not skip for its environment ({reason}); provide what it needs"


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded generator for each test."""
    return np.random.default_rng(SEED)


@pytest.fixture
def hide_package(monkeypatch: pytest.MonkeyPatch):
    """``hide_package("rosbags")``: importing that package raises ImportError, as without its extra."""
    real_import = builtins.__import__

    def hide(prefix: str) -> None:
        def guarded(name: str, *args: object, **kwargs: object) -> object:
            if name.startswith(prefix):
                raise ImportError(name)
            return real_import(name, *args, **kwargs)

        monkeypatch.setattr(builtins, "__import__", guarded)

    return hide


@pytest.fixture(scope="session")
def cluster(tmp_path_factory: pytest.TempPathFactory):
    """A real Dask cluster (a scheduler and two workers on 127.0.0.1), shared by the fleet tests."""
    from tests.support.dask_cluster import dask_cluster

    with dask_cluster(tmp_path_factory.mktemp("cluster")) as running:
        yield running
