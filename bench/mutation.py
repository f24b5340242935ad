"""Mutation testing of the core modules with mutmut (>= 3): how much of the code the unit tests guard.

``make mutation`` (the report's ``mutation`` section, bench/bench_mutation.py, which calls
``main`` here; ``python -m bench.mutation [MODULE...]`` alone writes only the JSON) copies the tracked
tree (ripcli/, tests/, fixtures/, docs/, pyproject.toml) to ``bench/out/mutation/tree`` -- mutmut
writes its ``mutants/`` copy and cache there, never in the working tree -- writes a ``setup.cfg``
naming the module to mutate and its own unit tests (:data:`TARGETS`), runs ``mutmut run`` under
``nice`` and reads ``mutmut results --all true``. Each module is run on its own (mutmut's test
selection is one list for a run), so a mutant of a module meets only that module's tests. The
scores land in ``bench/out/mutation.json``.

Score per module: killed / (killed + survived + no tests), timeouts counted killed (mutmut's own
rule); a suspicious or skipped mutant is listed, not scored. :data:`EQUIVALENT` names survivors
judged equivalent (no test can kill them: the mutated code behaves the same), each with its reason;
they are shown and excluded from the adjusted score, never from the raw one.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "out" / "mutation"
RESULTS = ROOT / "bench" / "out" / "mutation.json"
BAR = 0.80

# module -> the unit tests that are its own (run against each of its mutants)
TARGETS: dict[str, list[str]] = {  # smallest first
    "ripcli/core/arrays.py": ["tests/core/test_units_arrays.py"],
    "ripcli/core/units.py": ["tests/core/test_units_arrays.py"],
    "ripcli/core/rips.py": ["tests/characterise/test_rips.py", "tests/core/test_rip_templates.py"],
    "ripcli/core/normalisation.py": ["tests/characterise/test_segmentation.py",
                                     "tests/core/test_normalisation_rules.py"],
    "ripcli/core/alignment.py": ["tests/core/test_alignment.py"],
    "ripcli/core/demonstration.py": ["tests/core/test_demonstration.py", "tests/core/test_tool_orientation.py"],
    "ripcli/core/frames.py": ["tests/core/test_frames.py", "tests/core/test_object_frames.py"],
    "ripcli/core/obstacles.py": ["tests/core/test_obstacles.py"],
    # the modules issue 28 names: RIP search and culling, segmentation, the mixture fit, recognition's scoring
    "ripcli/characterise/culling.py": ["tests/characterise/test_rips.py", "tests/characterise/test_culling.py"],
    "ripcli/characterise/segmentation.py": ["tests/characterise/test_segmentation.py",
                                            "tests/characterise/test_segment_bounds.py"],
    # scoring's own tests: the rule step by step, and the fast ones of test_recognition / orientation_segments
    # (their others characterise a line model or pours first: seconds to 18 s a mutant)
    "ripcli/recognise/scoring.py": ["tests/recognise/test_scoring.py", *[
        f"tests/recognise/{name}" for name in (
            "test_orientation_segments.py::test_worst_window_mean_is_the_brute_force_minimum",
            "test_worst_stretch.py::test_worst_stretch_is_the_least_window_mean",
            "test_worst_stretch.py::test_a_dip_over_part_of_a_piece_is_found_where_the_mean_hides_it",
            "test_orientation_segments.py::test_tight_log_density_is_scipys_normal_on_the_tight_directions",
            "test_recognition.py::test_score_matches_closed_form",
            "test_recognition.py::test_observed_mixture_adds_measurement_noise_in_normalised_units",
            "test_recognition.py::test_anchors_are_refined_between_samples",
            "test_recognition.py::test_pieces_are_normalised_exactly_as_characterise_does",
            "test_recognition.py::test_observed_log_density_is_log_density_under_the_observed_mixture")]],
    "ripcli/gmm/_em.py": ["tests/gmm/test_em.py"],
    "ripcli/characterise/rip_search.py": ["tests/characterise/test_rips.py",
                                          "tests/characterise/test_rip_search_memory.py"],
    "ripcli/characterise/_tuple_search.py": ["tests/characterise/test_rips.py"],
    "ripcli/gmm/_moves.py": ["tests/gmm/test_gmm.py"],
    "ripcli/gmm/_criteria.py": ["tests/gmm/test_gmm.py", "tests/gmm/test_size_rule.py"],
}

# mutant name -> why no test can kill it (the mutated program behaves identically)
EQUIVALENT: dict[str, str] = {
    "ripcli.core.arrays.x_frozen_array__mutmut_7":
        "drops `copy=True` from np.array, whose default is copy=True: the same call",
    "ripcli.core.units.x_fits_int64_ns__mutmut_1":
        "the default nanos 0 -> 1: s * 10^9 + 1 <= 2^63 - 1 exactly when s * 10^9 <= 2^63 - 1, since "
        "2^63 - 1 is not a multiple of 10^9 (and 1 < 10^9): the same answer for every whole second",
    # culling: `step` is np.sign of integer differences (-1, 0 or 1) and any zero already answered True
    "ripcli.characterise.culling.x_contradicts__mutmut_11":
        "`step > 0` -> `step >= 0` after `np.any(step == 0)` returned False: no step is 0, the same test",
    "ripcli.characterise.culling.x_contradicts__mutmut_14":
        "`step < 0` -> `step <= 0` after `np.any(step == 0)` returned False: no step is 0, the same test",
    "ripcli.characterise.culling.x_contradicts__mutmut_15":
        "`step < 0` -> `step < 1` on signs (-1, 0, 1) with no 0 left: the same test",
    "ripcli.characterise.culling.x_cull_rips__mutmut_1":
        "the default transit_quorum 0 -> 1: chance_alignment needs n_demos < quorum, and no RIP has fewer "
        "than 1 demonstration, so neither default drops anything",
    "ripcli.characterise.segmentation.x_segment_bounds__mutmut_7":
        "`np.asarray(rip_indices, dtype=np.int64)` -> dtype=None: every index is read through int(), which truncates "
        "as the int64 cast does",
    "ripcli.characterise.segmentation.x_segment_bounds__mutmut_9":
        "the int64 dtype dropped: every index is read through int(), which truncates as the int64 cast does",
    "ripcli.characterise.segmentation.x_segment_bounds__mutmut_11":
        "reshape(-2, N): numpy takes any negative size as the one to infer, as -1",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_7":
        "`np.asarray(rip_indices, dtype=np.int64)` -> dtype=None: every index is read through int(), which truncates "
        "as the int64 cast does",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_9":
        "the int64 dtype dropped: every index is read through int(), which truncates as the int64 cast does",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_11":
        "reshape(-2, N): numpy takes any negative size as the one to infer, as -1",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_62":
        "`zip(..., strict=True)` loosened over demos and spans, lists this function builds one per demonstration: "
        "never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_65":
        "`zip(..., strict=True)` loosened over demos and spans, lists this function builds one per demonstration: "
        "never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_66":
        "`zip(..., strict=True)` loosened over demos and spans, lists this function builds one per demonstration: "
        "never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_77":
        "`zip(..., strict=True)` loosened over demos and spans (the chords), lists this function builds one per "
        "demonstration: never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_80":
        "`zip(..., strict=True)` loosened over demos and spans (the chords), lists this function builds one per "
        "demonstration: never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_81":
        "`zip(..., strict=True)` loosened over demos and spans (the chords), lists this function builds one per "
        "demonstration: never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_89":
        "`zip(..., strict=True)` loosened over demos and rotations, lists this function builds one per demonstration:"
        " never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_92":
        "`zip(..., strict=True)` loosened over demos and rotations, lists this function builds one per demonstration:"
        " never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_93":
        "`zip(..., strict=True)` loosened over demos and rotations, lists this function builds one per demonstration:"
        " never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_98":
        "`zip(..., strict=True)` loosened over demos and spans and rotations, lists this function builds one per "
        "demonstration: never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_102":
        "`zip(..., strict=True)` loosened over demos and spans and rotations, lists this function builds one per "
        "demonstration: never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_103":
        "`zip(..., strict=True)` loosened over demos and spans and rotations, lists this function builds one per "
        "demonstration: never of different lengths",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_28":
        "the last sample n - 1 -> n + 1 for a segment with no end RIP: only used as a slice end "
        "(times/positions[first:stop + 1]), which numpy clips to the same samples",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_58":
        "rotation_at(times[first:first + 2])[0]: the first of the rows is still the rotation at times[first]",
    "ripcli.characterise.segmentation.x_segment_demonstrations__mutmut_70":
        "demos[0].n_dims -> demos[1].n_dims: every demonstration of a set has the same dimension (checked before "
        "segmentation; a set has >= 2)",
    # EM (section 2.1.4)
    "ripcli.gmm._em.x__extrapolate__mutmut_5":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_8":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_9":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_18":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_22":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_23":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_63":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_67":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__extrapolate__mutmut_68":
        "`zip(..., strict=True)` loosened over the three Parameters tuples (weights, means, covariances): "
        "always three long",
    "ripcli.gmm._em.x__m_step__mutmut_14":
        "an empty component divided by 2.0 instead of 1.0: its mean and scatter are then replaced by the old "
        "ones, so the divisor is never seen",
    "ripcli.gmm._em.x_em_arrays__mutmut_48":
        "`len(history) > max_iter` -> `>=` after an accelerated first step: at len == max_iter the loop then "
        "takes the same EM step the second step would, and stops, no extrapolation either way",
    "ripcli.gmm._em.x_em_arrays__mutmut_62":
        "`continue` -> `break` where converged or past max_iter: the loop condition exits on exactly those",
    "ripcli.gmm._em.x_mixture_from_responsibilities__mutmut_5":
        "resp's float64 dtype dropped: every use of resp is a product or sum with X's float64, which promotes"
        " exactly (an int or float32 converts without rounding)",
    "ripcli.gmm._em.x_mixture_from_responsibilities__mutmut_7":
        "resp's float64 dtype dropped: every use of resp is a product or sum with X's float64, which promotes"
        " exactly (an int or float32 converts without rounding)",
    "ripcli.gmm._em.x_mixture_from_responsibilities__mutmut_24":
        "the placeholder means/covariances sized by n instead of K: _m_step reads them only for an empty "
        "component, which the check before refuses",
    "ripcli.gmm._em.x_mixture_from_responsibilities__mutmut_29":
        "the placeholder means None: _m_step reads them only for an empty component, which the check before "
        "refuses",
    "ripcli.gmm._em.x_mixture_from_responsibilities__mutmut_30":
        "the placeholder covariances None: _m_step reads them only for an empty component, which the check "
        "before refuses",
    # recognition's scoring rule
    "ripcli.recognise.scoring.x_headline__mutmut_4":
        "`if orientation_term != 0.0 or True`: adds a term of 0.0, and x + 0.0 == x bit for bit (only -0.0 "
        "turns +0.0, a score no log has)",
    "ripcli.recognise.scoring.x_observed_log_density__mutmut_100":
        "the fallback for a non-finite peak 0.0 -> 1.0: the peak is non-finite only when every value is -inf "
        "(or NaN), and c + log(sum(exp(-inf))) is -inf (NaN) for any finite c",
    "ripcli.recognise.scoring.x_observed_log_density__mutmut_40":
        "rows' float64 dtype dropped: the product with the float64 precision promotes an int or float32 row "
        "exactly",
    "ripcli.recognise.scoring.x_observed_log_density__mutmut_42":
        "rows' float64 dtype dropped: the product with the float64 precision promotes an int or float32 row "
        "exactly",
    "ripcli.recognise.scoring.x_observed_log_density__mutmut_87":
        "reshape(k, d, -2): numpy takes any negative size as the one to infer",
    "ripcli.recognise.scoring.x_orientation_inflation__mutmut_12":
        "rip_tolerance's floor 0 -> its default OBSERVATION_STD (0.5 mm) sqrt(3): the tolerance of a spread "
        "of 1 is >= 1, far above it, for every N",
    "ripcli.recognise.scoring.x_rip_orientation_errors__mutmut_36":
        "`apart < at` -> `<=`: the matched sample is never apart from itself (distance 0 <= a tolerance >= 0)",
    "ripcli.recognise.scoring.x_rip_orientation_errors__mutmut_44":
        "`apart > at` -> `>=`: the matched sample is never apart from itself (distance 0 <= a tolerance >= 0)",
    "ripcli.recognise.scoring.x_rip_orientation_term__mutmut_29":
        "`zip(errors, tolerances, strict=True)` loosened: both lists are one per model RIP",
    "ripcli.recognise.scoring.x_rip_orientation_term__mutmut_32":
        "`zip(errors, tolerances, strict=True)` loosened: both lists are one per model RIP",
    "ripcli.recognise.scoring.x_rip_orientation_term__mutmut_33":
        "`zip(errors, tolerances, strict=True)` loosened: both lists are one per model RIP",
    "ripcli.recognise.scoring.x_segment_orientation_term__mutmut_4":
        "`zip(segments, segment_orientation_rows(...), strict=True)` loosened: the rows are one per segment",
    "ripcli.recognise.scoring.x_segment_orientation_term__mutmut_7":
        "`zip(segments, segment_orientation_rows(...), strict=True)` loosened: the rows are one per segment",
    "ripcli.recognise.scoring.x_segment_orientation_term__mutmut_14":
        "`zip(segments, segment_orientation_rows(...), strict=True)` loosened: the rows are one per segment",
    "ripcli.recognise.scoring.x_segment_orientation_rows__mutmut_9":
        "anchors' float64 dtype dropped: each is read through float() and np.floor/np.rint, the same for an "
        "int or float32 anchor",
    "ripcli.recognise.scoring.x_segment_orientation_rows__mutmut_11":
        "anchors' float64 dtype dropped: each is read through float() and np.floor/np.rint, the same for an "
        "int or float32 anchor",
    "ripcli.recognise.scoring.x_segment_orientation_rows__mutmut_15":
        "`zip(segments, segment_pieces(...), strict=True)` loosened: the pieces are one per segment",
    "ripcli.recognise.scoring.x_segment_orientation_rows__mutmut_18":
        "`zip(segments, segment_pieces(...), strict=True)` loosened: the pieces are one per segment",
    "ripcli.recognise.scoring.x_segment_orientation_rows__mutmut_25":
        "`zip(segments, segment_pieces(...), strict=True)` loosened: the pieces are one per segment",
    "ripcli.recognise.scoring.x_segment_pieces__mutmut_3":
        "anchors' float64 dtype dropped: each is read through float(), the same for an int or float32 anchor",
    "ripcli.recognise.scoring.x_segment_pieces__mutmut_5":
        "anchors' float64 dtype dropped: each is read through float(), the same for an int or float32 anchor",
    "ripcli.recognise.scoring.x_worst_window_mean__mutmut_19":
        "a NaN value replaced by 1.0 instead of 0.0: its weight is 0 already, so it adds 0 to every sum "
        "either way",
    "ripcli.recognise.scoring.x_worst_window_mean__mutmut_27":
        "`< window` -> `<=`: at a span of exactly one window the only window is the whole log, whose mean the"
        " short-log branch gives too (the same weights)",
    "ripcli.recognise.scoring.x_worst_window_mean__mutmut_29":
        "the `weights.sum() > 0` guard in the short-log branch changed: a sum <= 0 has returned 0.0 three "
        "lines before, so the guard is always true",
    "ripcli.recognise.scoring.x_worst_window_mean__mutmut_36":
        "the `weights.sum() > 0` guard in the short-log branch changed: a sum <= 0 has returned 0.0 three "
        "lines before, so the guard is always true",
    "ripcli.recognise.scoring.x_worst_window_mean__mutmut_38":
        "the `weights.sum() > 0` guard in the short-log branch changed: a sum <= 0 has returned 0.0 three "
        "lines before, so the guard is always true",
    "ripcli.recognise.scoring.x_tight_log_density__mutmut_18":
        "einsum's subscripts upper-cased (\"MIJ,MI->MJ\"): the same contraction",
    "ripcli.recognise.scoring.x_tight_log_density__mutmut_63":
        "the placeholder variance of a loose direction 1.0 -> 2.0: its term is dropped by the outer "
        "np.where(tight, ..., 0.0)",
    "ripcli.recognise.scoring.x_tight_log_density__mutmut_74":
        "the placeholder variance of a loose direction 1.0 -> 2.0 inside the log: its term is dropped by the "
        "outer np.where(tight, ..., 0.0)",
    "ripcli.recognise.scoring.x_time_tolerant_log_density__mutmut_15":
        "`+= shift` -> `-= shift`: the shifts are linspace(-band, band, 9), symmetric about 0, so the best "
        "over them is the same (to an ulp)",
    "ripcli.recognise.scoring.x_trapezoid_weights__mutmut_8":
        "`weights[:-1] += gaps / 2` -> `=`: weights starts at zeros, so the first update is the same either "
        "way",
    "ripcli.recognise.scoring.x_segment_pieces__mutmut_71":
        "the end anchor passed for a segment without an end RIP: such a segment has a start RIP (segmentation"
        " refuses a model without RIPs), and a TRANSLATE piece shifts to its start",
    "ripcli.recognise.scoring.x_segment_pieces__mutmut_85":
        "the piece's length passed for a TRANSLATE piece too: its length is 1.0, the scale aligned_times uses"
        " for None",
    "ripcli.recognise.scoring.x_worst_window_mean__mutmut_77":
        "the placeholder divisor of an empty window 1.0 -> 2.0: such windows are dropped by means[spans > 0]",
}

STATUS = re.compile(r"^\s*(?P<name>[\w.]+__mutmut_\d+): (?P<status>[\w ]+?)\s*$")


def mutmut_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mutmut")
    except PackageNotFoundError:
        return "not installed"


def tracked(paths: list[str]) -> list[str]:
    """The files git would commit under ``paths``: tracked ones and new ones not ignored (a test being
    written counts), those deleted in the working tree left out."""
    done = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", *paths], cwd=ROOT,
                          capture_output=True, text=True, check=True)
    return [p for p in dict.fromkeys(done.stdout.split()) if (ROOT / p).is_file()]


def prepare(targets: dict[str, list[str]], tree: Path) -> None:
    """The tracked tree copied to ``tree`` (an old mutants/ cache kept), and its setup.cfg."""
    for name in ("ripcli", "tests", "fixtures", "docs", "mutants"):  # a fresh run: the cache keys on the config too
        shutil.rmtree(tree / name, ignore_errors=True)
    for relative in tracked(["ripcli", "tests", "fixtures", "docs", "pyproject.toml"]):
        target = tree / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / relative, target)
    tests = sorted({t for paths in targets.values() for t in paths})
    lines = ["[mutmut]", "source_paths=ripcli", "only_mutate=", *[f"    {m}" for m in targets],
             "pytest_add_cli_args_test_selection=", *[f"    {t}" for t in tests], "also_copy=", "    tests/",
             "    fixtures/", "    docs/", "    pyproject.toml", "pytest_add_cli_args=", "    -p",
             "    no:cacheprovider", "    -q", "use_git_change_detection=false", ""]
    # pyproject.toml has no [tool.mutmut]: mutmut reads setup.cfg
    (tree / "setup.cfg").write_text("\n".join(lines))


def module_of(mutant: str) -> str:
    """``ripcli.core.rips.x_f__mutmut_3`` -> ``ripcli/core/rips.py``."""
    dotted = mutant.rsplit("__mutmut_", 1)[0]
    parts = dotted.split(".")
    while parts:
        candidate = "/".join(parts) + ".py"
        if (ROOT / candidate).exists():
            return candidate
        parts.pop()
    return dotted


def score(statuses: dict[str, str], equivalent: dict[str, str]) -> dict[str, Any]:
    """Per module and in all: killed, survived, no tests, timeout, score and adjusted score."""
    by_module: dict[str, Counter] = {}
    survivors: dict[str, list[str]] = {}
    for name, status in statuses.items():
        module = module_of(name)
        by_module.setdefault(module, Counter())[status] += 1
        if status in ("survived", "no tests"):
            survivors.setdefault(module, []).append(name)
    rows = {}
    for module, counts in sorted(by_module.items()):
        killed = counts["killed"] + counts["timeout"]
        alive = counts["survived"] + counts["no tests"]
        equal = sum(name in equivalent for name in survivors.get(module, []))
        rows[module] = {"mutants": sum(counts.values()), "killed": killed, "survived": counts["survived"],
                        "no_tests": counts["no tests"], "timeout": counts["timeout"],
                        "other": sum(v for k, v in counts.items()
                                     if k not in ("killed", "timeout", "survived", "no tests")),
                        "equivalent": equal,
                        "score": killed / (killed + alive) if killed + alive else float("nan"),
                        "adjusted": killed / (killed + alive - equal) if killed + alive - equal else float("nan"),
                        "survivors": sorted(survivors.get(module, []))}
    return rows


def run_mutmut(tree: Path, jobs: int, names: list[str] | None = None) -> tuple[dict[str, str], float, str]:
    """``mutmut run`` in ``tree`` (only the mutants ``names``, if given) and every mutant's status."""
    env = {**os.environ, "PYTHONPATH": "", "CI": ""}
    started = time.time()
    done = subprocess.run(["nice", sys.executable, "-m", "mutmut", "run", "--max-children", str(jobs), *(names or [])],
                          cwd=tree, env=env, capture_output=True, text=True)
    seconds = time.time() - started
    listing = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=tree, env=env,
                             capture_output=True, text=True)
    statuses = {}
    for line in listing.stdout.splitlines():
        match = STATUS.match(line)
        if match:
            statuses[match["name"]] = match["status"]
    tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-5:])
    return statuses, seconds, tail


