"""Issue 15: mixtures that count their evidence, a physical floor, one degeneracy rule, honest calibration."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from ripcli import characterise as pipeline
from ripcli import gmm
from ripcli import recognise as recognition
from ripcli.characterise import calibration, segmentation
from ripcli.characterise.segmentation import resample_piece
from ripcli.core import normalisation
from ripcli.core.normalisation import FULL, MIN_SEGMENT_LENGTH, TRANSLATE
from ripcli.errors import DataError, RipcliWarning
from ripcli.io import mcap as mcap_io
from ripcli.model import SegmentModel
from ripcli.simulate import scenarios
from tests.support.loops import LOOP, TAU, TIMES, loop_demo, loop_paths
from tests.support.seed import SEED

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures" / "line-drawing"


@pytest.fixture(scope="module")
def characterised() -> tuple[pipeline.Characterisation, list]:
    """The issue's measurement set: fixtures/line-drawing (seed 0), characterised with seed 0."""
    demos = [mcap_io.read_demonstration(path) for path in sorted(FIXTURES.glob("*.mcap"))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.characterise(demos, pipeline.CharacteriseConfig(calibrate=False),
                                       rng=np.random.default_rng(0))
    return result, demos


def test_components_are_no_thinner_than_the_physical_floor(characterised) -> None:
    result, _ = characterised
    config = pipeline.CharacteriseConfig()
    for segment, fit in zip(result.segments, result.fits, strict=True):
        floor = pipeline.physical_floor(segment, config)
        for covariance in fit.mixture.covariances:  # Sigma >= diag(floor): no direction thinner
            assert np.linalg.eigvalsh(covariance - np.diag(floor)).min() >= -1e-12 * covariance.max()
        # in metres: the thinnest spatial direction is at least the position floor (0.5 mm >= 20 um)
        length = np.mean([p.normalisation.length for p in segment.pieces]) if segment.kind == FULL else 1.0
        scale = np.ones(fit.mixture.n_features - 1)
        scale[0] = length
        for covariance in fit.mixture.covariances:
            spatial = covariance[1:, 1:] * np.outer(scale, scale)
            assert np.sqrt(np.linalg.eigvalsh(spatial).min()) >= config.position_floor * (1 - 1e-9)


def test_no_component_is_one_demonstration_s(characterised) -> None:
    # on ripcli 0.5 40 of 55 components took >= 90 % of their responsibility from one demonstration
    result, _ = characterised
    dominated = total = 0
    for segment, fit in zip(result.segments, result.fits, strict=True):
        resp = np.array([gmm.responsibilities(resample_piece(p, 100), fit.mixture).sum(axis=0)
                         for p in segment.pieces])
        dominated += int(np.sum(resp.max(axis=0) / resp.sum(axis=0) >= 0.9))
        total += fit.mixture.n_components
    assert dominated <= total // 4, (dominated, total)


def test_held_out_demonstrations_are_likely(characterised) -> None:
    # leave one piece out: on ripcli 0.5 the median was -36 nats/sample here (the mixtures memorised)
    result, _ = characterised
    config = pipeline.CharacteriseConfig(calibrate=False)
    values = []
    for i, segment in enumerate(result.segments):
        for k in range(len(segment.pieces)):
            train = normalisation.Segment(segment.start_rip, segment.end_rip, segment.kind,
                                         segment.pieces[:k] + segment.pieces[k + 1:], segment.reference)
            mixture = pipeline.fit_segment(train, config, np.random.default_rng(k), i).mixture
            values.append(float(gmm.log_density(resample_piece(segment.pieces[k], 100), mixture).mean()))
    assert np.median(values) > 0.0, values


def test_evidence_counts_observations_not_interpolated_rows(characterised) -> None:
    result, _ = characterised
    config = pipeline.CharacteriseConfig()
    for segment in result.segments:
        n = pipeline.independent_observations(segment, config)
        rows = len(segment.pieces) * config.samples_per_segment
        expected = sum(min(len(p.times), 1 + p.duration / config.observation_interval) for p in segment.pieces)
        assert n == pytest.approx(expected) and n < rows
    literal = pipeline.CharacteriseConfig(observation_interval=None)
    assert pipeline.independent_observations(result.segments[0], literal) == 3 * literal.samples_per_segment


def test_fewer_observations_charge_more_per_component() -> None:
    # two touching blobs: 600 rows as 600 observations justify two components, as 12 they do not
    rng = np.random.default_rng(3)
    X = np.vstack([rng.normal([0, 0], 1.0, (300, 2)), rng.normal([3.2, 0], 1.0, (300, 2))])
    many = gmm.fit_mixture(X, rng=np.random.default_rng(1), min_eigenvalue=1e-3)
    few = gmm.fit_mixture(X, rng=np.random.default_rng(1), min_eigenvalue=1e-3, n_effective=12)
    assert many.n_components == 2 and few.n_components == 1


def test_a_vector_floor_is_the_scalar_floor_in_scaled_coordinates(rng: np.random.Generator) -> None:
    A = rng.normal(size=(5, 3, 3))
    covs = A @ A.transpose(0, 2, 1) * 1e-3
    floor = np.array([4e-2, 1e-4, 9e-6])
    root = np.sqrt(floor)
    expected = gmm.floor_eigenvalues(covs / np.outer(root, root), 1.0) * np.outer(root, root)
    np.testing.assert_allclose(gmm.floor_eigenvalues(covs, floor), expected, rtol=1e-10, atol=1e-18)
    above = covs + np.diag(floor) * 2
    assert np.array_equal(gmm.floor_eigenvalues(above, floor), above)  # untouched, bit for bit


def test_characterise_and_recognise_share_the_degeneracy_rule() -> None:
    # a 3 mm piece of a FULL segment: too short to rotate by characterise's 5 mm rule, so recognition
    # translates it too (it used 1e-9 m and rotated and scaled it by 1/3 mm)
    segment = SegmentModel(0, 1, FULL, 1.0, 0.1, gmm.GaussianMixture(np.ones(1), np.zeros((1, 4)),
                                                                     np.eye(4)[None]))
    start, end = np.zeros(3), np.array([0.003, 0.0, 0.0])
    assert 0.003 < MIN_SEGMENT_LENGTH
    mine = recognition.log_piece_normalisation(segment, start, end)
    theirs = normalisation.piece_normalisation(FULL, start, end, None)
    assert mine.kind == theirs.kind == TRANSLATE
    long = recognition.log_piece_normalisation(segment, start, np.array([0.006, 0.0, 0.0]))
    assert long.kind == FULL and long.length == pytest.approx(0.006)


def test_a_segment_that_cannot_be_refitted_warns_in_calibration(monkeypatch) -> None:
    rng = np.random.default_rng([SEED, 16])
    demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(3)]
    real_fit = pipeline.fit_segment
    calls = {"n": 0}

    def fit_or_fail(segment, config, rng, index=0, kept=()):
        if len(segment.pieces) < 3 and index == 1:
            calls["n"] += 1
            raise DataError(f"segment {index} is too short to fit.")
        return real_fit(segment, config, rng, index, kept)

    monkeypatch.setattr(calibration, "fit_segment", fit_or_fail)  # the refits' own reference
    with pytest.warns(RipcliWarning, match="segment 1 is too short to fit. Without one demonstration it cannot"):
        # the full refits call fit_segment (the default warm refits start EM from the full fit instead)
        pipeline.characterise(demos, pipeline.CharacteriseConfig(iterations=5, loo_refit="full"),
                              rng=np.random.default_rng(1))
    assert calls["n"] == 3


