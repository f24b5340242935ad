"""Imports point inward: the core and the boundary never load the shell (click, rich) or matplotlib."""

import subprocess
import sys

import pytest

CORE = [
    "ripcli.core.demonstration", "ripcli.core.frames", "ripcli.characterise.segmentation", "ripcli.model", "ripcli.gmm", "ripcli.core.rips",
    "ripcli.simulate.stylus", "ripcli.simulate.scenarios", "ripcli.characterise.fitting", "ripcli.reproduce", "ripcli.recognise",
    "ripcli.core.obstacles", "ripcli.core.frames",
]
BOUNDARY = [
    "ripcli.io.mcap", "ripcli.io.ros2", "ripcli.io.protobuf", "ripcli.io.csv_trace", "ripcli.io.scene", "ripcli.io.model_file",
    "ripcli.io.files",
    "ripcli.api.record", "ripcli.io.path_file", "ripcli.io.figures", "ripcli.api.fleet",
]


def loaded_after_import(modules: list[str], watched: tuple[str, ...]) -> set[str]:
    code = (
        "import sys, importlib\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        f"print(','.join(sorted(m for m in {watched!r} if m in sys.modules)))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return {name for name in result.stdout.strip().split(",") if name}


@pytest.mark.parametrize("layer", [CORE, BOUNDARY], ids=["core", "boundary"])
def test_no_shell_or_plotting_below_the_cli(layer: list[str]) -> None:
    assert loaded_after_import(layer, ("click", "rich", "matplotlib")) == set()


def test_core_reads_no_files_and_needs_no_boundary() -> None:
    boundary = tuple(BOUNDARY)
    assert loaded_after_import(CORE, boundary) == set()
