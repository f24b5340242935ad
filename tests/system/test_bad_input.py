"""Bad input never crashes ripcli, never touches the input, never leaves an output behind.

A corpus of broken inputs for every command (record, characterise, reproduce, recognise, inspect,
plot), derived from one valid set built once per module: ``record synth --demos 3 --seed 5
--rate 100``, characterised once. Every case asserts: exit code 1 (or 2 for usage errors), at most
three lines on stderr with the error line naming the file and the problem, no traceback and no
"internal error", every input byte-identical afterwards, and an output directory that is still
empty (no result, no temporary file).

Then damaged logs: truncation at many offsets is salvaged (read_pose_log, ``record replay``) to
exactly the samples of the complete chunks, with a warning giving their number and time span, and
refused with the same numbers by the strict reader; flipped bytes anywhere in a complete log are
errors (every byte of a canonical log is covered by a CRC or a structural check), and in a
truncated log they are errors or an exact prefix, except inside the header and metadata records,
which a truncated log leaves without a CRC.
"""

from __future__ import annotations

import copy
import hashlib
import io
import json
import re
import subprocess
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from click.testing import CliRunner, Result
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ripcli import characterise as pipeline
from ripcli.cli import cli
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.errors import DataError, LogError, ModelFileError, RipcliWarning
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import MAX_FILE_BYTES, VERSION, model_from_dict, model_from_text, payload_digest
from tests.support.environment import RIPCLI
from tests.support.seed import SEED

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
BIG_FILE = 64 * 1024 * 1024  # inputs larger than this are fingerprinted by stat, not hashed


