"""Round 3 of the hostile-user findings (issue 29), each pinned by a test that failed on 4043288.

The inputs a command reads are never its output (the manifest, the log list, a bag's directory); the
obstacles far from the path cost nothing; the fast pose decoder gives the strict one's verdict; float
options are finite at parse time; long names and symbolic links are written; matplotlib and Dask
say nothing of their own; a models folder's other files are skipped; a moving /tf chain under the
tool is refused by name; CSV quotes are read as Python's csv reads them, an unclosed one named where
it opened; the writability probe never appears in the directory; no model the writer can produce
makes numpy warn; every zstd input goes through ripcli.io.compression's bound.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import json
import os
import sqlite3
import struct
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner, Result
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from ripcli.cli import cli
from ripcli.errors import LogError, RipcliError
from ripcli.io import mcap as mcap_io
from ripcli.io import scene as scene_io
from ripcli.io.files import check_output_path, make_output_directory, write_bytes_atomic
from ripcli.io.model_file import load_model, save_model
from tests.support.make_fixtures import write_ros2_bag
from tests.support.processes import StillRunning, measured_run, memory_cap
from tests.support.seed import SEED

ROOT = Path(__file__).resolve().parents[2]
LOGS = sorted((ROOT / "fixtures" / "line-drawing").glob("demo-*.mcap"))
SCENE = ROOT / "fixtures" / "scenes" / "line-drawing-new.json"
TRACE = ROOT / "fixtures" / "trace.csv"
RIPCLI = [sys.executable, "-m", "ripcli"]


def invoke(*args: object, env: dict[str, str] | None = None) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args], env=env)


def ripcli_process(args: list[object], *, env: dict[str, str] | None = None, cwd: Path | None = None,
                   address_space: int | None = None, timeout: float = 120.0) -> tuple[int, str, str, int]:
    """ripcli in a child process: (exit code, stdout, stderr, peak RSS in bytes of the child alone)."""
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    try:
        run = measured_run([*RIPCLI, *args], env={k: v for k, v in full_env.items() if v is not None}, cwd=cwd,
                           address_space=address_space, timeout=timeout)
    except StillRunning as exc:
        pytest.fail(f"ripcli {exc}")
    return run.code, run.stdout.decode(errors="replace"), run.stderr.decode(errors="replace"), run.peak_rss


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("model") / "model.json"
    made = invoke("-q", "characterise", *LOGS, "-o", path, "--iterations", "2", "--em-iterations", "20")
    assert made.exit_code == 0, made.output
    return path


# --------------------------------------------------------------- float options: finite at parse time
FLOAT_CASES = [
    (["reproduce", "MODEL", "--fiducials", SCENE, "--rate", "nan", "-o", "OUT/p.csv"], "--rate", "nan"),
    (["reproduce", "MODEL", "--fiducials", SCENE, "--min-radius", "nan", "-o", "OUT/p.csv"], "--min-radius", "nan"),
    (["record", "replay", TRACE, "--rate", "nan", "-o", "OUT/r.mcap"], "--rate", "nan"),
    (["record", "replay", TRACE, "--rate", "inf", "-o", "OUT/r.mcap"], "--rate", "inf"),
    (["record", "synth", "--demos", "1", "--seed", "0", "--rate", "nan", "-o", "OUT/s"], "--rate", "nan"),
    (["record", "synth", "--demos", "1", "--seed", "0", "--rate", "inf", "-o", "OUT/s"], "--rate", "inf"),
    (["characterise", *LOGS, "--rip-threshold", "nan", "-o", "OUT/m.json"], "--rip-threshold", "nan"),
    (["recognise", LOGS[0], "-m", "MODEL", "--threshold", "nan"], "--threshold", "nan"),
]


@pytest.mark.parametrize(("args", "option", "value"), FLOAT_CASES,
                         ids=[f"{c[0][0]}-{c[1]}-{c[2]}" for c in FLOAT_CASES])
def test_a_non_finite_float_option_is_a_usage_error_before_any_work(model: Path, tmp_path: Path, args: list,
                                                                  option: str, value: str) -> None:
    """`reproduce --rate nan` did the whole reproduction, then blamed the output (exit 1)."""
    out = tmp_path / "out"
    out.mkdir()
    args = [model if a == "MODEL" else (str(a).replace("OUT", str(out)) if "OUT" in str(a) else a) for a in args]
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    assert f"Error: Invalid value for '{option}': {value} is not a finite number." in result.stderr
    assert list(out.iterdir()) == []


def _commands(group: click.Group, ctx: click.Context) -> Iterator[click.Command]:
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        if isinstance(command, click.Group):
            yield from _commands(command, click.Context(command, parent=ctx, info_name=name))
        elif command is not None:
            yield command


def test_every_float_option_of_every_command_is_checked_finite() -> None:
    """The rule, not a list: a new float option that is a plain FloatRange fails here."""
    from ripcli.cli.common import FiniteFloatRange

    floats = []
    for command in _commands(cli, click.Context(cli, info_name="ripcli")):
        for param in command.params:
            if isinstance(param.type, click.types.FloatParamType | click.FloatRange):
                floats.append((command.name, param.name))
                assert isinstance(param.type, FiniteFloatRange), (command.name, param.name)
    assert len(floats) >= 6, floats


# -------------------------------------------------------------------------- record synth at 0.1 Hz
def test_synth_at_a_rate_too_low_for_two_samples_is_one_error_and_leaves_no_folder(tmp_path: Path) -> None:
    """It was "internal error (ValueError ...)" and left an empty output folder."""
    out = tmp_path / "new" / "set"
    result = invoke("record", "synth", "--demos", "1", "--seed", "0", "--rate", "0.1", "-o", out)
    assert result.exit_code == 1, result.output
    assert "internal error" not in result.stderr
    assert "need at least 2" in result.stderr and "--rate" in result.stderr
    assert not (tmp_path / "new").exists()
    suggested = float(result.stderr.split("use --rate ")[1].split(" ")[0])
    again = invoke("-q", "record", "synth", "--demos", "1", "--seed", "0", "--rate", suggested, "-o", out)
    assert again.exit_code == 0, again.output  # the rate the message names does give a demonstration
    assert mcap_io.read_demonstration(out / "demo-000.mcap").n_samples >= 2


# ------------------------------------------------------------------ outputs never name an input
def test_a_manifest_beside_its_logs_is_not_overwritten_by_dash_o_dot(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """`characterise --manifest behaviours.json -o .` wrote the model over the manifest (exit 0)."""
    for log in LOGS:
        (tmp_path / log.name).write_bytes(log.read_bytes())
    manifest = tmp_path / "behaviours.json"
    manifest.write_text(json.dumps({"behaviours": [log.name for log in LOGS]}))
    before = manifest.read_bytes()
    monkeypatch.chdir(tmp_path)
    started = time.process_time()
    result = invoke("characterise", "--manifest", "behaviours.json", "-o", ".")
    assert result.exit_code == 1, result.output
    assert "behaviours.json: output would overwrite an input" in result.stderr
    assert time.process_time() - started < 5.0  # before any fit
    assert manifest.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*(log.name for log in LOGS), "behaviours.json"])


def test_a_log_list_is_not_overwritten_by_the_model(tmp_path: Path) -> None:
    listing = tmp_path / "list.json"
    listing.write_text("".join(f"{log}\n" for log in LOGS))
    before = listing.read_bytes()
    result = invoke("characterise", "--logs-from", listing, "-o", listing)
    assert result.exit_code == 1, result.output
    assert f"{listing}: output would overwrite an input" in result.stderr
    assert listing.read_bytes() == before


def test_replay_of_a_bag_directory_does_not_write_inside_it(tmp_path: Path) -> None:
    """`record replay bag -o bag/bag.mcap` replaced the bag's own storage file."""
    bag = write_ros2_bag(tmp_path / "bag", topic="/pose", times_ns=[10**9 + 10**7 * k for k in range(20)],
                         positions=np.zeros((20, 3)), directory=True)
    storage = next(p for p in bag.iterdir() if p.suffix == ".mcap")
    before = storage.read_bytes()
    result = invoke("record", "replay", bag, "-o", storage)
    assert result.exit_code == 1, result.output
    assert "output would write inside the input directory" in result.stderr
    assert storage.read_bytes() == before