def survivor_diffs(tree: Path, module: str, names: list[str]) -> str:
    """Each surviving mutant as a unified diff of its function against the original, read from mutmut's
    mutated copy of ``module`` (what ``mutmut show NAME`` prints, without a process per mutant)."""
    import ast
    import difflib

    source = (tree / "mutants" / module).read_text()
    lines = source.splitlines()
    functions = {node.name: "\n".join(lines[node.lineno - 1:node.end_lineno]) for node in ast.walk(ast.parse(source))
                 if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and "__mutmut_" in node.name}
    out = []
    for name in names:
        function = name.rsplit(".", 1)[-1]
        original = functions.get(function.rsplit("__mutmut_", 1)[0] + "__mutmut_orig", "")
        mutated = functions.get(function, "")
        diff = difflib.unified_diff(original.splitlines(), mutated.splitlines(), lineterm="", n=1)
        out += [f"# {name}", *list(diff)[2:], ""]
    return "\n".join(out)


def write_results(commit: str, runs: dict[str, Any], statuses: dict[str, str]) -> None:
    """bench/out/mutation.json from the runs kept and made: per module its run (commit, seconds, tests, hash,
    stale), the scores, every mutant's status; the targets not run listed."""
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    document = {"commit": commit, "mutmut": mutmut_version(),
                "seconds": round(sum(r["seconds"] for r in runs.values()), 1),
                "targets": {m: TARGETS[m] for m in TARGETS if m in runs}, "runs": runs,
                "bar": BAR, "equivalent": EQUIVALENT, "modules": score(statuses, EQUIVALENT),
                "statuses": dict(sorted(statuses.items())),
                "not_run": [m for m in TARGETS if m not in runs],
                "complete": all(m in runs for m in TARGETS)}
    RESULTS.write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")


