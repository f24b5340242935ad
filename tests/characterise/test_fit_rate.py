"""The fit's rate on long logs (ripcli.characterise.fit_rate): nothing changes up to MAX_FIT_SAMPLES, a
longer log is fitted on 1 sample in k, read one log at full rate at a time (memory bounded), and the
model fitted on the decimated logs finds what the full-rate one finds."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ripcli.api.characterise import characterise_logs
from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.characterise.fit_rate import MAX_FIT_SAMPLES, fit_indices, fit_stride, for_the_fit
from ripcli.characterise.rip_search import MAX_SEARCH_SAMPLES
from ripcli.core.demonstration import Demonstration
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import dumps_model
from ripcli.simulate import scenarios

ROOT = Path(__file__).resolve().parents[2]


@settings(max_examples=300, deadline=None)
@given(n=st.integers(2, 20_000_000), cap=st.integers(2, 2_000_000))
def test_fit_indices_are_a_fixed_stride_at_most_the_cap_and_keep_the_search_grid(n: int, cap: int) -> None:
    keep = fit_indices(n, cap)
    stride = fit_stride(n, cap)
    least = -(-n // cap)  # ceil: the least stride that leaves <= cap samples
    assert keep[0] == 0 and keep[-1] >= n - stride and len(keep) <= cap
    assert np.all(np.diff(keep) == stride)
    if n <= cap:
        assert stride == 1 and len(keep) == n
        return
    assert least <= stride <= 2 * least
    search = -(-n // MAX_SEARCH_SAMPLES)  # the RIP search's stride at full rate
    if stride != least or search % stride == 0:
        assert search % stride == 0
        # the search's stride on the fit's copy, times k, is the full-rate one: the same samples searched
        assert -(-len(keep) // MAX_SEARCH_SAMPLES) * stride == search


def test_a_cap_below_two_samples_is_refused() -> None:
    with pytest.raises(ValueError, match="max_samples must be >= 2, got 1"):
        fit_stride(10, 1)


def fixture_logs() -> list[Path]:
    return sorted((ROOT / "fixtures").rglob("*.mcap"))


@pytest.mark.parametrize("scenario", ["line-drawing", "turned-3", "detour-3", "reach-2", "loop-3d-30", "pour"])
def test_demonstrations_up_to_the_cap_are_fitted_as_they_are(scenario: str) -> None:
    # the same object: every model of a log of <= MAX_FIT_SAMPLES samples is the model it was
    for seed in range(3):
        demo = scenarios.synthesise(scenario, rng=np.random.default_rng(seed), variant=scenarios.SCENARIOS[scenario][0])
        assert for_the_fit(demo) is demo
        assert for_the_fit(demo, demo.n_samples) is demo
    for path in fixture_logs():
        demo = mcap_io.read_demonstration(path) if "bag" not in path.name else None
        if demo is not None:
            assert demo.n_samples <= MAX_FIT_SAMPLES and for_the_fit(demo) is demo


def test_the_fixtures_model_is_the_same_with_or_without_a_cap_above_their_length() -> None:
    logs = sorted((ROOT / "fixtures" / "line-drawing").glob("demo-*.mcap"))
    config = CharacteriseConfig()
    kept = characterise_logs(logs, name="line-drawing", seed=0, config=config)
    unlimited = characterise_logs(logs, name="line-drawing", seed=0, config=config, max_fit_samples=10**9)
    assert dumps_model(kept.model) == dumps_model(unlimited.model)
    assert all("fit_stride" not in log for log in kept.model.provenance["logs"])


def stretched(n: int, seed: int) -> Demonstration:
    """A line-drawing take (seed ``seed``) stretched to n samples at 1 kHz, with 0.02 mm sensor noise."""
    demo = scenarios.synthesise("line-drawing", rng=np.random.default_rng(seed))
    times = np.arange(n) / 1000.0
    source = times * (demo.times[-1] / times[-1])
    positions = np.column_stack([np.interp(source, demo.times, demo.positions[:, k]) for k in range(3)])
    positions += np.random.default_rng(seed + 100).normal(scale=2e-5, size=positions.shape)
    return Demonstration(times=times, positions=positions, fiducials=demo.fiducials,
                         start_ns=1_700_000_000_000_000_000)


@pytest.mark.parametrize("n", [40_000, 60_000])
def test_a_decimated_fit_finds_the_full_rate_fits_rips(n: int) -> None:
    # 3 takes fitted at full rate and at 1 in 4 (or 3): the same candidates, verdicts and RIPs within 2 mm
    demos = [stretched(n, seed) for seed in range(3)]
    config = CharacteriseConfig(calibrate=False)
    full = characterise(demos, config, rng=np.random.default_rng(0))
    cut = characterise([for_the_fit(d, n // 4 + 1) for d in demos], config, rng=np.random.default_rng(0))
    assert [(v.rip.fiducials, v.reason) for v in cut.verdicts] == [(v.rip.fiducials, v.reason) for v in full.verdicts]
    assert [r.fiducials for r in cut.model.rips] == [r.fiducials for r in full.model.rips]
    for a, b in zip(cut.model.rips, full.model.rips, strict=True):
        assert np.linalg.norm(np.subtract(a.offset, b.offset)) < 2e-3
        assert abs(a.normalised_time - b.normalised_time) < 0.01
    assert len(cut.model.segments) == len(full.model.segments)
    for a, b in zip(cut.model.segments, full.model.segments, strict=True):
        assert abs(a.duration_mean - b.duration_mean) < 0.01 * b.duration_mean


def test_characterising_long_logs_holds_one_at_full_rate(tmp_path: Path) -> None:
    # 3 logs of 150,000 samples capped at 15,000: the fit's memory is the decimated logs' plus one log read
    logs = []
    for seed in range(3):
        path = tmp_path / f"take-{seed}.mcap"
        mcap_io.write_demonstration(path, stretched(150_000, seed))
        logs.append(path)
    config = CharacteriseConfig(calibrate=False)
    messages: list[str] = []

    def peak(cap: int) -> float:
        tracemalloc.start()
        try:
            characterise_logs(logs, name="long", seed=0, config=config, max_fit_samples=cap, warn=messages.append)
            return tracemalloc.get_traced_memory()[1] / 2**20
        finally:
            tracemalloc.stop()

    capped = peak(15_000)
    # the three logs' samples alone are 14.4 MB at full rate, and the fit at full rate holds several
    # times that; capped, one log at full rate (4.8 MB) is held at a time beside the fit's copies
    assert capped < 25.0, f"{capped:.1f} MB"
    # the least stride 10 does not divide the search's 75; 15 does
    assert (fit_stride(150_000, 15_000), len(fit_indices(150_000, 15_000))) == (15, 10_000)
    assert sum("150,000 samples; the fit reads 1 sample in 15 (10,000, at most 15,000 a log)" in m
               for m in messages) == 3
