"""What a characterisation is asked to do: its parameters and what its callback hears.

Core module (no files, no printing). ``CharacteriseConfig`` holds the parameters of section 2.1
(the RIP threshold of 2.1.1, the transit quorum of 2.1.2's culling, the resampling of 2.1.3, the
split/merge EM of 2.1.4 with its floor, selection and covariance structure) and of the departures
docs/design.md describes (the normalisation choice, leave-one-out calibration, a --max-doubles budget).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ripcli.characterise import rip_search
from ripcli.core.alignment import ALIGNMENTS

LOO_REFITS = ("warm", "full", "downdate")
NORMALISATIONS = ("select", "full")  # between two RIPs: FULL or TRANSLATE by held-out likelihood; always FULL
COVARIANCES = ("select", "full")
SELECTIONS = ("loo", "loo-1se", "loo-lean", "loo-flat", "bic")
EMS = ("default", "literal")  # literal: section 2.1.4 as written (segment_fit.fit_segment)


@dataclass(frozen=True)
class CharacteriseConfig:
    """Parameters of section 2.1 (defaults: the paper's section 3 where it gives them)."""

    rip_threshold: float = rip_search.DEFAULT_THRESHOLD_FRACTION  # fraction of the workspace diagonal (spread)
    iterations: int = 45          # outer split/merge iterations (paper: 45)
    em_iterations: int = 500      # EM iterations per outer iteration (paper: 500)
    samples_per_segment: int = 100  # resampled points per demonstration and segment (see docs/design.md)
    covariance_floor: float | None = None  # None: the physical floor below; a number: the floor in units
    #                                        of each column's variance (ripcli <= 0.5's rule)
    position_floor: float = 1e-3    # m, least std of a component in space (>= the stylus's 20 um step)
    time_floor: float = 0.1         # s, least std of a component in time (how well a person repeats timing)
    observation_interval: float | None = 0.1  # s, samples closer than this are one observation for
    #                                            model selection (None: every resampled row counts)
    max_doubles: int | None = None  # a ceiling on the model's size (None: what the criterion chooses)
    covariance: str = "select"      # "select": each component full or block-diagonal; "full": the paper's
    normalisation: str = "select"  # "select": a segment between RIPs FULL or TRANSLATE by held-out likelihood
    #                                (choose_normalisation); "full": the paper's FULL wherever the ends allow
    selection: str = "loo"          # "loo": components and structures by leave-one-demonstration-out
    #                                 likelihood (>= 3 demonstrations; fewer: BIC); "loo-1se": the same, the
    #                                 size by the one-standard-error rule (gmm.held_out_size); "loo-lean" /
    #                                 "loo-flat": every double priced 0.25 / 2 held-out nats per demonstration,
    #                                 structures by majority vote (segment_fit.DOUBLE_COST); "bic": BIC alone
    routes: bool = True             # fit the routes of a segment apart (characterise.routes, docs/design.md
    #                                 "Routes"); False: the paper's one mixture over all pieces
    templates: tuple[str, ...] = ("displacement", "pair")
    orientation_rips: bool = True   # oriented demonstrations: also search RIPs precise in the tool's orientation
    #                                 relative to a turning fiducial and loose in position (characterise.
    #                                 orientation.extract_orientation_rips); False: position templates only
    transit_quorum: int = 0         # RIPs passed in transit need this many demonstrations (0: the paper's
    #                                 culling keeps them; culling.chance_alignment, docs/design.md)
    calibrate: bool = True          # leave-one-out scores for recognition's default threshold
    loo_refit: str = "downdate"     # calibration's refits: "warm" (EM from the full fit), "full" (fit_segment)
    #                                 or "downdate" (one M-step from the full fit's statistics)
    loo_em_iterations: int = 100    # "warm": EM steps per leave-one-out refit at most
    align: str = "none"             # "none": the paper's p(x, T) over real time; "dtw": each segment's pieces
    #                                 registered to their DBA template first (characterise.alignment)
    em: str = "default"             # "literal": the split/merge EM of section 2.1.4 as written (all
    #                                 `iterations`, the last mixture, the eigenvalue floor, pi < K/S);
    #                                 floor, selection and covariance options then do not apply

    def as_dict(self) -> dict[str, Any]:
        return {"rip_threshold": self.rip_threshold, "iterations": self.iterations,
                "em_iterations": self.em_iterations, "samples_per_segment": self.samples_per_segment,
                "covariance_floor": self.covariance_floor, "position_floor": self.position_floor,
                "time_floor": self.time_floor, "observation_interval": self.observation_interval,
                "max_doubles": self.max_doubles, "covariance": self.covariance, "selection": self.selection,
                "normalisation": self.normalisation,
                "templates": list(self.templates), "transit_quorum": self.transit_quorum,
                "calibrate": self.calibrate, "loo_refit": self.loo_refit,
                **({"align": self.align} if self.align != "none" else {}),
                **({"em": self.em} if self.em != "default" else {}),
                **({"routes": self.routes} if not self.routes else {}),  # absent: default (older models' bytes kept)
                **({"orientation_rips": False} if not self.orientation_rips else {})}

    def __post_init__(self) -> None:
        if int(self.transit_quorum) != self.transit_quorum or self.transit_quorum < 0:
            raise ValueError(f"transit_quorum must be an integer >= 0, got {self.transit_quorum!r}.")
        if self.loo_refit not in LOO_REFITS:
            raise ValueError(f"loo_refit must be one of {', '.join(LOO_REFITS)}, got {self.loo_refit!r}.")
        if self.covariance not in COVARIANCES:
            raise ValueError(f"covariance must be one of {', '.join(COVARIANCES)}, got {self.covariance!r}.")
        if self.align not in ALIGNMENTS:
            raise ValueError(f"align must be one of {', '.join(ALIGNMENTS)}, got {self.align!r}.")
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {', '.join(SELECTIONS)}, got {self.selection!r}.")
        if self.em not in EMS:
            raise ValueError(f"em must be one of {', '.join(EMS)}, got {self.em!r}.")
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(f"normalisation must be one of {', '.join(NORMALISATIONS)}, "
                             f"got {self.normalisation!r}.")


@dataclass(frozen=True)
class Progress:
    """What a callback hears: the stage, and how far it is."""

    stage: str        # "rips", "segment", "calibrate"
    done: int
    total: int
    detail: str = ""
