r"""Gaussian mixture modelling of subtrajectories: the split/merge EM of section 2.1.4 (eq. 6-12).

This subpackage owns the mixture value (eq. 6), its densities and responsibilities (eq. 7), EM with
the eigenvalue floor (eq. 7-11), the split/merge moves (eq. 12), model selection, and Gaussian
mixture regression. numpy and scipy only; no files, no printing, no clock. Every random choice comes
from the ``numpy.random.Generator`` passed in.

The data X has shape (S, D): S samples, D features. For a segment of normalised subtrajectories
D = 1 + d: column 0 is time (s from the segment start), then d = 2 or 3 normalised spatial
coordinates. The kernels (``log_density``, ``em``, ...) work in whatever units X is in;
``fit_mixture`` standardises each column first (see there).

The paper's steps map onto named functions, module by module:

``_mixture``   the value :class:`GaussianMixture` (eq. 6); block-diagonal structures (:data:`Blocks`,
               :func:`block_partitions`, :func:`mixture_blocks`) and parameter counts
               (:func:`parameters_per_component`, :func:`free_parameters`); :func:`log_density`,
               :func:`responsibilities` (eq. 7); :func:`column_scaling`, :func:`affine_mixture`
``_floor``     3. eigenvalue floor: :func:`floor_eigenvalues` (inside every M-step; a vector floor
               after the ridge ``RIDGE_SHARE``)
``_em``        2. standard EM (eq. 7-11): :func:`em`, :func:`mixture_from_responsibilities`
``_moves``     1. initialisation: :func:`initial_mixture` (:func:`kmeans_mixture` for grown sizes);
               4. elimination: :func:`annihilate`; 5. merge: :func:`merge_candidates`,
               :func:`merge_components`; 6. split (eq. 12): :func:`split_divergence`,
               :func:`split_component`
``_loo``       leave-one-group-out refits by downdated sufficient statistics: :func:`group_statistics`,
               :func:`downdated_m_step`, :func:`held_out_log_likelihood`, :func:`held_out_by_group`
``_criteria``  :func:`bic`, :func:`message_length`; covariance structures by BIC
               (:func:`select_structure`) or held out (:func:`cross_validated_structure`)
``_fit``       7-8. iteration: :func:`fit_mixture` (:class:`FitProgress`, :class:`MixtureFit`)
``_divergence`` between two mixtures (not the paper's; ``ripcli diff``): :func:`cauchy_schwarz_divergence`
               (closed form, symmetric), :func:`kl_monte_carlo` (with its standard error)
``_update``    a mixture updated from stored sufficient statistics (``characterise --update``):
               :class:`MixtureStatistics`, :func:`mixture_statistics`, :func:`combine_statistics`,
               :func:`mixture_from_statistics`, :func:`incremental_em`
``_regression`` :func:`regress` (GMR), :func:`condition`, :func:`marginal`,
               :func:`conditional_log_density`, :func:`sample`

Selection: :func:`fit_mixture` on its own keeps the best mixture by BIC (``criterion="bic"``, the
default; or MML) with full covariances. Given ``groups`` (one label per row: its demonstration) it
chooses the size, and with ``covariance="select"`` each component's block structure, by
leave-one-group-out likelihood instead. That is what characterisation does by default
(``ripcli.characterise``: ``selection="loo"``, ``covariance="select"``, the physical floor,
>= 3 demonstrations); with fewer demonstrations, ``selection="bic"`` or a relative
``covariance_floor`` it selects by BIC.

Gaussian mixture regression (:func:`regress`) and conditioning (:func:`condition`) serve
reproduction (section 2.2) and the benchmarks.
"""

from ripcli.gmm._criteria import Criterion, bic, cross_validated_structure, message_length, select_structure
from ripcli.gmm._divergence import KLEstimate, cauchy_schwarz_divergence, kl_monte_carlo, log_overlap
from ripcli.gmm._em import EMResult, em, mixture_from_responsibilities
from ripcli.gmm._fit import LOO_GROWTH_PATIENCE, SIZE_RULES, FitProgress, MixtureFit, fit_mixture, held_out_size
from ripcli.gmm._floor import RIDGE_SHARE, floor_eigenvalues
from ripcli.gmm._loo import (
    GroupStatistics,
    downdated_m_step,
    group_statistics,
    held_out_by_group,
    held_out_log_likelihood,
)
from ripcli.gmm._mixture import (
    LOG_2PI,
    WEIGHT_SUM_TOLERANCE,
    Blocks,
    GaussianMixture,
    affine_mixture,
    block_mask,
    block_partitions,
    column_scaling,
    covariance_blocks,
    covariance_parameters,
    free_parameters,
    log_component_densities,
    log_density,
    mixture_blocks,
    parameters_per_component,
    responsibilities,
)
from ripcli.gmm._moves import (
    annihilate,
    bhattacharyya_distances,
    initial_mixture,
    kmeans_mixture,
    merge_candidates,
    merge_components,
    principal_axes,
    split_component,
    split_divergence,
    split_divergence_axes,
    splittable_axes,
)
from ripcli.gmm._regression import condition, conditional_log_density, marginal, regress, sample
from ripcli.gmm._update import (
    MixtureStatistics,
    combine_statistics,
    incremental_em,
    merge_statistics,
    mixture_from_statistics,
    mixture_statistics,
    restructure,
    split_statistics,
)

__all__ = [
    "LOG_2PI",
    "LOO_GROWTH_PATIENCE",
    "SIZE_RULES",
    "RIDGE_SHARE",
    "WEIGHT_SUM_TOLERANCE",
    "Blocks",
    "Criterion",
    "EMResult",
    "FitProgress",
    "GaussianMixture",
    "GroupStatistics",
    "KLEstimate",
    "MixtureFit",
    "MixtureStatistics",
    "affine_mixture",
    "annihilate",
    "bhattacharyya_distances",
    "bic",
    "block_mask",
    "block_partitions",
    "cauchy_schwarz_divergence",
    "column_scaling",
    "combine_statistics",
    "condition",
    "conditional_log_density",
    "covariance_blocks",
    "covariance_parameters",
    "cross_validated_structure",
    "downdated_m_step",
    "em",
    "fit_mixture",
    "held_out_size",
    "floor_eigenvalues",
    "free_parameters",
    "group_statistics",
    "held_out_by_group",
    "held_out_log_likelihood",
    "incremental_em",
    "initial_mixture",
    "kl_monte_carlo",
    "kmeans_mixture",
    "log_component_densities",
    "log_density",
    "log_overlap",
    "marginal",
    "merge_candidates",
    "merge_components",
    "message_length",
    "mixture_blocks",
    "mixture_from_statistics",
    "mixture_from_responsibilities",
    "mixture_statistics",
    "merge_statistics",
    "restructure",
    "split_statistics",
    "parameters_per_component",
    "principal_axes",
    "regress",
    "responsibilities",
    "sample",
    "select_structure",
    "split_component",
    "split_divergence",
    "split_divergence_axes",
    "splittable_axes",
]
