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
    with pytest.raises(ValueError, match=r"`size_rule` must be one of best, one-se, per-double, got 'smallest'"):
        gmm.held_out_size({1: np.zeros(3)}, "smallest")  # type: ignore[arg-type]
    X, labels = curves(np.random.default_rng(0), 3)
    with pytest.raises(ValueError, match=r"`size_rule` must be one of best, one-se, per-double, got 'bic'"):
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


def test_per_double_rule_by_hand() -> None:
    """Each double must buy ``cost`` nats per demonstration: mean x observations - cost x doubles."""
    scores = {1: np.array([1.0, 1.2, 0.8]), 2: np.array([2.0, 2.2, 1.8]), 3: np.array([2.3, 2.5, 2.1])}
    doubles = {1: 9, 2: 24, 3: 39}
    # 10 observations a demonstration: 1 -> 2 buys 10 nats for 15 doubles, 2 -> 3 buys 3 nats for 15
    # values at cost 0.5: 10 - 4.5 = 5.5, 20 - 12 = 8.0, 23 - 19.5 = 3.5  -> 2
    assert gmm.held_out_size(scores, "per-double", doubles=doubles, observations=10.0, cost=0.5) == 2
    # cost 0.1: 9.1, 17.6, 19.1 -> 3 (the highest mean, as "best" takes)
    assert gmm.held_out_size(scores, "per-double", doubles=doubles, observations=10.0, cost=0.1) == 3
    assert gmm.held_out_size(scores, "best") == 3
    # cost 1.0: 1, -4, -16 -> 1
    assert gmm.held_out_size(scores, "per-double", doubles=doubles, observations=10.0, cost=1.0) == 1
    # a tie (2 -> 3 buys exactly its price; binary-exact numbers) keeps the smaller: 16 - 6 = 19.75 - 9.75
    tied = {3: np.array([2.46875]), 2: np.array([2.0])}
    assert gmm.held_out_size(tied, "per-double", doubles={2: 24, 3: 39}, observations=8.0, cost=0.25) == 2
    with pytest.raises(ValueError, match=r"needs the doubles of every size and a cost > 0"):
        gmm.held_out_size(scores, "per-double")


def test_double_cost_goes_with_the_per_double_rule_only() -> None:
    X, labels = curves(np.random.default_rng(0), 3)
    with pytest.raises(ValueError, match=r"`double_cost` must be > 0 with size_rule='per-double' and 0 otherwise"):
        gmm.fit_mixture(X, rng=np.random.default_rng(0), groups=labels, size_rule="per-double")
    with pytest.raises(ValueError, match=r"`double_cost` must be > 0 with size_rule='per-double' and 0 otherwise"):
        gmm.fit_mixture(X, rng=np.random.default_rng(0), groups=labels, double_cost=1.0)
    with pytest.raises(ValueError, match=r"`structure_vote` must be one of all-but-one, majority, got 'all'"):
        gmm.fit_mixture(X, rng=np.random.default_rng(0), groups=labels, structure_vote="all")  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_per_double_keeps_the_size_whose_held_out_gain_pays_for_its_doubles(seed: int) -> None:
    X, labels = curves(np.random.default_rng(seed), 10)
    floor = np.array([0.02, 0.01, 0.002]) ** 2
    evidence = 10 * 11.0
    cost = 0.5
    fits = {rule: gmm.fit_mixture(X, rng=np.random.default_rng(seed), floor=floor, n_effective=evidence,
                                  groups=labels, max_outer=20, size_rule=rule,
                                  double_cost=cost if rule == "per-double" else 0.0)
            for rule in ("best", "per-double")}
    # every size the selection weighed, its held-out scores and its doubles recomputed from its mixtures
    values = {m.n_components: float(np.mean(gmm.held_out_by_group(X, labels, m, min_eigenvalue=floor)))
              * evidence / 10 - cost * gmm.free_parameters(m) for m in fits["per-double"].by_size}
    expected = max(values, key=lambda k: (values[k], -k))
    assert fits["per-double"].n_components == expected
    assert fits["best"].n_components > expected  # on these curves the price trims components
    assert len(fits["per-double"].by_size) >= 3  # the rule had a choice
