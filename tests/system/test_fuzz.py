"""Property-based fuzzing of the boundary parsers: model loader, fiducial and scene parsers, CSV
reader, MCAP reader.

The property: any input either parses into a valid value (checked here against the value's own
invariants) or raises that module's ripcli error -- never another exception type, never a hang
(every example runs under a 10 s alarm). Inputs are arbitrary JSON values, edits of a valid
document (a field replaced, deleted or set to an awkward number, with the digest recomputed or
not), character edits of valid text, grammar-built CSV, and byte edits of a valid log.

The normal suite runs each property with the conftest profile (``ci``: derandomized, 60
examples); ``-m slow`` runs each 3000 times (or as the ``fuzz`` profile says).
"""

from __future__ import annotations

import contextlib
import copy
import functools
import json
import math
import signal
import time
import unicodedata
import warnings
from collections.abc import Iterator
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.units import MAX_NS
from ripcli.errors import LogError, ModelFileError, SceneError, TraceError
from ripcli.gmm import WEIGHT_SUM_TOLERANCE, GaussianMixture
from ripcli.io import csv_trace as csv_io
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import (
    MAX_COMPONENTS,
    MAX_COVARIANCE,
    MAX_MAGNITUDE,
    dumps_model,
    load_model,
    model_from_dict,
    model_from_text,
    model_to_dict,
    payload_digest,
)
from ripcli.io.scene import MAX_COORDINATE, Box, Scene, Sphere, parse_fiducials_mapping, parse_scene, read_scene
from ripcli.model import BehaviourModel, Calibration, ModelRip, SegmentModel
from tests.support.seed import SEED

SCHEMA = jsonschema.Draft202012Validator(json.loads(
    (Path(__file__).resolve().parents[2] / "docs" / "model.schema.json").read_text()))
THOUSANDS = settings(max_examples=3000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


class Hang(BaseException):
    """Raised by the alarm; a BaseException so no ``except Exception`` in the code under test eats it."""


CPU_SECONDS = 5.0  # per case: a parser that answers, but only after seconds of work, fails too


@contextlib.contextmanager
def no_hang(seconds: float = 10.0, cpu_seconds: float = CPU_SECONDS) -> Iterator[None]:
    """Fail a case that runs past ``seconds`` of wall clock (an alarm) or ``cpu_seconds`` of this
    process's CPU time (``time.process_time``: a busy machine slows the clock, not the count)."""
    def ring(signum: int, frame: object) -> None:
        raise Hang(f"no answer within {seconds} s")

    previous = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    started = time.process_time()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # unknown fields and the like warn; that is allowed
            yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        spent = time.process_time() - started
        assert spent <= cpu_seconds, f"{spent:.2f} s of CPU for one case (bound {cpu_seconds} s)"


# -------------------------------------------------------------------------------------- strategies
awkward_numbers = st.sampled_from([0, -1, 1, 2, 3, 64, 65, 10**7, 10**400, -10**400, 1e300, -1e300, 1e-300,
                                   5e-324, 1e6, 1e6 + 1, 1e12, 1e13, 0.5, -0.0, True, False, 1.0, 3.0,
                                   float("nan"), float("inf"), -float("inf")])
json_scalars = (st.none() | st.booleans() | st.integers() | st.floats() | awkward_numbers
                | st.text(max_size=12) | st.sampled_from(["", "1.0", "2.0", "m", "full", "pair", "start"]))
json_values = st.recursive(json_scalars, lambda children: st.lists(children, max_size=6)
                           | st.dictionaries(st.text(max_size=8), children, max_size=6), max_leaves=25)


def edit_document(data: st.DataObject, document: object, json_leaf: st.SearchStrategy = json_values) -> object:
    """1-3 edits: walk to a random place and replace, delete, or set an awkward number there."""
    document = copy.deepcopy(document)
    for _ in range(data.draw(st.integers(1, 3))):
        parent, key, node = None, None, document
        for _ in range(data.draw(st.integers(0, 7))):
            if isinstance(node, dict) and node:
                parent, key = node, data.draw(st.sampled_from(sorted(node)))
            elif isinstance(node, list) and node:
                parent, key = node, data.draw(st.integers(0, len(node) - 1))
            else:
                break
            node = parent[key]
        if parent is None:
            continue
        action = data.draw(st.sampled_from(["replace", "number", "delete", "grow"]))
        if action == "replace":
            parent[key] = data.draw(json_leaf)
        elif action == "number":
            parent[key] = data.draw(awkward_numbers)
        elif action == "delete":
            del parent[key]
        elif isinstance(node, list):
            node.extend(copy.deepcopy(node[:1]) * data.draw(st.integers(1, 70)))
        elif isinstance(parent, dict):
            parent[data.draw(st.text(max_size=6))] = data.draw(json_leaf)
    return document


def edit_text(data: st.DataObject, text: str) -> str:
    """1-4 character edits: delete, insert or replace, with characters JSON cares about."""
    characters = st.sampled_from(list('{}[]",:0123456789.eE-+ \n\\tfnaNI') + ["\u0000", "\u00e9", "\ud800"])
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(text)))
        action = data.draw(st.sampled_from(["delete", "insert", "replace"]))
        if action == "delete":
            text = text[:at] + text[at + 1:]
        elif action == "insert":
            text = text[:at] + data.draw(characters) + text[at:]
        else:
            text = text[:at] + data.draw(characters) + text[at + 1:]
    return text


