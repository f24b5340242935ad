"""The model file: versioned JSON that other teams receive (docs/model-format.md).

Boundary module. Never pickle, never import-by-name: the file is data, validated in full on load,
with limits checked before anything is allocated, and a digest of the numeric payload so a
corrupted copy is detected.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import unicodedata
import warnings
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ripcli.core.alignment import TIMING_KNOTS, check_timing_knots
from ripcli.core.frames import OBJECT, WORLD, is_unit_vector
from ripcli.errors import DataError, ModelFileError, RipcliWarning, first_line
from ripcli.gmm import WEIGHT_SUM_TOLERANCE, GaussianMixture, MixtureStatistics, covariance_parameters, mixture_blocks
from ripcli.io import strict_json
from ripcli.io.files import read_bounded, read_errors, write_text_atomic
from ripcli.model import (
    DISPLACEMENT,
    PAIR,
    BehaviourModel,
    Calibration,
    ModelRip,
    OrientationStatistics,
    RipOrientationStatistics,
    RipStatistics,
    SegmentModel,
    SegmentOrientation,
    SegmentStatistics,
    UpdateStatistics,
)

FORMAT = "ripcli-model"
VERSION = (1, 8)  # 1.1: segments[].roll_reference (absent in 1.0 files: world up); 1.2: rips[].frame (absent: world);
#                   1.3: mixture.blocks (block-diagonal covariances, only the blocks stored; absent: full) and
#                   no weights for a single component (its weight is 1); 1.4: rips[].roll_reference
#                   (a 3-D pair's; absent: world up)
#                   1.5: segments[].timing (an aligned segment's timing map; absent: t is real time)
#                   1.5: segments[].routes (each component's route; absent: one route)
#                   1.6: rips[].orientation_spread, .orientation, .orientation_frame and
#                   segments[].orientation (the tool's orientation; absent: position only)
#                   1.7: statistics (characterise --updatable: what --update needs; absent: not updatable)
#                   1.8: calibration.loo_stretches (the worst-stretch rule's calibration; absent: rule off),
#                   rips[].found_by ("orientation": a RIP precise in the tool's orientation, loose in
#                   position; absent: found by position)

MAX_FILE_BYTES = 8 * 1024 * 1024   # a line-drawing model is ~10 KB
MAX_RIPS = 256
MAX_COMPONENTS = 64                # per segment
MAX_CALIBRATION = 10_000           # training demonstrations
MAX_NAME = 256                     # characters in a name
# Magnitudes no real model reaches; far beyond them the optimiser's and scorer's arithmetic overflows
# (a model with an offset of 1e300 m made reproduce and recognise loop), so they are refused on load.
MAX_MAGNITUDE = 1e6                # m, s, m/s, K, normalised coordinates
MAX_COVARIANCE = 1e12              # squares of the above
MAX_SCORE = 1e12                   # per-sample log-likelihoods in the calibration
MIN_DURATION = 1e-6                # s: a segment's mean duration; shorter ones underflow the time grid
_VERSION = re.compile(r"(0|[1-9][0-9]{0,5})\.([0-9]{1,6})")  # ASCII digits only, like the schema

_TOP_KEYS = {"format", "version", "name", "units", "n_dims", "fiducials", "rips", "segments",
             "calibration", "provenance", "digest", "statistics"}
_RIP_KEYS = {"kind", "fiducials", "offset", "K", "spread", "normalised_time", "time_spread", "speed", "frame",
             "roll_reference", "orientation_spread", "orientation", "orientation_frame", "found_by"}
_SEGMENT_KEYS = {"start_rip", "end_rip", "normalisation", "duration", "mixture", "roll_reference",
                 "timing", "routes", "orientation"}
_SEGMENT_REQUIRED = {"start_rip", "end_rip", "normalisation", "duration", "mixture"}
_MIXTURE_KEYS = {"n_components", "weights", "means", "covariances", "blocks"}


# ---------------------------------------------------------------------------------------------- save

def model_to_dict(model: BehaviourModel) -> dict[str, Any]:
    """The model as the JSON document, digest included."""
    payload = _payload(model)
    major, minor = written_version(model)
    document: dict[str, Any] = {"format": FORMAT, "version": f"{major}.{minor}",
                                "name": model.name, "units": model.units}
    document.update(payload)
    document["provenance"] = dict(model.provenance)
    document["digest"] = payload_digest(payload)
    return document


def written_version(model: BehaviourModel) -> tuple[int, int]:
    """The format version a model is written at: the lowest from 1.4 on whose fields it uses, so a model
    without a newer feature keeps its bytes and loads in readers of 1.4 without a warning."""
    if (model.calibration is not None and model.calibration.loo_stretches is not None  # issue 27: worst stretch
            or any(rip.by_orientation for rip in model.rips)):  # issue 30: orientation-only RIPs
        return (1, 8)
    if model.statistics is not None:  # issue 32: only an updatable model is 1.7
        return (1, 7)
    if any(rip.orientation_spread is not None for rip in model.rips) or any(
            segment.orientation is not None for segment in model.segments):
        return (1, 6)
    if any(segment.timing is not None or segment.routes is not None for segment in model.segments):
        return (1, 5)
    return (1, 4)


def _payload(model: BehaviourModel) -> dict[str, Any]:
    payload: dict[str, Any] = {
        "n_dims": model.n_dims,
        "fiducials": list(model.fiducials),
        "rips": [_rip_to_dict(rip) for rip in model.rips],
        "segments": [_segment_to_dict(segment) for segment in model.segments],
    }
    if model.calibration is not None:
        payload["calibration"] = {"training_scores": _floats(model.calibration.training_scores),
                                  "loo_scores": _floats(model.calibration.loo_scores)}
        if model.calibration.loo_stretches is not None:
            payload["calibration"]["loo_stretches"] = _floats(model.calibration.loo_stretches)
    if model.statistics is not None:
        payload["statistics"] = _statistics_to_dict(model.statistics)
    return payload


def _rip_to_dict(rip: ModelRip) -> dict[str, Any]:
    out = {"kind": rip.kind, "fiducials": list(rip.fiducials), "offset": _floats(rip.offset),
           "K": None if rip.K is None else float(rip.K), "spread": float(rip.spread),
           "normalised_time": float(rip.normalised_time), "time_spread": float(rip.time_spread),
           "speed": None if rip.speed is None else float(rip.speed), "frame": rip.frame}
    if rip.reference is not None:
        out["roll_reference"] = _floats(rip.reference)
    if rip.orientation_spread is not None:  # 1.6
        out["orientation_spread"] = float(rip.orientation_spread)
    if rip.orientation is not None:
        out["orientation"] = _floats(rip.orientation)
        out["orientation_frame"] = rip.orientation_frame
    if rip.by_orientation:  # 1.8
        out["found_by"] = "orientation"
    return out


def _segment_to_dict(segment: SegmentModel) -> dict[str, Any]:
    out: dict[str, Any] = {
        "start_rip": segment.start_rip, "end_rip": segment.end_rip, "normalisation": segment.kind,
        "duration": {"mean": float(segment.duration_mean), "std": float(segment.duration_std)},
        "mixture": _mixture_to_dict(segment.mixture),
    }
    if segment.reference is not None:
        out["roll_reference"] = _floats(segment.reference)
    if segment.timing is not None:
        out["timing"] = _floats(segment.timing)
    if segment.routes is not None:
        out["routes"] = list(segment.routes)
    if segment.orientation is not None:  # 1.6
        orientation = segment.orientation
        out["orientation"] = {"base": _floats(orientation.base), "frame": orientation.frame,
                              "mixture": _mixture_to_dict(orientation.mixture)}
        if orientation.routes is not None:
            out["orientation"]["routes"] = list(orientation.routes)
    return out


def _mixture_to_dict(mixture: GaussianMixture) -> dict[str, Any]:
    """Weights (none for one component: its weight is 1), means, and each covariance's free entries:
    the lower triangle of each of its blocks (``gmm.covariance_blocks``; one block: the full matrix)."""
    out: dict[str, Any] = {"n_components": mixture.n_components}
    if mixture.n_components > 1:
        out["weights"] = _floats(mixture.weights)
    out["means"] = [_floats(mean) for mean in mixture.means]
    blocks = mixture_blocks(mixture)
    out["covariances"] = [_floats(np.concatenate([_lower(cov, block) for block in structure]))
                          for cov, structure in zip(mixture.covariances, blocks, strict=True)]
    if any(len(structure) > 1 for structure in blocks):
        out["blocks"] = [[list(block) for block in structure] for structure in blocks]
    return out


@cache
def _block_lower(block: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (in the full matrix) of a block's lower triangle, row-major: the stored order."""
    rows, cols = np.tril_indices(len(block))
    index = np.asarray(block)
    full_rows, full_cols = index[rows], index[cols]
    full_rows.setflags(write=False)  # cached: shared by every caller
    full_cols.setflags(write=False)
    return full_rows, full_cols