# ------------------------------------------------------------------------- obstacles out of reach
def far_spheres_scene(path: Path, n: int = 20_000) -> Path:
    """The fixture scene with ``n`` 1-mm spheres 3-4 m from the path (the issue's 5.2 GB case)."""
    rng = np.random.default_rng(SEED)
    document = json.loads(SCENE.read_text())
    centres = np.column_stack([3.0 + rng.integers(10, size=n) / 10, rng.integers(10, size=n) / 10, np.zeros(n)])
    document["obstacles"] = [{"sphere": {"centre": c.tolist(), "radius": 0.001}} for c in centres]
    path.write_text(json.dumps(document, separators=(",", ":")))
    assert path.stat().st_size < scene_io.MAX_SCENE_BYTES
    return path


def test_obstacles_far_from_the_path_cost_no_memory(model: Path, tmp_path: Path) -> None:
    """20,000 tiny spheres 3 m away: 5.2 GB peak before; now the path of the empty scene, < 300 MB."""
    scene = far_spheres_scene(tmp_path / "far.json")
    code, _, err, peak = ripcli_process(["-q", "reproduce", model, "--fiducials", scene, "-o", tmp_path / "far.csv"],
                                        address_space=3 * 1024**3)
    assert code == 0, err
    assert peak < 300 * 1024**2, f"peak RSS {peak / 1024**2:.0f} MB"
    assert invoke("-q", "reproduce", model, "--fiducials", SCENE, "-o", tmp_path / "none.csv").exit_code == 0
    assert (tmp_path / "far.csv").read_bytes() == (tmp_path / "none.csv").read_bytes()


