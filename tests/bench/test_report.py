"""The benchmark harness (bench/run.py) and the noise rule (bench/noise.py).

The published report is ``render`` of the JSON beside it, so a hand edit of docs/benchmarks.md fails
here; the harness's merging, stamping and staleness run on fake sections in a temporary tree.
"""

from __future__ import annotations

import json
import shutil
import sys
import types
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bench import noise
from bench import run as harness

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


@pytest.mark.may_skip_in_ci("until the first `make bench` by this harness, docs/benchmarks.md is the old hand-made one")
def test_the_published_report_is_the_rendering_of_its_json():
    report, results = DOCS / "benchmarks.md", DOCS / "benchmarks.json"
    if not results.exists():
        # once the harness has written the report, its JSON must be there
        assert "Written by `bench/run.py`" not in report.read_text(), "docs/benchmarks.json is missing"
        pytest.skip("docs/benchmarks.json is not there yet (the next `make bench` writes it)")
    document = json.loads(results.read_text())
    assert report.read_text() == harness.render(document), \
        "docs/benchmarks.md differs from render(docs/benchmarks.json): edited by hand? (`python -m bench.run --render`)"
    assert not document["quick"], "the published report is a quick run"


# --- the noise rule --------------------------------------------------------------------------------


def test_a_range_straddling_the_bar_is_within_noise_not_met():
    # the case: scaling ratios 3.91-4.74 over six runs, median 4.36, bar <= 4.5
    spread = noise.Spread.of([3.91, 4.21, 4.30, 4.50, 4.74, 4.43])
    assert spread.median == pytest.approx(4.365)
    assert noise.at_most(spread, 4.5) == noise.NOISE
    assert noise.word(noise.at_most(spread, 4.5)) == "within noise"
    assert noise.at_most(spread, 4.74) is True
    assert noise.at_most(spread, 3.9) is False
    assert noise.at_least(spread, 3.91) is True
    assert noise.at_least(spread, 4.75) is False
    assert noise.at_least(spread, 4.0) == noise.NOISE


def test_the_words_of_the_verdicts():
    import numpy as np

    assert [noise.word(v) for v in (True, False, None, noise.NOISE, np.bool_(True), np.bool_(False))] == \
        ["met", "not met", "see below", "within noise", "met", "not met"]
    with pytest.raises(ValueError, match="got 'maybe'"):
        noise.word("maybe")


def test_fewer_than_five_repeats_give_no_verdict():
    assert noise.at_most(noise.Spread.of([1.0, 1.0, 1.0, 1.0]), 2.0) is None
    assert noise.at_most(noise.Spread.of([1.0] * 5), 2.0) is True


@given(st.lists(st.floats(0.01, 100.0), min_size=5, max_size=20), st.floats(0.01, 100.0))
def test_the_verdict_follows_the_median_whenever_it_is_given(values, bar):
    spread = noise.Spread.of(values)
    verdict = noise.at_most(spread, bar)
    if verdict is True:
        assert spread.median <= bar and all(v <= bar for v in values)
    elif verdict is False:
        assert spread.median > bar and all(v > bar for v in values)
    else:
        assert verdict == noise.NOISE and min(values) <= bar < max(values)


def test_paired_ratio_is_taken_repeat_by_repeat():
    ratio = noise.paired_ratio([2.0, 4.0, 6.0], [1.0, 4.0, 2.0])
    assert ratio.values == (2.0, 1.0, 3.0)
    with pytest.raises(ValueError, match="3 and 2 repeats"):
        noise.paired_ratio([1.0, 2.0, 3.0], [1.0, 2.0])


def test_both_combines_clauses():
    assert noise.both(True, True) is True
    assert noise.both(True, noise.NOISE) == noise.NOISE
    assert noise.both(noise.NOISE, False) is False
    assert noise.both(None, noise.NOISE) is None
    assert noise.both(False, None) is False


def test_interleaved_runs_every_call_once_per_round():
    order: list[str] = []
    ticks = iter(range(100))
    spreads, last = noise.interleaved({"a": lambda: order.append("a") or 1, "b": lambda: order.append("b") or 2},
                                      repeats=3, clock=lambda: float(next(ticks)))
    assert order == ["a", "b"] * 3
    assert spreads["a"].values == (1.0, 1.0, 1.0) and last == {"a": 1, "b": 2}