def _lower(covariance: np.ndarray, block: tuple[int, ...]) -> np.ndarray:
    return covariance[_block_lower(tuple(block))]


def _definite(covariance: np.ndarray) -> bool:
    try:
        return bool(np.all(np.linalg.eigvalsh(covariance) > 0))
    except np.linalg.LinAlgError:
        return False


def _floats(values: Any) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]


def payload_digest(payload: Mapping[str, Any]) -> str:
    """SHA-256 of the numeric payload in a canonical form (sorted keys, shortest float repr)."""
    canonical = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return "sha256:" + hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def dumps_model(model: BehaviourModel) -> str:
    """The model file's text: objects indented, lists of numbers on one line (compact and diffable)."""
    return _format(model_to_dict(model), 0) + "\n"


def _format(value: Any, depth: int) -> str:
    pad, inner = "  " * depth, "  " * (depth + 1)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(key)}: {_format(item, depth + 1)}" for key, item in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, list) and value and any(isinstance(item, (dict, list)) for item in value):
        if all(isinstance(item, list) and not any(isinstance(x, (dict, list)) for x in item) for item in value):
            return "[" + ", ".join(_format(item, depth + 1) for item in value) + "]"
        return "[\n" + ",\n".join(inner + _format(item, depth + 1) for item in value) + "\n" + pad + "]"
    return json.dumps(value, allow_nan=False)


def save_model(path: str | os.PathLike[str], model: BehaviourModel) -> None:
    """Write the model file atomically, after checking that ripcli can read it back.

    A model that load_model would refuse (no segments, a number over the limits) is a DataError
    and nothing is written: characterise never leaves a file that reproduce cannot use.
    """
    write_text_atomic(path, checked_model_text(model, path))


