r"""The tool's orientation compared between two models (``ripcli diff`` on oriented models; issues 30, 32).

Per RIP: the geodesic angle between the two mean rotations (degrees), only when both are in the same
axes (the same ``orientation_frame``: a fiducial's, or the world's), and the change of the spread.

Per segment: the two (t, r) mixtures (``ripcli.model.SegmentOrientation``) live in tangent spaces at their
own base rotations. When the bases are equal (bit for bit) they are compared as they are; otherwise B's is
mapped into A's base, r_A = log(b_A^-1 b_B exp(r_B)), one component at a time by the delta method: the
mean mapped exactly, the covariance through the map's Jacobian at the mean (central differences,
step JACOBIAN_STEP rad), t unchanged. The map is smooth away from a half-turn, so for the few-degree spreads
of a mixture's components it is near-exact (tested against Monte Carlo). Then the same divergences as the
positions (``ripcli.gmm``: Cauchy-Schwarz closed form, Monte Carlo KL), and the largest angle over the
common time (a grid of PATH_TIMES from 0 to the shorter segment's last component mean) between the two
mixtures' regression means (GMR of r given t), along the directions both agree on
(:func:`path_angle_degrees`): the orientation path's change in degrees. Mixtures in
different axes (one in the cup's, one in the segment's) have no common frame: a structural change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ripcli.core import rotations
from ripcli.gmm import GaussianMixture, cauchy_schwarz_divergence, kl_monte_carlo, regress
from ripcli.model import ModelRip, SegmentOrientation

__all__ = ["JACOBIAN_STEP", "OrientationSegmentChange", "in_base", "path_angle_degrees", "rip_orientation_change",
           "segment_orientation_change"]

JACOBIAN_STEP = 1e-6  # rad: the central difference of the base change's Jacobian
PATH_TIMES = 101      # times at which the two orientation paths (GMR means) are compared
AGREED_DEGREES = 10.0  # a direction whose conditional std is within this is one the demonstrations agree on


def rip_orientation_change(a: ModelRip, b: ModelRip) -> tuple[str | None, float | None, float | None]:
    """(status, angle in degrees, spread change in degrees B - A) of a paired RIP's tool orientation.

    status: None (neither RIP has an orientation spread), "both" (both have a mean in the same axes:
    the angle), "frames" (both have a mean, in different axes: no angle), "appeared" / "disappeared"
    (only B's / only A's has a mean), "loose" (both spreads, neither a mean)."""
    if a.orientation_spread is None and b.orientation_spread is None:
        return None, None, None
    spread = None if a.orientation_spread is None or b.orientation_spread is None \
        else float(b.orientation_spread - a.orientation_spread)
    if a.oriented and b.oriented:
        if a.orientation_frame != b.orientation_frame:
            return "frames", None, spread
        assert a.orientation is not None and b.orientation is not None
        return "both", float(np.degrees(rotations.angles(a.orientation, b.orientation))), spread
    if a.oriented:
        return "disappeared", None, spread
    if b.oriented:
        return "appeared", None, spread
    return "loose", None, spread


def in_base(orientation: SegmentOrientation, base: np.ndarray) -> GaussianMixture:
    """The mixture of ``orientation`` over (t, r) moved to the tangent space at ``base`` (module docstring:
    each component by the delta method); the mixture itself when the bases are equal."""
    if np.array_equal(orientation.base, base):
        return orientation.mixture
    mixture = orientation.mixture
    change = rotations.multiply(rotations.conjugate(rotations.unit(base)), orientation.base)  # b_A^-1 b_B

    def mapped(r: np.ndarray) -> np.ndarray:
        return rotations.log(rotations.multiply(change, rotations.exp(r)))

    means = mixture.means.copy()
    covariances = mixture.covariances.copy()
    eye = np.eye(3) * JACOBIAN_STEP
    for k in range(mixture.n_components):
        r = mixture.means[k, 1:]
        means[k, 1:] = mapped(r[None, :])[0]
        jacobian = np.eye(4)
        jacobian[1:, 1:] = ((mapped(r[None, :] + eye) - mapped(r[None, :] - eye)) / (2 * JACOBIAN_STEP)).T
        covariance = jacobian @ mixture.covariances[k] @ jacobian.T
        covariances[k] = 0.5 * (covariance + covariance.T)
    return GaussianMixture(weights=mixture.weights, means=means, covariances=covariances)


def path_angle_degrees(a: GaussianMixture, b: GaussianMixture) -> float:
    """Degrees: the largest, over a common time grid, of the difference between the GMR means of r given t
    of two mixtures in one tangent space, along the directions both agree on: the difference projected on
    the eigenvectors of the mean of their two conditional covariances whose standard deviation is within
    AGREED_DEGREES (recognition's rule for the segment orientation term). A direction in which the
    demonstrations vary widely (the jug's free yaw about the vertical while carried) has no mean worth
    comparing: there two fits of the same behaviour differ by tens of degrees."""
    end = float(min(a.means[:, 0].max(), b.means[:, 0].max()))
    start = float(max(a.means[:, 0].min(), b.means[:, 0].min(), 0.0))
    times = np.linspace(min(start, end), end, PATH_TIMES)
    ra, ca = regress(a, times)
    rb, cb = regress(b, times)
    values, vectors = np.linalg.eigh(0.5 * (ca + cb))
    agreed = np.sqrt(np.maximum(values, 0.0)) <= np.radians(AGREED_DEGREES)
    along = np.einsum("mij,mi->mj", vectors, rb - ra) * agreed
    return float(np.degrees(np.linalg.norm(along, axis=1).max()))


@dataclass(frozen=True)
class OrientationSegmentChange:
    """The orientation mixtures of a paired segment compared.

    how : "same base", "B mapped into A's base (delta method)", or "frames differ" (no comparison)
    cauchy_schwarz : nats; kl_ab, kl_ba : (value, standard error) nats; path_degrees : the largest angle
    between the GMR orientation paths (None when the frames differ)
    """

    how: str
    cauchy_schwarz: float | None
    kl_ab: tuple[float, float] | None
    kl_ba: tuple[float, float] | None
    path_degrees: float | None


def segment_orientation_change(a: SegmentOrientation | None, b: SegmentOrientation | None, *,
                               rng: np.random.Generator, kl_samples: int) -> OrientationSegmentChange | None:
    """The comparison of two segments' orientation mixtures (None when either has none)."""
    if a is None or b is None:
        return None
    if a.frame != b.frame:
        return OrientationSegmentChange("frames differ", None, None, None, None)
    how = "same base" if np.array_equal(a.base, b.base) else "B mapped into A's base (delta method)"
    pa, pb = a.mixture, in_base(b, a.base)
    ab = kl_monte_carlo(pa, pb, rng=rng, n_samples=kl_samples)
    ba = kl_monte_carlo(pb, pa, rng=rng, n_samples=kl_samples)
    return OrientationSegmentChange(how, cauchy_schwarz_divergence(pa, pb), (ab.value, ab.standard_error),
                                    (ba.value, ba.standard_error), path_angle_degrees(pa, pb))