def test_max_doubles_is_honoured_down_to_one_component_per_segment(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from ripcli.cli import cli
    from ripcli.io.model_file import load_model

    logs = sorted(str(p) for p in FIXTURES.glob("*.mcap"))
    free = CliRunner().invoke(cli, ["characterise", *logs, "-o", str(tmp_path / "free.json"), "--seed", "0"])
    assert free.exit_code == 0, free.output
    unbudgeted = load_model(tmp_path / "free.json")
    refused = CliRunner().invoke(cli, ["characterise", *logs, "-o", str(tmp_path / "no.json"), "--seed", "0",
                                       "--max-doubles", "1"])
    assert refused.exit_code != 0 and "Traceback" not in refused.output
    least = int(re.search(r"is below the (\d+) doubles this model needs at least", refused.output)[1])
    # one component per segment with its covariance structure: at most a full 4-D one and the duration
    assert unbudgeted.rip_doubles + 6 * len(unbudgeted.segments) < least <= \
        min(unbudgeted.rip_doubles + 15 * len(unbudgeted.segments), unbudgeted.n_doubles)
    for budget in (least, least + 15, unbudgeted.n_doubles + 100):
        out = tmp_path / f"m{budget}.json"
        result = CliRunner().invoke(cli, ["characterise", *logs, "-o", str(out), "--seed", "0",
                                          "--max-doubles", str(budget)])
        assert result.exit_code == 0, result.output
        model = load_model(out)
        assert model.n_doubles <= budget
        if budget != least + 15:  # the least model exactly; a generous budget changes nothing
            assert model.n_doubles == min(budget, unbudgeted.n_doubles)
    assert [s.mixture.n_components for s in load_model(tmp_path / f"m{least}.json").segments] == \
        [1] * len(unbudgeted.segments)
    refused = CliRunner().invoke(cli, ["characterise", *logs, "-o", str(tmp_path / "no.json"), "--seed", "0",
                                       "--max-doubles", str(least - 1)])
    assert refused.exit_code != 0 and "Traceback" not in refused.output
    assert f"is below the {least} doubles this model needs at least: {unbudgeted.rip_doubles} for its RIPs" \
        in refused.output
    shown = CliRunner().invoke(cli, ["inspect", str(tmp_path / "free.json")])
    assert f"{unbudgeted.n_doubles} doubles ({unbudgeted.rip_doubles} in the RIPs" in shown.output
    assert "┃ doubles ┃" in shown.output


def test_old_models_load_with_the_old_roll_rule() -> None:
    from ripcli.io.model_file import model_from_dict, model_to_dict

    result = pipeline.characterise(
        [mcap_io.read_demonstration(p) for p in sorted(FIXTURES.glob("*.mcap"))],
        pipeline.CharacteriseConfig(calibrate=False, iterations=3), rng=np.random.default_rng(0))
    document = model_to_dict(result.model)
    assert tuple(map(int, document["version"].split("."))) >= (1, 1)  # roll_reference since 1.1
    assert any(seg.get("roll_reference") == [1.0, 0.0, 0.0] for seg in document["segments"])  # the dips
    for seg in document["segments"]:
        seg.pop("roll_reference", None)
    document["version"] = "1.0"
    old = model_from_dict(document, verify=False)
    assert all(segment.reference is None for segment in old.segments)


# ---------------------------------------------------------------- covariance structure (issue 15, goal 1)


def test_block_partitions_are_every_partition_once() -> None:
    for d, bell in ((1, 1), (2, 2), (3, 5), (4, 15)):
        partitions = gmm.block_partitions(d)
        assert len(partitions) == len(set(partitions)) == bell and partitions[0] == (tuple(range(d)),)
        for p in partitions:
            assert sorted(f for block in p for f in block) == list(range(d))


def _brute_force_structure(X: np.ndarray, floor: np.ndarray, n: float) -> tuple:
    """One Gaussian: each partition's ML covariance (blocks of the sample covariance, floored per block)."""
    mean, scatter = X.mean(axis=0), np.cov(X.T, bias=True)
    best = None
    for blocks in gmm.block_partitions(X.shape[1]):
        cov = np.zeros_like(scatter)
        for block in blocks:
            index = np.ix_(block, block)
            cov[index] = gmm.floor_eigenvalues(scatter[index][None], floor[list(block)])[0]
        mixture = gmm.GaussianMixture(np.ones(1), mean[None], cov[None])
        value = _bic(X, mixture, n)
        if best is None or value < best[0]:
            best = (value, blocks)
    return best


@pytest.mark.parametrize("coupled", [False, True])
def test_one_component_structure_is_the_brute_force_bic_choice(coupled: bool) -> None:
    # (t, x) coupled by the progress along the path; y and z coupled to them only in the second case
    rng = np.random.default_rng([SEED, 15, coupled])
    t = rng.uniform(0, 1, 400)
    lateral = rng.normal(0, 0.01, (400, 2)) + (np.column_stack([0.03 * t, -0.02 * t]) if coupled else 0)
    X = np.column_stack([t, t + rng.normal(0, 0.05, 400), lateral])
    floor = np.full(4, 1e-8)
    start = gmm.GaussianMixture(np.ones(1), X.mean(axis=0)[None], np.cov(X.T, bias=True)[None])
    chosen = gmm.select_structure(X, start, min_eigenvalue=floor, n_effective=60.0)
    value, blocks = _brute_force_structure(X, floor, 60.0)
    assert gmm.mixture_blocks(chosen) == (blocks,)
    assert blocks == (((0, 1, 2, 3),) if coupled else ((0, 1), (2,), (3,)))
    assert gmm.free_parameters(chosen) == 4 + gmm.covariance_parameters(blocks)


def _bic(X: np.ndarray, mixture: gmm.GaussianMixture, n: float) -> float:
    return -2 * gmm.log_density(X, mixture).sum() * n / len(X) + gmm.free_parameters(mixture) * np.log(n)


def test_structure_selection_never_raises_bic_and_keeps_exact_zeros(characterised) -> None:
    result, _ = characterised
    config = pipeline.CharacteriseConfig()
    for segment, fit in zip(result.segments, result.fits, strict=True):
        X = segmentation.segment_samples(segment, config.samples_per_segment)
        n = pipeline.independent_observations(segment, config)
        full = pipeline.fit_segment(segment, pipeline.CharacteriseConfig(covariance="full"),
                                    np.random.default_rng(0)).mixture
        structured = gmm.select_structure(X, full, min_eigenvalue=pipeline.physical_floor(segment, config),
                                          n_effective=n)
        assert _bic(X, structured, n) <= _bic(X, full, n) + 1e-6
        for cov, blocks in zip(structured.covariances, gmm.mixture_blocks(structured), strict=True):
            assert np.all(cov[~gmm.block_mask(blocks, 4)] == 0.0)
        # characterise's own fit chose its structures by the same criterion
        assert gmm.free_parameters(fit.mixture) <= gmm.free_parameters(full) or fit.n_components != full.n_components


def test_em_with_blocks_is_the_block_maximum_likelihood_and_warm_refits_keep_the_structure(characterised) -> None:
    rng = np.random.default_rng([SEED, 150])
    X = rng.normal(size=(300, 4)) @ rng.normal(size=(4, 4))
    blocks = ((0, 2), (1,), (3,))
    start = gmm.GaussianMixture(np.ones(1), np.zeros((1, 4)), np.eye(4)[None])
    fitted = gmm.em(X, start, blocks=[blocks], min_eigenvalue=1e-9).mixture
    scatter = np.cov(X.T, bias=True)
    np.testing.assert_allclose(fitted.covariances[0], scatter * gmm.block_mask(blocks, 4), rtol=1e-9, atol=1e-12)
    assert gmm.mixture_blocks(fitted) == (blocks,)
    result, _ = characterised
    config = pipeline.CharacteriseConfig()
    for index, (segment, model_segment) in enumerate(zip(result.segments, result.model.segments, strict=True)):
        held_out = normalisation.Segment(segment.start_rip, segment.end_rip, segment.kind, segment.pieces[1:],
                                        segment.reference)
        refit = pipeline.warm_refit(held_out, model_segment.mixture, config, index)
        if refit.n_components == model_segment.mixture.n_components:
            assert gmm.mixture_blocks(refit) == gmm.mixture_blocks(model_segment.mixture)


def test_select_is_a_departure_the_paper_s_full_covariances_stay_selectable(characterised) -> None:
    result, demos = characterised
    full = pipeline.characterise(demos, pipeline.CharacteriseConfig(calibrate=False, covariance="full"),
                                 rng=np.random.default_rng(0))
    assert all(gmm.mixture_blocks(s.mixture) == ((tuple(range(4)),),) * s.mixture.n_components
               for s in full.model.segments)
    assert any(len(b) > 1 for s in result.model.segments for b in gmm.mixture_blocks(s.mixture))
    assert result.model.n_doubles < full.model.n_doubles
    with pytest.raises(ValueError, match="covariance must be one of select, full"):
        pipeline.CharacteriseConfig(covariance="diagonal")


def _two_blob_pieces(rng: np.random.Generator, n_pieces: int) -> tuple[np.ndarray, np.ndarray]:
    """Pieces whose (t, x) are coupled and whose y, z each piece offsets by its own amount."""
    rows, labels = [], []
    for g in range(n_pieces):
        t = np.linspace(0, 1, 60)
        offset = rng.normal(0, 0.02, 2)
        rows.append(np.column_stack([t, t + rng.normal(0, 0.03, 60), offset + rng.normal(0, 0.004, (60, 2))]))
        labels.append(np.full(60, g))
    return np.vstack(rows), np.concatenate(labels)


def _ridge(floor: np.ndarray) -> np.ndarray:
    """The M-step's ridge for a vector floor, written out: RIDGE_SHARE of the floor off column 0 (time)."""
    return np.diag(np.r_[0.0, gmm.RIDGE_SHARE * floor[1:]])


def test_the_m_step_adds_the_ridge_to_the_spatial_columns_of_a_vector_floor_only() -> None:
    """Sigma = S + RIDGE_SHARE diag(0, f_x, f_y) then the floor diag(f); a scalar floor adds none."""
    rng = np.random.default_rng([SEED, 171])
    X = rng.normal(size=(300, 3)) * [1.0, 0.02, 0.5]  # column 1 thinner than its floor
    resp = rng.dirichlet(np.ones(2), size=300)
    floor = np.array([0.04, 0.01, 0.01])
    got = gmm.mixture_from_responsibilities(X, resp, min_eigenvalue=floor)
    scalar = gmm.mixture_from_responsibilities(X, resp, min_eigenvalue=1e-6)
    for k in range(2):
        scatter = np.cov(X.T, aweights=resp[:, k], bias=True)
        np.testing.assert_allclose(scalar.covariances[k], scatter, rtol=1e-10)  # above the scalar floor: as is
        expected = gmm.floor_eigenvalues((scatter + np.diag([0.0, 0.005, 0.005]))[None], floor)[0]
        np.testing.assert_allclose(got.covariances[k], expected, rtol=1e-10)
        assert np.linalg.eigvalsh(got.covariances[k] - np.diag(floor)).min() > -1e-12  # never below the floor
    wide = X * [1.0, 50.0, 1.0]  # every column above its floor: exactly S + the ridge, time untouched
    above = gmm.mixture_from_responsibilities(wide, resp, min_eigenvalue=floor)
    for k in range(2):
        scatter = np.cov(wide.T, aweights=resp[:, k], bias=True)
        np.testing.assert_allclose(above.covariances[k] - scatter, np.diag([0.0, 0.005, 0.005]), atol=1e-12)


def test_cross_validated_structure_is_the_brute_force_leave_one_group_out_choice() -> None:
    from scipy.stats import multivariate_normal

    X, groups = _two_blob_pieces(np.random.default_rng([SEED, 151]), 5)
    floor = np.full(4, 1e-8)
    one = gmm.GaussianMixture(np.ones(1), X.mean(axis=0)[None], np.cov(X.T, bias=True)[None])
    scores = {}
    for blocks in gmm.block_partitions(4):  # scipy's density of each fold's block ML fit, per fold
        mask = gmm.block_mask(blocks, 4)
        per_fold = []
        for g in range(5):
            train, test = X[groups != g], X[groups == g]
            cov = gmm.floor_eigenvalues(((np.cov(train.T, bias=True) + _ridge(floor)) * mask)[None], floor)[0] * mask
            per_fold.append(multivariate_normal(train.mean(axis=0), cov).logpdf(test).sum())
        scores[blocks] = np.array(per_fold)
    full = ((0, 1, 2, 3),)
    agreed = [blocks for blocks in scores if blocks == full or (scores[blocks] > scores[full]).sum() >= 4]
    best = max(agreed, key=lambda blocks: scores[blocks].sum())  # better than full on 4 of 5 folds, best total
    assert best != full  # per-piece sideways offsets: not all coupled
    assert len(agreed) < len(scores)  # and some structure is filtered out by the fold count
    assert gmm.cross_validated_structure(X, groups, one, min_eigenvalue=floor) == (best,)
    held_out = gmm.held_out_log_likelihood(X, groups, one, min_eigenvalue=floor)
    expected = np.mean([multivariate_normal(X[groups != g].mean(axis=0), np.cov(X[groups != g].T, bias=True)
                                            + _ridge(floor)).logpdf(X[groups == g]).mean() for g in range(5)])
    assert held_out == pytest.approx(expected, rel=1e-6)


def _two_component_mixture(X: np.ndarray) -> gmm.GaussianMixture:
    """Two components splitting the pieces at t = 0.5, one of them block-diagonal ((t, x), (y,), (z,))."""
    early = X[:, 0] < 0.5
    covs = np.stack([np.cov(X[early].T, bias=True), np.cov(X[~early].T, bias=True)])
    covs[1] *= gmm.block_mask(((0, 1), (2,), (3,)), 4)
    return gmm.GaussianMixture(np.array([early.mean(), 1 - early.mean()]),
                               np.stack([X[early].mean(axis=0), X[~early].mean(axis=0)]), covs)


def _brute_force_fold_moments(X, groups, mixture, g):
    """Responsibilities of the whole mixture on the rows outside group g, then their weighted moments."""
    from scipy.stats import multivariate_normal

    train = X[groups != g]
    joint = np.column_stack([w * multivariate_normal(m, c).pdf(train)
                             for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True)])
    resp = joint / joint.sum(axis=1, keepdims=True)
    totals = resp.sum(axis=0)
    means = (resp.T @ train) / totals[:, None]
    covs = np.stack([((train - means[k]).T * resp[:, k]) @ (train - means[k]) / totals[k] for k in range(len(totals))])
    return resp, totals, means, covs