def checked_model_text(model: BehaviourModel, path: str | os.PathLike[str] = "-") -> str:
    """The model file's text, once it is known to load back (DataError naming ``path`` if not)."""
    text = dumps_model(model)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RipcliWarning)
            model_from_text(text, source=str(path))
    except ModelFileError as exc:
        problem = str(exc).removeprefix(f"{path}: ")
        raise DataError(f"{path}: not written - the model would not load back ({problem})") from exc
    return text


# ---------------------------------------------------------------------------------------------- load

class NotAModelError(ModelFileError):
    """A JSON document that does not claim to be a ripcli model (no ``"format": FORMAT``): a results
    file or a manifest, which a models directory may hold beside its models (``recognise -m DIR``
    skips it with a warning); a document that claims to be a model and fails is a ModelFileError."""


def load_model(path: str | os.PathLike[str], *, verify: bool = True,
               require_digest: bool = False) -> BehaviourModel:
    """Read and validate a model file; ModelFileError (naming the file) on any problem.

    The size limit is checked before reading, and at most MAX_FILE_BYTES + 1 bytes are ever read,
    so a sparse 1 GB file or a device that never ends costs nothing.
    """
    path = Path(path)
    with read_errors(path, ModelFileError, what="model file", expected="a model file", end="."):
        data = read_bounded(path, MAX_FILE_BYTES)
    if data is None:
        raise ModelFileError(f"{path}: {_size(path, MAX_FILE_BYTES)} is over the model file limit of "
                             f"{MAX_FILE_BYTES} bytes; not a ripcli model.")
    try:
        # a BOM (Windows editors write one) is dropped; the digest is over the parsed numbers, not the bytes
        text = strict_json.decode_text(data)
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"{path}: not UTF-8 text; not a ripcli model.") from exc
    return model_from_text(text, source=str(path), verify=verify, require_digest=require_digest)


def model_from_text(text: str, *, source: str = "<model>", verify: bool = True,
                    require_digest: bool = False) -> BehaviourModel:
    """Parse and validate a model document."""
    try:
        document = strict_json.loads(text, duplicate=strict_json.duplicate_key, constant=_not_allowed)
    except RecursionError as exc:
        raise ModelFileError(f"{source}: JSON nested too deeply; not a ripcli model.") from exc
    except (json.JSONDecodeError, ValueError) as exc:  # also NaN, Infinity and a key given twice
        raise ModelFileError(f"{source}: not valid JSON ({first_line(exc)}).") from exc
    return model_from_dict(document, source=source, verify=verify, require_digest=require_digest)


def _size(path: Path, limit: int) -> str:
    """'N bytes' from stat, or 'more than LIMIT bytes' for a file that grows or a device."""
    size = path.stat().st_size
    return f"{size} bytes" if size > limit else f"more than {limit} bytes"


def _not_allowed(name: str) -> ValueError:
    return ValueError(f"{name} is not allowed in a model file")


def model_from_dict(document: Any, *, source: str = "<model>", verify: bool = True,
                    require_digest: bool = False) -> BehaviourModel:
    """Validate a parsed document and build the model.

    verify checks the digest when there is one; require_digest also refuses a file without one
    (``inspect --verify``).
    """
    reader = _Reader(source)
    return reader.model(document, verify=verify, require_digest=require_digest)