def with_digest(document: object) -> object:
    """Recompute the digest when the document still has the fields it covers (so the semantic
    checks, not the digest, are what an edit meets)."""
    if isinstance(document, dict):
        payload = {key: document[key] for key in ("n_dims", "fiducials", "rips", "segments", "calibration")
                   if key in document}
        with contextlib.suppress(ValueError, TypeError, RecursionError):
            document["digest"] = payload_digest(payload)
    return document


# ------------------------------------------------------------------------------------ valid inputs
def small_model() -> BehaviourModel:
    """A 3-D model with a displacement and a pair RIP and three segments (seeded, deterministic)."""
    rng = np.random.default_rng(SEED)

    def mixture(k: int) -> GaussianMixture:
        factors = rng.normal(size=(k, 4, 4))
        return GaussianMixture(weights=np.full(k, 1.0 / k), means=rng.normal(size=(k, 4)),
                               covariances=factors @ factors.transpose(0, 2, 1) + 0.1 * np.eye(4))

    rips = (ModelRip("displacement", ("cup",), np.array([0.0, 0.0, 0.01]), None, 1e-3, 0.3, 0.02, 0.001),
            ModelRip("pair", ("paper", "cup"), np.array([0.1, 0.002, 0.0]), 0.25, 7e-4, 0.7, 0.02))
    segments = (SegmentModel(None, 0, "translate", 1.0, 0.1, mixture(2)),
                SegmentModel(0, 1, "full", 2.0, 0.2, mixture(3)),
                SegmentModel(1, None, "translate", 0.5, 0.05, mixture(1)))
    return BehaviourModel(name="fuzz", n_dims=3, fiducials=("cup", "paper", "start"), rips=rips, segments=segments,
                          calibration=Calibration(np.array([4.0, 4.2]), np.array([3.1, 3.3])))


@functools.cache
def model_document() -> dict:
    return model_to_dict(small_model())


@functools.cache
def model_text() -> str:
    return dumps_model(small_model())


SCENE_DOCUMENT = {"fiducials": {"start": [0.0, 0.0, 0.1], "cup": [0.1, 0.0, 0.0], "paper": [0.2, 0.1, 0.0]},
                  "obstacles": [{"sphere": {"centre": [0.05, 0.0, 0.0], "radius": 0.01}},
                                {"box": {"min": [0.1, 0.1, 0.0], "max": [0.2, 0.2, 0.1]}}]}


# --------------------------------------------------------------------------------- validity checks
def assert_valid_model(model: BehaviourModel) -> None:
    """What every loaded model guarantees to reproduce and recognise."""
    assert isinstance(model, BehaviourModel) and model.n_dims in (2, 3) and model.segments
    for name in (model.name, *model.fiducials):
        assert isinstance(name, str) and 0 < len(name) <= 256
        assert not any(unicodedata.category(c) in ("Cc", "Cs") for c in name)
    for rip in model.rips:
        assert rip.offset.shape == (model.n_dims,) and set(rip.fiducials) <= set(model.fiducials)
        assert np.all(np.abs(rip.offset) <= MAX_MAGNITUDE) and 0 <= rip.spread <= MAX_MAGNITUDE
        assert (rip.K is None) == (rip.kind == "displacement")
    for segment in model.segments:
        mixture = segment.mixture
        assert 1 <= mixture.n_components <= MAX_COMPONENTS and mixture.n_features == model.n_dims + 1
        assert abs(mixture.weights.sum() - 1.0) <= WEIGHT_SUM_TOLERANCE and np.all(mixture.weights >= 0)
        assert np.all(np.isfinite(mixture.means)) and np.all(np.abs(mixture.covariances) <= MAX_COVARIANCE)
        assert np.all(np.linalg.eigvalsh(mixture.covariances) > 0)
        assert 0 < segment.duration_mean <= MAX_MAGNITUDE
        for anchor in (segment.start_rip, segment.end_rip):
            assert anchor is None or 0 <= anchor < len(model.rips)