def _box_distance_reference(low: np.ndarray, high: np.ndarray, point: np.ndarray) -> float:
    """min |p - point| over the box, by scipy's bounded optimiser (independent of near_box's formula)."""
    from scipy.optimize import minimize

    start = 0.5 * (low + high)
    found = minimize(lambda p: float(np.sum((p - point) ** 2)), start, method="L-BFGS-B",
                     bounds=list(zip(low, high, strict=True)), options={"ftol": 1e-15, "gtol": 1e-12})
    return float(np.sqrt(found.fun))


@settings(max_examples=40)
@given(st.integers(0, 2**32 - 1))
def test_near_box_keeps_exactly_the_spheres_within_the_margin(seed: int) -> None:
    from ripcli.core.obstacles import ObstacleField, Sphere

    rng = np.random.default_rng(seed)
    low = rng.uniform(-1, 0, size=3)
    high = low + rng.uniform(0, 1, size=3)
    spheres = [Sphere(rng.uniform(-3, 3, size=3), float(rng.uniform(0, 0.5)), f"s{i}") for i in range(12)]
    margin = float(rng.uniform(0, 1))
    kept = {o.name for o in ObstacleField.of(spheres, 3).near_box(low, high, margin).obstacles}
    for sphere in spheres:
        gap = _box_distance_reference(low, high, sphere.centre) - sphere.radius
        if abs(gap - margin) > 1e-6:
            assert (sphere.name in kept) == (gap < margin), (sphere.name, gap, margin)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_culling_changes_no_path_when_obstacles_are_near(model: Path, seed: int) -> None:
    """Obstacles 1 mm - 15 cm from the unobstructed path, and far ones: the path with the culled
    field is the path with every obstacle in the field."""
    from ripcli.core.obstacles import ObstacleField, Sphere
    from ripcli.reproduce import ReproductionConfig, check_scene, reproduce_in_scene

    document = load_model(model)
    fiducials = scene_io.read_scene(SCENE).fiducials
    config = ReproductionConfig(points=30)
    free = reproduce_in_scene(document, check_scene(document, fiducials, warn=False), config)
    rng = np.random.default_rng(seed)
    obstacles = []
    for i, at in enumerate(rng.choice(len(free.positions), size=12, replace=False)):
        radius = float(rng.uniform(0.002, 0.01))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        centre = free.positions[at] + direction * (radius + rng.uniform(0.001, 0.15))
        if np.min(np.linalg.norm(free.rip_positions - centre, axis=1)) > radius + 0.01:
            obstacles.append(Sphere(centre, radius, f"near{i}"))
    obstacles += [Sphere(np.array([3.0 + i, 0.0, 0.0]), 0.01, f"far{i}") for i in range(50)]
    culled = check_scene(document, fiducials, obstacles=obstacles, warn=False)
    assert culled.field is not None and not any(o.name.startswith("far") for o in culled.field.obstacles)
    whole = dataclasses.replace(culled, field=ObstacleField.of(obstacles, 3))

    def outcome(scene: object) -> tuple:
        try:
            done = reproduce_in_scene(document, scene, config)  # type: ignore[arg-type]
        except RipcliError as exc:  # a path into a near obstacle is refused: with or without the far ones
            return ("refused", str(exc))
        return ("path", done.positions, done.min_clearance)

    with_culling, without = outcome(culled), outcome(whole)
    assert with_culling[0] == without[0]
    if with_culling[0] == "refused":
        assert with_culling == without
        return
    assert with_culling[1].shape == without[1].shape
    np.testing.assert_allclose(with_culling[1], without[1], rtol=0, atol=1e-9)
    assert with_culling[2] == pytest.approx(without[2], abs=1e-9)


# ------------------------------------------------------------------ one verdict of the pose decoders
CANONICAL = (b'{"timestamp":{"sec":1,"nsec":2},"frame_id":"world","pose":{"position":{"x":0.5,"y":-0.25,"z":1e-3},'
             b'"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}}')


def verdict(decode: object, payloads: list[bytes]) -> tuple:
    try:
        positions, stamps, frame, orientations = decode(payloads)  # type: ignore[operator]
    except LogError as exc:
        return ("error", str(exc))
    return ("ok", positions.tobytes(), None if stamps is None else stamps.tobytes(), frame,
            None if orientations is None else orientations.tobytes())


hostile_edits = st.sampled_from([
    lambda p: b"garbage " + p, lambda p: p + b" trailing", lambda p: b"[" + p + b"]",
    lambda p: p.replace(b'{"timestamp"', b'{"pose":{"position":{"x":9,"y":9,"z":9}},"timestamp"'),
    lambda p: p[:-1] + b',"pose":{"position":{"x":7,"y":7,"z":7}}}',
    lambda p: p.replace(b",", b", ", 1), lambda p: p.replace(b'"x":0.5', b'"x":NaN'),
    lambda p: p.replace(b'"x":0.5', b'"x":1e999'), lambda p: p.replace(b'"world"', b'"w\\u006frld"'),
    lambda p: p.replace(b'"sec":1', b'"sec":01'), lambda p: p.replace(b'"nsec":2', b'"nsec":1000000000'),
    lambda p: p.replace(b"}", b"}\n", 1), lambda p: p + b"\n" + p, lambda p: p.replace(b'"frame_id"', b'"frame_id2"'),
    lambda p: p.replace(b',"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}', b""),
    lambda p: p.replace(b'"world"', b'"w\xc3rld"'), lambda p: p, lambda p: p,
])


