r"""The split/merge EM loop of section 2.1.4 (steps 1-8): :func:`fit_mixture`.

One outer iteration runs EM (steps 2-3, eq. 7-11), elimination (step 4), scores the result, then
merges (step 5) and splits (step 6, eq. 12) from the best mixture so far (``revert_worse``, the
default) or from the last one (the paper). After the search, the
winner is chosen by BIC/MML, or, given ``groups``, by leave-one-group-out likelihood (sizes grown
past the search's, structures by :func:`cross_validated_structure`). :class:`FitProgress` is one
iteration's report (``callback``), :class:`MixtureFit` the verdict.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray
from ripcli.errors import ConvergenceWarning
from ripcli.gmm._criteria import (
    CRITERIA,
    STRUCTURE_VOTES,
    Criterion,
    StructureVote,
    cross_validated_structure,
    select_structure,
)
from ripcli.gmm._em import check_iteration_options, em_arrays
from ripcli.gmm._floor import check_floor, floor_structured
from ripcli.gmm._loo import check_groups, downdated_held_out, group_labels, label_statistics
from ripcli.gmm._mixture import (
    GaussianMixture,
    affine_mixture,
    block_masks,
    check_samples,
    column_scaling,
    free_parameters,
    log_density,
    parameters_per_component,
    posterior,
)
from ripcli.gmm._moves import (
    annihilate,
    initial_mixture,
    kmeans_mixture,
    merge_candidates,
    merge_components,
    split_component,
    split_divergence_axes,
    splittable_axes,
)


@dataclass(frozen=True, eq=False)
class FitProgress:
    """One outer iteration of :func:`fit_mixture` (passed to ``callback`` and kept in the history).

    iteration : int          1-based outer iteration
    max_outer : int
    n_components : int       of the mixture evaluated this iteration (after EM and elimination)
    log_likelihood : float   nats per sample, mean log G(x) in the units of X
    criterion : float        its criterion value (lower is better)
    move : str               what was done after evaluation: "merge 0+2", "split 1 (axis 0)", ...
    em_iterations : int      EM steps this iteration (all EM runs)
    em_converged : bool      every EM run this iteration converged
    best_criterion : float   best so far, including this iteration
    best_iteration : int
    """

    iteration: int
    max_outer: int
    n_components: int
    log_likelihood: float
    criterion: float
    move: str
    em_iterations: int
    em_converged: bool
    best_criterion: float
    best_iteration: int


@dataclass(frozen=True, eq=False)
class MixtureFit:
    """What :func:`fit_mixture` returns.

    mixture : GaussianMixture           the best by ``criterion_name`` over all outer iterations, X's units
                                        (``keep="last"``: the last outer iteration's, the paper's)
    criterion : float                   its value (nats for "mml"; -2 x nats + penalty for "bic")
    criterion_name : str                "mml" or "bic"
    log_likelihood : float              nats per sample, mean log G(x) of ``mixture`` on X
    n_components : int
    best_iteration : int                1-based outer iteration that produced ``mixture`` (``keep="last"``:
                                        the last one run)
    history : tuple of FitProgress      one per outer iteration run
    moves : tuple of str                the ``move`` of each outer iteration
    converged : bool                    the EM runs behind ``mixture`` converged within max_em
    stop_reason : str                   "max_outer", "patience" or "no move"
    by_size : tuple of GaussianMixture  per number of components seen, the one of lowest criterion,
                                        ascending in size (what a budget may fall back to)
    by_size_criterion : tuple of float  their criterion values
    """

    mixture: GaussianMixture
    criterion: float
    criterion_name: str
    log_likelihood: float
    n_components: int
    best_iteration: int
    history: tuple[FitProgress, ...]
    moves: tuple[str, ...]
    converged: bool
    stop_reason: str
    by_size: tuple[GaussianMixture, ...] = ()
    by_size_criterion: tuple[float, ...] = ()


def _choose_split(Z: FloatArray, mixture: GaussianMixture, min_eigenvalue: float | FloatArray,
                  exclude: set[int], n_effective: float | None = None) -> int | None:
    """The component with the largest J(k) (eq. 12) among those not in ``exclude`` that can feed two
    children past elimination (pi_k S >= 2 K) and whose major axis can be split; None if there is none."""
    n = len(Z) if n_effective is None else n_effective
    eligible = mixture.weights * n >= 2 * parameters_per_component(mixture.n_features)
    eligible[[k for k in exclude if k >= 0]] = False
    if not eligible.any():
        return None
    per_axis = split_divergence_axes(Z, mixture)
    usable = splittable_axes(mixture, min_eigenvalue) & np.isfinite(per_axis) & eligible[:, None]
    if not usable[:, 0].any():  # axis 0 (the major axis) is the one split_component uses
        return None
    total = np.where(usable[:, 0], np.where(usable, per_axis, 0.0).sum(axis=1), -np.inf)
    k = int(np.argmax(total))
    return k


LOO_GROWTH_PATIENCE = 2  # sizes past the search's largest tried without a held-out gain before stopping
_MERGE_ONLY = -1  # marks "merge without a split" in the set of moves tried from the best mixture


@dataclass(frozen=True, eq=False)
class _Best:
    value: float
    standardised: GaussianMixture
    in_units: GaussianMixture
    iteration: int
    converged: bool
    log_likelihood: float
    per_group: FloatArray | None = None  # held-out mean log-likelihood per sample of each group, X's units


SizeRule = Literal["best", "one-se", "per-double"]
SIZE_RULES = ("best", "one-se", "per-double")


def held_out_size(per_group: dict[int, FloatArray], rule: SizeRule = "best", *,
                  doubles: dict[int, int] | None = None, observations: float = 1.0, cost: float = 0.0) -> int:
    """The number of components a leave-one-group-out selection keeps, from every size's held-out scores.

    ``per_group`` maps a size to its held-out mean log-likelihood per sample of each group (G,).
    "best": the size of the highest mean (ties: the smaller). "one-se": the one-standard-error rule
    (Breiman et al. 1984; Hastie, Tibshirani and Friedman, *Elements of Statistical Learning*, 7.10):
    the smallest size whose mean is within one standard error of the best's, the standard error
    being the spread of the best size's per-group scores over sqrt(G). More demonstrations shrink
    the standard error as well as adding evidence, so the rule trims the components that buy less
    than the groups' own variety, not a fixed share (docs/design.md, "Size against the number of
    demonstrations", has the measurements).

    "per-double": each stored double must buy ``cost`` nats of held-out likelihood per demonstration:
    the size of the highest mean x ``observations`` (the independent observations a group holds, so
    the mean per sample becomes nats per demonstration) - ``cost`` x ``doubles[size]`` (its free
    parameters; ties: the smaller). The price is in the units of one new demonstration, not of the
    rows fitted, so more demonstrations of one behaviour buy a component only where it predicts the
    next demonstration better by its price: a size that converges with the number of
    demonstrations, at what the behaviour's shape needs (docs/design.md, "where the doubles go").
    """
    if rule not in SIZE_RULES:
        raise ValueError(f"`size_rule` must be one of {', '.join(SIZE_RULES)}, got {rule!r}.")
    means = {size: float(np.mean(scores)) for size, scores in per_group.items()}
    top = max(means, key=lambda size: (means[size], -size))
    if rule == "best":
        return top
    if rule == "per-double":
        if doubles is None or not (math.isfinite(cost) and cost > 0) or not observations > 0:
            raise ValueError("`size_rule='per-double'` needs the doubles of every size and a cost > 0.")
        return max(means, key=lambda size: (means[size] * observations - cost * doubles[size], -size))
    scores = per_group[top]
    error = float(np.std(scores, ddof=1)) / math.sqrt(len(scores)) if len(scores) > 1 else 0.0
    return min(size for size, mean in means.items() if mean >= means[top] - error)


def _loo_candidate(Z: FloatArray, labels: NDArray[np.int64], mixture: GaussianMixture, candidate: _Best,
                   evidence: float, min_eigenvalue: float | FloatArray, scale: FloatArray,
                   offset: FloatArray) -> _Best:
    """A standardised mixture scored by -2 evidence x its held-out log-likelihood per sample in X's units."""
    log_scale = float(np.log(scale).sum())  # log-densities in X's units = standardised - this
    # held_out_log_likelihood (downdate) and log_density, sharing the one pass of responsibilities
    groups = group_labels(labels, len(Z))
    resp, log_densities = posterior(Z, mixture)
    statistics = label_statistics(Z, mixture, groups, resp)
    per_group = downdated_held_out(Z, groups, statistics, min_eigenvalue) - log_scale
    held_out = float(np.mean(per_group))
    return _Best(-2.0 * evidence * held_out, mixture, affine_mixture(mixture, scale, offset), candidate.iteration,
                 candidate.converged, float(log_densities.mean()) - log_scale, per_group)