def check_model_document(document: object) -> None:
    with no_hang():
        try:
            model = model_from_dict(document, source="fuzz.json")
        except ModelFileError as exc:
            assert str(exc).startswith("fuzz.json: ") and "\n" not in str(exc)
            return
    assert_valid_model(model)


def check_model_text(text: str, folder: Path) -> None:
    path = folder / "fuzz-model.json"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    with no_hang():
        try:
            model = load_model(path)
        except ModelFileError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
            return
    assert_valid_model(model)
    assert model_from_text(dumps_model(model)).n_doubles == model.n_doubles  # and it saves and loads back


def assert_valid_scene(scene: Scene, *, from_file: bool) -> None:
    assert scene.n_dims in (2, 3) and scene.fiducials
    for name, value in scene.fiducials.items():
        assert isinstance(name, str) and name.strip() and value.shape == (scene.n_dims,)
        assert np.all(np.isfinite(value)) and (not from_file or np.all(np.abs(value) <= MAX_COORDINATE))
    for obstacle in scene.obstacles:
        if isinstance(obstacle, Sphere):
            assert obstacle.centre.shape == (scene.n_dims,) and math.isfinite(obstacle.radius)
            assert obstacle.radius >= 0
        else:
            assert isinstance(obstacle, Box) and obstacle.min.shape == obstacle.max.shape == (scene.n_dims,)
            assert np.all(obstacle.min <= obstacle.max)


def check_scene_document(document: object) -> None:
    with no_hang():
        try:
            scene = parse_scene(document, source="fuzz.json")
        except SceneError as exc:
            assert str(exc).startswith("fuzz.json: ") and "\n" not in str(exc)
            return
    assert_valid_scene(scene, from_file=False)


def check_scene_text(text: str, folder: Path) -> None:
    path = folder / "fuzz-scene.json"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    with no_hang():
        try:
            scene = read_scene(path)
        except SceneError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
            return
    assert_valid_scene(scene, from_file=True)


def check_fiducials(mapping: object) -> None:
    with no_hang():
        try:
            fiducials = parse_fiducials_mapping(mapping, source="fid.json")
        except SceneError as exc:
            assert str(exc).startswith("fid.json: ")
            return
    assert fiducials and len({len(v) for v in fiducials.values()}) == 1
    assert all(np.all(np.isfinite(v)) and not v.flags.writeable for v in fiducials.values())


def check_csv(content: bytes, folder: Path) -> None:
    path = folder / "fuzz.csv"
    path.write_bytes(content)
    with no_hang():
        try:
            times, positions, n_dims = csv_io.read_trace_csv(path)
        except TraceError as exc:
            assert str(exc).startswith(f"{path}") and "\n" not in str(exc)
            return
    assert times.dtype == np.int64 and len(times) >= 2 and np.all(np.diff(times) > 0)
    assert 0 <= times[0] and times[-1] <= MAX_NS
    assert n_dims in (2, 3) and positions.shape == (len(times), n_dims) and np.all(np.isfinite(positions))


# -------------------------------------------------------------------------------------- the models
@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def test_the_valid_inputs_are_valid(folder: Path) -> None:
    assert_valid_model(model_from_dict(copy.deepcopy(model_document()), source="m.json"))
    assert SCHEMA.is_valid(model_document())
    check_model_text(model_text(), folder)
    assert_valid_scene(parse_scene(copy.deepcopy(SCENE_DOCUMENT)), from_file=False)


@given(json_values)
def test_model_loader_any_json(document: object) -> None:
    check_model_document(document)