@settings(max_examples=200)
@given(st.lists(st.tuples(hostile_edits, st.integers(0, 2)), min_size=1, max_size=4), st.data())
def test_the_fast_and_strict_pose_decoders_give_one_verdict_on_hostile_payloads(edits: list,
                                                                              data: st.DataObject) -> None:
    """Not-JSON text around a pose, a second "pose" key: the fast decoder took them (exit 0)."""
    payloads = []
    for edit, flips in edits:
        payload = bytearray(edit(CANONICAL))
        for _ in range(flips):
            payload[data.draw(st.integers(0, len(payload) - 1))] = data.draw(st.integers(0, 255))
        payloads.append(bytes(payload))
    path = Path("p.mcap")
    fast = verdict(lambda p: mcap_io.decode_pose_json(path, "/t", p, want_stamps=True), payloads)
    strict = verdict(lambda p: mcap_io.strict_pose_json(path, "/t", p), payloads)
    assert fast == strict


def pose_log(path: Path, payloads: list[bytes]) -> Path:
    """A Foxglove-style MCAP (valid CRCs) carrying ``payloads`` on /stylus/pose."""
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema(mcap_io.POSE_IN_FRAME, "jsonschema", b"{}")
        channel = writer.register_channel(mcap_io.POSE_TOPIC, "json", schema)
        for i, payload in enumerate(payloads):
            writer.add_message(channel, log_time=10**9 + i * 10**7, publish_time=10**9 + i * 10**7, data=payload)
        writer.finish()
    return path


def test_a_log_whose_poses_are_wrapped_in_text_is_refused(tmp_path: Path) -> None:
    payloads = [CANONICAL.replace(b'"nsec":2', f'"nsec":{i * 10**7}'.encode()) for i in range(20)]
    assert len(mcap_io.read_pose_log(pose_log(tmp_path / "good.mcap", payloads)).times_ns) == 20
    wrapped = pose_log(tmp_path / "wrapped.mcap", [b"NOT JSON " + p + b" !" for p in payloads])
    with pytest.raises(LogError, match=r"message 0 on /stylus/pose is not JSON"):
        mcap_io.read_pose_log(wrapped)
    doubled = pose_log(tmp_path / "doubled.mcap", [p[:-1] + b',"pose":{"position":{"x":9,"y":9,"z":9}}}'
                                                   for p in payloads])
    with pytest.raises(LogError, match=r"message 0 on /stylus/pose is not JSON \(key 'pose' appears twice"):
        mcap_io.read_pose_log(doubled)


# ------------------------------------------------------------------------ long names, symbolic links
@pytest.mark.parametrize("name", ["a" * 246 + ".mcap", "é" * 122 + "x.mcap", "b" * 250 + ".mcap"])
def test_any_name_the_file_system_takes_is_writable(tmp_path: Path, name: str) -> None:
    """241-255 bytes were "File name too long": the temporary added 15 bytes."""
    assert len(os.fsencode(name)) <= 255
    (tmp_path / "probe").mkdir()
    (tmp_path / "probe" / name).touch()  # the file system takes the name
    out = tmp_path / name
    result = invoke("-q", "record", "replay", TRACE, "-o", out)
    assert result.exit_code == 0, result.output
    assert mcap_io.read_demonstration(out).n_samples > 2
    assert not any(".part" in p.name for p in tmp_path.iterdir())
    write_bytes_atomic(tmp_path / ("c" * 255), b"data")
    assert (tmp_path / ("c" * 255)).read_bytes() == b"data"


def test_long_names_sharing_a_start_get_different_temporaries(tmp_path: Path) -> None:
    from ripcli.io.files import temporary_prefix

    first, second = tmp_path / ("d" * 250 + "1"), tmp_path / ("d" * 250 + "2")
    assert temporary_prefix(first) != temporary_prefix(second)
    assert all(len(os.fsencode(temporary_prefix(p))) + 8 + len(".part") <= 255 for p in (first, second))
    assert temporary_prefix(tmp_path / "m.json") == ".m.json."  # short names keep the documented form


