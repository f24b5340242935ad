"""The model file's JSON schema (docs/model.schema.json) and random Gaussian mixtures to fill models with."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ripcli.gmm import GaussianMixture

SCHEMA = json.loads((Path(__file__).parents[2] / "docs" / "model.schema.json").read_text())


def random_mixture(rng: np.random.Generator, k: int, n: int) -> GaussianMixture:
    weights = rng.dirichlet(np.ones(k))
    means = rng.normal(size=(k, n))
    factors = rng.normal(size=(k, n, n))
    covariances = factors @ factors.transpose(0, 2, 1) + 0.1 * np.eye(n)
    return GaussianMixture(weights=weights, means=means, covariances=covariances)
