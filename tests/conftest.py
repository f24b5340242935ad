"""Shared fixtures: a seeded generator per test and a deterministic hypothesis profile in CI."""

from __future__ import annotations

import builtins
import os
import warnings
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

SEED = int(os.environ.get("RIPCLI_TEST_SEED", "20261212"))

settings.register_profile(
    "ci", derandomize=True, database=None, deadline=None, max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("fuzz", deadline=None, max_examples=5000, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_report_header(config: pytest.Config) -> str:
    return f"ripcli test seed: {SEED} (set RIPCLI_TEST_SEED to change)"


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
    from tests.dask_cluster import dask_cluster

    with dask_cluster(tmp_path_factory.mktemp("cluster")) as running:
        yield running


def calibrated_line_drawing(rng: np.random.Generator):
    """A line-drawing model of three 100-Hz demonstrations drawn from ``rng``, with 20 outer iterations:
    (the model without calibration, the model with its leave-one-out calibration)."""
    from ripcli import characterise as pipeline
    from ripcli import recognise as recognition
    from ripcli.simulate import scenarios

    demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(3)]
    config = pipeline.CharacteriseConfig(iterations=20, calibrate=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.characterise(demos, config, rng=np.random.default_rng(SEED), name="line-drawing")
        calibration = recognition.calibration_from_held_out(
            demos, result.model, result.segments,
            lambda segment, i: pipeline.fit_segment(segment, config, np.random.default_rng([SEED, i]), i).mixture)
    return result.model, replace(result.model, calibration=calibration)