class _Reader:
    """Validation with messages that say where: ``m.json: segments[1].mixture.weights: ...``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, problem: str) -> ModelFileError:
        return ModelFileError(f"{self.source}: {where}: {problem}")

    # -- primitives
    def obj(self, value: Any, where: str, keys: set[str], required: set[str]) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected an object, got {type(value).__name__}.")
        missing = sorted(required - value.keys())
        if missing:
            raise self.fail(where, f"missing {', '.join(missing)}.")
        unknown = sorted(value.keys() - keys)
        if unknown:
            shown = ", ".join(key if key.isprintable() and len(key) <= 40 else _shown(key)
                              for key in unknown[:5]) + (", ..." if len(unknown) > 5 else "")
            warnings.warn(f"{self.source}: {where}: ignoring unknown field(s) {shown}.",
                          RipcliWarning, stacklevel=4)
        return value

    def number(self, value: Any, where: str, *, positive: bool = False, nonnegative: bool = False,
               limit: float = MAX_MAGNITUDE) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"expected a number, got {type(value).__name__}.")
        try:
            number = float(value)
        except OverflowError:  # an integer literal with hundreds of digits
            number = math.inf
        if not math.isfinite(number):
            raise self.fail(where, f"non-finite number {_shown(value)}.")
        if abs(number) > limit:
            raise self.fail(where, f"{number:.6g} is beyond the limit of +-{limit:g}.")
        if positive and number <= 0:
            raise self.fail(where, f"must be positive, got {number}.")
        if nonnegative and number < 0:
            raise self.fail(where, f"must be non-negative, got {number}.")
        return number

    def integer(self, value: Any, where: str, low: int, high: int) -> int:
        if isinstance(value, float) and value.is_integer():  # JSON (and its schema) make 3.0 == 3
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"expected an integer, got {type(value).__name__}.")
        if not low <= value <= high:
            raise self.fail(where, f"must be within {low}..{high}, got {_shown(value)}.")
        return value

    def vector(self, value: Any, where: str, length: int, *, limit: float = MAX_MAGNITUDE) -> np.ndarray:
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list of {length} numbers, got {type(value).__name__}.")
        if len(value) != length:
            raise self.fail(where, f"expected {length} numbers, got {len(value)}.")
        return np.array([self.number(v, f"{where}[{i}]", limit=limit) for i, v in enumerate(value)],
                        dtype=np.float64)

    def listing(self, value: Any, where: str, limit: int, *, nonempty: bool = False) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list, got {type(value).__name__}.")
        if len(value) > limit:
            raise self.fail(where, f"{len(value)} entries is over the limit of {limit}.")
        if nonempty and not value:
            raise self.fail(where, "must not be empty.")
        return value

    def name(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value or len(value) > MAX_NAME:
            raise self.fail(where, f"expected a non-empty name of at most {MAX_NAME} characters.")
        if any(unicodedata.category(c) in ("Cc", "Cf", "Cs") for c in value):  # escapes, bidi, surrogates
            raise self.fail(where, f"name {_shown(value)} has control characters, format characters (such as "
                                   f"bidi overrides) or lone surrogates.")
        return value

    # -- the document
    def model(self, document: Any, *, verify: bool, require_digest: bool = False) -> BehaviourModel:
        if not isinstance(document, dict) or document.get("format") != FORMAT:
            raise NotAModelError(f"{self.source}: not a ripcli model (expected \"format\": \"{FORMAT}\").")
        self.version(document.get("version"))
        doc = self.obj(document, "model", _TOP_KEYS,
                       {"format", "version", "name", "n_dims", "fiducials", "rips", "segments"})
        n_dims = self.integer(doc["n_dims"], "n_dims", 2, 3)
        units = doc.get("units", "m")
        if units != "m":
            raise self.fail("units", f"only metres (\"m\") are supported, got {units!r}.")
        fiducials = tuple(self.name(v, f"fiducials[{i}]") for i, v in
                          enumerate(self.listing(doc["fiducials"], "fiducials", MAX_RIPS * 2)))
        rips = tuple(self.rip(v, f"rips[{i}]", n_dims, set(fiducials))
                     for i, v in enumerate(self.listing(doc["rips"], "rips", MAX_RIPS)))
        segments = tuple(self.segment(v, f"segments[{i}]", n_dims, len(rips), set(fiducials))
                         for i, v in enumerate(self.listing(doc["segments"], "segments", MAX_RIPS + 1,
                                                            nonempty=True)))
        calibration = self.calibration(doc["calibration"]) if doc.get("calibration") is not None else None
        provenance = doc.get("provenance", {})
        if not isinstance(provenance, dict):
            raise self.fail("provenance", "expected an object.")
        statistics = _read_statistics(self, doc["statistics"], n_dims) if doc.get("statistics") is not None else None
        try:
            model = BehaviourModel(name=self.name(doc["name"], "name"), n_dims=n_dims, fiducials=fiducials,
                                   rips=rips, segments=segments, calibration=calibration,
                                   provenance=provenance, units=units, statistics=statistics)
        except ValueError as exc:
            raise self.fail("model", str(exc)) from exc
        if verify:
            self.digest(doc, model, required=require_digest)
        return model

    def version(self, value: Any) -> None:
        match = _VERSION.fullmatch(value) if isinstance(value, str) else None
        if match is None:
            raise ModelFileError(f"{self.source}: version must be \"MAJOR.MINOR\", got {_shown(value)}.")
        major, minor = int(match[1]), int(match[2])
        if major > VERSION[0]:
            raise ModelFileError(f"{self.source}: model format version {value} is newer than this ripcli "
                                 f"reads ({VERSION[0]}.{VERSION[1]}); upgrade ripcli.")
        if major < 1:
            raise ModelFileError(f"{self.source}: model format version {value} is not supported.")
        if minor > VERSION[1]:
            warnings.warn(f"{self.source}: model format {value} is newer than {VERSION[0]}.{VERSION[1]}; "
                          "fields this ripcli does not know are ignored.", RipcliWarning, stacklevel=4)

    def rip(self, value: Any, where: str, n_dims: int, fiducials: set[str]) -> ModelRip:
        rip = self.obj(value, where, _RIP_KEYS, {"kind", "fiducials", "offset", "spread", "normalised_time"})
        kind = rip["kind"]
        if kind not in (DISPLACEMENT, PAIR):
            raise self.fail(f"{where}.kind", f"expected {DISPLACEMENT!r} or {PAIR!r}, got {kind!r}.")
        names = tuple(self.name(v, f"{where}.fiducials[{i}]")
                      for i, v in enumerate(self.listing(rip["fiducials"], f"{where}.fiducials", 2)))
        unknown = sorted(set(names) - fiducials)
        if unknown:
            raise self.fail(f"{where}.fiducials", f"{', '.join(unknown)} not among the model's fiducials.")
        k_value = rip.get("K")
        frame = rip.get("frame", WORLD)  # absent in 1.0 files: the paper's world frame
        if frame not in (WORLD, OBJECT) or (frame == OBJECT and kind != DISPLACEMENT):
            raise self.fail(f"{where}.frame", f"expected {WORLD!r} or, for a displacement, {OBJECT!r}; "
                                              f"got {_shown(frame)}.")
        fields = dict(
            offset=self.vector(rip["offset"], f"{where}.offset", n_dims),
            K=None if k_value is None else self.number(k_value, f"{where}.K"),
            spread=self.number(rip["spread"], f"{where}.spread", nonnegative=True),
            normalised_time=self.number(rip["normalised_time"], f"{where}.normalised_time"),
            time_spread=self.number(rip.get("time_spread", 0.0), f"{where}.time_spread", nonnegative=True),
            speed=None if rip.get("speed") is None else self.number(rip["speed"], f"{where}.speed",
                                                                     nonnegative=True),
        )
        if rip.get("roll_reference") is not None:
            if kind != PAIR or n_dims != 3:
                raise self.fail(f"{where}.roll_reference", "only a 3-D pair RIP has a roll reference.")
            reference = self.vector(rip["roll_reference"], f"{where}.roll_reference", 3)
            if not is_unit_vector(reference):
                raise self.fail(f"{where}.roll_reference", f"must be a unit vector, got length "
                                                           f"{float(np.linalg.norm(reference)):.6g}.")
            fields["reference"] = reference
        fields.update(self.rip_orientation(rip, where, names))
        if rip.get("found_by") is not None:
            if rip["found_by"] != "orientation":
                raise self.fail(f"{where}.found_by",
                                f"expected \"orientation\" or absent, got {_shown(rip['found_by'])}.")
            fields["by_orientation"] = True
        try:
            return ModelRip(kind=kind, fiducials=names, frame=frame, **fields)
        except ValueError as exc:
            raise self.fail(where, str(exc)) from exc

    def rip_orientation(self, rip: dict[str, Any], where: str, names: tuple[str, ...]) -> dict[str, Any]:
        """rips[].orientation_spread (degrees), .orientation (unit quaternion) and .orientation_frame (1.6)."""
        fields: dict[str, Any] = {}
        if rip.get("orientation_spread") is not None:
            fields["orientation_spread"] = self.number(rip["orientation_spread"], f"{where}.orientation_spread",
                                                       nonnegative=True, limit=180.0)
        if rip.get("orientation") is not None:
            if "orientation_spread" not in fields:
                raise self.fail(f"{where}.orientation", "needs orientation_spread beside it.")
            fields["orientation"] = self.unit_quaternion(rip["orientation"], f"{where}.orientation")
            frame = rip.get("orientation_frame")
            if frame is not None and frame not in names:
                raise self.fail(f"{where}.orientation_frame", f"must be null or one of the RIP's fiducials "
                                                              f"{list(names)}, got {_shown(frame)}.")
            fields["orientation_frame"] = frame
        return fields

    def unit_quaternion(self, value: Any, where: str) -> np.ndarray:
        q = self.vector(value, where, 4, limit=1.0 + 1e-6)
        if not math.isclose(float(np.linalg.norm(q)), 1.0, abs_tol=1e-9):
            raise self.fail(where, f"must be a unit quaternion (x, y, z, w), got length "
                                   f"{float(np.linalg.norm(q)):.6g}.")
        return q

    def segment_orientation(self, value: Any, where: str, fiducials: set[str]) -> SegmentOrientation | None:
        """segments[].orientation (1.6): the base rotation, the frame (a fiducial or null), the mixture over
        (t, r1, r2, r3) and (with routes) each component's route. Absent: None."""
        if value is None:
            return None
        orientation = self.obj(value, where, {"base", "frame", "mixture", "routes"}, {"base", "mixture"})
        frame = orientation.get("frame")
        if frame is not None and frame not in fiducials:
            raise self.fail(f"{where}.frame", f"must be null or one of the model's fiducials, got {_shown(frame)}.")
        mixture = self.mixture(orientation["mixture"], f"{where}.mixture", 4)
        routes = None
        if orientation.get("routes") is not None:
            listed = self.listing(orientation["routes"], f"{where}.routes", MAX_COMPONENTS, nonempty=True)
            if len(listed) != mixture.n_components:
                raise self.fail(f"{where}.routes", f"names {len(listed)} routes but the mixture has "
                                                   f"{mixture.n_components} components.")
            routes = tuple(self.integer(v, f"{where}.routes[{i}]", 0, MAX_COMPONENTS - 1) for i, v in enumerate(listed))
        base = self.unit_quaternion(orientation["base"], f"{where}.base")
        try:
            return SegmentOrientation(base=base, mixture=mixture, frame=frame, routes=routes)
        except ValueError as exc:
            raise self.fail(where, str(exc)) from exc

    def segment(self, value: Any, where: str, n_dims: int, n_rips: int, fiducials: set[str]) -> SegmentModel:
        seg = self.obj(value, where, _SEGMENT_KEYS, _SEGMENT_REQUIRED)
        anchors = []
        for key in ("start_rip", "end_rip"):
            anchors.append(None if seg[key] is None else self.integer(seg[key], f"{where}.{key}", 0, n_rips - 1))
        if seg["normalisation"] not in ("full", "translate"):
            raise self.fail(f"{where}.normalisation", f"expected 'full' or 'translate', got {seg['normalisation']!r}.")
        duration = self.obj(seg["duration"], f"{where}.duration", {"mean", "std"}, {"mean", "std"})
        reference = None
        if seg.get("roll_reference") is not None:
            if n_dims != 3 or seg["normalisation"] != "full":
                raise self.fail(f"{where}.roll_reference", "only a 3-D full segment has a roll reference.")
            reference = self.vector(seg["roll_reference"], f"{where}.roll_reference", 3)
            if not is_unit_vector(reference):
                raise self.fail(f"{where}.roll_reference", f"must be a unit vector, got length "
                                                          f"{float(np.linalg.norm(reference)):.6g}.")
        timing = None
        if seg.get("timing") is not None:
            timing = self.vector(seg["timing"], f"{where}.timing", TIMING_KNOTS - 2)
            try:
                check_timing_knots(timing)
            except ValueError as exc:
                raise self.fail(f"{where}.timing", str(exc)) from exc
        mixture = self.mixture(seg["mixture"], f"{where}.mixture", n_dims + 1)
        if seg.get("orientation") is not None and n_dims != 3:
            raise self.fail(f"{where}.orientation", "only a 3-D model has the tool's orientation.")
        return SegmentModel(
            start_rip=anchors[0], end_rip=anchors[1], kind=seg["normalisation"], timing=timing,
            duration_mean=self.duration(duration["mean"], f"{where}.duration.mean"),
            duration_std=self.number(duration["std"], f"{where}.duration.std", nonnegative=True),
            mixture=mixture, reference=reference, routes=self.routes(seg.get("routes"), f"{where}.routes", mixture),
            orientation=self.segment_orientation(seg.get("orientation"), f"{where}.orientation", fiducials),
        )

    def routes(self, value: Any, where: str, mixture: GaussianMixture) -> tuple[int, ...] | None:
        """segments[].routes (1.5): one route number per component, 0, 1, ... without gaps; absent: None."""
        if value is None:
            return None
        k = mixture.n_components
        listed = self.listing(value, where, MAX_COMPONENTS, nonempty=True)
        if len(listed) != k:
            raise self.fail(where, f"names {len(listed)} routes but the mixture has {k} components.")
        routes = tuple(self.integer(v, f"{where}[{i}]", 0, k - 1) for i, v in enumerate(listed))
        if set(routes) != set(range(max(routes) + 1)):
            raise self.fail(where, f"routes must be numbered 0, 1, ... without gaps, got {list(routes)}.")
        return routes

    def mixture(self, value: Any, where: str, n_features: int) -> GaussianMixture:
        mix = self.obj(value, where, _MIXTURE_KEYS, {"means", "covariances"})
        means = self.listing(mix["means"], f"{where}.means", MAX_COMPONENTS, nonempty=True)
        if "weights" in mix:
            weights = self.listing(mix["weights"], f"{where}.weights", MAX_COMPONENTS, nonempty=True)
        elif len(means) == 1:  # since 1.3: one component, weight 1
            weights = [1.0]
        else:
            raise self.fail(where, f"missing weights ({len(means)} components; only one component may omit them).")
        k = len(weights)
        covariances = self.listing(mix["covariances"], f"{where}.covariances", MAX_COMPONENTS)
        if "n_components" in mix:
            stated = self.integer(mix["n_components"], f"{where}.n_components", 1, MAX_COMPONENTS)
            if stated != k:
                raise self.fail(f"{where}.n_components", f"says {stated} but there are {k} weights.")
        if len(means) != k or len(covariances) != k:
            raise self.fail(where, f"{k} weights but {len(means)} means and {len(covariances)} covariances.")
        structures = self.blocks(mix.get("blocks"), f"{where}.blocks", k, n_features)
        full = np.zeros((k, n_features, n_features))
        for i, (entries, structure) in enumerate(zip(covariances, structures, strict=True)):
            free = self.vector(entries, f"{where}.covariances[{i}]", covariance_parameters(structure),
                               limit=MAX_COVARIANCE)
            start = 0
            for block in structure:  # each block's lower triangle, row-major
                rows, cols = _block_lower(tuple(block))
                full[i, rows, cols] = free[start:start + len(rows)]
                full[i, cols, rows] = free[start:start + len(rows)]
                start += len(rows)
        w = np.array([self.number(v, f"{where}.weights[{i}]", nonnegative=True) for i, v in enumerate(weights)])
        if abs(w.sum() - 1.0) > 1e-6:
            raise self.fail(f"{where}.weights", f"must sum to 1, got {w.sum():.6g}.")
        mu = np.array([self.vector(m, f"{where}.means[{i}]", n_features) for i, m in enumerate(means)])
        try:  # all components in one LAPACK call; the first one that is not positive definite is named
            definite = np.all(np.linalg.eigvalsh(full) > 0, axis=1)
        except np.linalg.LinAlgError:  # LAPACK did not converge: no usable covariance either
            definite = np.array([_definite(c) for c in full])
        if not definite.all():
            raise self.fail(f"{where}.covariances[{int(np.argmin(definite))}]", "not positive definite.")
        try:
            # as stored (so load(save(m)) has m's bits), unless a hand-made file is off by more than
            # the mixture's own tolerance but within the file's 1e-6: then rescaled
            weights_used = w if abs(w.sum() - 1.0) <= WEIGHT_SUM_TOLERANCE else w / w.sum()
            return GaussianMixture(weights=weights_used, means=mu, covariances=full)
        except (ValueError, np.linalg.LinAlgError) as exc:  # what the mixture checks beyond the above
            raise self.fail(where, first_line(exc)) from exc

    def blocks(self, value: Any, where: str, k: int, n_features: int) -> list[tuple[tuple[int, ...], ...]]:
        """Per component a partition of the features into blocks (absent: every covariance full)."""
        if value is None:
            return [(tuple(range(n_features)),)] * k
        structures = self.listing(value, where, MAX_COMPONENTS)
        if len(structures) != k:
            raise self.fail(where, f"{len(structures)} structures for {k} components.")
        out = []
        for i, structure in enumerate(structures):
            blocks = self.listing(structure, f"{where}[{i}]", n_features, nonempty=True)
            parsed = tuple(tuple(self.integer(f, f"{where}[{i}][{j}][{m}]", 0, n_features - 1)
                                 for m, f in enumerate(self.listing(block, f"{where}[{i}][{j}]", n_features,
                                                                     nonempty=True)))
                           for j, block in enumerate(blocks))
            if sorted(f for block in parsed for f in block) != list(range(n_features)):
                raise self.fail(f"{where}[{i}]", f"must split the features 0..{n_features - 1} into blocks, each "
                                                 f"once; got {_shown(structure)}.")
            out.append(parsed)
        return out

    def duration(self, value: Any, where: str) -> float:
        seconds = self.number(value, where, positive=True)
        if seconds < MIN_DURATION:
            raise self.fail(where, f"{seconds:.3g} s is shorter than the {MIN_DURATION:g} s a segment needs.")
        return seconds

    def calibration(self, value: Any) -> Calibration:
        cal = self.obj(value, "calibration", {"training_scores", "loo_scores", "loo_stretches"},
                       {"training_scores", "loo_scores"})
        scores = []
        for key in ("training_scores", "loo_scores", "loo_stretches"):
            if key not in cal:
                scores.append(None)
                continue
            entries = self.listing(cal[key], f"calibration.{key}", MAX_CALIBRATION, nonempty=True)
            scores.append([self.number(v, f"calibration.{key}[{i}]", limit=MAX_SCORE)
                           for i, v in enumerate(entries)])
        try:
            return Calibration(training_scores=np.array(scores[0]), loo_scores=np.array(scores[1]),
                               loo_stretches=None if scores[2] is None else np.array(scores[2]))
        except ValueError as exc:
            raise self.fail("calibration", str(exc).removeprefix("calibration ")) from exc

    def digest(self, doc: dict[str, Any], model: BehaviourModel, *, required: bool = False) -> None:
        """The stated digest against the file's payload as parsed, else against the payload the writer
        would give the model read (``_payload``): JSON tools that keep the numbers but not their types
        (jq and JavaScript write 1.0 as 1) change the first, not the second."""
        stated = doc.get("digest")
        if stated is None:
            if required:
                raise ModelFileError(f"{self.source}: no digest - nothing to verify the numbers against "
                                     f"(re-save the model with ripcli characterise).")
            warnings.warn(f"{self.source}: no digest; cannot check the file for corruption.",
                          RipcliWarning, stacklevel=4)
            return
        payload = {key: doc[key] for key in ("n_dims", "fiducials", "rips", "segments", "calibration", "statistics")
                   if key in doc}
        try:
            actual = payload_digest(payload)
        except (RecursionError, ValueError) as exc:  # unknown fields nested deeply, or lone surrogates
            raise ModelFileError(f"{self.source}: cannot compute the digest ({first_line(exc)}).") from exc
        if stated != actual and stated != payload_digest(_payload(model)):
            raise ModelFileError(f"{self.source}: digest mismatch (file says {_shown(stated)}, content gives "
                                 f"{actual[:19]}...); the file is corrupted or was edited.")


