"""A ceiling on the model's size (paper section 4, ``--max-doubles``): how many components each
segment's mixture keeps so that the whole model fits in a budget of doubles.

Core module (no files, no printing). Works on the fits of section 2.1.4 (``MixtureFit.by_size``,
the best candidate of every size), so a budget costs no refitting.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from ripcli.errors import DataError
from ripcli.gmm import MixtureFit
from ripcli.model import segment_doubles


def budget_components(fits: Sequence[MixtureFit], budget: int, fixed: int = 0) -> list[int]:
    """How many components each segment keeps so that the model fits in ``budget`` doubles, ``fixed``
    of which the RIPs take.

    Every segment starts at its smallest candidate (one component); then, greedily, the move that buys
    the most criterion per double (BIC, counting independent observations: an estimate of how much
    held-out log-likelihood a component adds) is taken while it fits, never beyond the size the
    criterion chose unbudgeted. A candidate costs what the model file stores (``segment_doubles``:
    its covariance structure included). DataError when even one component per segment does not fit.
    """
    need = least_doubles(fits, fixed)
    if budget < need:
        raise DataError(f"--max-doubles {budget} is below the {need} doubles this model needs at least: "
                        f"{fixed} for its RIPs (and the tool's orientation, if any) and {need - fixed} for one "
                        f"component in each of its "
                        f"{len(fits)} segments.")
    candidates = [[m for m in fit.by_size if m.n_components <= fit.n_components] or [fit.mixture] for fit in fits]
    values = [list(fit.by_size_criterion[:len(c)]) or [0.0] for fit, c in zip(fits, candidates, strict=True)]
    chosen = [0] * len(fits)
    spent = need
    while True:
        best, move = 0.0, None
        for s, (ms, vs) in enumerate(zip(candidates, values, strict=True)):
            for j in range(chosen[s] + 1, len(ms)):
                # > 0: a component more costs at least 2 D means and a weight, a structure saves less
                cost = segment_doubles(ms[j]) - segment_doubles(ms[chosen[s]])
                gain = vs[chosen[s]] - vs[j]  # lower criterion is better
                if spent + cost <= budget and gain / cost > best:
                    best, move = gain / cost, (s, j, cost)
        if move is None:
            return [ms[c].n_components for ms, c in zip(candidates, chosen, strict=True)]
        s, j, cost = move
        chosen[s], spent = j, spent + cost


def least_doubles(fits: Sequence[MixtureFit], fixed: int = 0) -> int:
    """Doubles of the least model: ``fixed`` (the RIPs) and each segment's smallest candidate."""
    return fixed + sum(segment_doubles((fit.by_size or (fit.mixture,))[0]) for fit in fits)


def capped(fit: MixtureFit, cap: int | None) -> MixtureFit:
    """The fit, or its best candidate of at most ``cap`` components (``MixtureFit.by_size``)."""
    if cap is None or fit.n_components <= cap:
        return fit
    index = max(i for i, m in enumerate(fit.by_size) if m.n_components <= cap)
    mixture = fit.by_size[index]
    return replace(fit, mixture=mixture, n_components=mixture.n_components,
                   criterion=fit.by_size_criterion[index])