def test_downdated_held_out_likelihood_is_the_brute_force_one_step_refit_per_group() -> None:
    from scipy.stats import multivariate_normal

    X, groups = _two_blob_pieces(np.random.default_rng([SEED, 152]), 5)
    mixture = _two_component_mixture(X)
    floor = np.array([1e-4, 1e-4, 2e-5, 3e-5])
    per_group = []
    for g in range(5):
        _, totals, means, covs = _brute_force_fold_moments(X, groups, mixture, g)
        covs = covs + _ridge(floor)                          # the ridge on the spatial columns,
        covs[1] *= gmm.block_mask(((0, 1), (2,), (3,)), 4)  # the structure is kept ...
        covs = gmm.floor_eigenvalues(covs, floor)            # ... and floored block by block
        weights = totals / totals.sum()
        density = sum(w * multivariate_normal(m, c).pdf(X[groups == g])
                      for w, m, c in zip(weights, means, covs, strict=True))
        per_group.append(np.log(density).mean())
    got = gmm.held_out_log_likelihood(X, groups * 3 + 7, mixture, min_eigenvalue=floor)  # any integer labels
    assert got == pytest.approx(np.mean(per_group), rel=1e-9)
    np.testing.assert_allclose(gmm.held_out_by_group(X, groups * 3 + 7, mixture, min_eigenvalue=floor), per_group,
                               rtol=1e-9)
    # groups drawn alike from two separated blobs: from the converged fit on all rows, EM refits per
    # group land where the one-step refits do
    rng = np.random.default_rng([SEED, 154])
    blobs = np.vstack([rng.normal([0, 0], 0.3, (300, 2)), rng.normal([4, 1], 0.5, (300, 2))])
    labels = rng.permutation(np.repeat(np.arange(5), 120))
    start = gmm.GaussianMixture(np.full(2, 0.5), np.array([[0.2, 0.1], [3.8, 0.9]]), np.stack([np.eye(2)] * 2))
    fitted = gmm.em(blobs, start, min_eigenvalue=1e-3).mixture
    one_step = gmm.held_out_log_likelihood(blobs, labels, fitted, min_eigenvalue=1e-3)
    em = gmm.held_out_log_likelihood(blobs, labels, fitted, min_eigenvalue=1e-3, refit="em")
    assert abs(em - one_step) < 1e-3 * abs(one_step) and em != one_step
    with pytest.raises(ValueError, match="`refit` must be 'downdate' or 'em'"):
        gmm.held_out_log_likelihood(X, groups, mixture, min_eigenvalue=floor, refit="full")