# --- the harness on fake sections ------------------------------------------------------------------


@pytest.fixture
def tree(tmp_path, monkeypatch):
    """A copy of the code the stamps hash (ripcli/, bench/), fake sections registered beside the real ones."""
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "ripcli", root / "ripcli", ignore=shutil.ignore_patterns("__pycache__"))
    (root / "bench").mkdir()
    for name in ("noise.py", "fake_a.py", "fake_b.py"):
        (root / "bench" / name).write_text("# a shared helper\n" if name == "noise.py" else "")
    for name in ("fake_a", "fake_b"):
        (root / "bench" / f"bench_{name}.py").write_text(f"# {name}\n")
    calls = {"fake_a": 0, "fake_b": 0}

    def module(name: str, result: dict):
        def run(quick: bool = False) -> dict:
            calls[name] += 1
            if result.get("raise"):
                raise RuntimeError("the section broke")
            return dict(result, quick_seen=quick)
        return types.SimpleNamespace(run=run)

    monkeypatch.setitem(sys.modules, "bench.bench_fake_a", module("fake_a", {
        "title": "Fake A", "goal": "a is fast", "met": noise.NOISE, "goals": [("a is exact", True)],
        "markdown": "| a |\n|---|\n| 1 |", "figure": 1.23456, "rows": [{"x": 1}]}))
    monkeypatch.setitem(sys.modules, "bench.bench_fake_b", module("fake_b", {
        "title": "Fake B", "goal": "b", "met": False}))
    monkeypatch.setattr(harness, "SECTIONS", [*harness.SECTIONS, "fake_a", "fake_b"])
    monkeypatch.setattr(harness, "ROOT", root)
    return root, calls


def test_one_run_writes_json_and_its_rendering(tree, tmp_path):
    root, calls = tree
    out = tmp_path / "out" / "report.md"
    assert harness.main(["--only", "fake_a", "fake_b", "--out", str(out)]) == 0
    document = json.loads(out.with_suffix(".json").read_text())
    assert out.read_text() == harness.render(document)
    assert [r["command"] for r in document["runs"]] == ["python -m bench.run --only fake_a fake_b"]
    a = document["sections"]["fake_a"]
    assert [g["verdict"] for g in a["goals"]] == ["within noise", "met"]
    assert a["data"] == {"figure": 1.23456, "rows": [{"x": 1}], "quick_seen": False}
    assert a["code_hash"] == harness.code_hash("fake_a", root) and not a["stale"]
    text = out.read_text()
    assert "One run: `python -m bench.run --only fake_a fake_b` at commit" in text
    assert "| Fake A | a is fast | within noise |" in text and "| Fake B | b | not met |" in text
    assert "| figure | 1.235 |" in text
    assert "load average at the start" in text and "stale" not in text.lower().split("## summary")[1]


def test_a_hand_edit_is_not_the_rendering(tree, tmp_path):
    out = tmp_path / "report.md"
    harness.main(["--only", "fake_a", "--out", str(out)])
    document = json.loads(out.with_suffix(".json").read_text())
    edited = out.read_text().replace("within noise", "met", 1)
    assert edited != harness.render(document)


def test_only_merges_and_a_changed_section_is_stale(tree, tmp_path):
    root, calls = tree
    out = tmp_path / "report.md"
    harness.main(["--only", "fake_a", "fake_b", "--out", str(out)])
    (root / "bench" / "bench_fake_a.py").write_text("# fake_a, changed\n")
    harness.main(["--only", "fake_b", "--out", str(out)])
    document = json.loads(out.with_suffix(".json").read_text())
    assert calls == {"fake_a": 1, "fake_b": 2}
    assert document["sections"]["fake_a"]["run"] == 0 and document["sections"]["fake_b"]["run"] == 1
    assert document["sections"]["fake_a"]["stale"] and not document["sections"]["fake_b"]["stale"]
    text = out.read_text()
    assert "Merged from 2 runs" in text and "| Fake A (**stale**) |" in text
    assert "re-run with `--only fake_a`" in text
    # ripcli/ is every section's code: a change there makes both stale
    (root / "ripcli" / "__init__.py").write_text((root / "ripcli" / "__init__.py").read_text() + "\n# changed\n")
    assert harness.main(["--render", "--out", str(out)]) == 0
    document = json.loads(out.with_suffix(".json").read_text())
    assert all(section["stale"] for section in document["sections"].values())
    assert out.read_text() == harness.render(document)


