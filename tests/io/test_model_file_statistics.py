"""Model format 1.7's statistics (characterise --updatable): read as docs/model-format.md lays them out,
written back unchanged, refused when they do not fit the model, covered by the digest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ripcli.errors import ModelFileError
from ripcli.io.model_file import dumps_model, load_model, model_from_dict, written_version

FIXTURE = Path(__file__).resolve().parents[2] / "fixtures" / "models" / "line-drawing-1.7.json"


def test_the_1_7_file_reads_as_the_format_describes_and_round_trips() -> None:
    document = json.loads(FIXTURE.read_text())
    model = load_model(FIXTURE, require_digest=True)
    stats = model.statistics
    assert stats is not None and written_version(model) == (1, 7)
    assert stats.n_demonstrations == document["statistics"]["n_demonstrations"] == 3
    for seg, stored in zip(stats.segments, document["statistics"]["segments"], strict=True):
        d = seg.mixture.n_features
        np.testing.assert_array_equal(seg.mixture.counts, stored["mixture"]["counts"])
        for scatter, lower in zip(seg.mixture.scatters, stored["mixture"]["scatters"], strict=True):
            expected = np.zeros((d, d))
            values = iter(lower)
            for i in range(d):  # the lower triangle, row by row
                for j in range(i + 1):
                    expected[i, j] = expected[j, i] = next(values)
            np.testing.assert_array_equal(scatter, expected)
    assert dumps_model(model) == FIXTURE.read_text()  # today's writer gives the file's bytes back


def test_statistics_that_do_not_fit_the_model_are_refused() -> None:
    document = json.loads(FIXTURE.read_text())
    document["statistics"]["segments"].pop()
    with pytest.raises(ModelFileError, match="statistics for"):
        model_from_dict(document, source="m.json", verify=False)
    document = json.loads(FIXTURE.read_text())
    document["statistics"]["segments"][0]["mixture"]["counts"] = [-1.0]
    with pytest.raises(ModelFileError, match=r"m.json: statistics.segments\[0\].mixture.counts\[0\]"):
        model_from_dict(document, source="m.json", verify=False)


def test_an_edited_statistic_breaks_the_digest(tmp_path: Path) -> None:
    document = json.loads(FIXTURE.read_text())
    document["statistics"]["segments"][0]["mixture"]["sums"][0][0] += 1.0
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="digest mismatch"):
        load_model(path)
