"""The tool's orientation through the CLI end to end (issue 30): `record synth --scenario pour` writes
oriented logs Foxglove draws; `record replay` of a pose CSV keeps it, and of a bad one says which line."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from ripcli.io import mcap as mcap_io
from tests.support.environment import RIPCLI


def ripcli(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run([*RIPCLI, *map(str, args)], capture_output=True, text=True, timeout=300)


def pose_orientations(path: Path) -> np.ndarray:
    with path.open("rb") as handle:
        return np.array([[json.loads(m.data)["pose"]["orientation"][k] for k in "xyzw"]
                         for _, _, m in make_reader(handle).iter_messages(topics=["/stylus/pose"])])


def test_record_synth_pour_writes_oriented_logs_and_replay_keeps_them(tmp_path: Path) -> None:
    done = ripcli("record", "synth", "--scenario", "pour", "--variant", "wrong-way", "--demos", 2, "--seed", 4,
                  "--rate", 100, "-o", tmp_path / "pour", "--json")
    assert done.returncode == 0, done.stderr
    logs = [Path(entry["path"]) for entry in json.loads(done.stdout)["logs"]]
    for log in logs:
        q = pose_orientations(log)
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0) and not np.allclose(q, [0, 0, 0, 1])
        demo = mcap_io.read_demonstration(log)
        assert demo.metadata["variant"] == "wrong-way" and demo.fiducials["cup"].oriented
        np.testing.assert_array_equal(demo.orientations, q)
    again = ripcli("record", "synth", "--scenario", "pour", "--variant", "wrong-way", "--demos", 2, "--seed", 4,
                   "--rate", 100, "-o", tmp_path / "again")
    assert again.returncode == 0, again.stderr
    assert [p.read_bytes() for p in logs] == [(tmp_path / "again" / p.name).read_bytes() for p in logs]
    copy = tmp_path / "copy.mcap"
    assert ripcli("record", "replay", logs[0], "-o", copy).returncode == 0
    np.testing.assert_array_equal(pose_orientations(copy), pose_orientations(logs[0]))


def test_replay_of_a_pose_csv_and_of_a_bad_one(tmp_path: Path) -> None:
    half = math.sqrt(0.5)
    good = tmp_path / "pose.csv"
    good.write_text(f"t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n0.01,0.001,0,0,0,0,{half!r},{half!r}\n"
                    f"0.02,0.002,0,0,0,0,-1,0\n")
    out = tmp_path / "pose.mcap"
    done = ripcli("record", "replay", good, "-o", out)
    assert done.returncode == 0, done.stderr
    q = pose_orientations(out)
    assert q[2].tolist() == [0.0, 0.0, 1.0, -0.0]  # -q taken for q: the trace stays in one hemisphere
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n0.01,0.001,0,0,0.5,0.5,0.5,0.4\n")
    failed = ripcli("record", "replay", bad, "-o", tmp_path / "bad.mcap")
    assert failed.returncode == 1 and "Traceback" not in failed.stderr
    assert failed.stderr.strip().splitlines() == [
        f"ripcli: error: {bad}:3: orientation quaternion (x, y, z, w) = (0.5, 0.5, 0.5, 0.4) has norm 0.953939, "
        f"not 1 within 0.005 (normalise it)"]
    assert not (tmp_path / "bad.mcap").exists()