def _shown(value: Any) -> str:
    """A value for an error message: repr, cut short (a 10^5-character field stays one short line)."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


# ------------------------------------------------------------- statistics (format 1.7, issue 32)

MAX_COUNT = 1e9  # demonstrations, rows, a component's N_k


def _statistics_to_dict(stats: UpdateStatistics) -> dict[str, Any]:
    """``statistics``: counts, the RIP threshold, and per segment each component's N_k, sums and the
    lower triangle (row-major) of its scatter, in the segment's normalised frame."""
    def mixture(m: MixtureStatistics) -> dict[str, Any]:
        rows, cols = np.tril_indices(m.n_features)
        return {"counts": _floats(m.counts), "sums": [_floats(v) for v in m.sums],
                "scatters": [_floats(c[rows, cols]) for c in m.scatters]}
    def rip(r: RipStatistics) -> dict[str, Any]:
        out: dict[str, Any] = {"n": int(r.n), "length": None if r.length is None else float(r.length)}
        if r.orientation is not None:  # an oriented model's (issue 30): omitted for position-only RIPs
            rows, cols = np.tril_indices(4)
            out["orientation"] = {"frame": r.orientation.frame, "outer": _floats(r.orientation.outer[rows, cols]),
                                  "tangent_sum": _floats(r.orientation.tangent_sum),
                                  "squares": float(r.orientation.squares)}
        return out

    def segment(s: SegmentStatistics) -> dict[str, Any]:
        out = {"n": int(s.n), "floor": _floats(s.floor), "log_likelihood_min": float(s.log_likelihood_min),
               "mixture": mixture(s.mixture)}
        if s.orientation is not None:
            out["orientation"] = {"floor": _floats(s.orientation.floor), "mixture": mixture(s.orientation.mixture)}
        return out
    return {"n_demonstrations": int(stats.n_demonstrations),
            "rip_variance_threshold": float(stats.rip_variance_threshold),
            "samples_per_segment": int(stats.samples_per_segment),
            "rips": [rip(r) for r in stats.rips],
            "segments": [segment(s) for s in stats.segments]}


