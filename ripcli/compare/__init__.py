r"""Comparing two behaviour models: what changed between two versions of a behaviour (``ripcli diff``).

Not a step of the paper: models passed between teams are compared at three levels, one module each.

``matching``   RIPs paired between the models (:func:`match_model_rips`: same kind, fiducials and frame,
               then the Hungarian assignment on offset distance), and segments by their paired anchors
``frechet``    :func:`discrete_frechet`, the discrete Frechet distance between two sampled paths
``scenes``     :func:`shared_scenes`: seeded scenes generated from the models' fiducials
``diff``       :func:`diff_models`: per RIP (offset, spread, time), per segment (duration, components,
               doubles, the Cauchy-Schwarz divergence and a Monte Carlo KL in the segment's normalised
               frame, ``ripcli.gmm``), per scene (both reproductions, their Frechet distance in mm and
               each scored by the other model); a verdict against :class:`Tolerances`, largest change first
``orientation`` the tool's orientation of oriented models: per RIP the angle between the means, per segment
               the orientation mixtures (one mapped into the other's tangent base) compared

Rank: above characterise (it reproduces with ``ripcli.reproduce`` and scores with ``ripcli.recognise``),
below io. numpy and scipy only; no files, no printing; every random choice from the Generator passed in.
"""

from ripcli.compare.diff import (
    DEFAULT_TOLERANCE_DEGREES,
    DEFAULT_TOLERANCE_DIVERGENCE,
    DEFAULT_TOLERANCE_MM,
    DEFAULT_TOLERANCE_SCORE,
    Change,
    ModelDiff,
    RipChange,
    SceneComparison,
    SegmentChange,
    Tolerances,
    cross_recognition_loss,
    diff_models,
)
from ripcli.compare.frechet import discrete_frechet, resample_path
from ripcli.compare.matching import RipPairing, match_model_rips, match_segments
from ripcli.compare.scenes import GENERIC_BOX, shared_scenes

__all__ = [
    "DEFAULT_TOLERANCE_DEGREES",
    "DEFAULT_TOLERANCE_DIVERGENCE",
    "DEFAULT_TOLERANCE_MM",
    "DEFAULT_TOLERANCE_SCORE",
    "GENERIC_BOX",
    "Change",
    "ModelDiff",
    "RipChange",
    "RipPairing",
    "SceneComparison",
    "SegmentChange",
    "Tolerances",
    "cross_recognition_loss",
    "diff_models",
    "discrete_frechet",
    "match_model_rips",
    "match_segments",
    "resample_path",
    "shared_scenes",
]
