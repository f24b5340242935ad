"""The worst-stretch rule (issue 27, goal 2): an aligned model holds each aligned segment's worst 0.5 s
stretch of per-sample log-likelihood to a bound calibrated from the leave-one-out worst stretches, so a
loop that is wrong over part of its sweep is rejected while a slow but correct one is still recognised;
the value against a brute force over windows; the rule off for unaligned models and with --no-stretch."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.io.model_file import dumps_model, load_model, save_model, written_version
from ripcli.io.results import result_json, result_text
from ripcli.recognise import evaluate, segment_pieces, stretch_threshold, worst_stretch
from ripcli.recognise.fast import score_demonstration
from ripcli.recognise.scoring import (
    LOG_DENSITY_FLOOR,
    STRETCH_WINDOW,
    interpolate,
    observed_log_density,
    trapezoid_weights,
)
from ripcli.simulate import loops
from tests.support.seed import SEED

SEEDS = (SEED % 1000, SEED % 1000 + 1, SEED % 1000 + 2)
SCENARIO = "loop-2d-30"


def brute_force(times: np.ndarray, values: np.ndarray, weights: np.ndarray, window: float) -> tuple[float, float]:
    """Every window [t_i, t_i + window] that fits, its weighted mean by a plain loop; the least (first)."""
    if times[-1] - times[0] < window:
        return float(np.sum(weights * values) / np.sum(weights)), float(times[0])
    best, at = np.inf, np.nan
    for i in range(len(times)):
        if times[i] + window > times[-1]:
            continue
        inside = (times >= times[i]) & (times <= times[i] + window)
        total = weights[inside].sum()
        if total <= 0:
            continue
        mean = float(np.sum(weights[inside] * values[inside]) / total)
        if mean < best:
            best, at = mean, float(times[i])
    return best, at


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.001, 0.3), min_size=1, max_size=60), st.data(), st.floats(0.05, 2.0))
def test_worst_stretch_is_the_least_window_mean(gaps: list[float], data, window: float) -> None:
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    values = np.array(data.draw(st.lists(st.floats(-40.0, 10.0), min_size=len(times), max_size=len(times))))
    weights = trapezoid_weights(times)
    got, at = worst_stretch(times, values, weights, window)
    want, _ = brute_force(times, values, weights, window)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-9)
    # where it begins: a sample time whose window has that least mean
    assert at in times
    if times[-1] - times[0] >= window:
        inside = (times >= at) & (times <= at + window)
        assert np.sum(weights[inside] * values[inside]) / weights[inside].sum() == pytest.approx(got, abs=1e-9)


def test_a_dip_over_part_of_a_piece_is_found_where_the_mean_hides_it() -> None:
    times = np.arange(0.0, 3.0, 0.01)
    values = np.full(len(times), 2.0)
    values[(times >= 1.2) & (times < 1.7)] = -20.0  # 0.5 s far off
    weights = trapezoid_weights(times)
    worst, at = worst_stretch(times, values, weights, 0.5)
    assert np.dot(weights, values) / weights.sum() > -2.0  # the mean: 1/6 of the time off
    assert worst < -16.0 and at == pytest.approx(1.2, abs=0.011)
    short = times[:20]  # shorter than the window: its whole mean, from its start
    assert worst_stretch(short, values[:20], trapezoid_weights(short), 0.5) == (pytest.approx(2.0), 0.0)


@pytest.fixture(scope="module")
def loop_sets():
    """Per seed: an aligned and an unaligned model of 6 loops (timing +-30 %), two held-out correct loops,
    one slow, and one of each wrong shape (bench_loops' protocol)."""
    out = {}
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        demos = [loops.synthesise_loop(SCENARIO, rng=rng) for _ in range(6)]
        test_rng = np.random.default_rng(2000 + seed)
        logs = {"correct": [loops.synthesise_loop(SCENARIO, rng=test_rng) for _ in range(2)],
                "slow": [loops.synthesise_loop(SCENARIO, rng=test_rng, variant="slow")]}
        for variant in ("shrunk", "partial", "square"):
            logs[variant] = [loops.synthesise_loop(SCENARIO, rng=test_rng, variant=variant)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            aligned = characterise(demos, CharacteriseConfig(align="dtw"), rng=np.random.default_rng(seed)).model
        out[seed] = (aligned, logs)
    return out


def verdicts(model, logs, *, stretch: bool = True) -> dict[str, list[bool]]:
    return {variant: [evaluate(model, score_demonstration(model, log), stretch=stretch).recognised for log in group]
            for variant, group in logs.items()}


def test_wrong_loops_are_rejected_and_slow_correct_ones_kept_on_every_seed(loop_sets) -> None:
    wrong, slow, correct = [], [], []
    for seed, (model, logs) in loop_sets.items():
        got = verdicts(model, logs)
        correct += got["correct"]
        slow += got["slow"]
        wrong += got["shrunk"] + got["partial"] + got["square"]
        assert not got["partial"][0], seed  # a quarter of the sweep cut: rejected in every seed
    assert all(correct) and all(slow), (correct, slow)
    assert sum(wrong) <= 3, wrong  # of 9; the paper's score alone accepts 26-30 of 30 (bench_loops)


def test_the_paper_score_is_kept_selectable(loop_sets) -> None:
    """Without the rule (stretch=False, ``recognise --no-stretch``) the decisions are the mean score's and the
    RIPs': the wrong shapes the rule rejects are accepted again."""
    off = [v for model, logs in loop_sets.values() for variant, group in verdicts(model, logs, stretch=False).items()
           if variant in ("shrunk", "partial", "square") for v in group]
    on = [v for model, logs in loop_sets.values() for variant, group in verdicts(model, logs).items()
          if variant in ("shrunk", "partial", "square") for v in group]
    assert sum(off) > sum(on)
    for model, logs in loop_sets.values():
        for group in logs.values():
            for log in group:
                score = score_demonstration(model, log)
                result = evaluate(model, score, stretch=False)
                assert result.stretch_threshold is None and result.stretch_reason is None
                assert result.recognised == (score.log_likelihood >= result.threshold and not result.missed)


def test_the_stretch_value_against_the_rule_functions(loop_sets) -> None:
    """Score.segment_stretches from the step functions (scoring.segment_pieces, observed_log_density, the
    log's real sample times) and a brute force over windows, not from the fast path."""
    model, logs = loop_sets[SEEDS[0]]
    log = logs["square"][0]
    score = score_demonstration(model, log)
    # the fast path refines anchors within half a sample; recover them from the matched times
    anchors = np.array([np.interp(m.time, log.times, np.arange(log.n_samples)) for m in score.rip_matches])
    for s, (segment, (rows, norm)) in enumerate(zip(model.segments, segment_pieces(model, log, anchors),
                                                    strict=True)):
        u0 = 0.0 if segment.start_rip is None else anchors[segment.start_rip]
        u1 = log.n_samples - 1.0 if segment.end_rip is None else anchors[segment.end_rip]
        inside = np.arange(int(np.floor(u0)) + 1, int(np.ceil(u1)))
        times = np.concatenate([[interpolate(log, u0)[0]], log.times[inside], [interpolate(log, u1)[0]]])
        length = np.nan if norm.kind == "translate" else norm.length
        values = np.maximum(observed_log_density(rows, segment.mixture, norm.kind, length), LOG_DENSITY_FLOOR)
        want, at = brute_force(times, values, trapezoid_weights(times), STRETCH_WINDOW)
        if segment.timing is None:
            assert np.isnan(score.segment_stretches[s])
            continue
        assert score.segment_stretches[s] == pytest.approx(want, rel=1e-6, abs=1e-6), s
        assert score.segment_stretch_times[s] == pytest.approx(at, abs=1e-9), s


def test_the_diagnosis_names_the_segment_and_time(loop_sets) -> None:
    model, logs = loop_sets[SEEDS[0]]
    score = score_demonstration(model, logs["partial"][0])
    result = evaluate(model, score)
    assert not result.recognised and result.stretch_reason is not None
    s = score.worst_segment
    assert result.stretch_reason.startswith(f"worst stretch: segment {s} (")
    assert f"from {score.segment_stretch_times[s]:.2f} s" in result.stretch_reason
    assert f"below its threshold {stretch_threshold(model.calibration):.2f}" in result.stretch_reason
    # the partial loop leaves the circle after 250 of its 340 degrees: its worst stretch is in the last third
    assert score.segment_stretch_times[s] > 0.5 * logs["partial"][0].duration


def test_the_calibration_and_json_fields_round_trip(loop_sets, tmp_path: Path) -> None:
    model, logs = loop_sets[SEEDS[0]]
    assert model.calibration.loo_stretches is not None and written_version(model) == (1, 8)
    path = tmp_path / "loop.json"
    save_model(path, model)
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.calibration.loo_stretches, model.calibration.loo_stretches)
    assert dumps_model(loaded) == path.read_text()
    score = score_demonstration(loaded, logs["square"][0])
    result = evaluate(loaded, score)
    document = result_json("log.mcap", str(path), loaded, result)
    assert document["worst_stretch"] == pytest.approx(score.worst_stretch)
    assert document["worst_stretch_segment"] == score.worst_segment
    assert document["stretch_threshold"] == pytest.approx(stretch_threshold(loaded.calibration))
    assert json.loads(result_text("log.mcap", str(path), loaded, result)) == json.loads(json.dumps(document))


def test_an_unaligned_model_has_no_stretch_rule(loop_sets) -> None:
    """The rule is for aligned pieces: an unaligned model stores no LOO worst stretches (its file and its
    --json results keep their bytes) and its decisions are the paper's score's."""
    rng = np.random.default_rng(SEEDS[0])
    demos = [loops.synthesise_loop(SCENARIO, rng=rng) for _ in range(6)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = characterise(demos, CharacteriseConfig(), rng=np.random.default_rng(SEEDS[0])).model
    assert plain.calibration.loo_stretches is None and written_version(plain) < (1, 8)
    assert "loo_stretches" not in dumps_model(plain)
    score = score_demonstration(plain, loop_sets[SEEDS[0]][1]["square"][0])
    assert score.segment_stretches is None and np.isnan(score.worst_stretch)
    result = evaluate(plain, score)
    assert result.stretch_threshold is None
    assert "worst_stretch" not in result_json("l", "m", plain, result)


def test_the_1_8_file_of_its_commit_reads_its_worst_stretches() -> None:
    """fixtures/models/line-drawing-1.8.json (written by the commit that introduced the field): the LOO worst
    stretches are read as written and set the rule's threshold by the formula of docs/cli.md."""
    path = Path(__file__).resolve().parents[2] / "fixtures" / "models" / "line-drawing-1.8.json"
    stored = json.loads(path.read_text())["calibration"]["loo_stretches"]
    model = load_model(path, verify=True, require_digest=True)
    np.testing.assert_array_equal(model.calibration.loo_stretches, stored)
    from scipy.stats import t as student_t
    n = len(stored)
    want = np.mean(stored) - student_t.ppf(0.99, n - 1) * max(np.std(stored, ddof=1), 1.0) * np.sqrt(1 + 1 / n)
    assert stretch_threshold(model.calibration) == pytest.approx(want, rel=1e-9)


def test_an_update_keeps_the_rule_calibrated() -> None:
    """``characterise --update`` of an aligned model adds the new demonstration's LOO worst stretch beside its
    LOO score (without it the updated model would silently lose the rule)."""
    from ripcli.characterise.update import update_model, with_statistics

    rng = np.random.default_rng([SEEDS[0], 32])
    demos = [loops.synthesise_loop(SCENARIO, rng=rng) for _ in range(6)]
    config = CharacteriseConfig(align="dtw")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = with_statistics(characterise(demos[:5], config, rng=np.random.default_rng(SEEDS[0])), config)
        updated = update_model(model, demos[5:], config, rng=np.random.default_rng(1)).model
    assert model.calibration.loo_stretches is not None
    stretches = updated.calibration.loo_stretches
    assert stretches is not None and len(stretches) == len(updated.calibration.loo_scores) == 6
    np.testing.assert_array_equal(stretches[:5], model.calibration.loo_stretches)
    assert np.isfinite(stretches).all()


def test_the_cli_end_to_end_on_mcap_logs(tmp_path: Path) -> None:
    """record synth -> characterise --align dtw -> recognise --json on partial loops: rejected, the reason naming
    the segment and time, the fields in --json; --no-stretch: the paper's score alone decides."""
    from click.testing import CliRunner

    from ripcli.cli import cli

    def run(*args: str) -> str:
        result = CliRunner().invoke(cli, ["-q", *args])
        assert result.exit_code in (0, 3), result.output
        return result.output

    run("record", "synth", "--scenario", SCENARIO, "--demos", "6", "--seed", str(SEEDS[0]), "--rate", "100",
        "-o", str(tmp_path / "demos"))
    run("record", "synth", "--scenario", SCENARIO, "--variant", "partial", "--demos", "2", "--seed",
        str(SEEDS[1]), "--rate", "100", "-o", str(tmp_path / "wrong"))
    model = tmp_path / "loop.json"
    run("characterise", *sorted(str(p) for p in (tmp_path / "demos").glob("*.mcap")), "--align", "dtw",
        "--seed", "0", "-o", str(model))
    document = json.loads(model.read_text())
    assert document["version"] == "1.8"
    segments = document["segments"]
    logs = sorted(str(p) for p in (tmp_path / "wrong").glob("*.mcap"))
    on = json.loads(run("recognise", *logs, "-m", str(model), "--json"))
    off = json.loads(run("recognise", *logs, "-m", str(model), "--json", "--no-stretch"))
    for result, decision, plain in zip(on["results"], on["decisions"], off["results"], strict=True):
        assert not result["recognised"] and result["worst_stretch"] < result["stretch_threshold"]
        s, at = result["worst_stretch_segment"], result["worst_stretch_time"]
        ends = [("trace start" if e is None else f"RIP {e}") if k == "start_rip" else
                ("trace end" if e is None else f"RIP {e}")
                for k, e in (("start_rip", segments[s]["start_rip"]), ("end_rip", segments[s]["end_rip"]))]
        reason = (f"worst stretch: segment {s} ({ends[0]} -> {ends[1]}) from {at:.2f} s for 0.25 s at "
                  f"{result['worst_stretch']:.2f} nats/sample, below its threshold {result['stretch_threshold']:.2f}")
        assert decision["reason"].endswith(reason) or result["log_likelihood"] < result["threshold"]
        assert plain["stretch_threshold"] is None and plain["worst_stretch"] == result["worst_stretch"]
        assert plain["recognised"] == (plain["log_likelihood"] >= plain["threshold"] and
                                       all(r["spreads"] < 3.0 for r in plain["rips"]))