def test_cross_validated_structure_of_several_components_is_the_brute_force_choice() -> None:
    from scipy.stats import multivariate_normal

    X, groups = _two_blob_pieces(np.random.default_rng([SEED, 153]), 6)
    mixture = _two_component_mixture(X)
    floor = np.full(4, 1e-8)
    resp_all = gmm.responsibilities(X, mixture)
    partitions = gmm.block_partitions(4)
    scores = np.zeros((6, 2, len(partitions)))  # fold, component, structure
    for g in range(6):
        _, _, means, covs = _brute_force_fold_moments(X, groups, mixture, g)
        for p, blocks in enumerate(partitions):
            mask = gmm.block_mask(blocks, 4)
            for k in range(2):
                cov = gmm.floor_eigenvalues((covs[k] * mask)[None], floor)[0] * mask
                scores[g, k, p] = resp_all[groups == g, k] @ multivariate_normal(means[k], cov).logpdf(X[groups == g])
    expected = []
    for k in range(2):  # of the structures better than full on 5 of the 6 folds (and full), the best total
        agreed = [p for p in range(len(partitions)) if p == 0 or (scores[:, k, p] > scores[:, k, 0]).sum() >= 5]
        expected.append(partitions[max(agreed, key=lambda p: scores[:, k, p].sum())])
    assert gmm.cross_validated_structure(X, groups, mixture, min_eigenvalue=floor) == tuple(expected)
    assert expected != [partitions[0]] * 2  # the comparison has a block structure to find


