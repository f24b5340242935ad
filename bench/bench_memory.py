"""Peak memory per input sample: each command run on long logs in a child process of its own.

Three takes of a slow line-drawing demonstration (the simulated stylus's, seeds 0-2, stretched in
time to n samples at 1 kHz, t,x,y,z) are written in a temporary folder as CSV (with a fiducial
sidecar) and as canonical MCAP, at two sizes (1e5 and 1e6 samples; quick: 1e4 and 1e5). Each
command runs as ``python -m ripcli ...`` in a child process; its peak resident set is the child's
``ru_maxrss``, as ``resource.getrusage(RUSAGE_CHILDREN)`` reports it in a small launcher process
that runs only that command. Bytes per sample is the growth of the peak between the two sizes over the growth in
input samples, so the interpreter's and the libraries' baseline cancels; characterise reads three
takes, so its input is 3n samples. Goal: every command <= 100 B/sample.

``--hour`` (``python -m bench.bench_memory --hour``, or ``make bench-hour``) runs every command on
1-hour takes (3.6 M samples at 1 kHz; characterise on three of them) against the 400 MB goal and stores
the result in HOUR_FILE (bench/memory-hour.json, tracked, with the commit it measured); the ``memory``
section renders that file as its "1-hour trace" table and goal, or says it was never run. It is not
part of ``make bench``: it costs about 20-40 min (writing the takes, then replay of a CSV and of an
MCAP, characterise, recognise, each in a child process; see the table's seconds).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GOAL_BYTES = 100.0   # per input sample, over the baseline
GOAL_HOUR_MB = 400.0  # a 1-hour trace at 1 kHz, each command
HOUR_SAMPLES = 3_600_000
HOUR_FILE = Path(__file__).resolve().parent / "memory-hour.json"
RATE = 1000.0        # Hz
TAKES = 3


def stretched_take(n: int, seed: int):
    """A line-drawing demonstration (seed ``seed``) stretched in time to ``n`` samples at 1 kHz."""
    from ripcli.core.demonstration import Demonstration
    from ripcli.simulate import scenarios

    demo = scenarios.synthesise("line-drawing", rng=np.random.default_rng(seed))
    times = np.arange(n) / RATE
    source = times * (demo.times[-1] / times[-1])
    positions = np.column_stack([np.interp(source, demo.times, demo.positions[:, k]) for k in range(3)])
    positions += np.random.default_rng(seed + 100).normal(scale=2e-5, size=positions.shape)  # sensor noise
    return Demonstration(times=times, positions=positions, fiducials=demo.fiducials,
                         start_ns=1_700_000_000_000_000_000, metadata={"scenario": "bench", "seed": seed})


def write_takes(folder: Path, n: int) -> dict[str, list[Path]]:
    """TAKES takes of n samples as canonical MCAP, and the first as CSV with its fiducial sidecar."""
    from ripcli.io import mcap as mcap_io

    folder.mkdir(parents=True, exist_ok=True)
    logs = []
    for seed in range(TAKES):
        demo = stretched_take(n, seed)
        path = folder / f"take-{seed}.mcap"
        mcap_io.write_demonstration(path, demo)
        logs.append(path)
        if seed == 0:
            csv = folder / "take-0.csv"
            t = demo.start_ns / 1e9 + demo.times  # seconds on the recorder's clock
            with csv.open("w") as handle:
                handle.write("t,x,y,z\n")
                np.savetxt(handle, np.column_stack([t, demo.positions]), fmt=["%.3f", "%.17g", "%.17g", "%.17g"],
                           delimiter=",")
            sidecar = {"fiducials": {name: [float(v) for v in track.positions[0]]
                                     for name, track in demo.fiducials.items()}}
            (folder / "take-0.fiducials.json").write_text(json.dumps(sidecar))
    return {"mcap": logs, "csv": [folder / "take-0.csv"]}


# A launcher, so the command is forked from a small process: on Linux a child's ru_maxrss counts the
# memory of the process it was forked from (until exec), which for the bench process is the traces.
_LAUNCHER = ("import resource, subprocess, sys; code = subprocess.call(sys.argv[1:], stdout=subprocess.DEVNULL, "
             "stderr=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, code)")


def peak_mb(args: list[str], cwd: Path) -> tuple[float, float, int]:
    """(peak resident MB, wall s, exit code) of ``python -m ripcli -q *args`` in a child process."""
    started = time.perf_counter()
    shown = subprocess.run([sys.executable, "-c", _LAUNCHER, sys.executable, "-m", "ripcli", "-q", *args],
                           cwd=cwd, capture_output=True, text=True, check=True).stdout.split()
    return int(shown[0]) / 1024, time.perf_counter() - started, int(shown[1])  # ru_maxrss: KiB on Linux


def commands(files: dict[str, list[Path]], out: Path) -> dict[str, tuple[list[str], int]]:
    """name -> (arguments, input samples per n); characterise's model feeds recognise and inspect."""
    model = out / "model.json"
    return {
        "record replay (CSV)": (["record", "replay", str(files["csv"][0]), "-o", str(out / "csv.mcap")], 1),
        "record replay (MCAP)": (["record", "replay", str(files["mcap"][0]), "-o", str(out / "mcap.mcap")], 1),
        "characterise": (["characterise", *map(str, files["mcap"]), "-o", str(model), "--seed", "0"], TAKES),
        "recognise": (["recognise", str(files["mcap"][0]), "-m", str(model)], 1),
        "inspect": (["inspect", str(model)], 1),
    }


