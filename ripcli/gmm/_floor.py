r"""Step 3 of section 2.1.4: the eigenvalue floor, and the ridge a physical floor adds before it.

:func:`floor_eigenvalues` raises every eigenvalue below the floor to it: the exact maximiser of the
M-step objective (eq. 11) under lambda_min(Sigma) >= floor, so EM stays monotone. A vector floor f
(one variance per column, e.g. s^2 and m^2) floors Sigma >= diag(f) instead, after the additive
ridge ``RIDGE_SHARE`` of f's spatial columns. The downdated leave-one-out M-step, structure
selection and the starts make their covariances a component's through :func:`regularised_scatter` (ridge,
then the floor, block by block); EM's M-step adds the ridge itself (:func:`ridge_floor`) and calls
:func:`floor_structured`.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray

# A vector (physical) floor f's spatial columns also enter every M-step as an additive ridge: Sigma =
# S + RIDGE_SHARE diag(0, f_x, ...) before the floor. 1/2 of (1 mm)^2 is 2 x (0.5 mm)^2, the variance of
# two independent measurement errors (a new log's and its anchor's; docs/design.md, "The ridge").
RIDGE_SHARE = 0.5


def _floor(covariances: FloatArray, min_eigenvalue: float | FloatArray) -> FloatArray:
    """Raise each covariance to the floor: scalar f, Sigma >= f I; vector f (D,), Sigma >= diag(f) (Loewner)."""
    if np.ndim(min_eigenvalue) == 0:
        return _floor_scalar(covariances, float(min_eigenvalue))
    floor = np.asarray(min_eigenvalue, dtype=np.float64)
    if not _floor_binds(covariances, floor):  # fast path, as for a scalar floor
        return covariances
    # in coordinates scaled by sqrt(f) the floor is the identity: floor the eigenvalues there at 1
    root = np.sqrt(floor)
    outer = root[:, None] * root[None, :]
    white = covariances / outer
    eigenvalues, eigenvectors = np.linalg.eigh(white)
    low = eigenvalues[:, 0] < 1.0
    if not low.any():
        return covariances
    rebuilt = np.matmul(eigenvectors * np.maximum(eigenvalues, 1.0)[:, None, :], eigenvectors.transpose(0, 2, 1))
    rebuilt = 0.5 * (rebuilt + rebuilt.transpose(0, 2, 1)) * outer
    return np.where(low[:, None, None], rebuilt, covariances)


def _floor_scalar(covariances: FloatArray, min_eigenvalue: float) -> FloatArray:
    if not _floor_binds(covariances, min_eigenvalue):
        return covariances
    eigenvalues, eigenvectors = np.linalg.eigh(covariances)
    low = eigenvalues[:, 0] < min_eigenvalue  # eigh sorts ascending
    if not low.any():
        return covariances
    rebuilt = np.matmul(eigenvectors * np.maximum(eigenvalues, min_eigenvalue)[:, None, :],
                        eigenvectors.transpose(0, 2, 1))
    rebuilt = 0.5 * (rebuilt + rebuilt.transpose(0, 2, 1))
    return np.where(low[:, None, None], rebuilt, covariances)


def _floor_binds(covariances: FloatArray, floor: float | FloatArray) -> bool:
    """False when Sigma - f I (scalar f) or Sigma - diag(f) (vector f) has a Cholesky factor for every
    matrix of the stack (K, D, D): all its eigenvalues are above the floor, which leaves it unchanged.

    A diagonal entry Sigma_ii <= f_i answers True without the factorisation, which nearly every floor in
    EM fails (a component at the floor stays there) at about the cost of the eigendecomposition that
    follows. The answer is the factorisation's own: Sigma_ii - f_i rounds to <= 0 (a rounded difference
    has the sign of the exact one), and every Cholesky algorithm computes pivot i as that entry minus
    squares, each subtraction rounding to no more than it started from (fused multiply-add or not), so
    pivot i, if reached, is <= 0 and the factorisation fails.
    """
    if np.any(np.diagonal(covariances, axis1=1, axis2=2) <= floor):
        return True
    shift = np.diag(floor) if np.ndim(floor) else floor * np.eye(covariances.shape[-1])
    try:
        np.linalg.cholesky(covariances - shift)
        return False
    except np.linalg.LinAlgError:
        return True


def floor_eigenvalues(covariances: FloatArray, min_eigenvalue: float | FloatArray) -> FloatArray:
    r"""Step 3: raise every eigenvalue of each covariance below ``min_eigenvalue`` to it.

    Sigma = V diag(lambda) V^T becomes V diag(max(lambda, floor)) V^T; a covariance whose eigenvalues
    are all >= the floor is returned unchanged (bit for bit). This is also the exact maximiser of the
    M-step objective under the constraint lambda_min(Sigma) >= floor, so EM stays monotone with it.

    covariances : ndarray of shape (K, D, D), symmetric; min_eigenvalue > 0 in data units squared.
    A vector floor f of shape (D,) (one variance per column, e.g. s^2 and m^2) floors
    Sigma >= diag(f) instead: the same operation in coordinates scaled by sqrt(f), so still the exact
    constrained M-step.
    Returns a new (K, D, D) array.
    """
    covs = np.array(covariances, dtype=np.float64, copy=True)
    if covs.ndim != 3 or covs.shape[1] != covs.shape[2]:
        raise ValueError(f"`covariances` must have shape (K, D, D), got {covs.shape}.")
    check_floor(min_eigenvalue, covs.shape[1])
    if not np.all(np.isfinite(covs)):
        raise ValueError("`covariances` has non-finite values.")
    return _floor(covs, min_eigenvalue if np.ndim(min_eigenvalue) else float(min_eigenvalue))


def check_floor(min_eigenvalue: float | FloatArray, n_features: int | None = None) -> None:
    values = np.asarray(min_eigenvalue, dtype=np.float64)
    if values.ndim > 1 or (values.ndim == 1 and n_features is not None and values.shape != (n_features,)) \
            or not (np.all(np.isfinite(values)) and np.all(values > 0)) or values.size == 0:
        raise ValueError(f"`min_eigenvalue` must be a finite number > 0 (or one per feature), "
                         f"got {min_eigenvalue!r}.")


def floor_structured(scatter: FloatArray, structure: NDArray[np.bool_] | FloatArray | None,
                      min_eigenvalue: float | FloatArray) -> FloatArray:
    """Step 3's floor on a stack (..., K, D, D), keeping the zeros of ``structure`` (K, D, D; bool or
    0/1; None: every entry free) zero: the floor of a block-diagonal matrix, floored block by block."""
    shape = scatter.shape
    flat = scatter.reshape(-1, shape[-2], shape[-1])
    if structure is None or structure.all():
        return _floor(flat, min_eigenvalue).reshape(shape)
    mask = np.broadcast_to(structure, shape).reshape(flat.shape)
    return (_floor(flat * mask, min_eigenvalue) * mask).reshape(shape)


def ridge_floor(min_eigenvalue: float | FloatArray, n_features: int) -> FloatArray:
    """The M-step's additive ridge (D, D), read-only: RIDGE_SHARE of a vector floor's spatial columns
    (column 0 is time: none), zero for a scalar floor (the relative rule keeps the paper's pure floor)."""
    if np.ndim(min_eigenvalue) == 0:
        return _vector_ridge((0.0,) * n_features, 0.0)
    return _vector_ridge(tuple(np.asarray(min_eigenvalue, dtype=np.float64).tolist()), RIDGE_SHARE)


@functools.lru_cache(maxsize=256)
def _vector_ridge(floor: tuple[float, ...], share: float) -> FloatArray:
    """ridge_floor, built once per floor (every M-step of a fit adds the same one)."""
    shares = np.full(len(floor), share)
    shares[0] = 0.0
    ridge = np.diag(shares * np.array(floor))
    ridge.setflags(write=False)
    return ridge


def regularised_scatter(scatter: FloatArray, structure: NDArray[np.bool_] | FloatArray | None,
                 min_eigenvalue: float | FloatArray) -> FloatArray:
    """An estimated covariance stack (..., D, D) made a component's: the ridge (:func:`ridge_floor`), then step
    3's floor, block by block (:func:`floor_structured`). :func:`_m_step` adds the ridge itself, before a
    component with no responsibility takes back its old covariance."""
    return floor_structured(scatter + ridge_floor(min_eigenvalue, scatter.shape[-1]), structure, min_eigenvalue)