def _odd_fold_case(rng: np.random.Generator, shared: np.ndarray, odd: np.ndarray, n: int):
    """Four demonstrations (groups) of ``n`` rows drawn with covariance ``shared``, a fifth with ``odd``;
    the one-component mixture of all of them."""
    zero = np.zeros(len(shared))
    X = np.vstack([rng.multivariate_normal(zero, shared, n) for _ in range(4)]
                  + [rng.multivariate_normal(zero, odd, n)])
    one = gmm.GaussianMixture(np.ones(1), X.mean(axis=0)[None], np.cov(X.T, bias=True)[None])
    return X, np.repeat(np.arange(5), n), one


def _fold_scores(X: np.ndarray, groups: np.ndarray, structures: dict) -> dict:
    """name -> (G,): scipy's density of each leave-one-group-out block ML fit on the left-out group."""
    from scipy.stats import multivariate_normal

    per_fold = {name: np.zeros(groups.max() + 1) for name in structures}
    for g in range(groups.max() + 1):
        train, test = X[groups != g], X[groups == g]
        for name, blocks in structures.items():
            cov = np.cov(train.T, bias=True) * gmm.block_mask(blocks, X.shape[1])
            per_fold[name][g] = multivariate_normal(train.mean(axis=0), cov).logpdf(test).sum()
    return per_fold


