"""The rate the fit reads: a demonstration longer than MAX_FIT_SAMPLES is fitted on every k-th sample.

Core module (numpy only). Section 2.1 never needs a long log's full rate: the RIP search (2.1.1)
already reads a copy decimated to rip_search.MAX_SEARCH_SAMPLES and refines each tuple among the
+-(stride - 1) samples around it; segmentation (2.1.3) resamples every subtrajectory to a fixed
number of points (``samples_per_segment``, 100) before the mixture fit (2.1.4); calibration scores the
demonstrations' mean log-likelihood per sample. So a 1-hour trace at 1 kHz (3.6 M samples) is fitted
at 250 Hz (stride 4): the RIP search reads the samples it reads at full rate (:func:`fit_stride`),
each RIP is refined to 4 ms instead of 1 ms, and every subtrajectory is interpolated from a 4 ms grid
instead of 1 ms. A demonstration of MAX_FIT_SAMPLES samples or fewer is
returned as it is (the same object), so every model of a shorter log is byte-identical to before
(tests/characterise/test_fit_rate.py). See docs/design.md, "The fit's rate on long logs".
"""

from __future__ import annotations

import numpy as np

from ripcli.characterise.rip_search import MAX_SEARCH_SAMPLES
from ripcli.core.demonstration import Demonstration

__all__ = ["MAX_FIT_SAMPLES", "fit_indices", "fit_stride", "for_the_fit"]

MAX_FIT_SAMPLES = 1_000_000  # a demonstration's samples the fit reads at most (3 x 1e6: 322 MB peak, measured)


def fit_stride(n_samples: int, max_samples: int = MAX_FIT_SAMPLES) -> int:
    """The stride k >= 1 that leaves at most ``max_samples`` of ``n_samples`` samples (0, k, 2k, ...).

    Where it costs at most twice the least such stride, k divides the RIP search's own stride
    s = ceil(n / MAX_SEARCH_SAMPLES): the search's decimated copy of the fit's copy (stride
    ceil(ceil(n / k) / MAX_SEARCH_SAMPLES) = s / k) is then the very samples it reads at full rate, so
    every candidate is found where it was; only the refinement around each (+-(s - 1) samples) reads
    1 sample in k.
    """
    if max_samples < 2:
        raise ValueError(f"max_samples must be >= 2, got {max_samples}")
    if n_samples <= max_samples:
        return 1
    least = -(-n_samples // max_samples)  # ceil(n / max): ceil(n / k) samples for stride k
    search = -(-n_samples // MAX_SEARCH_SAMPLES)
    divisor = next((k for k in range(least, 2 * least + 1) if search % k == 0), None)
    return least if divisor is None else divisor


def fit_indices(n_samples: int, max_samples: int = MAX_FIT_SAMPLES) -> np.ndarray:
    """The samples the fit reads: 0, k, 2k, ... (the last k - 1 samples at most are left out)."""
    return np.arange(0, n_samples, fit_stride(n_samples, max_samples))


def for_the_fit(demo: Demonstration, max_samples: int = MAX_FIT_SAMPLES) -> Demonstration:
    """``demo`` itself when it has at most ``max_samples`` samples, else a copy of every k-th sample
    (:func:`fit_indices`): times, positions and the tool's orientations; fiducials, start and metadata
    as they were."""
    if demo.n_samples <= max_samples:
        return demo
    keep = fit_indices(demo.n_samples, max_samples)
    return Demonstration(times=demo.times[keep], positions=demo.positions[keep], fiducials=demo.fiducials,
                         start_ns=demo.start_ns, metadata=demo.metadata,
                         orientations=None if demo.orientations is None else demo.orientations[keep])