def _read_mixture_statistics(reader: _Reader, value: Any, where: str, d: int) -> MixtureStatistics:
    rows, cols = np.tril_indices(d)
    mix = reader.obj(value, where, {"counts", "sums", "scatters"}, {"counts", "sums", "scatters"})
    counts = reader.listing(mix["counts"], f"{where}.counts", MAX_COMPONENTS, nonempty=True)
    k = len(counts)
    counts = np.array([reader.number(v, f"{where}.counts[{j}]", nonnegative=True, limit=MAX_COUNT)
                       for j, v in enumerate(counts)])
    sums = [reader.vector(v, f"{where}.sums[{j}]", d, limit=MAX_COVARIANCE)
            for j, v in enumerate(reader.listing(mix["sums"], f"{where}.sums", MAX_COMPONENTS))]
    lowers = [reader.vector(v, f"{where}.scatters[{j}]", len(rows), limit=MAX_COVARIANCE)
              for j, v in enumerate(reader.listing(mix["scatters"], f"{where}.scatters", MAX_COMPONENTS))]
    if len(sums) != k or len(lowers) != k:
        raise reader.fail(where, f"expected {k} sums and scatters (one per count), got {len(sums)} and {len(lowers)}.")
    scatters = np.zeros((k, d, d))
    for j, lower in enumerate(lowers):
        scatters[j][rows, cols] = lower
        scatters[j][cols, rows] = lower
    return MixtureStatistics(counts, np.array(sums), scatters)