def test_one_odd_demonstration_does_not_buy_a_block_structure() -> None:
    """Four demonstrations share a time-space correlation, a fifth runs against it: the diagonal fit's
    leave-one-out total is higher (it loses a little on four folds and wins a lot on the odd one), but
    the structure must win on G - 1 folds to replace the full covariance (docs/design.md)."""
    X, groups, one = _odd_fold_case(np.random.default_rng([SEED, 155]), np.array([[1.0, 0.6], [0.6, 1.0]]),
                                    np.array([[1.0, -0.95], [-0.95, 1.0]]), 200)
    per_fold = _fold_scores(X, groups, {"full": ((0, 1),), "diagonal": ((0,), (1,))})
    assert per_fold["diagonal"].sum() > per_fold["full"].sum()        # the total prefers the diagonal ...
    assert (per_fold["diagonal"] > per_fold["full"]).sum() == 1       # ... because of the odd fold alone
    assert gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-8) == (((0, 1),),)


def test_a_structure_all_folds_agree_on_beats_the_full_covariance_an_odd_fold_carries() -> None:
    """t and x share a correlation in four demonstrations and a fifth runs against it (and couples x
    with y). The diagonal has the highest leave-one-out total (the odd fold's gain), but only
    ((t, x), (y,)) beats the full covariance on at least G - 1 folds: it wins, not the full covariance
    (what the total's winner, checked alone, would give)."""
    X, groups, one = _odd_fold_case(np.random.default_rng([SEED, 156]),
                                    np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]]),
                                    np.array([[1.0, -0.9, 0.0], [-0.9, 1.0, 0.4], [0.0, 0.4, 1.0]]), 300)
    structures = {"full": ((0, 1, 2),), "tx|y": ((0, 1), (2,)), "diagonal": ((0,), (1,), (2,))}
    per_fold = _fold_scores(X, groups, structures)
    totals = {name: values.sum() for name, values in per_fold.items()}
    assert max(totals, key=totals.get) == "diagonal"                           # the total's choice ...
    assert (per_fold["diagonal"] > per_fold["full"]).sum() < 4                 # ... carried by the odd fold
    assert (per_fold["tx|y"] > per_fold["full"]).sum() >= 4                    # the folds agree on this one
    assert gmm.cross_validated_structure(X, groups, one, min_eigenvalue=1e-8) == (structures["tx|y"],)