@given(st.data())
def test_model_loader_edited_documents(data: st.DataObject) -> None:
    document = edit_document(data, model_document())
    check_model_document(with_digest(document) if data.draw(st.booleans()) else document)


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_model_loader_edited_text(folder: Path, data: st.DataObject) -> None:
    check_model_text(edit_text(data, model_text()), folder)


def check_schema_agrees(document: object) -> None:
    """What the loader accepts, the schema accepts (the loader may refuse more: the arithmetic)."""
    document = json.loads(json.dumps(with_digest(document), allow_nan=True))
    with no_hang():
        try:
            model_from_dict(copy.deepcopy(document), source="fuzz.json")
        except ModelFileError:
            return
    assert SCHEMA.is_valid(document), list(SCHEMA.iter_errors(document))[:1]


@given(st.data())
def test_what_the_loader_accepts_the_schema_accepts(data: st.DataObject) -> None:
    check_schema_agrees(edit_document(data, model_document()))


@pytest.mark.slow
@THOUSANDS
@given(st.data())
def test_what_the_loader_accepts_the_schema_accepts_thousands(data: st.DataObject) -> None:
    check_schema_agrees(edit_document(data, model_document()))


@pytest.mark.slow
@THOUSANDS
@given(json_values)
def test_model_loader_any_json_thousands(document: object) -> None:
    check_model_document(document)


@pytest.mark.slow
@THOUSANDS
@given(st.data())
def test_model_loader_edited_documents_thousands(data: st.DataObject) -> None:
    document = edit_document(data, model_document())
    check_model_document(with_digest(document) if data.draw(st.booleans()) else document)


@pytest.mark.slow
@THOUSANDS
@given(st.data())
def test_model_loader_edited_text_thousands(folder: Path, data: st.DataObject) -> None:
    check_model_text(edit_text(data, model_text()), folder)


# -------------------------------------------------------------------------------------- the scenes
@given(json_values)
def test_scene_parser_any_json(document: object) -> None:
    check_scene_document(document)
    if isinstance(document, dict):
        check_fiducials(document)


@given(st.data())
def test_scene_parser_edited_documents(data: st.DataObject) -> None:
    check_scene_document(edit_document(data, SCENE_DOCUMENT))


@given(st.data())
def test_scene_file_edited_text(folder: Path, data: st.DataObject) -> None:
    check_scene_text(edit_text(data, json.dumps(SCENE_DOCUMENT)), folder)


@pytest.mark.slow
@THOUSANDS
@given(json_values)
def test_scene_parser_any_json_thousands(document: object) -> None:
    check_scene_document(document)
    if isinstance(document, dict):
        check_fiducials(document)


@pytest.mark.slow
@THOUSANDS
@given(st.data())
def test_scene_parser_edited_documents_thousands(data: st.DataObject) -> None:
    check_scene_document(edit_document(data, SCENE_DOCUMENT))


@pytest.mark.slow
@THOUSANDS
@given(st.data())
def test_scene_file_edited_text_thousands(folder: Path, data: st.DataObject) -> None:
    check_scene_text(edit_text(data, json.dumps(SCENE_DOCUMENT)), folder)


# ------------------------------------------------------------------------------------------ the CSV
cells = st.one_of(
    st.sampled_from(["0", "1", "-1", "1.5", ".5", "5.", "1e3", "1E-3", "1e999999", "1e-400", "nan", "NaN", "inf",
                     "-Infinity", "", " ", "abc", "0x10", "1_000", "\u0661", "9" * 40, "+2", "--1", "1.2.3", "e5",
                     "9223372036.854775807", "9223372036.854775808", "0.0000000005", "0.0000000015"]),
    st.floats().map(repr), st.integers(-10**20, 10**20).map(str), st.text(max_size=6))
headers = st.sampled_from(["t,x,y,z", "t,x,y", "T, X ,Y", "x,y,t", "t,x,y,z,button", "t,t,x,y", "a,b,c", "",
                           "t;x;y", "\ufefft,x,y"]) | st.lists(st.sampled_from(["t", "x", "y", "z", "w", ""]),
                                                               max_size=6).map(",".join)
increasing_rows = st.lists(st.tuples(st.integers(0, 10**12), st.lists(cells, max_size=4)), max_size=8).map(
    lambda rows: [",".join([str(t), *rest]) for t, rest in sorted(rows)])
free_rows = st.lists(st.lists(cells, max_size=5).map(",".join), max_size=8)