def _read_floor(reader: _Reader, value: Any, where: str, d: int) -> np.ndarray:
    floor = reader.vector(value, where, d, limit=MAX_COVARIANCE)
    if np.any(floor <= 0):
        raise reader.fail(where, "every variance floor must be positive.")
    return floor


def _read_rip_orientation(reader: _Reader, value: Any, where: str) -> RipOrientationStatistics:
    entry = reader.obj(value, where, {"frame", "outer", "tangent_sum", "squares"},
                       {"frame", "outer", "tangent_sum", "squares"})
    frame = entry["frame"]
    if frame is not None and not isinstance(frame, str):
        raise reader.fail(f"{where}.frame", "must be a fiducial's name or null.")
    rows, cols = np.tril_indices(4)
    lower = reader.vector(entry["outer"], f"{where}.outer", 10, limit=MAX_COUNT)
    outer = np.zeros((4, 4))
    outer[rows, cols] = lower
    outer[cols, rows] = lower
    return RipOrientationStatistics(frame=frame, outer=outer,
                                    tangent_sum=reader.vector(entry["tangent_sum"], f"{where}.tangent_sum", 3,
                                                              limit=MAX_COUNT),
                                    squares=reader.number(entry["squares"], f"{where}.squares", nonnegative=True,
                                                          limit=MAX_COUNT))