def content_hash(module: str, tests: list[str]) -> str:
    """sha256 (16 hex digits) of what a module's score depends on: its source, its test files, tests/conftest.py."""
    import hashlib

    digest = hashlib.sha256()
    for relative in [module, *sorted({t.split("::")[0] for t in tests}), "tests/conftest.py"]:
        path = ROOT / relative
        digest.update(relative.encode() + b"\0" + (path.read_bytes() if path.exists() else b"<missing>") + b"\0")
    return digest.hexdigest()[:16]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="mutants tested at once (default 2)")
    parser.add_argument("--again", action="store_true",
                        help="re-run only each module's stored survivors (valid while the module is unchanged "
                             "since its stored run and its tests were only added to: a killed mutant stays killed)")
    parser.add_argument("--reuse", action="store_true",
                        help="skip a module whose stored run saw the same source and tests (content_hash)")
    parser.add_argument("--stored-only", action="store_true",
                        help="run no mutant: rewrite the results from the stored runs, a changed module marked stale")
    parser.add_argument("modules", nargs="*", help=f"a subset of {', '.join(TARGETS)}")
    args = parser.parse_args(argv)
    unknown = [m for m in args.modules if m not in TARGETS]
    if unknown:
        print(f"bench.mutation: error: not a target: {', '.join(unknown)}", file=sys.stderr)
        return 2
    targets = {m: TARGETS[m] for m in args.modules} if args.modules else TARGETS
    # one mutmut run per module, each against its own tests only (mutmut's test selection is global)
    statuses, seconds = {}, 0.0
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    # a run of some modules keeps the stored results of the other targets (each with its own commit and time)
    stored = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    fresh = {m for m, r in stored.get("runs", {}).items()
             if m in TARGETS and r.get("hash") == content_hash(m, TARGETS[m])}
    kept = {m for m in stored.get("runs", {}) if m in TARGETS and (
        m not in targets or args.stored_only or (args.reuse and m in fresh))}
    runs = {m: {**r, "stale": m not in fresh} for m, r in stored.get("runs", {}).items() if m in kept}
    statuses.update({n: s for n, s in stored.get("statuses", {}).items() if module_of(n) in runs})
    if args.stored_only or all(m in kept for m in targets):
        targets = {}
        write_results(commit, runs, statuses)
    for module, tests in targets.items():
        if module in kept:
            continue
        tree = OUT / "tree"
        tree.mkdir(parents=True, exist_ok=True)
        seen = content_hash(module, tests)  # what the copy holds (a file edited during the run is not in it)
        prepare({module: tests}, tree)
        again, before = None, stored.get("runs", {}).get(module)
        if args.again:
            unchanged = before is not None and subprocess.run(
                ["git", "diff", "--quiet", before["commit"], "--", module], cwd=ROOT).returncode == 0
            if not unchanged:
                print(f"bench.mutation: error: --again needs a stored run of {module} at a commit with the same "
                      f"source", file=sys.stderr)
                return 2
            previous = {n: v for n, v in stored["statuses"].items() if module_of(n) == module}
            again = sorted(n for n, v in previous.items() if v in ("survived", "no tests"))
        found, took, tail = run_mutmut(tree, args.jobs, again)
        found = {name: status for name, status in found.items() if module_of(name) == module}
        if again is not None:
            found = {**previous, **{n: found[n] for n in again if n in found}}
            took += before["seconds"]
        if not found or all(status == "not checked" for status in found.values()):
            print(f"bench.mutation: error: mutmut reported no mutants of {module}; its output ended:\n{tail}",
                  file=sys.stderr)
            return 1
        print(f"{module}: {sum(v in ('killed', 'timeout') for v in found.values())}/{len(found)} killed "
              f"({took:.0f} s)", file=sys.stderr, flush=True)
        alive = sorted(n for n, v in found.items() if v in ("survived", "no tests"))
        try:  # for reading the survivors (the tree is reset by the next module's run)
            (OUT / (module.replace("/", "_") + ".survivors.txt")).write_text(survivor_diffs(tree, module, alive))
        except (OSError, SyntaxError, ValueError) as error:
            print(f"bench.mutation: survivors of {module} not written: {error}", file=sys.stderr)
        statuses.update(found)
        runs[module] = {"commit": commit if again is None else before["commit"], "seconds": round(took, 1),
                        "tests": tests, "survivors_rerun_at": commit if again is not None else None,
                        "hash": seen, "stale": seen != content_hash(module, tests)}
        # written after every module, so a long run stopped part-way keeps the modules it finished
        write_results(commit, runs, statuses)
    seconds = sum(r["seconds"] for r in runs.values())
    for module, row in json.loads(RESULTS.read_text())["modules"].items():
        print(f"{module}: {row['killed']}/{row['killed'] + row['survived'] + row['no_tests']} killed "
              f"({row['score']:.0%}), {row['survived']} survived, {row['no_tests']} no tests")
    print(f"wrote {RESULTS} ({seconds:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