@st.composite
def csv_texts(draw: st.DrawFn) -> bytes:
    lines = [draw(headers), *draw(increasing_rows | free_rows)]
    if draw(st.booleans()):
        lines.insert(draw(st.integers(0, len(lines))), "")
    text = draw(st.sampled_from(["\n", "\r\n", "\r"])).join(lines)
    raw = text.encode("utf-8", "surrogatepass")
    if draw(st.integers(0, 9)) == 0:
        raw = draw(st.binary(max_size=40)) + raw
    return raw


@given(csv_texts())
def test_csv_reader(folder: Path, content: bytes) -> None:
    check_csv(content, folder)


@pytest.mark.slow
@THOUSANDS
@given(csv_texts())
def test_csv_reader_thousands(folder: Path, content: bytes) -> None:
    check_csv(content, folder)


# ------------------------------------------------------------------------------------------ the log
@pytest.fixture(scope="module")
def small_log() -> tuple[Demonstration, bytes]:
    rng = np.random.default_rng(SEED)
    demo = Demonstration(times=np.arange(300) / 100.0, positions=rng.normal(size=(300, 3)) * 0.01,
                         fiducials={"start": FiducialTrack.fixed([0.0, 0.0, 0.0]),
                                    "cup": FiducialTrack(times=[0.0, 1.5], positions=[[0.1, 0, 0], [0.2, 0, 0]])},
                         start_ns=1_700_000_000_000_000_000, metadata={"scenario": "fuzz"})
    return demo, mcap_io.demonstration_bytes(demo)


@st.composite
def edited_bytes(draw: st.DrawFn, data: bytes) -> bytes:
    """A cut, or 1-3 byte edits (flip, insert, delete), of ``data``."""
    if draw(st.integers(0, 3)) == 0:
        return data[:draw(st.integers(0, len(data)))]
    edited = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        at = draw(st.integers(0, len(edited) - 1))
        action = draw(st.sampled_from(["flip", "insert", "delete"]))
        if action == "flip":
            edited[at] ^= draw(st.integers(1, 255))
        elif action == "insert":
            edited[at:at] = draw(st.binary(min_size=1, max_size=4))
        else:
            del edited[at]
    return bytes(edited)


def check_log(demo: Demonstration, content: bytes, folder: Path) -> None:
    """The strict reader gives the original samples or a LogError; the salvaging one an exact
    prefix of them (never other samples) or a LogError."""
    path = folder / "fuzz.mcap"
    path.write_bytes(content)
    with no_hang():
        try:
            again = mcap_io.read_demonstration(path)
        except LogError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
        else:
            assert again.positions.tobytes() == demo.positions.tobytes() and again.start_ns == demo.start_ns
        try:
            log = mcap_io.read_pose_log(path)
        except LogError as exc:
            assert str(exc).startswith(f"{path}: ")
            return
    k = len(log.times_ns)
    assert 0 < k <= demo.n_samples
    assert log.positions.tobytes() == demo.positions[:k].tobytes()
    assert log.times_ns.tolist() == mcap_io.sample_times_ns(demo)[:k].tolist()


@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.data())
def test_log_readers_edited_bytes(small_log: tuple, folder: Path, data: st.DataObject) -> None:
    demo, content = small_log
    check_log(demo, data.draw(edited_bytes(content)), folder)


@pytest.mark.slow
@THOUSANDS
@given(st.data())
def test_log_readers_edited_bytes_thousands(small_log: tuple, folder: Path, data: st.DataObject) -> None:
    demo, content = small_log
    check_log(demo, data.draw(edited_bytes(content)), folder)


# ------------------------------------------------- records and lines: cut, flipped, duplicated, reordered
FUZZ = settings(settings.get_profile("fuzz"), suppress_health_check=[HealthCheck.too_slow,
                                                                     HealthCheck.data_too_large])
MCAP_MAGIC = b"\x89MCAP0\r\n"


def mcap_records(data: bytes) -> list[bytes]:
    """A well-formed MCAP file's records, each with its opcode and length (the magic bytes apart)."""
    assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC)
    records, at, end = [], len(MCAP_MAGIC), len(data) - len(MCAP_MAGIC)
    while at < end:
        length = int.from_bytes(data[at + 1:at + 9], "little")
        records.append(data[at:at + 9 + length])
        at += 9 + length
    assert at == end
    return records


