"""CLI start: how long ``ripcli --version`` and ``ripcli --help`` take, and what they import.

Each command runs in a fresh interpreter (the console script's own ``python``), timed by wall clock
from spawn to exit; median [min, max] over the runs, alternating with the peers so drifting machine
load hits all alike. Peers in the same run: the bare interpreter (``python -c pass``, the floor),
``import click`` (the CLI framework alone) and ``import numpy`` (what --version used to pay at
least). The imported modules come from ``python -X importtime``.

Run ``python -m bench.bench_cli [--quick]``.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from typing import Any

GOAL_S = 0.2
HEAVY = ("numpy", "scipy", "matplotlib")

RUNS = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "python -c 'import click'": [sys.executable, "-c", "import click"],
    "python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
    "ripcli --version": [sys.executable, "-m", "ripcli", "--version"],
    "ripcli --help": [sys.executable, "-m", "ripcli", "--help"],
    "ripcli inspect --help": [sys.executable, "-m", "ripcli", "inspect", "--help"],
}


def wall(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, capture_output=True, check=True)
    return time.perf_counter() - started


def imported(command: list[str]) -> set[str]:
    done = subprocess.run([command[0], "-X", "importtime", *command[1:]], capture_output=True, text=True,
                          check=True)
    return {line.split("|")[-1].strip() for line in done.stderr.splitlines() if line.startswith("import time:")}


def run(quick: bool = False) -> dict[str, Any]:
    repeats = 5 if quick else 15
    times: dict[str, list[float]] = {name: [] for name in RUNS}
    for command in RUNS.values():
        wall(command)  # warm the file cache
    for _ in range(repeats):
        for name, command in RUNS.items():
            times[name].append(wall(command))
    median = {name: statistics.median(values) for name, values in times.items()}
    heavy = {name: sorted(m for m in imported(RUNS[name]) if m.split(".")[0] in HEAVY and "." not in m)
             for name in ("ripcli --version", "ripcli --help", "ripcli inspect --help")}
    floor = median["python -c pass"]
    md = [f"Wall time from spawn to exit, {repeats} runs each, alternating; seconds.", "",
          "| command | median s | min s | max s | over bare python | heavy packages imported |",
          "|---|---|---|---|---|---|"]
    for name, values in times.items():
        md.append(f"| `{name}` | {median[name]:.3f} | {min(values):.3f} | {max(values):.3f} | "
                  f"{median[name] / floor:.2f} | {', '.join(heavy.get(name, [])) or '-'} |")
    start = max(median["ripcli --version"], median["ripcli --help"])
    clean = not heavy["ripcli --version"] and not heavy["ripcli --help"]
    return {
        "title": "CLI start",
        "goal": f"`ripcli --version` and `ripcli --help` import neither numpy nor scipy and take <= {GOAL_S:g} s "
                "(median)",
        "met": clean and start <= GOAL_S,
        "markdown": "\n".join(md),
        "version_median_s": median["ripcli --version"],
        "help_median_s": median["ripcli --help"],
        "numpy_import_median_s": median["python -c 'import numpy'"],
        "version_over_bare_python": median["ripcli --version"] / floor,
    }


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    outcome = run(quick=parser.parse_args().quick)
    print(outcome.pop("markdown"))
    for key, value in outcome.items():
        print(f"{key}: {value}")