def invoke(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


# ------------------------------------------------------------------------------------ the valid set
@dataclass(frozen=True)
class Valid:
    """Good inputs every bad one is derived from (shared, read-only)."""

    root: Path
    demos: tuple[Path, ...]
    model: Path
    scene: Path
    trace: Path  # CSV of demo-000, no sidecar

    @property
    def document(self) -> dict:
        return json.loads(self.model.read_text())


@pytest.fixture(scope="module")
def valid(tmp_path_factory: pytest.TempPathFactory) -> Valid:
    root = tmp_path_factory.mktemp("valid")
    synth = invoke("-q", "record", "synth", "--demos", "3", "--seed", "5", "--rate", "100", "-o", root / "demos")
    assert synth.exit_code == 0, synth.output
    demos = tuple(sorted((root / "demos").glob("demo-*.mcap")))
    made = invoke("-q", "characterise", *demos, "-o", root / "model.json")
    assert made.exit_code == 0, made.output
    first = mcap_io.read_demonstration(demos[0])
    scene = root / "scene.json"
    scene.write_text(json.dumps({"fiducials": {name: track.initial.tolist()
                                               for name, track in first.fiducials.items()}}))
    trace = root / "trace.csv"
    rows = [f"{t!r},{x!r},{y!r},{z!r}" for t, (x, y, z) in zip(first.times.tolist(), first.positions.tolist(),
                                                              strict=True)]
    trace.write_text("t,x,y,z\n" + "\n".join(rows) + "\n")
    return Valid(root, demos, root / "model.json", scene, trace)


# ----------------------------------------------------------------------------------------- helpers
def fingerprint(path: Path) -> tuple:
    """sha256 of the bytes; for the sparse 1 GB input, size, mtime and allocated blocks (hashing a
    gigabyte per case would dominate the suite, and any write changes mtime)."""
    stat = path.stat()
    if stat.st_size > BIG_FILE:
        return stat.st_size, stat.st_mtime_ns, stat.st_blocks
    return (hashlib.sha256(path.read_bytes()).hexdigest(),)


def fingerprints(*folders: Path) -> dict[Path, tuple]:
    return {p: fingerprint(p) for folder in folders for p in sorted(folder.rglob("*")) if p.is_file()}


def with_digest(document: dict) -> dict:
    """The document with its digest recomputed, so checks beyond the digest are what refuses it."""
    payload = {key: document[key] for key in ("n_dims", "fiducials", "rips", "segments", "calibration")
               if key in document}
    document["digest"] = payload_digest(payload)
    return document


def write_json(path: Path, document: object) -> Path:
    path.write_text(json.dumps(document))
    return path


def pose_payload(i: int, x: str = "0.1", stamp: str | None = None) -> bytes:
    stamp = stamp or f'{{"sec":1,"nsec":{i * 10_000_000}}}'
    return (f'{{"timestamp":{stamp},"frame_id":"world","pose":{{"position":{{"x":{x},"y":0.0,"z":{i / 100}}},'
            f'"orientation":{{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}}}}}').encode()


def write_log(path: Path, channels: list[tuple[str, str, list[bytes]]], *,
              metadata: dict[str, str] | None = None) -> Path:
    """An MCAP of JSON channels (topic, schema name, payloads); messages 10 ms apart from t = 1 s."""
    with path.open("wb") as handle:
        writer = Writer(handle, compression=CompressionType.ZSTD)
        writer.start(profile="", library="ripcli-tests")
        if metadata is not None:
            writer.add_metadata(mcap_io.METADATA_NAME, metadata)
        for topic, schema_name, payloads in channels:
            schema = writer.register_schema(schema_name, "jsonschema", b"{}")
            channel = writer.register_channel(topic, "json", schema)
            for i, payload in enumerate(payloads):
                t = 1_000_000_000 + i * 10_000_000
                writer.add_message(channel, t, payload, t, i)
        writer.finish()
    return path


def poses(n: int = 20, **kwargs: str) -> list[bytes]:
    return [pose_payload(i, **kwargs) for i in range(n)]


def csv_case(text: str | bytes, fragment: str, name: str = "trace.csv") -> Callable[[Valid, Path], Bad]:
    def build(v: Valid, d: Path) -> Bad:
        path = d / name
        path.write_bytes(text.encode() if isinstance(text, str) else text)
        return Bad(["record", "replay", path, "-o", out(d, ".mcap")], fragment, path)
    return build


def out(d: Path, suffix: str) -> Path:
    return d / "out" / f"result{suffix}"


@dataclass(frozen=True)
class Bad:
    args: list
    fragment: str    # must appear in the error line (a regular expression)
    culprit: Path | None  # the file the error line must name


CASES: dict[str, tuple[Callable[[Valid, Path], Bad], int]] = {}


def case(name: str, build: Callable[[Valid, Path], Bad], code: int = 1) -> None:
    assert name not in CASES, name
    CASES[name] = (build, code)


# -------------------------------------------------------------------- record replay: CSV traces
case("replay/csv text cell", csv_case("t,x,y,z\n0,0,0,0\n0.01,abc,0,0\n", "column 2 = 'abc' is not a number"))
case("replay/csv NaN", csv_case("t,x,y,z\n0,0,0,0\n0.01,nan,0,0\n", "column 2 = 'nan' is not finite"))
case("replay/csv inf", csv_case("t,x,y,z\n0,0,0,0\n0.01,0,-Infinity,0\n", "column 3 = '-Infinity' is not finite"))
case("replay/csv one row", csv_case("t,x,y,z\n0,0,0,0\n", r"1 sample\(s\) - a trace needs at least 2"))
case("replay/csv backwards", csv_case("t,x,y,z\n0,0,0,0\n2,1,1,1\n1,2,2,2\n", "timestamp 1 goes backwards"))
case("replay/csv repeated", csv_case("t,x,y,z\n0,0,0,0\n1,1,1,1\n1,2,2,2\n", "timestamp 1 repeats"))
case("replay/csv no header", csv_case("0,0,0,0\n1,1,1,1\n", "missing header row"))
case("replay/csv header without t", csv_case("time,x,y\n0,0,0\n1,1,1\n", r"header lacks column\(s\) t"))
case("replay/csv empty", csv_case("", "empty file"))
case("replay/csv not UTF-8", csv_case(b"t,x,y\n\xff\xfe\x00\x81,1,2\n", "not UTF-8"))
case("replay/csv short row", csv_case("t,x,y,z\n0,0,0,0\n1,1,1\n", "row has 3 cells, the header needs 4"))
case("replay/csv time out of range", csv_case("t,x,y\n-1e10,0,0\n0,1,1\n", "outside -9.2e9 .. 9.2e9 s"))
# a million-digit integer would take half a minute per cell to expand: refused by the exponent
case("replay/csv huge exponent", csv_case("t,x,y\n0,0,0\n1e999990,1,1\n", "t = 1e999990 s is outside"))
# a cell of 10^5 digits and a letter: the number pattern once backtracked quadratically (minutes)
case("replay/csv long garbage cell", csv_case("t,x,y\n0,0,0\n1," + "9" * 100_000 + "x,1\n",
                                              r"\.\.\.' is not a number"))


# ---------------------------------------------------------------------- record replay: MCAP traces
def _replay(log: Callable[[Path], Path], fragment: str) -> Callable[[Valid, Path], Bad]:
    def build(v: Valid, d: Path) -> Bad:
        path = log(d)
        return Bad(["record", "replay", path, "-o", out(d, ".mcap")], fragment, path)
    return build


def _junk(d: Path) -> Path:
    path = d / "junk.mcap"
    path.write_bytes(mcap_io.MCAP_MAGIC + bytes(range(256)) * 8)
    return path


case("replay/mcap garbage after magic", _replay(_junk, "nothing can be recovered"))
case("replay/mcap no pose topic", _replay(
    lambda d: write_log(d / "tf.mcap", [("/tf", mcap_io.FRAME_TRANSFORMS, [b'{"transforms":[]}'])]),
    r"no pose topic; found /tf \(foxglove.FrameTransforms\)"))
case("replay/mcap two pose topics", _replay(
    lambda d: write_log(d / "two.mcap", [("/left/pose", mcap_io.POSE_IN_FRAME, poses()),
                                         ("/right/pose", mcap_io.POSE_IN_FRAME, poses())]),
    "several pose topics: /left/pose .* /right/pose .*choose one with --topic"))
case("replay/mcap wrong schema", _replay(
    lambda d: write_log(d / "vec.mcap", [("/stylus/pose", "foxglove.Vector3", poses())]),
    r"no pose topic; found /stylus/pose \(foxglove.Vector3\)"))
case("replay/mcap payload not JSON", _replay(
    lambda d: write_log(d / "nj.mcap", [("/stylus/pose", mcap_io.POSE_IN_FRAME, [b"{not json"] * 3)]),
    "message 0 on /stylus/pose is not JSON"))
case("replay/mcap NaN position", _replay(
    lambda d: write_log(d / "nan.mcap", [("/stylus/pose", mcap_io.POSE_IN_FRAME, poses(x="NaN"))]),
    "non-finite position on /stylus/pose"))
case("replay/mcap 400-digit position", _replay(
    lambda d: write_log(d / "big.mcap", [("/stylus/pose", mcap_io.POSE_IN_FRAME, poses(x="1" + "0" * 400))]),
    "non-finite position on /stylus/pose"))
case("replay/mcap stamp beyond int64 ns", _replay(
    lambda d: write_log(d / "stamp.mcap", [("/stylus/pose", mcap_io.POSE_IN_FRAME,
                                            poses(stamp='{"sec":' + "9" * 30 + ',"nsec":0}'))]),
    "missing or invalid timestamp.sec/nsec"))


# ---------------------------------------------------------------------------- fiducial files
def _fiducials(text: str, fragment: str) -> Callable[[Valid, Path], Bad]:
    def build(v: Valid, d: Path) -> Bad:
        path = d / "fid.json"
        path.write_text(text)
        return Bad(["record", "replay", v.trace, "--fiducials", path, "-o", out(d, ".mcap")], fragment, path)
    return build


case("replay/fiducials not JSON", _fiducials("[1, 2", "not JSON"))
case("replay/fiducials no key", _fiducials('{"points": {"a": [0, 0, 0]}}', 'missing "fiducials"'))
case("replay/fiducials empty name", _fiducials('{"fiducials": {" ": [0, 0, 0]}}', "names must be non-empty"))
case("replay/fiducials four numbers", _fiducials('{"fiducials": {"a": [0, 0, 0, 0]}}', "2 or 3 coordinates"))
case("replay/fiducials 2-D for a 3-D trace", _fiducials('{"fiducials": {"a": [0, 0]}}', "is 2-D but the trace"))
case("replay/fiducials overflow", _fiducials('{"fiducials": {"a": [0, 1e999, 0]}}', "non-finite coordinate"))
case("replay/fiducials NaN", _fiducials('{"fiducials": {"a": [NaN, 0, 0]}}', "NaN is not a finite number"))
case("replay/fiducials 400-digit integer", _fiducials('{"fiducials": {"a": [1' + "0" * 400 + ', 0, 0]}}',
                                                       "non-finite coordinate"))
case("replay/fiducials 1e300 m away", _fiducials('{"fiducials": {"a": [1e300, 0, 0]}}', r"beyond the \+-1e\+06 m"))
case("replay/fiducials escape in a name", _fiducials('{"fiducials": {"a\\u001b[2J": [0, 0, 0]}}',
                                                      "control characters"))
case("replay/fiducials nested deeply", _fiducials("[" * 100_000, "nested too deeply"))
case("replay/fiducials a list", _fiducials("[]", "must be a JSON object"))


def _synth_onto_a_file(v: Valid, d: Path) -> Bad:
    blocker = d / "out" / "demos"
    blocker.write_text("a file where the output directory should go")
    return Bad(["record", "synth", "--demos", "1", "--seed", "1", "-o", blocker], "is a file", blocker)


# ------------------------------------------------------------------------------ characterise
def _characterise(logs: Callable[[Valid, Path], list[Path]], fragment: str,
                  culprit: Callable[[Valid, Path], Path | None] = lambda v, d: None) -> Callable[[Valid, Path], Bad]:
    def build(v: Valid, d: Path) -> Bad:
        paths = logs(v, d)
        return Bad(["characterise", *paths, "-o", out(d, ".json")], fragment, culprit(v, d))
    return build


def _cut(v: Valid, d: Path) -> Path:
    """demo-001 cut just after its (only) chunk: every sample is readable, the summary is gone."""
    data = v.demos[1].read_bytes()
    path = d / "cut.mcap"
    path.write_bytes(data[: chunk_layout(data)[-1][1] + 10])
    return path


def _flipped(v: Valid, d: Path) -> Path:
    data = bytearray(v.demos[1].read_bytes())
    data[len(data) // 3] ^= 0x10
    path = d / "flipped.mcap"
    path.write_bytes(bytes(data))
    return path


def _replayed(d: Path, name: str, times: np.ndarray, positions: np.ndarray, fiducials: dict) -> Path:
    csv = d / f"{name}.csv"
    columns = "t,x,y,z" if positions.shape[1] == 3 else "t,x,y"
    csv.write_text(columns + "\n" + "\n".join(",".join(repr(v) for v in [t, *p]) for t, p in zip(
        times.tolist(), positions.tolist(), strict=True)) + "\n")
    fid = d / f"{name}.fiducials.json"
    fid.write_text(json.dumps({"fiducials": fiducials}))
    log = d / f"{name}.mcap"
    result = invoke("-q", "record", "replay", csv, "-o", log)
    assert result.exit_code == 0, result.output
    return log


def _still(v: Valid, d: Path) -> list[Path]:
    """Demonstrations that never move: every segment between RIPs has zero length."""
    return [_replayed(d, f"still{i}", np.arange(50 + i) / 100, np.zeros((50 + i, 3)),
                      {"cup": [0.1, 0, 0], "paper": [0.2, 0.1, 0]}) for i in range(2)]


def _two_samples(v: Valid, d: Path) -> list[Path]:
    """Two samples each: a RIP at each end and nothing between them to model."""
    return [_replayed(d, f"two{i}", np.array([0.0, 1.0 + i]), np.array([[0, 0, 0], [0.1, 0, 0.001 * i]]),
                      {"cup": [0.1, 0, 0], "paper": [0.2, 0.1, 0]}) for i in range(2)]


def _flat(v: Valid, d: Path) -> list[Path]:
    demo = mcap_io.read_demonstration(v.demos[1])
    return [v.demos[0], _replayed(d, "flat", demo.times, demo.positions[:, :2],
                                  {name: t.initial[:2].tolist() for name, t in demo.fiducials.items()})]


def _other_fiducials(v: Valid, d: Path) -> list[Path]:
    demo = mcap_io.read_demonstration(v.demos[1])
    return [v.demos[0], _replayed(d, "other", demo.times, demo.positions, {"cup": [0.1, 0, 0]})]


def _copy(v: Valid, d: Path) -> list[Path]:
    copy = d / "copy.mcap"
    copy.write_bytes(v.demos[0].read_bytes())
    return [v.demos[0], copy, v.demos[1]]


def _deep_metadata(v: Valid, d: Path) -> Path:
    return write_log(d / "deep.mcap", [("/stylus/pose", mcap_io.POSE_IN_FRAME, poses())],
                     metadata={"n_dims": "[" * 100_000})


def _n_dims_7(v: Valid, d: Path) -> Path:
    return write_log(d / "seven.mcap", [("/stylus/pose", mcap_io.POSE_IN_FRAME, poses())],
                     metadata={"n_dims": "7"})


def _bag(v: Valid, d: Path) -> Path:
    path = d / "bag.mcap"
    path.write_bytes((FIXTURES / "geomagic-bag.mcap").read_bytes())
    return path


def _text(d: Path, name: str, text: str) -> Path:
    path = d / name
    path.write_text(text)
    return path


case("characterise/one demonstration", _characterise(lambda v, d: [v.demos[0]], "at least 2 demonstrations"))
case("characterise/same file twice", _characterise(lambda v, d: [v.demos[0], v.demos[0]],
                                                   "hold the same demonstration", lambda v, d: v.demos[0]))
case("characterise/identical copy", _characterise(_copy, "copy.mcap hold the same demonstration",
                                                  lambda v, d: d / "copy.mcap"))
case("characterise/truncated log", _characterise(
    lambda v, d: [v.demos[0], _cut(v, d)], r"truncated MCAP \(no footer\) - \d+ pose samples over [0-9.]+ s are "
                                           r"readable; salvage them with `ripcli record replay",
    lambda v, d: d / "cut.mcap"))
case("characterise/flipped byte", _characterise(lambda v, d: [v.demos[0], _flipped(v, d)], "CRC mismatch",
                                                lambda v, d: d / "flipped.mcap"))
case("characterise/text file", _characterise(lambda v, d: [v.demos[0], _text(d, "notes.mcap", "hello")],
                                             "not an MCAP file", lambda v, d: d / "notes.mcap"))
case("characterise/CSV given as a log", _characterise(lambda v, d: [v.demos[0], v.trace], "not an MCAP file",
                                                      lambda v, d: v.trace))
case("characterise/ROS 2 bag", _characterise(lambda v, d: [v.demos[0], _bag(v, d)],
                                             "not a ripcli demonstration log", lambda v, d: d / "bag.mcap"))
case("characterise/wrong schema", _characterise(
    lambda v, d: [v.demos[0], write_log(d / "vec.mcap", [("/stylus/pose", "foxglove.Vector3", poses())])],
    "/stylus/pose carries unsupported message type foxglove.Vector3", lambda v, d: d / "vec.mcap"))
case("characterise/2-D and 3-D", _characterise(_flat, "differ in dimensions"))
case("characterise/other fiducials", _characterise(
    _other_fiducials, "fiducials differ from .*missing ink_cup, paper; has extra cup", lambda v, d: d / "other.mcap"))
case("characterise/never moving", _characterise(_still, "the demonstrations must move"))
case("characterise/zero-length segments", _characterise(
    _two_samples, r"nothing between their 1 RIP\(s\) to model"))
case("characterise/missing log", _characterise(lambda v, d: [v.demos[0], d / "absent.mcap"], "no such file",
                                               lambda v, d: d / "absent.mcap"))
case("characterise/metadata nested deeply", _characterise(lambda v, d: [v.demos[0], _deep_metadata(v, d)],
                                                          "metadata ripcli.demonstration.n_dims is not JSON",
                                                          lambda v, d: d / "deep.mcap"))
case("characterise/metadata n_dims 7", _characterise(lambda v, d: [v.demos[0], _n_dims_7(v, d)],
                                                     "metadata n_dims = 7; must be 2 or 3",
                                                     lambda v, d: d / "seven.mcap"))
case("characterise/output over an input", lambda v, d: Bad(
    ["characterise", *v.demos, "-o", v.demos[2]], "output would overwrite an input", v.demos[2]))
case("characterise/output directory missing", lambda v, d: Bad(
    ["characterise", *v.demos, "-o", d / "out" / "no" / "m.json"], "does not exist", None))
case("record synth/output onto a file", _synth_onto_a_file, code=2)


# ----------------------------------------------------------------------------------- model files
def _mutated(mutate: Callable[[dict], object], digest: bool = True) -> Callable[[Valid, Path], Path]:
    def make(v: Valid, path: Path) -> Path:
        document = v.document
        mutate(document)
        return write_json(path, with_digest(document) if digest else document)
    return make


def _text_model(text: Callable[[Valid], str | bytes]) -> Callable[[Valid, Path], Path]:
    def make(v: Valid, path: Path) -> Path:
        content = text(v)
        path.write_bytes(content.encode() if isinstance(content, str) else content)
        return path
    return make


def _sparse(v: Valid, path: Path) -> Path:
    """1 GB of whitespace as a sparse file: refused by the size limit before a byte is read."""
    with path.open("wb") as handle:
        handle.write(b" ")
        handle.truncate(1024**3)
    return path


def _ten_million_components(v: Valid, path: Path) -> Path:
    document = v.document
    document["segments"][0]["mixture"]["weights"] = ["WEIGHTS"]
    text = json.dumps(document).replace('"WEIGHTS"', ",".join(["0"] * 10**7))
    path.write_text(text)
    return path


def _number_to_nan(v: Valid) -> str:
    document = v.document
    document["rips"][0]["spread"] = "NAN_HERE"
    return json.dumps(document).replace('"NAN_HERE"', "NaN")


def _segment(i: int, key: str, value: object) -> Callable[[dict], None]:
    return lambda doc: doc["segments"][i]["mixture"].__setitem__(key, value)


def _not_definite(doc: dict) -> None:
    lower = doc["segments"][0]["mixture"]["covariances"][0]
    lower[0] = -abs(lower[0])


def _mixed(doc: dict) -> dict:
    """The first mixture of more than one component (one component's weight is not stored)."""
    return next(s["mixture"] for s in doc["segments"] if "weights" in s["mixture"])


def _weights_off(doc: dict) -> None:
    _mixed(doc)["weights"][0] += 0.01


def _huge_integer(v: Valid) -> str:
    document = v.document
    document["rips"][0]["spread"] = "BIG"
    return json.dumps(document).replace('"BIG"', "1" + "0" * 400)


MODELS: dict[str, tuple[Callable[[Valid, Path], Path], str]] = {
    "NaN": (_text_model(_number_to_nan), "not valid JSON .*NaN is not allowed"),
    "not JSON": (_text_model(lambda v: '{"format": "ripcli-model",'), "not valid JSON"),
    "empty": (_text_model(lambda v: ""), "not valid JSON"),
    "not UTF-8": (_text_model(lambda v: b"\xff\xfe{}"), "not UTF-8 text"),
    "nested deeply": (_text_model(lambda v: "[" * 100_000 + "]" * 100_000), "nested too deeply"),
    "1 GB of whitespace": (_sparse, "1073741824 bytes is over the model file limit"),
    "10^7 components": (_ten_million_components, "bytes is over the model file limit"),
    "old version": (_mutated(lambda doc: doc.__setitem__("version", "0.9")), "version 0.9 is not supported"),
    "newer major version": (_mutated(lambda doc: doc.__setitem__("version", "2.0")),
                            rf"version 2.0 is newer than this ripcli reads \({VERSION[0]}.{VERSION[1]}\)"),
    "version not MAJOR.MINOR": (_mutated(lambda doc: doc.__setitem__("version", "1")), "MAJOR.MINOR"),
    "version in Arabic-Indic digits": (_mutated(lambda doc: doc.__setitem__("version", "\u0661.\u0660")),
                                       "MAJOR.MINOR"),
    "wrong format": (_mutated(lambda doc: doc.__setitem__("format", "gmm")), "not a ripcli model"),
    "not positive definite": (_mutated(_not_definite), r"covariances\[0\]: not positive definite"),
    "weights not summing to one": (_mutated(_weights_off), "must sum to 1"),
    "n_components 10^7": (_mutated(_segment(0, "n_components", 10**7)), r"must be within 1..64, got 10000000"),
    "65 components": (_mutated(_segment(0, "weights", [1 / 65] * 65)), "65 entries is over the limit of 64"),
    "400-digit integer": (_text_model(_huge_integer), r"rips\[0\].spread: non-finite number"),
    "offset of 1e300 m": (_mutated(lambda doc: doc["rips"][1]["offset"].__setitem__(0, 1e300)),
                          r"rips\[1\].offset\[0\]: 1e\+300 is beyond the limit"),
    "duration of 1e-300 s": (_mutated(lambda doc: doc["segments"][1]["duration"].__setitem__("mean", 1e-300)),
                             "shorter than the 1e-06 s a segment needs"),
    "edited number": (_mutated(lambda doc: doc["rips"][0].__setitem__("spread", 0.5), digest=False),
                      "digest mismatch"),
    "missing segments": (_mutated(lambda doc: doc.pop("segments")), "missing segments"),
    "anchor out of range": (_mutated(lambda doc: doc["segments"][0].__setitem__("end_rip", 99)),
                            r"end_rip: must be within"),
    "escape in the name": (_mutated(lambda doc: doc.__setitem__("name", "x\u001b]0;pwned\u0007")),
                           "control characters"),
    "three dimensions declared as 7": (_mutated(lambda doc: doc.__setitem__("n_dims", 7)), "n_dims"),
}


def _model_command(command: str, make: Callable[[Valid, Path], Path], fragment: str) -> Callable[[Valid, Path], Bad]:
    def build(v: Valid, d: Path) -> Bad:
        model = make(v, d / "model.json")
        args = {
            "inspect": ["inspect", model],
            "inspect --verify": ["inspect", "--verify", model],
            "reproduce": ["reproduce", model, "--fiducials", v.scene, "-o", out(d, ".csv")],
            "recognise": ["recognise", v.demos[0], "-m", model],
            "plot": ["plot", model, v.demos[0], "--kind", "rips", "-o", out(d, ".png")],
        }[command]
        return Bad(args, fragment, model)
    return build


for _command in ("inspect", "reproduce", "recognise", "plot"):
    for _name, (_make, _fragment) in MODELS.items():
        case(f"{_command}/model {_name}", _model_command(_command, _make, _fragment))
case("inspect --verify/no digest", _model_command("inspect --verify", _mutated(lambda doc: doc.pop("digest"),
                                                                                digest=False), "no digest"))
case("inspect/missing model", lambda v, d: Bad(["inspect", d / "absent.json"], "no such model file",
                                               d / "absent.json"))
case("inspect/model is a directory", lambda v, d: Bad(["inspect", d], "is a directory", d), code=2)
case("recognise/empty model directory", lambda v, d: Bad(["recognise", v.demos[0], "-m", d / "out"],
                                                         "no model files", d / "out"))


# ------------------------------------------------------------------------------------- scenes
def _scene(document: object, fragment: str, raw: str | None = None) -> Callable[[Valid, Path], Bad]:
    def build(v: Valid, d: Path) -> Bad:
        path = d / "scene.json"
        path.write_text(raw if raw is not None else json.dumps(document))
        return Bad(["reproduce", v.model, "--fiducials", path, "-o", out(d, ".csv")], fragment, path)
    return build


def _scene_with(**changes: object) -> dict:
    fiducials = {"start": [0.05, -0.05, 0.17], "ink_cup": [0.13, -0.06, 0.0], "paper": [-0.04, 0.05, 0.0]}
    fiducials.update(changes)
    return {"fiducials": {name: value for name, value in fiducials.items() if value is not None}}


case("reproduce/scene not JSON", _scene(None, "not JSON", raw="{fiducials:"))
case("reproduce/scene without fiducials", _scene({"obstacles": []}, 'missing "fiducials"'))
case("reproduce/scene missing a RIP's fiducial", _scene(_scene_with(ink_cup=None), "ink_cup"))
case("reproduce/scene 2-D for a 3-D model", _scene({"fiducials": {"start": [0, 0], "ink_cup": [0.1, 0],
                                                                  "paper": [0, 0.1]}}, "the model is 3-D"))
case("reproduce/scene overflow", _scene(None, "non-finite coordinate",
                                        raw=json.dumps(_scene_with()).replace("0.17", "1e999")))
case("reproduce/scene NaN", _scene(None, "NaN is not a finite number",
                                   raw=json.dumps(_scene_with()).replace("0.17", "NaN")))
case("reproduce/scene 1e300 m", _scene(_scene_with(paper=[1e300, 0.0, 0.0]), r"beyond the \+-1e\+06 m"))
case("reproduce/scene mixed dimensions", _scene(_scene_with(paper=[0.0, 0.1]), "mix 2-D and 3-D"))
case("reproduce/scene bad obstacle", _scene({**_scene_with(), "obstacles": [{"cone": {}}]}, r"obstacles\[0\]"))
case("reproduce/scene negative radius", _scene({**_scene_with(), "obstacles": [
    {"sphere": {"centre": [0, 0, 0], "radius": -1}}]}, "radius must be >= 0"))
case("reproduce/scene of 2 MB", _scene(None, "over the 1048576-byte limit", raw=" " * (2 * 1024**2)))
case("reproduce/unsupported output", lambda v, d: Bad(["reproduce", v.model, "--fiducials", v.scene, "-o",
                                                        out(d, ".txt")], "unsupported output format", None))


# ------------------------------------------------------------------------------ logs elsewhere
def _log_command(command: str, make: Callable[[Valid, Path], Path], fragment: str) -> Callable[[Valid, Path], Bad]:
    def build(v: Valid, d: Path) -> Bad:
        log = make(v, d)
        args = {
            "recognise": ["recognise", log, "-m", v.model],
            "recognise -j 2": ["recognise", log, v.demos[0], "-m", v.model, "-j", "2"],
            "plot": ["plot", log, "--kind", "demos", "-o", out(d, ".png")],
        }[command]
        return Bad(args, fragment, log)
    return build


LOGS: dict[str, tuple[Callable[[Valid, Path], Path], str]] = {
    "truncated log": (_cut, r"truncated MCAP \(no footer\)"),
    "flipped byte": (lambda v, d: _flipped(v, d), "CRC mismatch"),
    "garbage after magic": (lambda v, d: _junk(d), "nothing can be recovered"),
    "ROS 2 bag": (_bag, "not a ripcli demonstration log"),
}
for _command in ("recognise", "recognise -j 2", "plot"):
    for _name, (_make, _fragment) in LOGS.items():
        case(f"{_command}/{_name}", _log_command(_command, _make, _fragment))


# ---------------------------------------------------------------------------------- the harness
def test_the_corpus_is_large_and_covers_every_command() -> None:
    commands = {name.split("/")[0].removesuffix(" --verify").removesuffix(" -j 2") for name in CASES}
    assert commands >= {"replay", "characterise", "reproduce", "recognise", "inspect", "plot", "record synth"}
    assert len(CASES) >= 40


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_one_line_and_changes_nothing(valid: Valid, tmp_path: Path, name: str) -> None:
    build, code = CASES[name]
    (tmp_path / "out").mkdir()
    bad = build(valid, tmp_path)
    before = fingerprints(valid.root, tmp_path)
    started = time.process_time()  # CPU time (in-process): a loaded machine does not stretch it
    result = invoke(*bad.args)
    elapsed = time.process_time() - started
    assert result.exit_code == code, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exc_info
    assert "Traceback" not in result.output and "internal error" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert 1 <= len(lines) <= 3, result.stderr
    errors = [line for line in lines if line.startswith(("ripcli: error: ", "Error: "))]
    assert errors, result.stderr
    assert re.search(bad.fragment, result.stderr), (bad.fragment, result.stderr)
    if bad.culprit is not None:
        assert str(bad.culprit) in errors[0], errors[0]
    assert fingerprints(valid.root, tmp_path) == before, "an input changed"
    assert sorted((tmp_path / "out").iterdir()) == [] or name == "record synth/output onto a file"
    if name == "record synth/output onto a file":
        assert [p.name for p in (tmp_path / "out").iterdir()] == ["demos"]
    assert elapsed < 10, f"{name} took {elapsed:.1f} s of CPU to refuse"


def test_ten_million_components_fail_fast(valid: Valid, tmp_path: Path) -> None:
    """By the file size limit (stat, before reading), and in memory by the component limit.

    CPU time, not wall time: the bound is about the work done, which a loaded machine does not change."""
    path = _ten_million_components(valid, tmp_path / "huge.json")
    started = time.process_time()
    result = invoke("inspect", path)
    assert time.process_time() - started < 2.0
    assert result.exit_code == 1 and "over the model file limit" in result.stderr
    document = valid.document
    document["segments"][0]["mixture"]["weights"] = [0.0] * 10**7
    started = time.process_time()
    with pytest.raises(ModelFileError, match=r"weights: 10000000 entries is over the limit of 64"):
        model_from_dict(document, source="m.json")
    text = path.read_text()
    with pytest.raises(ModelFileError, match=r"weights: 10000000 entries is over the limit of 64"):
        model_from_text(text, source="m.json")  # past the size limit: json parses, the limit refuses
    assert time.process_time() - started < 2.0
    assert len(text) > MAX_FILE_BYTES


def test_tolerated_model_changes_load_with_a_warning(valid: Valid, tmp_path: Path) -> None:
    """Unknown fields and a newer minor version load (exit 0), each with one warning line."""
    document = valid.document
    document["version"] = "1.99"  # newer than any minor version this ripcli reads
    document["comment"] = "from team B"
    document["rips"][0]["colour"] = "red"
    path = write_json(tmp_path / "newer.json", with_digest(document))
    result = invoke("inspect", "--verify", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"{path}: ok (sha256:")
    warnings_seen = [line for line in result.stderr.splitlines() if line.startswith("ripcli: warning: ")]
    assert len(warnings_seen) == 3, result.stderr
    assert any(f"1.99 is newer than {VERSION[0]}.{VERSION[1]}" in line for line in warnings_seen)
    assert any("ignoring unknown field(s) comment" in line for line in warnings_seen)
    assert any("rips[0]: ignoring unknown field(s) colour" in line for line in warnings_seen)


def test_verify_reports_the_digest_of_an_intact_model(valid: Valid) -> None:
    result = invoke("inspect", "--verify", valid.model)
    assert result.exit_code == 0 and result.stderr == ""
    assert result.stdout.strip() == f"{valid.model}: ok ({valid.document['digest']})"


def test_real_subprocesses_report_one_line(valid: Valid, tmp_path: Path) -> None:
    """The installed command, as CI runs it: exit 1, one line on stderr, no traceback."""
    (tmp_path / "out").mkdir()
    sparse = _sparse(valid, tmp_path / "huge.json")
    nan_scene = _text(tmp_path, "nan.json", json.dumps(_scene_with()).replace("0.17", "NaN"))
    cut = _cut(valid, tmp_path)  # recognise and characterise refuse it; record replay salvages it
    runs = [
        (["inspect", sparse], "over the model file limit"),
        (["reproduce", valid.model, "--fiducials", nan_scene, "-o", out(tmp_path, ".csv")], "NaN"),
        (["recognise", cut, "-m", valid.model, "--json"], "truncated MCAP"),
    ]
    before = fingerprints(valid.root, tmp_path)
    for args, fragment in runs:
        done = subprocess.run([*RIPCLI, *map(str, args)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 1, (args, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("ripcli: error: ") and fragment in lines[0], done.stderr
        assert "Traceback" not in done.stderr
        if args[0] != "recognise":
            assert done.stdout == ""
        else:  # recognise still prints its JSON: the log's error is in it
            assert json.loads(done.stdout)["exit_code"] == 1
    assert fingerprints(valid.root, tmp_path) == before
    assert list((tmp_path / "out").iterdir()) == []


def pair_model(v: Valid, path: Path) -> Path:
    """The valid model with RIP 1 made a pair RIP on ink_cup and paper (eq. 1)."""
    document = v.document
    document["rips"][1].update(kind="pair", fiducials=["ink_cup", "paper"], K=0.1, offset=[0.1, 0.0, 0.0])
    return write_json(path, with_digest(document))


def coincident_scene(path: Path) -> Path:
    return write_json(path, _scene_with(paper=[0.13, -0.06, 0.0]))  # where ink_cup is


def test_verbose_shows_the_traceback_of_an_internal_error(valid: Valid, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A bug still ends in one line; -v adds the traceback for the report. No bug is known, so one is
    planted: the reproduction step raises an error that is not a ripcli error."""
    from ripcli.cli import reproduce as command

    def planted_bug(*args: object, **kwargs: object) -> None:
        raise ZeroDivisionError("planted")

    monkeypatch.setattr(command, "reproduce_behaviour", planted_bug)
    quiet = invoke("reproduce", valid.model, "--fiducials", valid.scene, "-o", tmp_path / "p.csv")
    assert quiet.exit_code == 1 and "Traceback" not in quiet.stderr
    assert len(quiet.stderr.strip().splitlines()) == 1 and "this is a bug in ripcli" in quiet.stderr
    loud = invoke("-v", "reproduce", valid.model, "--fiducials", valid.scene, "-o", tmp_path / "p.csv")
    assert loud.exit_code == 1 and "Traceback (most recent call last)" in loud.stderr
    assert not (tmp_path / "p.csv").exists()


# ------------------------------------------------------- problems found here, fixed in their modules
def test_coincident_pair_fiducials_are_a_scene_error(valid: Valid, tmp_path: Path) -> None:
    model, scene = pair_model(valid, tmp_path / "pair.json"), coincident_scene(tmp_path / "same.json")
    result = invoke("reproduce", model, "--fiducials", scene, "-o", tmp_path / "p.csv")
    assert result.exit_code == 1
    line = result.stderr.strip()
    assert line.startswith(f"ripcli: error: {scene}") and "internal error" not in line
    assert "ink_cup" in line and "paper" in line


def test_reproduce_refuses_an_absurd_number_of_samples(valid: Valid, tmp_path: Path) -> None:
    document = valid.document
    document["segments"][1]["duration"]["mean"] = 1e6
    model = write_json(tmp_path / "long.json", with_digest(document))
    try:
        done = subprocess.run([*RIPCLI, "reproduce", str(model), "--fiducials", str(valid.scene), "-o",
                               str(tmp_path / "p.csv")], capture_output=True, text=True, timeout=30)
    except subprocess.TimeoutExpired:  # the bug ran for minutes; 30 s leaves room for a loaded machine's start-up
        pytest.fail("reproduce ran for more than 30 s instead of refusing")
    assert done.returncode == 1 and "--rate" in done.stderr


def test_characterise_library_refuses_demonstrations_with_nothing_between_rips() -> None:
    fiducials = {"cup": FiducialTrack.fixed([0.1, 0, 0]), "paper": FiducialTrack.fixed([0.2, 0.1, 0]),
                 "start": FiducialTrack.fixed([0.0, 0.0, 0.0])}
    demos = [Demonstration(times=[0.0, 1.0 + i], positions=[[0, 0, 0], [0.1, 0, 0.001 * i]], fiducials=fiducials)
             for i in range(2)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RipcliWarning)
        with pytest.raises(DataError):
            pipeline.characterise(demos, pipeline.CharacteriseConfig(), rng=np.random.default_rng(SEED))


# ------------------------------------------------------------------------------------ damaged logs
@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Demonstration, bytes]:
    """A 6000-sample canonical log (6 chunks) with a fiducial that moves halfway."""
    rng = np.random.default_rng(SEED)
    n = 6000
    demo = Demonstration(times=np.arange(n) / 1000.0, positions=np.cumsum(rng.normal(scale=1e-4, size=(n, 3)), 0),
                         fiducials={"start": FiducialTrack.fixed([0.0, 0.0, 0.0]),
                                    "cup": FiducialTrack(times=[0.0, 3.5], positions=[[0.1, 0, 0], [0.2, 0, 0]])},
                         start_ns=1_700_000_000_000_000_000, metadata={"scenario": "test"})
    return demo, mcap_io.demonstration_bytes(demo)


def chunk_layout(data: bytes) -> list[tuple[int, int, int]]:
    """(start offset, end offset, pose messages) of each chunk, from the complete file's index."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    pose = next(c.id for c in summary.channels.values() if c.topic == mcap_io.POSE_TOPIC)
    layout = []
    for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        count = 0
        if pose in chunk.message_index_offsets:
            at = chunk.message_index_offsets[pose]
            count = int.from_bytes(data[at + 9 + 2:at + 9 + 6], "little") // 16  # (log time, offset) pairs
        layout.append((chunk.chunk_start_offset, chunk.chunk_start_offset + chunk.chunk_length, count))
    return layout


def read_salvaged(path: Path) -> tuple[mcap_io.PoseLog, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = mcap_io.read_pose_log(path)
    return log, [str(w.message) for w in caught if issubclass(w.category, RipcliWarning)]


def test_truncation_anywhere_salvages_exactly_the_complete_chunks(long_log: tuple, tmp_path: Path) -> None:
    demo, data = long_log
    layout = chunk_layout(data)
    assert len(layout) >= 4
    ns = mcap_io.sample_times_ns(demo)
    first_end = layout[0][1]
    cuts = sorted({first_end - 1, first_end, first_end + 1} | {end for _, end, _ in layout[1:-1]} |
                  {int(len(data) * f) for f in np.linspace(0.02, 0.98, 9)})
    path = tmp_path / "cut.mcap"
    for cut in cuts:
        path.write_bytes(data[:cut])
        complete = sum(count for _, end, count in layout if end <= cut)
        if complete == 0:
            with pytest.raises(LogError, match="no complete chunk of pose samples - nothing can be recovered"):
                mcap_io.read_pose_log(path)
            continue
        log, messages = read_salvaged(path)
        span = (ns[complete - 1] - ns[0]) / 1e9
        assert messages == [f"{path}: truncated MCAP; recovered {complete} samples on /stylus/pose spanning "
                            f"{span:.3f} s (the rest is lost)"], cut
        assert log.truncated and log.positions.tobytes() == demo.positions[:complete].tobytes()
        assert log.times_ns.tolist() == ns[:complete].tolist()
        with pytest.raises(LogError, match=rf"truncated MCAP \(no footer\) - {complete} pose samples over "
                                           rf"{span:.3f} s are readable; salvage them with `ripcli record replay"):
            mcap_io.read_demonstration(path)


def test_a_log_without_summary_or_footer_keeps_every_sample(long_log: tuple, tmp_path: Path) -> None:
    """A recorder that died before finish(): every chunk is there, the summary is not."""
    demo, data = long_log
    summary_start = int.from_bytes(data[-8 - 20:-8 - 12], "little")
    cut = summary_start - 13  # everything before the DataEnd record
    assert data[cut] == 0x0F
    path = tmp_path / "unfinished.mcap"
    path.write_bytes(data[:cut] + b"\0" * 4096)  # and a preallocated tail of zeros
    log, messages = read_salvaged(path)
    assert log.positions.tobytes() == demo.positions.tobytes()
    assert {name: points.tolist() for name, (_, points) in log.fiducials.items()} == {
        "start": [[0.0, 0.0, 0.0]], "cup": [[0.1, 0, 0], [0.2, 0, 0]]}
    assert len(messages) == 1 and "recovered 6000 samples" in messages[0]


def test_record_replay_salvages_and_characterise_says_so(valid: Valid, long_log: tuple, tmp_path: Path) -> None:
    demo, data = long_log
    cut = tmp_path / "crashed.mcap"
    cut.write_bytes(data[: len(data) // 2])
    before = fingerprint(cut)
    fixed = tmp_path / "fixed.mcap"
    result = invoke("record", "replay", cut, "-o", fixed)
    assert result.exit_code == 0, result.output
    warned = [line for line in result.stderr.splitlines() if line.startswith("ripcli: warning: ")]
    assert len(warned) == 1 and re.search(r"recovered (\d+) samples on /stylus/pose spanning [0-9.]+ s", warned[0])
    n = int(re.search(r"recovered (\d+) samples", warned[0])[1])
    salvaged = mcap_io.read_demonstration(fixed)
    assert salvaged.n_samples == n and salvaged.metadata["salvaged"] is True
    assert salvaged.positions.tobytes() == demo.positions[:n].tobytes()
    assert fingerprint(cut) == before
    # a salvaged log is usable, but characterise says that it was salvaged
    copy = tmp_path / "salvaged-demo.mcap"
    original = valid.demos[1].read_bytes()
    (tmp_path / "cut1.mcap").write_bytes(original[: len(original) * 3 // 4])
    assert invoke("-q", "record", "replay", tmp_path / "cut1.mcap", "-o", copy).exit_code == 0
    learnt = invoke("characterise", valid.demos[0], copy, valid.demos[2], "-o", tmp_path / "m.json",
                    "--iterations", "2", "--em-iterations", "20")
    assert learnt.exit_code in (0, 1), learnt.output
    assert f"ripcli: warning: {copy}: salvaged from a truncated recording" in learnt.stderr


def flip(data: bytes, offset: int, mask: int) -> bytes:
    changed = bytearray(data)
    changed[offset] ^= mask
    return bytes(changed)


def complete_log_offsets(data: bytes, rng: np.random.Generator, n_random: int, step: int) -> list[int]:
    """Every ``step``-th byte of the magic, header, metadata, DataEnd, start of the summary,
    footer and trailing magic, and of the first and last 48 bytes of each chunk (its header and
    the end of its compressed records); and random offsets anywhere."""
    layout = chunk_layout(data)
    summary_start = int.from_bytes(data[-8 - 20:-8 - 12], "little")
    fixed = set(range(0, layout[0][0] + 48)) | set(range(summary_start - 13, summary_start + 48))
    fixed |= set(range(len(data) - 8 - 29, len(data)))
    for start, end, _ in layout:
        fixed |= set(range(start, start + 48)) | set(range(end - 48, end))
    every = {offset for offset in fixed if offset % step == 0} | set(range(len(data) - 8 - 29, len(data)))
    return sorted(every | set(range(8)) | set(rng.integers(0, len(data), n_random).tolist()))


def check_complete_log_flips(data: bytes, offsets: list[int], path: Path, masks: tuple[int, ...]) -> int:
    """Each offset flipped with each mask (or, with masks=(), alternately 0x01 and 0x80): a LogError."""
    refused = 0
    for i, offset in enumerate(offsets):
        for mask in masks or ((0x01, 0x80)[i % 2],):
            path.write_bytes(flip(data, offset, mask))
            with pytest.raises(LogError):
                mcap_io.read_demonstration(path)
            refused += 1
    return refused


def test_every_flipped_byte_of_a_complete_log_is_an_error(long_log: tuple, tmp_path: Path) -> None:
    """No byte of a canonical log is outside a check: magic (compared), data section (DataEnd CRC),
    DataEnd (layout + CRC), summary and footer fields (summary CRC), summary CRC itself (mismatch),
    trailing magic (no footer found: truncated, refused)."""
    _, data = long_log
    offsets = complete_log_offsets(data, np.random.default_rng(SEED), 100, step=2)
    assert check_complete_log_flips(data, offsets, tmp_path / "f.mcap", masks=()) == len(offsets) > 500


@pytest.mark.slow
def test_every_byte_of_a_complete_log_flipped(long_log: tuple, tmp_path: Path) -> None:
    _, data = long_log
    offsets = sorted(set(range(0, len(data), 61)) | set(complete_log_offsets(data, np.random.default_rng(SEED),
                                                                              0, step=1)))
    assert check_complete_log_flips(data, offsets, tmp_path / "f.mcap", masks=(0x01, 0x80, 0xFF)) == 3 * len(offsets)


def check_truncated_flips(demo: Demonstration, data: bytes, cut: int, offsets: list[int], path: Path,
                          masks: tuple[int, ...] = ()) -> dict:
    """Each flip of the cut log: an error, or an exact prefix of the samples and fiducial updates;
    its metadata may differ only when the flip hits the header or metadata record (no CRC covers
    them once the DataEnd is gone)."""
    layout = chunk_layout(data)
    unprotected = range(len(mcap_io.MCAP_MAGIC), layout[0][0])  # header + metadata records
    path.write_bytes(data[:cut])
    reference, _ = read_salvaged(path)
    outcomes = {"error": 0, "prefix": 0, "metadata changed": 0}
    for i, offset in enumerate(offsets):
        for mask in masks or ((0x01, 0x80)[i % 2],):
            path.write_bytes(flip(data[:cut], offset, mask))
            try:
                log, _ = read_salvaged(path)
            except LogError:
                outcomes["error"] += 1
                continue
            k = len(log.times_ns)
            assert 0 < k <= len(reference.times_ns)
            assert log.positions.tobytes() == reference.positions[:k].tobytes(), offset
            assert log.times_ns.tolist() == reference.times_ns[:k].tolist(), offset
            for name, (times, points) in log.fiducials.items():
                ref_times, ref_points = reference.fiducials[name]
                assert times.tolist() == ref_times[:len(times)].tolist(), offset
                assert points.tolist() == ref_points[:len(points)].tolist(), offset
            if dict(log.metadata) != dict(reference.metadata):
                assert offset in unprotected, offset
                outcomes["metadata changed"] += 1
            else:
                outcomes["prefix"] += 1
    return outcomes


def truncated_offsets(data: bytes, cut: int, rng: np.random.Generator, n_random: int, step: int) -> list[int]:
    """Every ``step``-th byte of the header and metadata records; the opcode, length and header
    fields of each complete chunk and the bytes around its end; random offsets before the cut."""
    layout = chunk_layout(data)
    fixed = set(range(len(mcap_io.MCAP_MAGIC), layout[0][0], step))
    for start, end, _ in layout:
        if end <= cut:
            fixed |= set(range(start, start + 48, step)) | {start, end - 1, end, end + 1}
    return sorted(fixed | set(rng.integers(0, cut, n_random).tolist()))


def test_flips_in_a_truncated_log_are_errors_or_an_exact_prefix(long_log: tuple, tmp_path: Path) -> None:
    demo, data = long_log
    cut = int(len(data) * 0.7)
    offsets = truncated_offsets(data, cut, np.random.default_rng(SEED), 15, step=5)
    outcomes = check_truncated_flips(demo, data, cut, offsets, tmp_path / "t.mcap")
    assert sum(outcomes.values()) == len(offsets) > 100
    assert outcomes["error"] > 0 and outcomes["prefix"] > 0


@pytest.mark.slow
def test_flips_in_a_truncated_log_thoroughly(long_log: tuple, tmp_path: Path) -> None:
    demo, data = long_log
    for fraction in (0.35, 0.7):
        cut = int(len(data) * fraction)
        offsets = truncated_offsets(data, cut, np.random.default_rng([SEED, int(fraction * 100)]), 600, step=1)
        outcomes = check_truncated_flips(demo, data, cut, offsets, tmp_path / "t.mcap", masks=(0x01, 0x80))
        assert sum(outcomes.values()) == 2 * len(offsets)


# ------------------------------------------------------------- the model schema and the loader agree
SCHEMA = json.loads((ROOT / "docs" / "model.schema.json").read_text())


def schema_accepts(document: object) -> bool:
    return jsonschema.Draft202012Validator(SCHEMA).is_valid(document)


def loader_accepts(document: object) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RipcliWarning)
        try:
            model_from_dict(copy.deepcopy(document), source="m.json")
        except ModelFileError:
            return False
    return True


def test_every_fixture_model_matches_the_schema_and_loads(valid: Valid) -> None:
    """fixtures/models/*.json (when the fixture builder makes some) and a freshly characterised one."""
    models = [valid.model, *sorted((FIXTURES / "models").glob("*.json"))]
    for path in models:
        document = json.loads(path.read_text())
        jsonschema.validate(document, SCHEMA)
        assert loader_accepts(document), path


def _set(*where: object) -> Callable[[dict], None]:
    """A mutation: document[where[0]][where[1]]... = where[-1]."""
    *keys, value = where

    def mutate(document: dict) -> None:
        node = document
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
    return mutate


def _drop(*keys: object) -> Callable[[dict], None]:
    def mutate(document: dict) -> None:
        node = document
        for key in keys[:-1]:
            node = node[key]
        del node[keys[-1]]
    return mutate


MIX = ("segments", 0, "mixture")
REFUSED_BY_BOTH = {
    "newer major version": _set("version", "2.0"),
    "version with a leading zero": _set("version", "01.0"),
    "other format": _set("format", "other"),
    "4 dimensions": _set("n_dims", 4),
    "n_dims as text": _set("n_dims", "3"),
    "empty name": _set("name", ""),
    "257-character name": _set("name", "x" * 257),
    "fiducials not a list": _set("fiducials", {"a": 1}),
    "unknown RIP kind": _set("rips", 0, "kind", "magic"),
    "RIP without fiducials": _set("rips", 0, "fiducials", []),
    "RIP with three fiducials": _set("rips", 0, "fiducials", ["start", "paper", "ink_cup"]),
    "2 offsets in 3-D": _set("rips", 1, "offset", [0.0, 0.1]),
    "negative spread": _set("rips", 0, "spread", -1.0),
    "spread as text": _set("rips", 0, "spread", "0.1"),
    "K as text": _set("rips", 0, "K", "x"),
    "negative speed": _set("rips", 0, "speed", -1.0),
    "no segments": _set("segments", []),
    "unknown normalisation": _set("segments", 0, "normalisation", "rotate"),
    "zero duration": _set("segments", 0, "duration", "mean", 0.0),
    "duration without std": _drop("segments", 0, "duration", "std"),
    "negative anchor": _set("segments", 0, "end_rip", -1),
    "fractional anchor": _set("segments", 0, "end_rip", 0.5),
    "no weights": _set(*MIX, "weights", []),
    "65 weights": _set(*MIX, "weights", [1 / 65] * 65),
    "negative weight": lambda doc: _mixed(doc)["weights"].__setitem__(0, -0.1),
    "n_components 0": _set(*MIX, "n_components", 0),
    "n_components true": _set(*MIX, "n_components", True),
    "mean of 3 numbers in 3-D": _set(*MIX, "means", 0, [0.0, 0.0, 0.0]),
    "covariance of 6 numbers in 3-D": lambda doc: (_set(*MIX, "covariances", 0, [1.0, 0.0, 1.0, 0.0, 0.0, 1.0])(doc),
                                                   doc["segments"][0]["mixture"].pop("blocks", None)),
    "empty calibration scores": _set("calibration", "loo_scores", []),
    "provenance a list": _set("provenance", []),
    "digest of another kind": _set("digest", "md5:0123"),
    "millimetres": _set("units", "mm"),
    "no name": _drop("name"),
}
# What JSON Schema cannot say: arithmetic, cross-references, limits of trust, the digest's value
REFUSED_BY_THE_LOADER_ONLY = {
    "weights summing to 0.9": lambda doc: _mixed(doc).__setitem__("weights", [w * 0.9 for w in _mixed(doc)["weights"]]),
    "covariance not positive definite": _not_definite,
    "anchor past the last RIP": _set("segments", 0, "end_rip", 99),
    "RIP on an unknown fiducial": _set("rips", 1, "fiducials", ["moon"]),
    "offset of 1e300 m": _set("rips", 1, "offset", 0, 1e300),
    "duration of 1e-300 s": _set("segments", 1, "duration", "mean", 1e-300),
    "escape in the name": _set("name", "x\u001b[2J"),
    "n_components 3 with other weights": lambda doc: _mixed(doc).__setitem__(
        "n_components", len(_mixed(doc)["weights"]) + 1),
    "fewer means than weights": lambda doc: next(s["mixture"]["means"] for s in doc["segments"]
                                                 if len(s["mixture"]["means"]) > 1).pop(),
}


@pytest.mark.parametrize("name", sorted(REFUSED_BY_BOTH))
def test_mutated_models_are_refused_by_schema_and_loader(valid: Valid, name: str) -> None:
    document = valid.document
    REFUSED_BY_BOTH[name](document)
    if name != "digest of another kind":
        with_digest(document)
    assert not schema_accepts(document)
    assert not loader_accepts(document)


@pytest.mark.parametrize("name", sorted(REFUSED_BY_THE_LOADER_ONLY))
def test_semantic_mutations_are_refused_by_the_loader(valid: Valid, name: str) -> None:
    document = valid.document
    REFUSED_BY_THE_LOADER_ONLY[name](document)
    with_digest(document)
    assert schema_accepts(document)  # if the schema learns to say it, move the case up
    assert not loader_accepts(document)


def test_integral_floats_are_integers_to_both(valid: Valid) -> None:
    """JSON (and JSON Schema) do not tell 3 from 3.0; neither does the loader."""
    document = valid.document
    document["n_dims"] = 3.0
    document["segments"][1]["start_rip"] = float(document["segments"][1]["start_rip"])
    document = json.loads(json.dumps(with_digest(document)))
    assert schema_accepts(document) and loader_accepts(document)