@st.composite
def shuffled_units(draw: st.DrawFn, units: list[bytes]) -> list[bytes]:
    """1-3 edits of a list of records or lines: one duplicated, two swapped, one moved or dropped."""
    units = list(units)
    for _ in range(draw(st.integers(1, 3))):
        if not units:
            break
        i, j = draw(st.integers(0, len(units) - 1)), draw(st.integers(0, len(units) - 1))
        action = draw(st.sampled_from(["duplicate", "swap", "move", "drop"]))
        if action == "duplicate":
            units.insert(j, units[i])
        elif action == "swap":
            units[i], units[j] = units[j], units[i]
        elif action == "move":
            units.insert(j, units.pop(i))
        else:
            del units[i]
    return units


@st.composite
def damaged(draw: st.DrawFn, data: bytes, split: object) -> bytes:
    """A cut, bit flips, or records/lines duplicated and reordered (``split(data)`` -> units, joined back)."""
    kind = draw(st.sampled_from(["cut", "flips", "units"]))
    if kind == "cut":
        return data[:draw(st.integers(0, len(data)))]
    if kind == "flips":
        edited = bytearray(data)
        for _ in range(draw(st.integers(1, 4))):
            edited[draw(st.integers(0, len(edited) - 1))] ^= 1 << draw(st.integers(0, 7))
        return bytes(edited)
    return split(draw(shuffled_units(split(data))))  # type: ignore[operator]


def lines_of(data: bytes | list[bytes]) -> list[bytes] | bytes:
    """bytes -> its lines (with their endings); a list of lines -> the bytes again."""
    return data.splitlines(keepends=True) if isinstance(data, bytes) else b"".join(data)


def records_of(data: bytes | list[bytes]) -> list[bytes] | bytes:
    """An MCAP file -> its records; records -> the file again, between the two magics."""
    return mcap_records(data) if isinstance(data, bytes) else MCAP_MAGIC + b"".join(data) + MCAP_MAGIC


@functools.cache
def csv_document() -> bytes:
    rng = np.random.default_rng(SEED)
    rows = "".join(f"{k / 100},{x!r},{y!r},{z!r}\n" for k, (x, y, z) in enumerate(rng.normal(size=(40, 3)) * 0.01))
    return ("t,x,y,z\n" + rows).encode()


def check_model_bytes(content: bytes, folder: Path) -> None:
    path = folder / "fuzz-model.json"
    path.write_bytes(content)
    with no_hang():
        try:
            model = load_model(path)
        except ModelFileError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
            return
    assert_valid_model(model)


def check_scene_bytes(content: bytes, folder: Path) -> None:
    path = folder / "fuzz-scene.json"
    path.write_bytes(content)
    with no_hang():
        try:
            scene = read_scene(path)
        except SceneError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
            return
    assert_valid_scene(scene, from_file=True)


def model_bytes() -> bytes:
    return json.dumps(model_document(), indent=1).encode()  # one value a line: lines to reorder


def scene_bytes() -> bytes:
    return json.dumps(SCENE_DOCUMENT, indent=1).encode()


@given(st.data())
def test_csv_reader_damaged(folder: Path, data: st.DataObject) -> None:
    check_csv(data.draw(damaged(csv_document(), lines_of)), folder)


@given(st.data())
def test_model_reader_damaged(folder: Path, data: st.DataObject) -> None:
    check_model_bytes(data.draw(damaged(model_bytes(), lines_of)), folder)


@given(st.data())
def test_scene_reader_damaged(folder: Path, data: st.DataObject) -> None:
    check_scene_bytes(data.draw(damaged(scene_bytes(), lines_of)), folder)


@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.data())
def test_mcap_container_damaged(small_log: tuple, folder: Path, data: st.DataObject) -> None:
    demo, content = small_log
    check_log(demo, data.draw(damaged(content, records_of)), folder)


@pytest.mark.slow
@FUZZ
@given(st.data())
def test_csv_reader_damaged_long(folder: Path, data: st.DataObject) -> None:
    check_csv(data.draw(damaged(csv_document(), lines_of)), folder)


@pytest.mark.slow
@FUZZ
@given(st.data())
def test_model_reader_damaged_long(folder: Path, data: st.DataObject) -> None:
    check_model_bytes(data.draw(damaged(model_bytes(), lines_of)), folder)


