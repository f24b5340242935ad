"""The development / held-out split of the benchmark data: one home, fixed, named.

Tune on one part, judge on the other (issue 28, goal 3). A default chosen by a measurement may be
chosen on :data:`LASA_DEVELOPMENT` shapes and development seeds only; a quality verdict in the
report is taken on :data:`LASA_HELD_OUT` shapes and held-out seeds, the all-data figure beside it.
docs/design.md ("Development and held-out data") says which part chose each default.

* LASA: the 30 shapes drawn once into two halves of 15 (``np.random.default_rng(28).permutation``
  of the sorted names, the first 15 development) and written out here as names, so the split never
  moves with numpy or with the shape list.
* Synthetic scenarios: every bench draws its demonstrations from ``np.random.default_rng([key,
  seed])``. Seeds below :data:`HELD_OUT_FROM` are development (the seeds the defaults were measured
  on: fixtures' seed 0, bench_gmm's 0-2, bench_characterise's 0-12, bench_size's 1-3, ...); seeds
  from :data:`HELD_OUT_FROM` on are held out: no default may be chosen on them. bench_size keeps
  its own older split (development seeds 1-3, held-out 4-6; docs/design.md "Size ...").

Caveat written where the figures are: every default chosen before this split (issue 28) was chosen
on all 30 LASA shapes, the held-out half included; LASA's held-out figures are therefore held out
from the peers' tuning and from every choice made since, not from the history. The synthetic
held-out seeds are new: no measurement had used them.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

DEVELOPMENT = "development"
HELD_OUT = "held-out"
ALL = "all"

LASA_DEVELOPMENT: tuple[str, ...] = (
    "Angle", "GShape", "JShape_2", "Khamesh", "LShape", "Leaf_1", "Multi_Models_1", "Multi_Models_2",
    "Multi_Models_3", "PShape", "Saeghe", "Sine", "Snake", "Trapezoid", "Zshape")
LASA_HELD_OUT: tuple[str, ...] = (
    "BendedLine", "CShape", "DoubleBendedLine", "JShape", "Leaf_2", "Line", "Multi_Models_4", "NShape",
    "RShape", "Sharpc", "Spoon", "Sshape", "WShape", "Worm", "heee")

HELD_OUT_FROM = 1000

# the synthetic seeds each bench uses, per part (full runs; quick runs take the first of each)
LINE_DRAWING_SEEDS = {DEVELOPMENT: (0, 1, 2), HELD_OUT: (1000, 1001, 1002)}     # bench_gmm, key 31
CALIBRATION_SEEDS = {DEVELOPMENT: (0, 1, 2), HELD_OUT: (1000, 1001, 1002)}      # bench_characterise, key 41
# the sections split in wave 13 (each verdict on the held-out seeds, the development figure beside it)
ROUTES_SEEDS = {DEVELOPMENT: tuple(range(10)), HELD_OUT: tuple(range(1000, 1010))}  # synthesise_set(seed=)
LOOPS_SEEDS = {DEVELOPMENT: tuple(range(10)), HELD_OUT: tuple(range(1000, 1010))}   # bench_loops, key 61
# bench_reproduce and bench_budget (key 51): the line-drawing model's 4 demonstrations, and the scenes it is
# reproduced in. The development scenes keep their older numbers 2024-2035 (``default_rng(seed)``,
# measured before the split: they chose the join low-pass), development despite the rule above.
REPRODUCE_SEEDS = {DEVELOPMENT: (100, 101, 102, 103), HELD_OUT: (1000, 1001, 1002, 1003)}
REPRODUCE_SCENES = {DEVELOPMENT: tuple(range(2024, 2036)), HELD_OUT: tuple(range(1000, 1012))}
# bench_oriented (key 71): demonstrations 300-305, scenes 4000-4011, recognition logs 500-505 (correct)
# and 600-605 (line elsewhere) in development, older numbers again; held out: new seeds of each kind
ORIENTED_SEEDS = {DEVELOPMENT: {"demos": tuple(range(300, 306)), "scenes": tuple(range(4000, 4012)),
                                "correct": tuple(range(500, 506)), "elsewhere": tuple(range(600, 606))},
                  HELD_OUT: {"demos": tuple(range(1000, 1006)), "scenes": tuple(range(1000, 1012)),
                             "correct": tuple(range(1100, 1106)), "elsewhere": tuple(range(1200, 1206))}}
REPRODUCE_KEY, LOOPS_KEY, ORIENTED_KEY = 51, 61, 71


def held_out_rng(key: int, seed: int, stream: int = 0) -> np.random.Generator:
    """The generator of one held-out draw: ``default_rng([key, seed, stream])`` (a bench's key, a seed
    >= HELD_OUT_FROM, one stream per use: demonstrations, scene, test logs), a stream no development
    measurement drew from (the development draws keep their older ``default_rng(seed)`` forms)."""
    if seed < HELD_OUT_FROM:
        raise ValueError(f"seed {seed} is a development seed (held-out seeds are >= {HELD_OUT_FROM})")
    return np.random.default_rng([key, seed, stream])


def lasa_part(shape: str) -> str:
    """``"development"`` or ``"held-out"``; a name outside the 30 shapes is an error."""
    if shape in LASA_DEVELOPMENT:
        return DEVELOPMENT
    if shape in LASA_HELD_OUT:
        return HELD_OUT
    raise ValueError(f"{shape!r} is not a LASA shape of the split")


def seed_part(seed: int) -> str:
    return HELD_OUT if seed >= HELD_OUT_FROM else DEVELOPMENT


def lasa_shapes(part: str, names: Iterable[str] | None = None) -> list[str]:
    """The shapes of a part (``ALL``: both), in sorted order, restricted to ``names`` if given."""
    chosen = {DEVELOPMENT: LASA_DEVELOPMENT, HELD_OUT: LASA_HELD_OUT,
              ALL: LASA_DEVELOPMENT + LASA_HELD_OUT}[part]
    pool = sorted(chosen) if names is None else [n for n in names if n in chosen]
    return sorted(pool)


def quick_lasa_shapes(per_part: int) -> list[str]:
    """A quick run's subset: the first ``per_part`` shapes of each part (sorted), so a quick run
    still has both parts."""
    return sorted(sorted(LASA_DEVELOPMENT)[:per_part] + sorted(LASA_HELD_OUT)[:per_part])
