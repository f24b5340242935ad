"""``cross_validated_structure(vote=...)``: a coarser covariance structure replaces the full one when it
wins on G - 1 groups ("all-but-one", the default) or on at least half ("majority", the priced
selections' vote), checked against scipy's densities of each fold's block maximum-likelihood fit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from ripcli import gmm


def pieces(rng: np.random.Generator, coupled: int, plain: int, n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """(t, x, y) groups: ``coupled`` of them with x and y correlated (0.8), ``plain`` without."""
    rows = []
    for g in range(coupled + plain):
        r = 0.8 if g < coupled else 0.0
        cov = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, r], [0.0, r, 1.0]])
        rows.append(rng.multivariate_normal(np.zeros(3), cov, n))
    order = rng.permutation(coupled + plain)  # the coupled groups anywhere in the labels
    X = np.vstack([rows[g] for g in order])
    return X, np.repeat(np.arange(coupled + plain), n)


def fold_scores(X: np.ndarray, groups: np.ndarray) -> tuple[list, np.ndarray]:
    """Every structure's per-fold held-out log-likelihood (G, P): the fold's ML block fit on the others
    (the tiny floor never binds here), scored by scipy on the fold."""
    partitions = gmm.block_partitions(X.shape[1])
    scores = np.zeros((groups.max() + 1, len(partitions)))
    for g in range(groups.max() + 1):
        train, test = X[groups != g], X[groups == g]
        for p, blocks in enumerate(partitions):
            cov = np.cov(train.T, bias=True) * gmm.block_mask(blocks, X.shape[1])
            scores[g, p] = multivariate_normal(train.mean(axis=0), cov).logpdf(test).sum()
    return partitions, scores


def expected(partitions: list, scores: np.ndarray, needed: int):
    agreed = [p for p in range(len(partitions)) if p == 0 or (scores[:, p] > scores[:, 0]).sum() >= needed]
    return partitions[max(agreed, key=lambda p: scores[:, p].sum())]


@pytest.mark.parametrize("seed", range(6))
def test_each_vote_is_the_brute_force_choice(seed: int) -> None:
    X, groups = pieces(np.random.default_rng([27, seed]), coupled=2, plain=4)
    one = gmm.GaussianMixture(np.ones(1), X.mean(axis=0)[None], np.cov(X.T, bias=True)[None])
    partitions, scores = fold_scores(X, groups)
    assert partitions[0] == ((0, 1, 2),)  # the full covariance is listed first
    majority, all_but_one = expected(partitions, scores, 3), expected(partitions, scores, 5)
    assert gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-10, vote="majority") == (majority,)
    assert gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-10) == (all_but_one,)


def test_majority_drops_a_coupling_four_of_six_demonstrations_lack() -> None:
    """x and y coupled in two of six demonstrations: structures without the coupling win 4 folds of 6,
    a majority but not G - 1; all-but-one keeps the full covariance (6 parameters), majority a coarser one."""
    X, groups = pieces(np.random.default_rng([27, 0]), coupled=2, plain=4)
    one = gmm.GaussianMixture(np.ones(1), X.mean(axis=0)[None], np.cov(X.T, bias=True)[None])
    _, scores = fold_scores(X, groups)
    assert ((scores[:, 1:] > scores[:, :1]).sum(axis=0) == 4).all()  # every coarser structure: 4 of 6
    majority = gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-10, vote="majority")[0]
    assert gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-10) == (((0, 1, 2),),)
    assert gmm.covariance_parameters(majority) < 6


def test_the_votes_agree_at_three_groups() -> None:
    """2 of 3 is both G - 1 and a majority: 3-demonstration models are the same under either vote."""
    for seed in range(4):
        X, groups = pieces(np.random.default_rng([27, 10 + seed]), coupled=1, plain=2)
        one = gmm.GaussianMixture(np.ones(1), X.mean(axis=0)[None], np.cov(X.T, bias=True)[None])
        assert (gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-10, vote="majority")
                == gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-10))


def test_unknown_vote_is_named() -> None:
    X, groups = pieces(np.random.default_rng(0), coupled=1, plain=2, n=20)
    one = gmm.GaussianMixture(np.ones(1), X.mean(axis=0)[None], np.cov(X.T, bias=True)[None])
    with pytest.raises(ValueError, match=r"`vote` must be one of all-but-one, majority, got 'all'"):
        gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-10, vote="all")  # type: ignore[arg-type]
