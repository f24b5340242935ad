"""Builders for the route tests: detour demonstration sets, their models, and an independent mode finder.

The modes of p(x | T) are found here by scipy (Nelder-Mead on the conditional density written out from
the mixture's parameters with scipy.stats), not by ripcli.reproduce's fixed-point iteration, so a test
that counts them does not trust the code under test.
"""

from __future__ import annotations

import statistics
import warnings
from functools import cache

import numpy as np
from scipy.optimize import minimize
from scipy.stats import multivariate_normal

from ripcli import characterise as pipeline
from ripcli.api.record import synthesise_set
from ripcli.core.demonstration import Demonstration
from ripcli.gmm import GaussianMixture
from ripcli.simulate import detour


@cache
def demonstration_set(scenario: str, variant: str, n: int, seed: int) -> tuple[Demonstration, ...]:
    return tuple(synthesise_set(scenario, n=n, seed=seed, variant=variant, rate=100.0))


@cache
def characterised(scenario: str, variant: str, n: int, seed: int, selection: str = "loo",
                  routes: bool = True) -> pipeline.Characterisation:
    config = pipeline.CharacteriseConfig(calibrate=False, selection=selection, **({} if routes else {"routes": False}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pipeline.characterise(demonstration_set(scenario, variant, n, seed), config,
                                     rng=np.random.default_rng(1))


def route_labels(demos: tuple[Demonstration, ...], scenario: str) -> list[int]:
    """Each demonstration's ground-truth route (its metadata), as an index into detour.ROUTES[scenario]."""
    names = [name for name, _ in detour.ROUTES[scenario]]
    return [names.index(demo.metadata["ground_truth"]["route"]) for demo in demos]


def median_clearance(demos: tuple[Demonstration, ...]) -> float:
    """m, the demonstrations' median least distance from the post's axis, each in its own scene."""
    return statistics.median(
        float(detour.post_distances(d.positions, d.metadata["ground_truth"]["post"],
                                    d.metadata["ground_truth"].get("post_height")).min()) for d in demos)


def conditional_log_density(mixture: GaussianMixture, t: float, x: np.ndarray) -> float:
    """log p(x, T = t) written out from the parameters (independent of ripcli.gmm's kernels)."""
    values = [np.log(w) + multivariate_normal(mean=m, cov=c).logpdf(np.concatenate([[t], x]))
              for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True) if w > 0]
    return float(np.logaddexp.reduce(values))


def climb(mixture: GaussianMixture, t: float, start: np.ndarray) -> np.ndarray:
    """A local maximum of p(x | T = t) over x reached from ``start`` (scipy Nelder-Mead, tight tolerances)."""
    result = minimize(lambda x: -conditional_log_density(mixture, t, x), start, method="Nelder-Mead",
                      options={"xatol": 1e-6, "fatol": 1e-9, "maxiter": 4000})
    return result.x


def separated_time(segment: object, labels: list[int]) -> tuple[float, list]:
    """The resampled index where the routes' pieces lie farthest apart across the chord (the columns after
    the first: timing moves pieces along it) -- the largest least distance between two pieces of
    different routes --, its time (s, mean over the pieces), and per route the pieces' normalised
    positions there."""
    from ripcli.characterise import resample_piece

    rows = np.stack([resample_piece(piece, 101) for piece in segment.pieces])          # (N, 101, 1 + d)
    lateral = rows[:, :, 2:]
    apart = np.array(labels)[:, None] != np.array(labels)[None, :]
    gaps = np.linalg.norm(lateral[:, None] - lateral[None, :], axis=3)                  # (N, N, 101)
    j = int(np.argmax(np.where(apart[:, :, None], gaps, np.inf).min(axis=(0, 1))))
    routes = sorted(set(labels))
    return float(rows[:, j, 0].mean()), [rows[[i for i, lab in enumerate(labels) if lab == r], j, 1:] for r in routes]