def measure(sizes: tuple[int, ...], folder: Path) -> dict[str, list[tuple[int, float, float, int]]]:
    """command -> [(input samples, peak MB, s, exit code)] for each size."""
    rows: dict[str, list[tuple[int, float, float, int]]] = {}
    for n in sizes:
        files = write_takes(folder / f"n{n}", n)
        out = folder / f"out{n}"
        out.mkdir()
        for name, (args, per) in commands(files, out).items():
            mb, seconds, code = peak_mb(args, folder)
            rows.setdefault(name, []).append((per * n, mb, seconds, code))
    return rows


def growth(points: list[tuple[int, float, float, int]]) -> float:
    """Bytes of peak per extra input sample between the first and last size."""
    (n0, mb0, *_), (n1, mb1, *_) = points[0], points[-1]
    return (mb1 - mb0) * 1024**2 / (n1 - n0)


def run(quick: bool = False) -> dict:
    sizes = (10_000, 100_000) if quick else (100_000, 1_000_000)
    with tempfile.TemporaryDirectory(prefix="ripcli-bench-memory-") as tmp:
        baseline = peak_mb(["--version"], Path(tmp))[0]
        rows = measure(sizes, Path(tmp))
    lines = [f"Peak resident memory of each command in a child process (`ru_maxrss`), on {TAKES} slow line-drawing "
             f"takes at 1 kHz of n samples each (characterise reads all {TAKES}; the others one). B/sample: growth of "
             f"the peak between n = {sizes[0]:,} and {sizes[1]:,}, per input sample. The interpreter with ripcli "
             f"imported (`ripcli --version`) peaks at {baseline:.0f} MB.", "",
             "| command | input samples | peak MB | s | exit | input samples | peak MB | s | exit | B/sample |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    worst = 0.0
    ok = True
    for name, points in rows.items():
        per = growth(points)
        worst = max(worst, per)
        ok = ok and all(code in (0, 3) for *_, code in points)  # 3: recognise's "not recognised"
        cells = " | ".join(f"{n:,} | {mb:.0f} | {s:.1f} | {code}" for n, mb, s, code in points)
        lines.append(f"| {name} | {cells} | {per:.0f} |")
    hour_lines, hour_met = hour_table()
    lines += ["", *hour_lines]
    return {
        "goals": [(f"a 1-hour trace at 1 kHz ({HOUR_SAMPLES:,} samples) replays, characterises (with two more "
                   f"like it) and is recognised in <= {GOAL_HOUR_MB:g} MB peak each", hour_met)],
        "title": "Memory per input sample",
        "goal": f"every command <= {GOAL_BYTES:g} B/sample of peak memory (growth {sizes[0]:.0e} -> {sizes[1]:.0e})",
        "met": bool(ok and worst <= GOAL_BYTES),
        "markdown": "\n".join(lines),
        "worst_bytes_per_sample": round(worst, 1),
        "baseline_mb": round(baseline, 1),
    }


def hour(folder: Path) -> dict[str, tuple[int, float, float, int]]:
    """Each command on 1-hour takes (3.6 M samples at 1 kHz)."""
    return {name: points[0] for name, points in measure((HOUR_SAMPLES,), folder).items()}


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=HOUR_FILE.parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def store_hour(found: dict[str, tuple[int, float, float, int]], path: Path = HOUR_FILE) -> dict:
    """The 1-hour result as HOUR_FILE holds it (written atomically): rows, commit, date."""
    document = {"commit": _commit(), "date": time.strftime("%Y-%m-%d", time.gmtime()), "goal_mb": GOAL_HOUR_MB,
                "rows": [{"command": name, "input_samples": n, "peak_mb": round(mb, 1), "seconds": round(s, 1),
                          "exit": code} for name, (n, mb, s, code) in found.items()]}
    part = path.with_name(f".{path.name}.part")
    part.write_text(json.dumps(document, indent=1) + "\n")
    part.replace(path)
    return document


def hour_table(path: Path = HOUR_FILE) -> tuple[list[str], bool | None]:
    """The "1-hour trace" table and its verdict (None: never run) from HOUR_FILE."""
    if not path.is_file():
        return [f"**1-hour trace:** not measured (run `python -m bench.bench_memory --hour`; it writes "
                f"{path.name})."], None
    document = json.loads(path.read_text())
    met = all(row["peak_mb"] <= GOAL_HOUR_MB and row["exit"] in (0, 3) for row in document["rows"]
              if row["command"] != "inspect")
    lines = [f"**1-hour trace** ({HOUR_SAMPLES:,} samples at 1 kHz; characterise reads three such takes, fitted "
             f"at 1 sample in 4: ripcli.characterise.fit_rate), measured at commit `{document['commit']}` on "
             f"{document['date']} by `python -m bench.bench_memory --hour`:", "",
             "| command | input samples | peak MB | s | exit | <= 400 MB |", "|---|---:|---:|---:|---:|---|"]
    lines += [f"| {row['command']} | {row['input_samples']:,} | {row['peak_mb']:.0f} | {row['seconds']:.0f} | "
              f"{row['exit']} | {'met' if row['peak_mb'] <= GOAL_HOUR_MB else 'NOT met'} |"
              for row in document["rows"]]
    if document.get("note"):
        lines += ["", f"Note: {document['note']}."]
    return lines, met


def main(argv: list[str]) -> int:
    if "--hour" in argv:
        with tempfile.TemporaryDirectory(prefix="ripcli-bench-memory-") as tmp:
            found = hour(Path(tmp))
        store_hour(found)
        lines, met = hour_table()
        print("\n".join(lines))
        return 0 if met else 1
    result = run(quick="--quick" in argv)
    print(result["markdown"])
    return 0 if result["met"] else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