def test_a_run_without_only_starts_afresh(tree, tmp_path, monkeypatch):
    out = tmp_path / "report.md"
    harness.main(["--only", "fake_a", "--out", str(out)])
    monkeypatch.setattr(harness, "SECTIONS", ["fake_b"])
    harness.main(["--out", str(out)])
    document = json.loads(out.with_suffix(".json").read_text())
    assert list(document["sections"]) == ["fake_b"] and len(document["runs"]) == 1


def test_quick_never_writes_the_full_report_nor_merges_into_it(tree, tmp_path, capsys):
    assert harness.main(["--quick", "--only", "fake_a", "--out", str(ROOT / "docs" / "benchmarks.md")]) == 2
    assert "--quick never writes" in capsys.readouterr().err
    out = tmp_path / "full.md"
    harness.main(["--only", "fake_a", "--out", str(out)])
    assert harness.main(["--quick", "--only", "fake_b", "--out", str(out)]) == 2
    assert "holds full results" in capsys.readouterr().err
    assert harness.QUICK_OUT.parts[:2] == ("bench", "out")


def test_a_raising_section_is_reported_and_fails_the_run(tree, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "bench.bench_fake_b",
                        types.SimpleNamespace(run=lambda quick=False: 1 / 0))
    out = tmp_path / "report.md"
    assert harness.main(["--only", "fake_a", "fake_b", "--out", str(out)]) == 1
    text = out.read_text()
    assert "| fake_b | the section runs | not met |" in text and "ZeroDivisionError" in text


def test_unknown_sections_are_refused(capsys):
    assert harness.main(["--only", "no_such_section", "--out", "/dev/null"]) == 2
    assert "unknown section(s) no_such_section" in capsys.readouterr().err


def test_every_registered_section_has_its_bench_file():
    for name in harness.SECTIONS:
        assert (ROOT / "bench" / f"bench_{name}.py").exists(), name


def test_the_written_markdown_is_the_rendering_of_the_stored_json_whatever_the_key_order(tmp_path):
    """A section's scalar data in insertion order (not sorted) rendered one way at run time and another
    from the sorted JSON: the published report failed its own re-rendering test."""
    document = harness.new_document(quick=False)
    document["runs"].append(harness.run_stamp("make bench", quick=False))
    document["sections"]["cli"] = harness.section_record("cli", {"title": "t", "zeta": 1.0, "alpha": 2.0}, 1.0, 0)
    out = tmp_path / "report.md"
    harness.write(document, out)
    assert out.read_text() == harness.render(json.loads(out.with_suffix(".json").read_text()))


def test_a_full_run_keeps_an_on_request_section_with_its_own_stamp(tree, tmp_path, monkeypatch):
    # `make mutation` runs its section on request; a later `make bench` neither reruns nor drops it
    root, calls = tree
    monkeypatch.setattr(harness, "SECTIONS", ["fake_b"])
    monkeypatch.setattr(harness, "ON_REQUEST", ["fake_a"])
    out = tmp_path / "report.md"
    assert harness.main(["--only", "fake_a", "--out", str(out)]) == 0
    first = json.loads(out.with_suffix(".json").read_text())
    assert harness.main(["--out", str(out)]) == 0
    document = json.loads(out.with_suffix(".json").read_text())
    assert calls == {"fake_a": 1, "fake_b": 1}
    assert list(document["sections"]) == ["fake_a", "fake_b"]
    kept = document["sections"]["fake_a"]
    assert document["runs"][kept["run"]] == first["runs"][0]
    assert document["runs"][document["sections"]["fake_b"]["run"]]["command"] == "make bench"
    assert "Merged from 2 runs" in out.read_text()
