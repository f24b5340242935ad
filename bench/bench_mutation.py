"""Benchmark section: mutation score of the core modules against their own unit tests (mutmut >= 3).

Runs ``bench.mutation`` (see there: a scratch copy of the tree, mutmut run under nice, the scores per
module). A section run on request only (``make mutation`` = ``python -m bench.run --only mutation``):
a full ``make bench`` keeps the last mutation section it finds, with its own run stamp, rather than
spend the minutes again. ``--quick`` mutates only the two smallest modules (a smoke test of the
machinery, no verdict).
"""

from __future__ import annotations

import json
from typing import Any

from bench import mutation

QUICK_TARGETS = ("ripcli/core/units.py", "ripcli/core/arrays.py")


def table(document: dict[str, Any]) -> list[str]:
    lines = ["| module | mutants | killed (timeouts incl.) | survived | no tests | score | equivalent survivors | "
             "score without them | run (s, commit) |", "|---|---|---|---|---|---|---|---|---|"]
    runs = document.get("runs", {})
    for module, row in document["modules"].items():
        run = runs.get(module, {})
        stamp = f"{run.get('seconds', float('nan')):.0f} s, {str(run.get('commit', '?'))[:7]}" + (
            " (survivors re-run at " + run["survivors_rerun_at"][:7] + ")" if run.get("survivors_rerun_at") else "") + (
            ", **stale**: module or tests changed since" if run.get("stale") else "")
        lines.append(f"| `{module}` | {row['mutants']} | {row['killed']} | {row['survived']} | {row['no_tests']} | "
                     f"{row['score']:.1%} | {row['equivalent']} | {row['adjusted']:.1%} | {stamp} |")
    return lines


def run(quick: bool = False) -> dict[str, Any]:
    """Each target module's score; a module whose stored run (bench/out/mutation.json) saw the same source
    and tests is not run again (``--reuse``). With MUTATION_STORED_ONLY=1 in the environment nothing is
    run: the stored runs are rendered, a changed module marked stale, the targets never run listed."""
    import os

    modules = list(QUICK_TARGETS) if quick else list(mutation.TARGETS)
    flags = ["--stored-only"] if os.environ.get("MUTATION_STORED_ONLY") == "1" else ["--reuse"]
    code = mutation.main([*flags, *modules])
    if code != 0:
        raise RuntimeError(f"bench.mutation exited {code}")
    document = json.loads(mutation.RESULTS.read_text())
    rows = document["modules"]
    scored = {m: r for m, r in rows.items() if r["killed"] + r["survived"] + r["no_tests"]}
    below = [m for m, r in scored.items() if r["score"] < mutation.BAR]
    killed = sum(r["killed"] for r in scored.values())
    alive = sum(r["survived"] + r["no_tests"] for r in scored.values())
    not_run = [m for m in modules if m not in rows]
    md = [f"mutmut {mutation.mutmut_version()} on {len(rows)} of {len(modules)} target module(s), each against its "
          "own unit tests (bench/mutation.py `TARGETS`); score = killed / (killed + survived + no tests), timeouts "
          f"killed. {document['seconds']:.0f} s wall under nice in all (the runs' own times below; a module is "
          "re-run only when it or its tests changed).", "", *table(document), ""]
    if not_run:
        md += ["Targets not scored yet (no stored run): " + ", ".join(f"`{m}`" for m in not_run) + ".", ""]
    survivors = [(m, name) for m, r in scored.items() for name in r["survivors"]]
    if survivors:
        md += ["Surviving mutants (their diffs: bench/out/mutation/<module>.survivors.txt; equivalent ones say why):",
               ""]
        md += [f"- `{name}`" + (f": equivalent, {mutation.EQUIVALENT[name]}" if name in mutation.EQUIVALENT else "")
               for _, name in survivors[:60]]
        if len(survivors) > 60:
            md.append(f"- ... and {len(survivors) - 60} more")
        md.append("")
    return {"title": "Mutation testing: the core modules against their unit tests",
            "goal": f"every core module >= {mutation.BAR:.0%} of its mutants killed by its own unit tests "
                    f"({len(scored) - len(below)}/{len(scored)} modules; in all {killed}/{killed + alive})",
            "met": None if quick or not_run else not below, "markdown": "\n".join(md),
            "killed": killed, "mutants_scored": killed + alive,
            "score_all": killed / (killed + alive) if killed + alive else float("nan"),
            "modules": rows}