def test_leave_one_out_selection_needs_three_demonstrations(characterised) -> None:
    result, _ = characterised
    segment = result.segments[1]
    config = pipeline.CharacteriseConfig()
    assert len(segment.pieces) >= pipeline.MIN_LOO_PIECES
    assert pipeline.fit_segment(segment, config, np.random.default_rng(0)).criterion_name == "loo"
    two = normalisation.Segment(segment.start_rip, segment.end_rip, segment.kind, segment.pieces[:2], segment.reference)
    assert pipeline.fit_segment(two, config, np.random.default_rng(0)).criterion_name == "bic"
    bic = pipeline.CharacteriseConfig(selection="bic")
    assert pipeline.fit_segment(segment, bic, np.random.default_rng(0)).criterion_name == "bic"
    with pytest.raises(ValueError, match="`groups` must hold >= 2 groups"):
        gmm.held_out_log_likelihood(np.zeros((4, 2)) + np.arange(4)[:, None], np.zeros(4, dtype=int),
                                    gmm.GaussianMixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None]),
                                    min_eigenvalue=1e-3)


# ---------------------------------------------------------------------------------------------------
# One normalisation per segment, chosen by held-out likelihood in the world (choose_normalisation)
# ---------------------------------------------------------------------------------------------------

def _full_segment(paths: list[np.ndarray]) -> normalisation.Segment:
    pieces = []
    for path in paths:
        norm = normalisation.piece_normalisation(FULL, path[0], path[-1])
        pieces.append(normalisation.Subtrajectory(TIMES, norm.apply(path), norm))
    return normalisation.Segment(0, 1, FULL, tuple(pieces))


def test_translated_segment_holds_the_same_world_samples_shifted_to_their_starts() -> None:
    paths = loop_paths("chord", np.random.default_rng([SEED, 160]))
    shifted = pipeline.translated(_full_segment(paths))
    assert shifted.kind == TRANSLATE and (shifted.start_rip, shifted.end_rip) == (0, 1)
    for piece, path in zip(shifted.pieces, paths, strict=True):
        np.testing.assert_allclose(piece.positions, path - path[0], atol=1e-12)
        np.testing.assert_allclose(piece.normalisation.invert(piece.positions), path, atol=1e-12)
        assert piece.normalisation.kind == TRANSLATE


def test_world_held_out_of_full_and_translate_agree_where_the_maps_differ_only_by_scale() -> None:
    # every chord along +x with one length L: FULL is TRANSLATE with x divided by L, and the fit is
    # equivariant to that, so the held-out densities in the world agree once FULL's Jacobian 1/L is
    # applied (without it they would differ by log L = 1.2 nats per sample)
    rng = np.random.default_rng([SEED, 161])
    length = 0.3
    base = np.column_stack([length * TAU, 0.04 * np.sin(np.pi * TAU)])
    paths = []
    for _ in range(5):
        path = base + rng.normal(0.0, 2e-3, base.shape) * np.sin(np.pi * TAU)[:, None]  # ends exact
        paths.append(rng.uniform(-0.2, 0.2, 2) + path)
    full = _full_segment(paths)
    shifted = pipeline.translated(full)
    config = pipeline.CharacteriseConfig()
    full_fit = pipeline.fit_segment(full, config, np.random.default_rng(0))
    shifted_fit = pipeline.fit_segment(shifted, config, np.random.default_rng(0))
    assert full_fit.n_components == shifted_fit.n_components
    np.testing.assert_allclose(pipeline.world_held_out(full, full_fit.mixture, config),
                               pipeline.world_held_out(shifted, shifted_fit.mixture, config), rtol=1e-6)
    assert abs(np.log(length)) > 1.0


@pytest.mark.parametrize("seed", [0, 1])
def test_choose_normalisation_keeps_a_world_fixed_shape_and_turns_a_chord_fixed_one(seed: int) -> None:
    config = pipeline.CharacteriseConfig()
    chosen = {}
    for kind in ("world", "chord", "same"):
        segment = _full_segment(loop_paths(kind, np.random.default_rng([SEED, 162, seed])))
        fit = pipeline.fit_segment(segment, config, np.random.default_rng(seed))
        picked, picked_fit = pipeline.choose_normalisation(segment, fit, config, np.random.default_rng(seed))
        chosen[kind] = picked.kind
        assert (picked_fit is fit) == (picked is segment)
        if kind == "world":  # shifted only, the loop predicts a left-out demonstration better by > 1 nat
            gain = (pipeline.world_held_out(picked, picked_fit.mixture, config)
                    - pipeline.world_held_out(segment, fit.mixture, config))
            assert gain.mean() > 1.0
        if kind == "same":  # one scene cannot show whether the loop turns with its ends: the paper's rule
            assert pipeline.chord_turn(segment) < pipeline.MIN_CHORD_TURN
    assert chosen == {"world": TRANSLATE, "chord": FULL, "same": FULL}
    assert pipeline.chord_turn(_full_segment(loop_paths("chord", np.random.default_rng([SEED, 162, seed])))) > 30


