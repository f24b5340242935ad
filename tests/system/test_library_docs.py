"""The library's front door and its documentation: docs/library.md's example and the README's run as
written and print what they say; ``import ripcli`` loads no numpy and names every entry point."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

import ripcli
from ripcli.cli import cli

ROOT = Path(__file__).parents[2]


def fenced(path: Path, language: str) -> list[str]:
    """The bodies of the ``language`` fenced blocks in ``path``, in order."""
    return re.findall(rf"^```{language}\n(.*?)^```$", path.read_text(), flags=re.M | re.S)


def run_python(code: str, cwd: Path) -> str:
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_library_example_runs_and_prints_what_the_page_shows(tmp_path: Path) -> None:
    (code,) = fenced(ROOT / "docs" / "library.md", "python")
    (shown,) = fenced(ROOT / "docs" / "library.md", "text")
    printed = run_python(code, tmp_path)
    assert printed == shown
    assert sorted(path.name for path in tmp_path.iterdir()) == [
        "demo-0.mcap", "demo-1.mcap", "demo-2.mcap", "line-drawing.json"]
    assert ripcli.load_model(tmp_path / "line-drawing.json").name == "line-drawing"


def test_the_readme_example_runs_on_the_logs_make_demo_writes(tmp_path: Path) -> None:
    (code,) = fenced(ROOT / "README.md", "python")
    # the logs of `make demo`'s first step (scripts/demo.sh)
    result = CliRunner().invoke(cli, ["-q", "record", "synth", "--scenario", "line-drawing", "--demos", "4",
                                      "--seed", "1", "--rate", "100", "-o", str(tmp_path / "demo-out" / "demos")])
    assert result.exit_code == 0, result.output
    assert "docs/library.md" in (ROOT / "README.md").read_text()
    assert run_python(code, tmp_path) == "line-drawing\n"


# each front-door name -> the subpackage (or module) it comes from, as docs/library.md's table says
ENTRY_POINTS = {
    "Demonstration": "ripcli.core.demonstration", "read_demonstration": "ripcli.io.mcap",
    "write_demonstration": "ripcli.io.mcap", "synthesise": "ripcli.simulate.scenarios",
    "CharacteriseConfig": "ripcli.characterise", "BehaviourModel": "ripcli.model",
    "load_model": "ripcli.io.model_file", "save_model": "ripcli.io.model_file",
    "score_demonstration": "ripcli.recognise", "recognise_log": "ripcli.recognise",
}


@pytest.mark.parametrize("name", ENTRY_POINTS)
def test_each_entry_point_is_its_subpackages_own(name: str) -> None:
    value = getattr(ripcli, name)
    assert name in ripcli.__all__ and name in dir(ripcli)
    assert value.__name__ == name
    assert value is getattr(importlib.import_module(ENTRY_POINTS[name]), name)
    assert f"`{ENTRY_POINTS[name]}`" in (ROOT / "docs" / "library.md").read_text()


def test_the_front_door_names_exactly_the_documented_entry_points() -> None:
    assert set(ripcli.__all__) == {"__version__", *ENTRY_POINTS}


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="module 'ripcli' has no attribute 'charactarise'"):
        ripcli.charactarise  # noqa: B018
    assert not hasattr(ripcli, "mcap_io")  # the old module names are gone


def test_the_subpackages_hold_the_two_entry_functions() -> None:
    from ripcli.characterise import CharacteriseConfig, characterise
    from ripcli.reproduce import reproduce

    assert callable(characterise) and callable(reproduce) and CharacteriseConfig is ripcli.CharacteriseConfig


def test_import_ripcli_loads_no_numpy_until_a_name_is_used() -> None:
    code = ("import sys, ripcli\n"
            "before = 'numpy' in sys.modules\n"
            "ripcli.__version__, dir(ripcli)\n"
            "quiet = 'numpy' in sys.modules\n"
            "ripcli.Demonstration\n"
            "print(before, quiet, 'numpy' in sys.modules)\n")
    assert run_python(code, ROOT) == "False False True\n"