def test_dash_o_through_a_symbolic_link_writes_its_target(tmp_path: Path) -> None:
    """The link was replaced by a regular file and its target left as it was."""
    target = tmp_path / "v3.mcap"
    target.write_bytes(b"old")
    link = tmp_path / "current.mcap"
    link.symlink_to("v3.mcap")
    assert invoke("-q", "record", "replay", TRACE, "-o", link).exit_code == 0
    assert link.is_symlink() and os.readlink(link) == "v3.mcap"
    assert mcap_io.read_demonstration(target).n_samples > 2
    dangling = tmp_path / "next.mcap"
    dangling.symlink_to("v4.mcap")
    assert invoke("-q", "record", "replay", TRACE, "-o", dangling).exit_code == 0
    assert dangling.is_symlink() and mcap_io.read_demonstration(tmp_path / "v4.mcap").n_samples > 2
    (tmp_path / "a.mcap").symlink_to("b.mcap")
    (tmp_path / "b.mcap").symlink_to("a.mcap")
    looped = invoke("record", "replay", TRACE, "-o", tmp_path / "a.mcap")
    assert looped.exit_code == 1 and "loop of symbolic links" in looped.stderr
    away = tmp_path / "away.mcap"
    away.symlink_to(tmp_path / "missing" / "x.mcap")
    refused = invoke("record", "replay", TRACE, "-o", away)
    assert refused.exit_code == 1 and "does not exist" in refused.stderr and "missing" in refused.stderr
    assert sorted(p.name for p in tmp_path.iterdir() if ".part" in p.name) == []


# ----------------------------------------------------------------- matplotlib's own lines, and its temp dirs
def plot_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    temporary = tmp_path / "tmp"
    temporary.mkdir(exist_ok=True)
    env = {"HOME": "/dev/null/home", "TMPDIR": str(temporary), "XDG_CONFIG_HOME": None, "XDG_CACHE_HOME": None,
           "MPLCONFIGDIR": None, **extra}
    return env  # type: ignore[return-value]


def test_plot_with_an_unwritable_home_says_nothing_and_leaves_no_temporary_directory(model: Path,
                                                                                    tmp_path: Path) -> None:
    """matplotlib printed two raw cache lines past -q and left a matplotlib-* directory a run."""
    for run in range(2):
        code, out, err, _ = ripcli_process(["-q", "plot", model, LOGS[0], "--kind", "segments", "-o",
                                            tmp_path / f"f{run}.png"], env=plot_env(tmp_path))
        assert code == 0, err
        assert err == "" and out == ""
        assert list((tmp_path / "tmp").iterdir()) == []


def test_a_librarys_log_lines_are_ripcli_warnings_and_quiet_under_q(model: Path, tmp_path: Path) -> None:
    env = plot_env(tmp_path, MPLCONFIGDIR="/dev/null/mpl")  # matplotlib's own fallback logs two lines
    code, _, err, _ = ripcli_process(["plot", model, LOGS[0], "--kind", "segments", "-o", tmp_path / "f.png"],
                                     env=env)
    assert code == 0, err
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("wrote ")]
    assert lines and all(line.startswith("ripcli: warning: LibraryLog: matplotlib: ") for line in lines), err
    code, _, err, _ = ripcli_process(["-q", "plot", model, LOGS[0], "--kind", "segments", "-o", tmp_path / "g.png"],
                                     env=env)
    assert code == 0 and err == "", err


# ------------------------------------------------------------------------------ a models folder
def test_a_results_file_in_a_models_folder_is_skipped_with_one_warning(model: Path, tmp_path: Path) -> None:
    """One results .json in `-m DIR` made the whole run exit 1 with no results."""
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / "line.json").write_bytes(model.read_bytes())
    (folder / "one.json").write_text(json.dumps({"results": [], "exit_code": 0}))
    result = invoke("recognise", LOGS[0], "-m", folder, "--json")
    assert result.exit_code in (0, 3), result.output
    warned = [line for line in result.stderr.splitlines() if "one.json" in line]
    assert len(warned) == 1 and warned[0].startswith("ripcli: warning: ") and "not a ripcli model" in warned[0]
    assert [m["path"] if isinstance(m, dict) and "path" in m else m for m in json.loads(result.stdout)["models"]]
    assert "one.json" not in result.stdout
    document = json.loads(model.read_text())  # a model that claims to be one and is damaged stays an error
    del document["segments"]
    (folder / "two.json").write_text(json.dumps(document))
    damaged = invoke("recognise", LOGS[0], "-m", folder)
    assert damaged.exit_code == 1 and "two.json" in damaged.stderr
    alone = tmp_path / "only"
    alone.mkdir()
    (alone / "one.json").write_text("{}")
    assert "no ripcli model among its *.json files" in invoke("recognise", LOGS[0], "-m", alone).stderr
    named = invoke("recognise", LOGS[0], "-m", folder / "one.json")  # named with -m: still an error
    assert named.exit_code == 1 and "not a ripcli model" in named.stderr