def test_characterise_shifts_a_world_fixed_shape_and_reproduces_it_closer_in_a_new_scene() -> None:
    from ripcli import reproduce as reproduction

    rng = np.random.default_rng([SEED, 163])
    demos = [loop_demo(path) for path in loop_paths("world", rng)]
    models = {}
    for rule in ("select", "full"):
        config = pipeline.CharacteriseConfig(calibrate=False, normalisation=rule)
        result = pipeline.characterise(demos, config, rng=np.random.default_rng(0))
        models[rule] = result.model
        assert result.model.provenance["parameters"]["normalisation"] == rule
    kinds = {rule: [s.kind for s in model.segments if s.start_rip is not None and s.end_rip is not None]
             for rule, model in models.items()}
    assert kinds["full"] and set(kinds["full"]) == {FULL}
    assert TRANSLATE in kinds["select"]
    # a new scene: the loop drawn from a new start, its end moved as in the demonstrations
    truth = np.array([0.05, -0.1]) + LOOP
    errors = {}
    for rule, model in models.items():
        path = reproduction.reproduce(model, {"start": truth[0], "goal": truth[-1]})
        on_path = path.spline(np.linspace(path.times[0], path.times[-1], 400))
        errors[rule] = np.linalg.norm(on_path[:, None, :] - truth[None, :, :], axis=2).min(axis=1).max()
    assert errors["select"] < 0.5 * errors["full"]


def test_normalisation_option_is_checked() -> None:
    with pytest.raises(ValueError, match="normalisation must be one of select, full, got 'chord'"):
        pipeline.CharacteriseConfig(normalisation="chord")


def test_carried_over_onto_its_own_segment_is_the_converged_full_covariance_fit() -> None:
    # the moments under a converged EM fit's own responsibilities are that fit (EM's fixed point)
    segment = _full_segment(loop_paths("chord", np.random.default_rng([SEED, 164])))
    config = pipeline.CharacteriseConfig(covariance="full")
    fit = pipeline.fit_segment(segment, config, np.random.default_rng(0))
    resp = gmm.responsibilities(segmentation.segment_samples(segment, config.samples_per_segment), fit.mixture)
    again = pipeline.carried_over(resp, segment, config)
    assert again.n_components == fit.n_components > 1
    np.testing.assert_allclose(again.weights, fit.mixture.weights, atol=1e-3)
    np.testing.assert_allclose(again.means, fit.mixture.means, atol=1e-3 * np.abs(fit.mixture.means).max())


def test_kmeans_start_is_each_cluster_s_share_mean_and_floored_covariance() -> None:
    rng = np.random.default_rng([SEED, 161])
    centres = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    blobs = [c + rng.normal(0, s, (n, 2)) for c, s, n in zip(centres, (0.3, 0.5, 1e-4), (40, 60, 20), strict=True)]
    X = np.vstack(blobs)
    floor = np.array([1e-2, 4e-2])
    start = gmm.kmeans_mixture(X, 3, np.random.default_rng(0), min_eigenvalue=floor)
    order = [int(np.argmin(np.linalg.norm(start.means - c, axis=1))) for c in centres]
    assert sorted(order) == [0, 1, 2]  # one cluster per separated blob
    for k, blob in zip(order, blobs, strict=True):
        np.testing.assert_allclose(start.means[k], blob.mean(axis=0), atol=1e-12)
        assert start.weights[k] == pytest.approx(len(blob) / len(X))
        expected = gmm.floor_eigenvalues((np.cov(blob.T, bias=True) + _ridge(floor))[None], floor)[0]
        np.testing.assert_allclose(start.covariances[k], expected, rtol=1e-9, atol=1e-15)
    assert np.allclose(start.covariances[order[2]], np.diag(floor))  # the 0.1 mm-thin blob sits at the floor
    again = gmm.kmeans_mixture(X, 3, np.random.default_rng(0), min_eigenvalue=floor)
    assert np.array_equal(again.means, start.means)  # seeded: the same start
    with pytest.raises(ValueError, match=r"`n_components` must be in \[1, 120\], got 0"):
        gmm.kmeans_mixture(X, 0, rng, min_eigenvalue=floor)


def _blob_pieces(rng: np.random.Generator, n_pieces: int = 5, n_blobs: int = 4,
                 spacing: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Every piece visits the same overlapping blobs along x: each blob is in every demonstration."""
    rows = [np.column_stack([np.full(30, b * spacing), np.zeros(30)]) + rng.normal(0, 0.1, (30, 2))
            for _ in range(n_pieces) for b in range(n_blobs)]
    return np.vstack(rows), np.repeat(np.arange(n_pieces), 30 * n_blobs)


def test_held_out_selection_grows_past_the_size_bic_s_search_stopped_at() -> None:
    X, groups = _blob_pieces(np.random.default_rng(3))
    floor = np.array([1e-4, 1e-4])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = gmm.fit_mixture(X, rng=np.random.default_rng(0), n_effective=60, groups=groups, floor=floor)
    searched = max(p.n_components for p in fit.history)
    assert fit.n_components > searched  # BIC over 60 observations stops early; held out, more components pay
    held_out = {m.n_components: gmm.held_out_log_likelihood(X, groups, m, min_eigenvalue=floor)
                for m in fit.by_size}
    assert max(held_out, key=held_out.get) == fit.n_components
    assert held_out[fit.n_components] > max(v for k, v in held_out.items() if k <= searched)
    assert fit.criterion == pytest.approx(-2 * 60 * held_out[fit.n_components], rel=1e-9)
    # growth stops after at most LOO_GROWTH_PATIENCE sizes without a gain (or where elimination strikes)
    assert fit.n_components < max(held_out) <= fit.n_components + gmm.LOO_GROWTH_PATIENCE
