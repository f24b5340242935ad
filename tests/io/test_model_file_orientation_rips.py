"""Model format 1.8: rips[].found_by, a RIP found by the tool's orientation (issue 30, goal 2)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ripcli.io.model_file import (
    ModelFileError,
    dumps_model,
    load_model,
    model_from_dict,
    model_to_dict,
    written_version,
)

BRUSH = Path(__file__).resolve().parents[2] / "fixtures" / "models" / "brush-1.8.json"


def test_the_brush_file_reads_its_orientation_rip_and_writes_it_back_byte_identical():
    model = load_model(BRUSH, verify=True, require_digest=True)
    flagged = [rip for rip in model.rips if rip.by_orientation]
    assert len(flagged) == 1 and flagged[0].orientation_frame == "canvas" and flagged[0].frame == "object"
    assert flagged[0].label == "canvas [tool orientation]"
    assert written_version(model) == (1, 8)
    assert dumps_model(model) == BRUSH.read_text()


def test_without_the_flag_it_is_a_1_6_model():
    from dataclasses import replace

    model = load_model(BRUSH)
    plain = replace(model, rips=tuple(replace(rip, by_orientation=False) for rip in model.rips))
    assert written_version(plain) == (1, 6)
    assert "found_by" not in dumps_model(plain)


@pytest.mark.parametrize(("value", "message"), [
    ("position", r"rips\[1\]\.found_by: expected \"orientation\" or absent, got 'position'"),
    (True, r"rips\[1\]\.found_by: expected \"orientation\" or absent"),
])
def test_a_bad_found_by_is_refused_naming_the_field(value, message):
    document = model_to_dict(load_model(BRUSH))
    r = next(i for i, rip in enumerate(document["rips"]) if rip.get("found_by"))
    assert r == 1
    document["rips"][r]["found_by"] = value
    with pytest.raises(ModelFileError, match=message):
        model_from_dict(json.loads(json.dumps(document)), verify=False)


def test_found_by_on_a_rip_without_an_orientation_is_refused():
    document = model_to_dict(load_model(BRUSH))
    document["rips"][0]["found_by"] = "orientation"  # the start: no mean orientation (loose)
    with pytest.raises(ModelFileError, match=r"rips\[0\].*found by the tool's orientation needs"):
        model_from_dict(document, verify=False)