def test_models_of_one_file_name_in_two_folders_are_told_apart(model: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Both showed as "model" in the table."""
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "model.json").write_bytes(model.read_bytes())
    monkeypatch.chdir(tmp_path)
    logs = [str(log) for log in LOGS]
    result = invoke("recognise", *logs, "-m", "a/model.json", "-m", "b/model.json", env={"COLUMNS": "300"})
    assert result.exit_code in (0, 3), result.output
    rows = [line for line in result.stdout.splitlines() if "demo-" in line]
    assert rows and all("model (a/model.json)" in row or "model (b/model.json)" in row for row in rows), result.stdout
    alone = invoke("recognise", logs[0], "-m", "a/model.json", env={"COLUMNS": "300"})
    row = next(line for line in alone.stdout.splitlines() if "demo-" in line)
    assert " model " in row and "a/model.json" not in row  # one model of the name: its name alone


# ---------------------------------------------------------------------------------- Dask's own lines
def test_the_dask_clients_log_lines_stay_off_stderr_while_a_pool_is_open(cluster: object) -> None:
    """distributed.client logs through a stderr handler of its own at WARNING, which setting the
    "distributed" logger's level left alone: a lost worker's lines leaked. A child process, as the
    CLI runs (pytest's logging plugin takes distributed's handlers in this one)."""
    code = f"""if True:
        import logging
        import distributed  # its logging set-up, as the pool's import would make it
        from ripcli.api import fleet
        names = ("distributed.client", "distributed.worker", "distributed.scheduler", "distributed")
        before = [logging.getLogger(n).level for n in names]
        with fleet.open_pool(2, {cluster.address!r}):  # type: ignore[attr-defined]
            for name in names:
                logging.getLogger(name).warning("a worker was lost (test)")
                logging.getLogger(name).error("a task failed (test)")
        assert [logging.getLogger(n).level for n in names] == before
        print("done")
        """
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0 and done.stdout == b"done\n", done.stderr.decode()[-2000:]
    assert b"(test)" not in done.stderr, done.stderr.decode()[-2000:]


# ------------------------------------------------------------------------- a moving /tf chain
def tf_log(path: Path, wrist_moves: bool) -> Path:
    """tool under wrist on /tf; wrist under world on /tf (moving) or on /tf_static."""
    def transform(sec: int, nsec: int, parent: str, child: str, x: float) -> dict:
        return {"timestamp": {"sec": sec, "nsec": nsec}, "parent_frame_id": parent, "child_frame_id": child,
                "translation": {"x": x, "y": 0.0, "z": 0.0}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}

    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema(mcap_io.FRAME_TRANSFORMS, "jsonschema", b"{}")
        tf = writer.register_channel(mcap_io.TF_TOPIC, "json", schema)
        static = writer.register_channel(mcap_io.TF_STATIC_TOPIC, "json", schema)
        if not wrist_moves:
            payload = json.dumps({"transforms": [transform(1, 0, "world", "wrist", 0.5)]}).encode()
            writer.add_message(static, log_time=10**9, publish_time=10**9, data=payload)
        for i in range(30):
            items = [transform(1, i * 10**7, "wrist", "tool", 0.01 * i)]
            if wrist_moves:
                items.append(transform(1, i * 10**7, "world", "wrist", 0.5 + 0.02 * i))
            t = 10**9 + i * 10**7
            writer.add_message(tf, log_time=t, publish_time=t, data=json.dumps({"transforms": items}).encode())
        writer.finish()
    return path


def test_a_tool_under_a_frame_that_moves_on_tf_is_refused_naming_it(tmp_path: Path) -> None:
    """tool -> wrist -> world with the wrist moving: the positions were taken in the wrist's frame."""
    moving = tf_log(tmp_path / "moving.mcap", wrist_moves=True)
    result = invoke("record", "replay", moving, "--tool-frame", "tool", "-o", tmp_path / "out.mcap")
    assert result.exit_code == 1, result.output
    assert "frame tool hangs under wrist, which itself moves on /tf (under world)" in result.stderr
    assert not (tmp_path / "out.mcap").exists()
    fixed = tf_log(tmp_path / "fixed.mcap", wrist_moves=False)  # a static wrist: read as before
    assert mcap_io.read_pose_log(fixed, tool_frame="tool").positions[:, 0].tolist() == \
        [0.01 * i for i in range(30)]


# -------------------------------------------------------------------------------------- CSV quotes
def test_an_unclosed_quote_names_the_line_where_it_opened(tmp_path: Path) -> None:
    path = tmp_path / "q.csv"
    path.write_text('t,x,y\n0,1,2\n1,"2,3\n2,5,6\n3,8,9\n4,1,1\n')
    from ripcli.errors import TraceError
    from ripcli.io.csv_trace import read_trace_csv

    with pytest.raises(TraceError, match=r"q\.csv:3: a quote opened on this line is never closed \(its cell runs "
                                         r"on to line 6\)"):
        read_trace_csv(path)


def test_spaces_around_quoted_header_names_read_as_pythons_csv_reads_them(tmp_path: Path) -> None:
    import csv

    from ripcli.io.csv_trace import read_trace_csv

    text = '"t" ,"x" , "y"\n0 ,1.5, 2\n"1" , 2.5 ,3\n'
    assert [c.strip() for c in next(csv.reader([text.splitlines()[0]], skipinitialspace=True))] == ["t", "x", "y"]
    (tmp_path / "spaced.csv").write_text(text)
    (tmp_path / "plain.csv").write_text("t,x,y\n0,1.5,2\n1,2.5,3\n")
    spaced, plain = read_trace_csv(tmp_path / "spaced.csv"), read_trace_csv(tmp_path / "plain.csv")
    assert spaced[0].tolist() == plain[0].tolist() and spaced[1].tobytes() == plain[1].tobytes()


# ------------------------------------------------------------------------ the probe has no name
IN_CREATE, IN_NONBLOCK = 0x100, 0o4000


def test_the_writability_probe_never_appears_in_the_directory(tmp_path: Path) -> None:
    """The probe was a named .part file for a moment: a reader listing the folder could meet it."""
    libc = ctypes.CDLL(None, use_errno=True)
    fd = libc.inotify_init1(IN_NONBLOCK)
    assert fd >= 0
    try:
        folder = tmp_path / "models"
        folder.mkdir()
        assert libc.inotify_add_watch(fd, os.fsencode(folder), IN_CREATE) >= 0
        make_output_directory(folder)
        check_output_path(folder / "walk.json")
        try:
            events = os.read(fd, 4096)
        except BlockingIOError:
            events = b""
        names = []
        while events:
            _, _, _, length = struct.unpack_from("iIII", events)
            names.append(events[16:16 + length].rstrip(b"\0"))
            events = events[16 + length:]
        assert names == []
    finally:
        os.close(fd)
    assert list(folder.iterdir()) == []


# --------------------------------------------------- numpy says nothing on any model the writer writes
def mixture_like(rng: np.random.Generator, original: object, k: int) -> object:
    """k components around a fitted mixture's: weights from flat to near-zero, covariances over ten
    decades and turned at random (a model another program could have written)."""
    from ripcli.gmm import GaussianMixture

    n = original.means.shape[1]  # type: ignore[attr-defined]
    pick = rng.integers(original.n_components, size=k)  # type: ignore[attr-defined]
    scale = np.sqrt(np.diagonal(original.covariances, axis1=1, axis2=2))[pick]  # type: ignore[attr-defined]
    means = original.means[pick] + rng.normal(size=(k, n)) * scale * rng.uniform(0, 3)  # type: ignore[attr-defined]
    weights = np.maximum(rng.dirichlet(np.full(k, rng.choice([0.05, 1.0, 10.0]))), 1e-300)
    covariances = []
    for j in range(k):
        q, _ = np.linalg.qr(rng.normal(size=(n, n)))
        covariances.append(q @ np.diag(10 ** rng.uniform(-9, 1, size=n) * scale[j].mean() ** 2) @ q.T)
    covariances = np.array(covariances)
    return GaussianMixture(weights=weights / weights.sum(), means=means,
                           covariances=0.5 * (covariances + covariances.transpose(0, 2, 1)))


@pytest.mark.parametrize("seed", [0, 1])
def test_no_runtime_warning_on_any_model_the_writer_can_produce(model: Path, tmp_path: Path, seed: int) -> None:
    """The step cost's batch multiplied -inf by a zero stencil weight ("invalid value in matmul")."""
    from ripcli import recognise as recognition
    from ripcli.reproduce import ReproductionConfig, reproduce

    base = load_model(model)
    rng = np.random.default_rng([SEED, seed])
    demo = mcap_io.read_demonstration(LOGS[0])
    fiducials = scene_io.read_scene(SCENE).fiducials
    written = 0
    for k in (2, 3, 5, 8, 13, 21, 34, 64):
        segments = [dataclasses.replace(s, mixture=mixture_like(rng, s.mixture, k)) for s in base.segments]
        path = tmp_path / f"m{k}.json"
        try:
            save_model(path, dataclasses.replace(base, segments=tuple(segments)))
        except RipcliError:
            continue  # not a model the writer produces
        written += 1
        generated = load_model(path)
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            with contextlib.suppress(RipcliError):  # refusing the scene is allowed; numpy noise is not
                reproduce(generated, fiducials, config=ReproductionConfig(points=20))
            with contextlib.suppress(RipcliError):
                recognition.evaluate(generated, recognition.score_demonstration(generated, demo), None, 0)
    assert written >= 6


def test_characterise_makes_numpy_say_nothing(tmp_path: Path) -> None:
    from ripcli.api.characterise import characterise_logs
    from ripcli.characterise import CharacteriseConfig

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        result = characterise_logs(LOGS, name="m", seed=SEED, config=CharacteriseConfig(iterations=3, em_iterations=30),
                                   warn=lambda message: None)
    assert 2 <= max(s.mixture.n_components for s in result.model.segments) <= 64


# --------------------------------------------------- every zstd input through the one bounded decompressor
def zstd_frame(total: int, *, claim: int | None) -> bytes:
    """A zstd frame of ``total`` zero bytes in 128 KiB RLE blocks (4 bytes each); its header states
    ``claim`` as the content size (None: no size stated), so it may claim more or less than it gives."""
    frame = bytearray(struct.pack("<I", 0xFD2FB528))
    if claim is None:
        frame += bytes([0b0000_0000, (20 - 10) << 3])  # no content size; window 1 MiB
    else:
        frame += bytes([0b1100_0000, (20 - 10) << 3]) + struct.pack("<Q", claim)
    block = 128 * 1024
    sizes = [block] * (total // block) + ([total % block] if total % block else [])
    for i, size in enumerate(sizes):
        frame += (int(i == len(sizes) - 1) | (1 << 1) | (size << 3)).to_bytes(3, "little") + b"\0"
    return bytes(frame)


BOMBS = {  # one frame past each cap, three ways
    "claims 2 GiB": lambda cap: zstd_frame(4096, claim=2 * 1024**3),
    "states nothing, gives more than the cap": lambda cap: zstd_frame(cap + (1 << 20), claim=None),
    "claims 1000, gives more than the cap": lambda cap: zstd_frame(cap + (1 << 20), claim=1000),
}


@pytest.mark.parametrize("bomb", sorted(BOMBS))
def test_a_zstd_bomb_in_a_message_compressed_db3_bag_is_refused_naming_the_cap(tmp_path: Path, bomb: str) -> None:
    """rosbags' zstd.decompress took 2 GB for a 32 KB payload, and the error blamed the message's fields."""
    from ripcli.io import ros2 as ros2_io

    bag = write_ros2_bag(tmp_path / "bag", topic="/pose", times_ns=[10**9 + 10**7 * k for k in range(20)],
                         positions=np.zeros((20, 3)), storage="sqlite3", compression="message", directory=True)
    database = next(bag.glob("*.db3"))
    with sqlite3.connect(database) as connection:
        topic_id = connection.execute("SELECT id FROM topics WHERE name = '/pose'").fetchone()[0]
        first = connection.execute("SELECT min(id) FROM messages WHERE topic_id = ?", (topic_id,)).fetchone()[0]
        connection.execute("UPDATE messages SET data = ? WHERE id = ?",
                           (BOMBS[bomb](ros2_io.MAX_MESSAGE_BYTES), first))
    started = time.process_time()
    with memory_cap(), warnings.catch_warnings(), pytest.raises(LogError) as caught:
        warnings.simplefilter("ignore")
        mcap_io.read_pose_log(bag)
    assert time.process_time() - started < 10.0
    message = str(caught.value)
    assert message.startswith(f"{bag}: message 0 on /pose: zstd-compressed"), message
    assert "not a valid" not in message
    if "gives more" in bomb and "1000" not in bomb:
        assert f"{ros2_io.MAX_MESSAGE_BYTES}-byte cap" in message


def test_a_zstd_bomb_as_a_file_compressed_bags_storage_is_refused_naming_file_and_cap(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """rosbags inflated a file-compressed storage file into a temporary directory without a bound."""
    from ripcli.io import ros2 as ros2_io

    cap = 4 * 1024**2  # the cap is 2 GiB; a smaller one keeps the test's frame small, the rule the same
    monkeypatch.setattr(ros2_io, "MAX_STORAGE_BYTES", cap, raising=False)
    bag = write_ros2_bag(tmp_path / "bag", topic="/pose", times_ns=[10**9 + 10**7 * k for k in range(20)],
                         positions=np.zeros((20, 3)), storage="mcap", compression="file", directory=True)
    storage = next(p for p in bag.iterdir() if p.name.endswith(".zstd"))
    storage.write_bytes(zstd_frame(cap + (1 << 20), claim=None))
    with pytest.raises(LogError) as caught:
        mcap_io.read_pose_log(bag)
    assert f"{storage.name}: zstd-compressed, and decompresses to over the {cap}-byte cap" in str(caught.value)
    assert str(caught.value).startswith(f"{bag}: ")


def test_a_zstd_bomb_as_a_lone_compressed_storage_file_holds_nothing(tmp_path: Path) -> None:
    """A *.mcap.zstd read on its own: counted before it is kept, so past the 2 GiB cap costs one block."""
    from ripcli.io.mcap.container import MAX_LOG_BYTES

    path = tmp_path / "bag.mcap.zstd"
    path.write_bytes(zstd_frame(MAX_LOG_BYTES + (1 << 20), claim=None))
    with memory_cap(512 * 1024**2), pytest.raises(LogError) as caught:
        mcap_io.read_pose_log(path)
    assert str(caught.value) == f"{path}: zstd-compressed, and decompresses to over the {MAX_LOG_BYTES}-byte cap " \
                                f"for one log"


def test_stdin_is_read_to_its_cap_and_no_further() -> None:
    """stdin carries no compressed input (a CSV trace, a list, a manifest, a model or a scene); its bound
    is read_stdin_bounded, which reads at most the cap + one block."""
    code = ("import sys; from ripcli.io.files import read_stdin_bounded; data = read_stdin_bounded(1 << 20); "
            "rest = sys.stdin.buffer.read(); print(data is None, len(rest))")
    done = subprocess.run([sys.executable, "-c", code], input=bytes(3 << 20), capture_output=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, check=True)
    refused, rest = done.stdout.split()
    assert refused == b"True" and int(rest) >= (3 << 20) - (1 << 20) - (1 << 20) - 1