def _read_statistics(reader: _Reader, value: Any, n_dims: int) -> UpdateStatistics:
    doc = reader.obj(value, "statistics", {"n_demonstrations", "rip_variance_threshold", "samples_per_segment",
                                           "rips", "segments"},
                     {"n_demonstrations", "rip_variance_threshold", "samples_per_segment", "rips", "segments"})
    d = n_dims + 1
    rips = []
    for i, item in enumerate(reader.listing(doc["rips"], "statistics.rips", MAX_RIPS)):
        where = f"statistics.rips[{i}]"
        entry = reader.obj(item, where, {"n", "length", "orientation"}, {"n"})
        length = entry.get("length")
        turned = entry.get("orientation")
        rips.append(RipStatistics(n=reader.integer(entry["n"], f"{where}.n", 1, int(MAX_COUNT)),
                                  length=None if length is None else reader.number(length, f"{where}.length",
                                                                                   positive=True),
                                  orientation=None if turned is None else _read_rip_orientation(
                                      reader, turned, f"{where}.orientation")))
    segments = []
    for i, item in enumerate(reader.listing(doc["segments"], "statistics.segments", MAX_RIPS + 1)):
        where = f"statistics.segments[{i}]"
        entry = reader.obj(item, where, {"n", "floor", "log_likelihood_min", "mixture", "orientation"},
                           {"n", "floor", "log_likelihood_min", "mixture"})
        turned = entry.get("orientation")
        orientation = None
        if turned is not None:
            block = reader.obj(turned, f"{where}.orientation", {"floor", "mixture"}, {"floor", "mixture"})
            orientation = OrientationStatistics(
                floor=_read_floor(reader, block["floor"], f"{where}.orientation.floor", 4),
                mixture=_read_mixture_statistics(reader, block["mixture"], f"{where}.orientation.mixture", 4))
        segments.append(SegmentStatistics(
            n=reader.integer(entry["n"], f"{where}.n", 1, int(MAX_COUNT)),
            floor=_read_floor(reader, entry["floor"], f"{where}.floor", d),
            log_likelihood_min=reader.number(entry["log_likelihood_min"], f"{where}.log_likelihood_min",
                                             limit=MAX_SCORE),
            mixture=_read_mixture_statistics(reader, entry["mixture"], f"{where}.mixture", d),
            orientation=orientation))
    return UpdateStatistics(
        n_demonstrations=reader.integer(doc["n_demonstrations"], "statistics.n_demonstrations", 2, int(MAX_COUNT)),
        rip_variance_threshold=reader.number(doc["rip_variance_threshold"], "statistics.rip_variance_threshold",
                                             positive=True, limit=MAX_COVARIANCE),
        samples_per_segment=reader.integer(doc["samples_per_segment"], "statistics.samples_per_segment", 2, 100_000),
        rips=tuple(rips), segments=tuple(segments))
