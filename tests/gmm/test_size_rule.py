"""The held-out size rule (``fit_mixture(size_rule=...)``, ``gmm.held_out_size``): the one-standard-error
rule by hand, and inside the leave-one-group-out selection against held-out scores computed here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ripcli import gmm


def curves(rng: np.random.Generator, n_demos: int) -> tuple[np.ndarray, np.ndarray]:
    """(t, s, y) rows of curved demonstrations of one movement, and each row's demonstration."""
    rows, labels = [], []
    for i in range(n_demos):
        duration = rng.uniform(0.9, 1.1)
        t = np.linspace(0.0, duration, 60)
        s = t / duration
        y = 0.2 * rng.uniform(0.8, 1.2) * np.sin(2 * np.pi * s) + 0.005 * rng.normal(size=s.size)
        rows.append(np.column_stack([t, s, y]))
        labels.append(np.full(len(t), i))
    return np.vstack(rows), np.concatenate(labels)


def test_one_standard_error_rule_by_hand() -> None:
    # means 1.0, 2.0, 2.2; the best's (size 3) standard error: sd 0.4 / sqrt(3) = 0.231 > 2.2 - 2.0
    scores = {1: np.array([1.0, 1.2, 0.8]), 2: np.array([2.0, 2.6, 1.4]), 3: np.array([2.2, 2.6, 1.8])}
    assert gmm.held_out_size(scores, "best") == 3
    assert gmm.held_out_size(scores, "one-se") == 2
    scores[2] = np.array([1.9, 2.5, 1.3])  # 0.3 below the best: outside its 0.231
    assert gmm.held_out_size(scores, "one-se") == 3
    tied = {2: np.array([1.0, 2.0]), 1: np.array([1.0, 2.0])}
    assert gmm.held_out_size(tied, "best") == 1 == gmm.held_out_size(tied, "one-se")


def test_unknown_size_rule_is_named() -> None:
    with pytest.raises(ValueError, match=r"`size_rule` must be one of best, one-se, got 'smallest'"):
        gmm.held_out_size({1: np.zeros(3)}, "smallest")  # type: ignore[arg-type]
    X, labels = curves(np.random.default_rng(0), 3)
    with pytest.raises(ValueError, match=r"`size_rule` must be one of best, one-se, got 'bic'"):
        gmm.fit_mixture(X, rng=np.random.default_rng(0), groups=labels, size_rule="bic")  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_se_keeps_the_smallest_size_within_a_standard_error_of_the_best(seed: int) -> None:
    X, labels = curves(np.random.default_rng(seed), 10)
    floor = np.array([0.02, 0.01, 0.002]) ** 2
    fits = {rule: gmm.fit_mixture(X, rng=np.random.default_rng(seed), floor=floor, n_effective=10 * 11.0,
                                  groups=labels, size_rule=rule, max_outer=20) for rule in ("best", "one-se")}
    # the held-out scores of every size the selection weighed, recomputed from its mixtures
    scores = {m.n_components: gmm.held_out_by_group(X, labels, m, min_eigenvalue=floor)
              for m in fits["one-se"].by_size}
    means = {k: float(np.mean(v)) for k, v in scores.items()}
    top = max(means, key=means.get)
    error = float(np.std(scores[top], ddof=1)) / math.sqrt(len(scores[top]))
    expected = min(k for k, mean in means.items() if mean >= means[top] - error)
    assert fits["one-se"].n_components == expected
    assert fits["best"].n_components == top > expected  # on these curves the rule trims components
    assert len(fits["one-se"].by_size) >= 3  # the curves need several components: the rule had a choice
