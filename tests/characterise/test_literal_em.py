"""``--em literal``: the split/merge EM of section 2.1.4 as written, selectable beside the default."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ripcli import characterise as pipeline
from ripcli import gmm
from ripcli.cli import cli
from ripcli.errors import ConvergenceWarning
from ripcli.simulate import scenarios

LOGS = sorted(str(p) for p in (Path(__file__).parents[2] / "fixtures" / "line-drawing").glob("demo-*.mcap"))


@pytest.fixture(scope="module")
def literal() -> pipeline.Characterisation:
    demos = [scenarios.synthesise(rng=np.random.default_rng([5, k]), rate=100.0) for k in range(3)]
    config = pipeline.CharacteriseConfig(em="literal", iterations=12, em_iterations=200, calibrate=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return pipeline.characterise(demos, config, rng=np.random.default_rng(0))


def test_every_iteration_runs_and_the_last_mixture_is_kept(literal) -> None:
    assert literal.fits
    for fit, segment in zip(literal.fits, literal.model.segments, strict=True):
        # steps 7-8: the iteration limit alone stops the loop (unless no merge or split is possible)
        assert len(fit.history) == 12 or fit.stop_reason == "no move", (len(fit.history), fit.stop_reason)
        assert fit.best_iteration == len(fit.history)  # the last, not the best criterion's
        assert fit.n_components == fit.history[-1].n_components == segment.mixture.n_components
        assert "revert" not in " ".join(fit.moves)  # the paper continues from the last mixture


def test_the_papers_elimination_and_floor_hold(literal) -> None:
    for segment in literal.model.segments:
        mixture = segment.mixture
        rows = 3 * pipeline.CharacteriseConfig().samples_per_segment  # S: every resampled row counts
        assert np.all(mixture.weights >= gmm.parameters_per_component(mixture.n_features) / rows)  # step 4
        assert np.all(np.linalg.eigvalsh(mixture.covariances) > 0)  # step 3: kept positive definite


def test_literal_differs_from_the_default_and_is_named_in_the_provenance(literal) -> None:
    assert literal.model.provenance["parameters"]["em"] == "literal"
    assert "em" not in pipeline.CharacteriseConfig().as_dict()  # default models keep their bytes
    with pytest.raises(ValueError, match="em must be one of default, literal"):
        pipeline.CharacteriseConfig(em="paper")


def test_the_cli_selects_it(tmp_path: Path) -> None:
    out = tmp_path / "m.json"
    result = CliRunner().invoke(cli, ["-q", "characterise", *LOGS, "-o", str(out), "--em", "literal",
                                      "--iterations", "6", "--em-iterations", "100"])
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["provenance"]["parameters"]["em"] == "literal"
    bad = CliRunner().invoke(cli, ["characterise", *LOGS, "-o", str(tmp_path / "x.json"), "--em", "paper"])
    assert bad.exit_code == 2 and "'paper' is not one of 'default', 'literal'" in bad.output
