"""Foreign traces: a ROS 2 bag through rosbags, and a CSV through the stdlib csv module.

Peers in the same run, alternated so machine load hits both alike:
- bag: ``ripcli``'s ``read_pose_log`` of a rosbag2 directory (mcap storage, rosbags-written) vs
  rosbags' own ``AnyReader`` loop that deserialises every message (the least any rosbags user pays);
- CSV: ``csv_io.read_trace_csv`` (exact Decimal ns, checked cells) vs ``numpy.loadtxt`` (floats,
  no checks), on the same file.
Both of ripcli's readers are also checked exact against what was written. Beside numpy.loadtxt, the
stdlib ``csv`` module with ``float`` per cell (what a pandas-free script does by hand) is timed in
the same rounds, for scale only.

The goal's cost clause is a ratio with a bar, decided by bench.noise on every repeat: ripcli's CSV
read at most :data:`CSV_BAR` times numpy.loadtxt's CPU time, ripcli's bag read at most
:data:`BAG_BAR` times rosbags' own reader loop ("near": within a factor 2, fixed before measuring).
"""

from __future__ import annotations

import csv
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import noise
from ripcli.io import csv_trace as csv_io
from ripcli.io import mcap as mcap_io


def _timed(fn, *args, **kwargs) -> tuple[float, object]:
    """CPU seconds (the machine is shared) of one call, and its value."""
    start = time.process_time()
    value = fn(*args, **kwargs)
    return time.process_time() - start, value


CSV_BAR = 2.0
BAG_BAR = 2.0


def _stdlib_csv(path: Path) -> np.ndarray:
    """The CSV read by hand without pandas: csv.reader, a float per cell."""
    with path.open(newline="") as handle:
        rows = csv.reader(handle)
        next(rows)
        return np.array([[float(cell) for cell in row] for row in rows])


def _rosbags_loop(path: Path) -> int:
    from rosbags.highlevel import AnyReader

    count = 0
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    return count


def run(quick: bool = False) -> dict:
    from tests.support.make_fixtures import write_ros2_bag

    n = 5_000 if quick else 30_000
    rows = 20_000 if quick else 100_000
    rng = np.random.default_rng(20261217)
    times = [1_700_000_000_000_000_000 + 1_000_000 * k + k % 7 for k in range(n)]
    positions = rng.normal(scale=0.05, size=(n, 3))
    repeats = noise.MIN_REPEATS
    with tempfile.TemporaryDirectory(prefix="ripcli-bench-") as folder:
        bag = write_ros2_bag(Path(folder) / "bag", topic="/phantom/pose", times_ns=times, positions=positions,
                             tf_static={"object/cup": (0.1, 0.2, 0.0)}, directory=True)
        ours, peer = [], []
        for _ in range(repeats):
            t, log = _timed(mcap_io.read_pose_log, bag)
            ours.append(t)
            peer.append(_timed(_rosbags_loop, bag)[0])
        bag_exact = log.times_ns.tolist() == times and log.positions.tobytes() == positions.tobytes()
        csv_path = Path(folder) / "trace.csv"
        values = rng.normal(size=(rows, 3))
        lines = ["t,x,y,z"] + [f"{1_700_000_000 + k // 1000}.{k % 1000:03d},{x!r},{y!r},{z!r}"
                               for k, (x, y, z) in enumerate(values.tolist())]
        csv_path.write_text("\n".join(lines) + "\n")
        csv_ours, csv_peer, csv_stdlib = [], [], []
        for _ in range(repeats):
            t, (times_ns, read, _) = _timed(csv_io.read_trace_csv, csv_path)
            csv_ours.append(t)
            csv_peer.append(_timed(np.loadtxt, csv_path, delimiter=",", skiprows=1)[0])
            csv_stdlib.append(_timed(_stdlib_csv, csv_path)[0])
        csv_exact = read.tobytes() == values.tobytes() and bool(np.all(np.diff(times_ns) == 1_000_000))
    bag_s, peer_s = float(np.median(ours)), float(np.median(peer))
    csv_s, loadtxt_s = float(np.median(csv_ours)), float(np.median(csv_peer))
    bag_ratio, csv_ratio = noise.paired_ratio(ours, peer), noise.paired_ratio(csv_ours, csv_peer)
    stdlib_ratio = noise.paired_ratio(csv_ours, csv_stdlib)
    stdlib_s = float(np.median(csv_stdlib))
    bag_verdict, csv_verdict = noise.at_most(bag_ratio, BAG_BAR), noise.at_most(csv_ratio, CSV_BAR)
    markdown = "\n".join([
        f"CPU seconds, median of {repeats} interleaved repeats; ripcli / peer repeat by repeat, median [min, max].",
        "",
        "| what | ripcli | peer | ripcli / peer | exact |",
        "|---|---|---|---|---|",
        f"| ROS 2 bag directory, {n} PoseStamped + /tf_static | {bag_s:.3f} s ({bag_s / n * 1e6:.1f} us/msg) | "
        f"rosbags AnyReader + deserialize {peer_s:.3f} s | {bag_ratio.text()} | {bag_exact} |",
        f"| CSV, {rows} rows t,x,y,z | {csv_s:.3f} s ({csv_s / rows * 1e6:.1f} us/row) | numpy.loadtxt "
        f"{loadtxt_s:.3f} s | {csv_ratio.text()} | {csv_exact} |",
        f"| CSV, the same file | | stdlib csv + float (for scale) {stdlib_s:.3f} s | {stdlib_ratio.text()} | |",
        "",
        f"Cost clause: bag / rosbags {noise.claim(bag_ratio, BAG_BAR)}: **{noise.word(bag_verdict)}**; CSV / "
        f"numpy.loadtxt {noise.claim(csv_ratio, CSV_BAR)}: **{noise.word(csv_verdict)}** "
        "(ripcli's CSV reader checks every cell and keeps exact Decimal nanoseconds; loadtxt does neither).",
    ])
    return {"title": "Foreign traces (ROS 2 bag, CSV)",
            "goal": "bags and CSV read exactly, at a cost near the library a user would use by hand: ripcli / "
                    f"rosbags' reader <= {BAG_BAR:g} and ripcli / numpy.loadtxt <= {CSV_BAR:g} (CPU, median "
                    f"[min, max] of {repeats} interleaved repeats: bag {bag_ratio.text()}, CSV {csv_ratio.text()})",
            "met": noise.both(bool(bag_exact and csv_exact), bag_verdict, csv_verdict), "markdown": markdown,
            "goals": [("bag and CSV read exactly", bool(bag_exact and csv_exact)),
                      (f"bag read <= {BAG_BAR:g} x rosbags' own reader", bag_verdict),
                      (f"CSV read <= {CSV_BAR:g} x numpy.loadtxt", csv_verdict)],
            "stdlib_csv_s": stdlib_s, "csv_over_stdlib_csv": stdlib_ratio.as_dict(),
            "bag_s": bag_s, "rosbags_loop_s": peer_s, "csv_s": csv_s, "loadtxt_s": loadtxt_s,
            "bag_over_rosbags": bag_ratio.as_dict(), "csv_over_loadtxt": csv_ratio.as_dict()}