def fit_mixture(X: FloatArray, *, rng: np.random.Generator, max_outer: int = 45, max_em: int = 500,
                tol: float = 1e-6, criterion: Criterion = "bic", min_eigenvalue: float = 1e-2,
                merge_threshold: float = 0.1, patience: int | None = 10, revert_worse: bool = True,
                accelerate: bool = True, callback: Callable[[FitProgress], None] | None = None,
                floor: FloatArray | None = None, n_effective: float | None = None,
                covariance: Literal["full", "select"] = "full", groups: object | None = None,
                keep: Literal["best", "last"] = "best", size_rule: SizeRule = "best", double_cost: float = 0.0,
                structure_vote: StructureVote = "all-but-one") -> MixtureFit:
    r"""The split/merge EM of section 2.1.4: fit a Gaussian mixture of unknown size to X (S, D).

    Each column is standardised (mean 0, std 1; a constant column keeps std 1) and the result mapped
    back, so ``min_eigenvalue`` (step 3) is in standardised units, whatever each column's unit (s or
    normalised length), and rescaling a column does not change the fit. The default 1e-2 keeps every
    component's standard deviation >= 10 % of the data's in every direction: with a few demonstrations
    a thinner component hugs one demonstration and generalises badly to the next (see the design notes).

    Outer iteration t = 1..max_outer:

    1. (t = 1) one component, :func:`initial_mixture`;
    2-3. :func:`em` with the floor, at most ``max_em`` steps, until the mean gain is <= ``tol``;
    4. :func:`annihilate` components with pi < K/S, re-running EM after a removal;
    * score the result by ``criterion`` and keep the best mixture seen (the paper admits its stopping
      rule is imprecise). "bic" (default, :func:`bic`) charges every component (N + 1)/2 log S nats;
      "mml" (:func:`message_length`, Figueiredo and Jain 2002) charges a component only
      (N/2) log(S pi / 12) plus a constant, so small components are cheap: it kept a split child of
      one Gaussian blob in 5 of 8 seeded three-blob sets, and on synthetic trajectory sets it fits
      about 1.5-2x as many components for a held-out likelihood 0.18 nats/sample lower on one and
      0.09 higher on the other. Samples along a trajectory are strongly
      correlated (the effective sample size is far below S), so the heavier penalty is the safer one.
      With ``revert_worse`` (default) a result that does not lower the criterion is undone and the
      next move starts again from the best mixture, skipping the splits already tried from it (the
      acceptance test of SMEM, the paper's ref. [9]); ``revert_worse=False`` continues from the last
      mixture, as the paper does;
    5. :func:`merge_candidates` (Bhattacharyya distance < ``merge_threshold``) -> :func:`merge_components`;
    6. split (:func:`split_component`, along the major axis) the component of largest J(k) (eq. 12,
       :func:`split_divergence`) among those with pi S >= 2K; not on the last iteration;
    7-8. stop after ``max_outer`` iterations; or when the criterion has not improved for ``patience``
       iterations (``patience=None`` never stops on this ground); or when every move from the best
       mixture has been tried ("exhausted"), or no move is possible at all ("no move").

    ``floor`` (D,), in X's units squared, replaces ``min_eigenvalue`` by a per-column floor
    Sigma >= diag(floor) (e.g. s^2 for time, m^2 for space: a floor with a physical meaning rather than
    a fraction of each column's spread). ``n_effective`` is the number of independent observations
    the S rows stand for (rows interpolated densely along a few trajectories are not independent):
    the criterion then scores the log-likelihood scaled by n_effective / S and charges log n_effective
    per parameter, elimination (step 4) destroys components with pi < K / n_effective, and a split
    needs pi n_effective >= 2K. None: every row is an observation (the paper's S).

    ``covariance="select"`` (BIC only) then chooses each component's covariance structure, full or
    block-diagonal, by the same criterion: :func:`select_structure` from the best mixture of every
    size, and the best (size, structure) by BIC wins ("full": the paper's full covariances).

    ``groups`` (one integer label per row, e.g. the demonstration it comes from; >= 3 groups) selects
    by leave-one-group-out likelihood instead of BIC once the split/merge search is done: per size,
    the best mixture's structures by :func:`cross_validated_structure` (with ``covariance="select"``),
    and the size of highest :func:`held_out_log_likelihood` (one downdated M-step per group) wins.
    BIC's search stops where BIC does, so the sizes past its largest are tried too (EM from
    :func:`kmeans_mixture`, scored the same way) until ``LOO_GROWTH_PATIENCE`` sizes in a row gain no
    held-out likelihood, elimination strikes, or a component would hold fewer observations than it
    has parameters. The winner is then refined by EM with its structures on all rows (if that lowers
    its held-out likelihood below another size's, that size is refined in turn, until the best is
    refined). ``size_rule`` (with ``groups``) is how the size is read from the held-out scores:
    "best", the highest mean; "one-se", the smallest within one standard error of it
    (:func:`held_out_size`); "per-double", the highest held-out likelihood per demonstration less
    ``double_cost`` nats per free parameter (n_effective / groups observations a group). ``structure_vote``
    is :func:`cross_validated_structure`'s ``vote``. The
    criterion reported is then -2 n_effective x that held-out mean log-likelihood (``criterion_name``
    "loo"), so lower is still better.

    ``keep="last"`` returns the mixture of the last outer iteration run (after its EM and elimination),
    whatever its criterion: section 2.1.4 as written keeps no best-so-far, it stops at the iteration
    limit (steps 7-8). With ``patience=None, revert_worse=False`` it is the paper's loop (the baseline
    ``characterise --em literal`` runs); not with ``groups`` or ``covariance="select"``, which choose
    among the iterations by construction.

    Every EM run uses SQUAREM acceleration unless ``accelerate=False`` (see :func:`em`); EM runs that
    exhaust ``max_em`` produce one ConvergenceWarning at the end. ``callback`` receives a
    :class:`FitProgress` after every outer iteration. Deterministic: the same X and the same seeded
    ``rng`` give a bit-identical mixture (the only draws are step 1's sample, each split's u and the
    k-means seeds of the grown sizes).
    """
    samples = check_samples(X)
    if len(samples) < 2:
        raise ValueError(f"`X` needs >= 2 samples to fit a mixture, got {len(samples)}.")
    check_iteration_options(max_iter=max_em, tol=tol, min_eigenvalue=min_eigenvalue)
    if floor is not None:
        check_floor(floor, samples.shape[1])
    if n_effective is not None and not (math.isfinite(n_effective) and 1 <= n_effective):
        raise ValueError(f"`n_effective` must be a number >= 1, got {n_effective!r}.")
    if int(max_outer) != max_outer or max_outer < 1:
        raise ValueError(f"`max_outer` must be an integer >= 1, got {max_outer!r}.")
    if patience is not None and (int(patience) != patience or patience < 1):
        raise ValueError(f"`patience` must be an integer >= 1 or None, got {patience!r}.")
    if size_rule not in SIZE_RULES:
        raise ValueError(f"`size_rule` must be one of {', '.join(SIZE_RULES)}, got {size_rule!r}.")
    if (size_rule == "per-double") != (double_cost != 0.0) or not (math.isfinite(double_cost) and double_cost >= 0):
        raise ValueError(f"`double_cost` must be > 0 with size_rule='per-double' and 0 otherwise, got {double_cost!r}.")
    if structure_vote not in STRUCTURE_VOTES:
        raise ValueError(f"`structure_vote` must be one of {', '.join(STRUCTURE_VOTES)}, got {structure_vote!r}.")
    if criterion not in CRITERIA:
        raise ValueError(f"`criterion` must be one of {sorted(CRITERIA)}, got {criterion!r}.")
    if covariance not in ("full", "select") or (covariance == "select" and criterion != "bic"):
        raise ValueError(f"`covariance` must be 'full' or (with criterion 'bic') 'select', got {covariance!r}.")
    if keep not in ("best", "last"):
        raise ValueError(f"`keep` must be 'best' or 'last', got {keep!r}.")
    if keep == "last" and (groups is not None or covariance != "full"):
        raise ValueError("`keep='last'` (the paper's last mixture) takes no `groups` and covariance='full'.")
    score = CRITERIA[criterion]
    n = len(samples)
    evidence = float(n if n_effective is None else n_effective)
    offset, scale = column_scaling(samples)
    Z = (samples - offset) / scale
    if floor is not None:  # the per-column floor in standardised units
        min_eigenvalue = np.asarray(floor, dtype=np.float64) / scale**2

    current = initial_mixture(Z, rng, min_eigenvalue=min_eigenvalue)
    history: list[FitProgress] = []
    best: _Best | None = None
    tried: set[int] = set()  # split candidates already tried from the best mixture (revert_worse)
    per_size: dict[int, _Best] = {}
    unconverged_runs = 0
    stop_reason = "max_outer"
    for iteration in range(1, max_outer + 1):
        result = em_arrays(Z, current, max_em, tol, min_eigenvalue, accelerate)
        steps, converged, moves = result.n_iter, result.converged, []
        mixture, removed = annihilate(result.mixture, evidence)
        while removed:
            unconverged_runs += not result.converged
            moves.append("annihilate " + ",".join(map(str, removed)))
            result = em_arrays(Z, mixture, max_em, tol, min_eigenvalue, accelerate)
            steps, converged = steps + result.n_iter, converged and result.converged
            mixture, removed = annihilate(result.mixture, evidence)
        unconverged_runs += not result.converged

        in_units = affine_mixture(mixture, scale, offset)
        total_log_lik = float(log_density(samples, in_units).sum())
        mean_log_lik = total_log_lik / n
        value = score(total_log_lik * evidence / n, in_units, evidence)
        candidate = _Best(value, mixture, in_units, iteration, converged, mean_log_lik)
        if in_units.n_components not in per_size or value < per_size[in_units.n_components].value:
            per_size[in_units.n_components] = candidate
        improved = best is None or value < best.value
        if improved:
            best = candidate
            tried = set()
        elif patience is not None and iteration - best.iteration >= patience:
            stop_reason = "patience"
        base = mixture
        if not improved and revert_worse:
            base = best.standardised
            moves.append(f"revert to {best.iteration}")

        if iteration < max_outer and stop_reason == "max_outer":
            pairs = merge_candidates(base, merge_threshold)
            merged = merge_components(base, pairs) if pairs else base
            choice = _choose_split(Z, merged, min_eigenvalue, tried if revert_worse else set(), evidence)
            if choice is not None:
                if revert_worse:
                    tried.add(choice)
                current = split_component(merged, choice, rng)
                moves.append(("merge " + ", ".join(f"{i}+{j}" for i, j in pairs) + "; " if pairs else "")
                             + f"split {choice}")
            elif pairs and not (revert_worse and _MERGE_ONLY in tried):
                tried.add(_MERGE_ONLY)
                current = merged
                moves.append("merge " + ", ".join(f"{i}+{j}" for i, j in pairs))
            else:
                stop_reason = "exhausted" if tried else "no move"

        progress = FitProgress(
            iteration=iteration, max_outer=max_outer, n_components=in_units.n_components,
            log_likelihood=mean_log_lik, criterion=value,
            move="; ".join(moves) if moves else "none", em_iterations=steps, em_converged=converged,
            best_criterion=best.value, best_iteration=best.iteration)
        history.append(progress)
        if callback is not None:
            callback(progress)
        if stop_reason != "max_outer":
            break

    last = candidate  # the last outer iteration's mixture (keep="last")
    if unconverged_runs:
        warnings.warn(
            f"fit_mixture: {unconverged_runs} EM run(s) stopped at max_em={max_em} before the mean "
            f"log-likelihood gain fell to tol={tol:g}; raise max_em or tol.", ConvergenceWarning,
            stacklevel=2)
    if groups is not None:
        labels = check_groups(groups, n)
        structures: dict[int, FloatArray] = {}

        def held_out(size: int, candidate: _Best) -> _Best:
            chosen = candidate.standardised
            if covariance == "select":  # the blocks of the converged fit: the structured M-step, no EM yet
                structures[size] = block_masks(
                    cross_validated_structure(Z, labels, chosen, min_eigenvalue=min_eigenvalue, vote=structure_vote),
                    samples.shape[1])
                chosen = GaussianMixture(chosen.weights, chosen.means,
                                         floor_structured(chosen.covariances, structures[size], min_eigenvalue))
            return _loo_candidate(Z, labels, chosen, candidate, evidence, min_eigenvalue, scale, offset)

        for size, candidate in list(per_size.items()):
            per_size[size] = held_out(size, candidate)
        best = min(per_size.values(), key=lambda b: b.value)
        # BIC's search stops where BIC does; held out, larger mixtures may still gain: EM from k-means
        # starts at the next sizes while the held-out likelihood improves (LOO_GROWTH_PATIENCE misses)
        size, misses = max(per_size), 0
        per_component = parameters_per_component(samples.shape[1])
        while misses < LOO_GROWTH_PATIENCE and (size + 1) * per_component <= evidence:
            size += 1
            start = kmeans_mixture(Z, size, rng, min_eigenvalue=min_eigenvalue)
            result = em_arrays(Z, start, max_em, tol, min_eigenvalue, accelerate)
            mixture, removed = annihilate(result.mixture, evidence)
            if removed or mixture.n_components != size:
                break
            in_units = affine_mixture(mixture, scale, offset)
            total_log_lik = float(log_density(samples, in_units).sum())
            grown = _Best(score(total_log_lik * evidence / n, in_units, evidence), mixture, in_units,
                          len(history), result.converged, total_log_lik / n)
            per_size[size] = held_out(size, grown)
            misses = 0 if per_size[size].value < best.value else misses + 1
            best = min(best, per_size[size], key=lambda b: b.value)

        def chosen() -> _Best:
            if size_rule == "best":  # the held-out criterion's minimum, as before the rule was an option
                return min(per_size.values(), key=lambda b: b.value)
            return per_size[held_out_size({k: b.per_group for k, b in per_size.items()}, size_rule,
                                          doubles={k: free_parameters(b.in_units) for k, b in per_size.items()},
                                          observations=evidence / (int(labels.max()) + 1), cost=double_cost)]

        best = chosen()
        while covariance == "select" and best.in_units.n_components in structures:
            # EM with its structure for the best candidate only (not one run a size), until the best is refined
            size = best.in_units.n_components
            refined = em_arrays(Z, best.standardised, max_em, tol, min_eigenvalue, accelerate, structures.pop(size))
            per_size[size] = _loo_candidate(Z, labels, refined.mixture, best, evidence, min_eigenvalue, scale, offset)
            best = chosen()
    elif covariance == "select":
        for size, candidate in list(per_size.items()):
            structured = select_structure(Z, candidate.standardised, min_eigenvalue=min_eigenvalue,
                                          n_effective=evidence, max_iter=max_em, tol=tol)
            structured, removed = annihilate(structured, evidence)
            if removed:
                continue
            in_units = affine_mixture(structured, scale, offset)
            total_log_lik = float(log_density(samples, in_units).sum())
            value = score(total_log_lik * evidence / n, in_units, evidence)
            if value < candidate.value:
                per_size[size] = _Best(value, structured, in_units, candidate.iteration, candidate.converged,
                                       total_log_lik / n)
        best = min(per_size.values(), key=lambda b: b.value)
    if keep == "last":
        best = last
    return MixtureFit(
        mixture=best.in_units, criterion=best.value, criterion_name=criterion if groups is None else "loo",
        log_likelihood=best.log_likelihood,
        n_components=best.in_units.n_components, best_iteration=best.iteration, history=tuple(history),
        moves=tuple(p.move for p in history), converged=best.converged, stop_reason=stop_reason,
        by_size=tuple(per_size[k].in_units for k in sorted(per_size)),
        by_size_criterion=tuple(per_size[k].value for k in sorted(per_size)))
