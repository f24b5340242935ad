"""Characterisation (paper section 2.1): demonstrations -> RIPs -> segments -> mixtures -> BehaviourModel.

Core subpackage (no files, no printing): it takes Demonstration values and returns the model with its
audit trail (``Characterisation``). Reading logs and writing the model file are ripcli.api.characterise's.
It owns, in pipeline order:

- ``rip_search``: the search for relational interest points (2.1.1, eq. 1-5; ``extract_rips``);
- ``culling``: culling for temporal consistency (2.1.2; ``cull_rips``), RIPs passed in transit;
- ``segmentation``: cutting the demonstrations at the kept RIPs and normalising each piece (2.1.3);
- ``normalisation_choice``: FULL or TRANSLATE per segment between two RIPs (a departure, docs/design.md);
- ``segment_fit``: one mixture per segment by split/merge EM (2.1.4), with the physical floor;
- ``budget``: a ceiling on the model's size in doubles (section 4, ``--max-doubles``);
- ``calibration``: leave-one-demonstration-out scores for recognition's default threshold;
- ``orientation``: the tool's orientation at the RIPs and a (t, r) mixture per segment (oriented
  demonstrations only; docs/design.md, "The tool's orientation in the model");
- ``config``: ``CharacteriseConfig`` (the parameters) and ``Progress`` (what a callback hears);
- ``entry``: ``characterise``, which runs them all.
"""

from ripcli.characterise.budget import budget_components, capped, least_doubles
from ripcli.characterise.calibration import (
    PieceStatistics,
    calibrate,
    downdated_refit,
    held_out_piece,
    piece_statistics,
    warm_refit,
)
from ripcli.characterise.config import LOO_REFITS, CharacteriseConfig, Progress
from ripcli.characterise.culling import CullResult, RipVerdict, cull_rips
from ripcli.characterise.entry import Characterisation, characterise, check_demonstrations, warn_transit_rips
from ripcli.characterise.normalisation_choice import (
    MIN_CHORD_TURN,
    carried_over,
    choose_normalisation,
    chord_turn,
    translated,
    world_held_out,
)
from ripcli.characterise.rip_search import RelationalInterestPoint, extract_rips, rip_threshold, search_rips
from ripcli.characterise.segment_fit import MIN_LOO_PIECES, fit_segment, independent_observations, physical_floor
from ripcli.characterise.segmentation import resample_piece, segment_demonstrations, segment_samples

__all__ = [
    # the entry point (section 2.1 end to end)
    "characterise", "CharacteriseConfig", "Characterisation", "Progress", "check_demonstrations",
    # 2.1.1 RIP search, 2.1.2 culling
    "extract_rips", "search_rips", "rip_threshold", "RelationalInterestPoint",
    "cull_rips", "CullResult", "RipVerdict", "warn_transit_rips",
    # 2.1.3 segmentation and the normalisation choice
    "segment_demonstrations", "segment_samples", "resample_piece",
    "choose_normalisation", "translated", "world_held_out", "chord_turn", "carried_over", "MIN_CHORD_TURN",
    # 2.1.4 one mixture per segment, and the budget of section 4
    "fit_segment", "physical_floor", "independent_observations", "MIN_LOO_PIECES",
    "budget_components", "capped", "least_doubles",
    # calibration (leave-one-demonstration-out)
    "calibrate", "warm_refit", "piece_statistics", "PieceStatistics", "held_out_piece", "downdated_refit",
    "LOO_REFITS",
]
