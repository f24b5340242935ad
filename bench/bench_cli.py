"""CLI start: how long ``ripcli --version`` and ``ripcli --help`` take, and what they import.

Each command runs in a fresh interpreter (the console script's own ``python``), timed by wall clock
from spawn to exit; median [min, max] over the runs, alternating with the peers so drifting machine
load hits all alike. Peers in the same run: the bare interpreter (``python -c pass``, the floor),
``import click`` (the CLI framework alone) and ``import numpy`` (what --version used to pay at
least). The imported modules come from ``python -X importtime``. The verdict is on the process's
CPU time (user + system): on this shared machine the wall time of bare ``python -c pass`` ranges
from 0.02 s to 0.4 s with the load, the CPU time far less; the wall times are in the table.

Run ``python -m bench.bench_cli [--quick]``.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from typing import Any

from bench import noise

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


def wall(command: list[str]) -> tuple[float, float]:
    """Wall seconds from spawn to exit, and the child's CPU seconds (user + system)."""
    started = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited with {process.returncode}")
    return time.perf_counter() - started, usage.ru_utime + usage.ru_stime


def imported(command: list[str]) -> set[str]:
    done = subprocess.run([command[0], "-X", "importtime", *command[1:]], capture_output=True, text=True,
                          check=True)
    return {line.split("|")[-1].strip() for line in done.stderr.splitlines() if line.startswith("import time:")}


def run(quick: bool = False) -> dict[str, Any]:
    repeats = 5 if quick else 15
    times: dict[str, list[float]] = {name: [] for name in RUNS}
    cpu: dict[str, list[float]] = {name: [] for name in RUNS}
    for command in RUNS.values():
        wall(command)  # warm the file cache
    for _ in range(repeats):
        for name, command in RUNS.items():
            seconds, cpu_seconds = wall(command)
            times[name].append(seconds)
            cpu[name].append(cpu_seconds)
    median = {name: statistics.median(values) for name, values in times.items()}
    cpu_median = {name: statistics.median(values) for name, values in cpu.items()}
    heavy = {name: sorted(m for m in imported(RUNS[name]) if m.split(".")[0] in HEAVY and "." not in m)
             for name in ("ripcli --version", "ripcli --help", "ripcli inspect --help")}
    floor = median["python -c pass"]
    md = [f"Wall time from spawn to exit and the child's CPU time (user + system), {repeats} runs each, "
          "alternating; seconds. On a loaded machine the wall time of even bare Python grows several-fold; "
          "the CPU time and the ratios to the peers in the same run hold better.", "",
          "| command | median s | min s | max s | CPU s, median | over bare python | over `import click` | "
          "heavy packages imported |", "|---|---|---|---|---|---|---|---|"]
    click_time = median["python -c 'import click'"]
    for name, values in times.items():
        md.append(f"| `{name}` | {median[name]:.3f} | {min(values):.3f} | {max(values):.3f} | "
                  f"{cpu_median[name]:.3f} | {median[name] / floor:.2f} | {median[name] / click_time:.2f} | "
                  f"{', '.join(heavy.get(name, [])) or '-'} |")
    # the goals repeat by repeat (bench.noise): the slower of --version and --help in each repeat
    start_wall = noise.Spread.of(max(a, b) for a, b in zip(times["ripcli --version"], times["ripcli --help"],
                                                            strict=True))
    start_cpu = noise.Spread.of(max(a, b) for a, b in zip(cpu["ripcli --version"], cpu["ripcli --help"],
                                                           strict=True))
    over_click = noise.paired_ratio(start_cpu, cpu["python -c 'import click'"])
    clean = not heavy["ripcli --version"] and not heavy["ripcli --help"]
    return {
        "goals": [(f"`ripcli --version` and `--help` cost no more than importing click: <= 1.3x `python -c "
                   f"'import click'`'s CPU time in the same repeat ({noise.claim(over_click, 1.3)})",
                   noise.both(clean, noise.at_most(over_click, 1.3)))],
        "title": "CLI start",
        "goal": f"`ripcli --version` and `ripcli --help` import neither numpy nor scipy and take <= {GOAL_S:g} s "
                f"CPU time of the process ({noise.claim(start_cpu, GOAL_S, spec='.3f', unit=' s')}; wall "
                f"{start_wall.text('.3f')} s on this machine's load)",
        "met": noise.both(clean, noise.at_most(start_cpu, GOAL_S)),
        "markdown": "\n".join(md),
        "version_median_s": median["ripcli --version"],
        "version_cpu_median_s": cpu_median["ripcli --version"],
        "help_median_s": median["ripcli --help"],
        "numpy_import_median_s": median["python -c 'import numpy'"],
        "version_over_bare_python": median["ripcli --version"] / floor,
    }


if __name__ == "__main__":
    from bench.lasa import bench_main

    bench_main(run, __doc__.splitlines()[0], "the quick subset")