@pytest.mark.slow
@FUZZ
@given(st.data())
def test_scene_reader_damaged_long(folder: Path, data: st.DataObject) -> None:
    check_scene_bytes(data.draw(damaged(scene_bytes(), lines_of)), folder)


@pytest.mark.slow
@FUZZ
@given(st.data())
def test_mcap_container_damaged_long(small_log: tuple, folder: Path, data: st.DataObject) -> None:
    demo, content = small_log
    check_log(demo, data.draw(damaged(content, records_of)), folder)


# ------------------------------------------------------ through the CLI: one line, and nothing written
def check_cli(args: list[object], source: Path, output: Path) -> None:
    """``ripcli ARGS`` on a damaged ``source``: exit 0 with its output readable, or exit 1 with one
    error line naming the source (never "internal error", never a traceback) and nothing at
    ``output``, not even a temporary file."""
    from click.testing import CliRunner

    from ripcli.cli import cli

    with no_hang(30.0, 15.0):
        result = CliRunner().invoke(cli, ["-q", *map(str, args)])
    errors = [line for line in result.stderr.splitlines() if line.startswith("ripcli: error: ")]
    others = [line for line in result.stderr.splitlines()
              if line.strip() and not line.startswith(("ripcli: error: ", "ripcli: warning: "))]
    assert others == [] and "Traceback" not in result.output, result.stderr[-2000:]
    leftovers = [p.name for p in output.parent.iterdir() if p.name.startswith(f".{output.name}")]
    assert leftovers == []
    if result.exit_code == 0:
        assert errors == [] and output.exists()
        return
    assert result.exit_code == 1, result.output[-2000:]
    assert len(errors) == 1 and "internal error" not in errors[0], result.stderr[-2000:]
    assert errors[0].startswith(f"ripcli: error: {source}"), errors[0]
    assert not output.exists()


@settings(max_examples=20, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                  HealthCheck.function_scoped_fixture])
@given(st.data())
def test_replay_of_a_damaged_log_or_trace_writes_nothing_on_refusal(small_log: tuple, tmp_path: Path,
                                                                  data: st.DataObject) -> None:
    _, content = small_log
    if data.draw(st.booleans()):
        source, damaged_bytes = tmp_path / "in.mcap", data.draw(damaged(content, records_of))
    else:
        source, damaged_bytes = tmp_path / "in.csv", data.draw(damaged(csv_document(), lines_of))
    source.write_bytes(damaged_bytes)
    output = tmp_path / "out.mcap"
    output.unlink(missing_ok=True)
    check_cli(["record", "replay", source, "-o", output], source, output)
    if output.exists():
        assert mcap_io.read_demonstration(output).n_samples >= 2


@pytest.fixture(scope="module")
def fitted_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A model characterised from the line-drawing fixture logs (few iterations: its shape, not its fit)."""
    from click.testing import CliRunner

    from ripcli.cli import cli

    logs = sorted((Path(__file__).resolve().parents[2] / "fixtures" / "line-drawing").glob("demo-*.mcap"))
    path = tmp_path_factory.mktemp("fitted") / "m.json"
    made = CliRunner().invoke(cli, ["-q", "characterise", *map(str, logs), "-o", str(path), "--iterations", "2",
                                    "--em-iterations", "20"])
    assert made.exit_code == 0, made.output
    return path


LINE_DRAWING_SCENE = (Path(__file__).resolve().parents[2] / "fixtures" / "scenes" / "line-drawing-new.json")


@settings(max_examples=20, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                  HealthCheck.function_scoped_fixture])
@given(st.data())
def test_reproduce_in_a_damaged_scene_or_with_a_damaged_model_writes_nothing_on_refusal(
        fitted_model: Path, tmp_path: Path, data: st.DataObject) -> None:
    scene, model = tmp_path / "scene.json", tmp_path / "m.json"
    scene.write_bytes(LINE_DRAWING_SCENE.read_bytes())
    model.write_bytes(fitted_model.read_bytes())
    source = data.draw(st.sampled_from([scene, model]))
    source.write_bytes(data.draw(damaged(source.read_bytes(), lines_of)))
    output = tmp_path / "path.csv"
    output.unlink(missing_ok=True)
    check_cli(["reproduce", model, "--fiducials", scene, "--points", "10", "-o", output], source, output)
