"""Hand-made behaviour models (mixtures along known routes) and the two-fiducial scene they are
reproduced in, shared by the reproduction tests and the reproduce command's tests."""

from __future__ import annotations

import numpy as np

from ripcli.core.normalisation import FULL, TRANSLATE
from ripcli.gmm import GaussianMixture
from ripcli.model import DISPLACEMENT, BehaviourModel, ModelRip, SegmentModel

NOISE = 0.002     # m, lateral std of the hand-made demonstrations
BUMP = 0.05       # m, sideways bow of the arc route
DURATION = 2.0    # s
SCENE = {"a": np.array([0.0, 0.0, 0.1]), "b": np.array([0.3, 0.1, 0.1])}


def chain_mixture(route, duration: float, n_components: int, noise: float, n: int = 400) -> GaussianMixture:
    """A mixture over (t, position) along ``route(s)``, s in [0, 1] at t = s * duration.

    The route's samples are cut into consecutive chunks, one component per chunk (its mean and
    covariance), with ``noise``^2 added to the spatial variances: what EM gives for a tube of
    demonstrations of that width around the route.
    """
    s = np.linspace(0.0, 1.0, n)
    samples = np.column_stack([s * duration, route(s)])
    d = samples.shape[1]
    means, covariances = [], []
    for chunk in np.array_split(np.arange(n), n_components):
        block = samples[chunk]
        means.append(block.mean(axis=0))
        covariances.append(np.cov(block.T, bias=True) + np.diag([1e-6, *([noise**2] * (d - 1))]))
    return GaussianMixture(np.full(n_components, 1.0 / n_components), np.array(means), np.array(covariances))


def join_mixtures(*mixtures: GaussianMixture) -> GaussianMixture:
    """Equal-weight union of mixtures (e.g. two routes)."""
    weights = np.concatenate([m.weights for m in mixtures]) / len(mixtures)
    return GaussianMixture(weights, np.vstack([m.means for m in mixtures]),
                           np.vstack([m.covariances for m in mixtures]))


def arc(sign: float = 1.0, bump: float = BUMP):
    """The normalised (FULL) arc from (0, 0, 0) to (1, 0, 0), bowing sideways by ``bump`` m."""
    return lambda s: np.column_stack([s, sign * bump * np.sin(np.pi * s), np.zeros_like(s)])


def lift(s: np.ndarray) -> np.ndarray:
    """A TRANSLATE tail: 5 cm straight up from the last RIP."""
    return np.column_stack([np.zeros_like(s), np.zeros_like(s), 0.05 * s])


def rips_ab() -> tuple[ModelRip, ...]:
    return (ModelRip(DISPLACEMENT, ("a",), np.zeros(3), None, 0.001, 0.0),
            ModelRip(DISPLACEMENT, ("b",), np.zeros(3), None, 0.001, 0.8))


def model_of(*segments: SegmentModel, rips: tuple[ModelRip, ...] | None = None) -> BehaviourModel:
    return BehaviourModel(name="test", n_dims=3, fiducials=("a", "b"),
                          rips=rips_ab() if rips is None else rips, segments=segments)


def arc_model(*, tail: bool = True, mixture: GaussianMixture | None = None) -> BehaviourModel:
    """RIP 0 (at fiducial a) -> arc -> RIP 1 (at b) [-> 5 cm lift]."""
    main = SegmentModel(0, 1, FULL, DURATION, 0.1, mixture or chain_mixture(arc(), DURATION, 8, NOISE))
    segments = [main]
    if tail:
        segments.append(SegmentModel(1, None, TRANSLATE, 0.5, 0.05, chain_mixture(lift, 0.5, 3, NOISE)))
    return model_of(*segments)


def bimodal_model() -> BehaviourModel:
    """Half the demonstrations bow left of the line a -> b, half right: the middle is empty."""
    mixture = join_mixtures(chain_mixture(arc(+1.0), DURATION, 8, NOISE),
                            chain_mixture(arc(-1.0), DURATION, 8, NOISE))
    return model_of(SegmentModel(0, 1, FULL, DURATION, 0.1, mixture))
