"""An instant CLI: --version and --help load no numpy or scipy, and a command loads only its own module.

Each check runs the real entry point in a fresh interpreter and reads its sys.modules afterwards
(the start time itself is measured in bench/bench_cli.py, not here).
"""

from __future__ import annotations

import json
import subprocess
import sys

import click
import pytest

from ripcli.cli import COMMANDS, cli

DRIVER = """
import atexit, json, sys
# main() ends the process itself (common.exit_after runs the atexit callbacks, then os._exit)
atexit.register(lambda: print("\\n" + json.dumps(sorted(sys.modules)), file=sys.stderr, flush=True))
from ripcli.cli import main
sys.argv = ["ripcli", *json.loads(sys.argv[1])]
main()
"""

def run(*args: str) -> tuple[subprocess.CompletedProcess, set[str]]:
    """``ripcli ARGS`` in a fresh interpreter, and the modules it imported."""
    done = subprocess.run([sys.executable, "-c", DRIVER, json.dumps(args)], capture_output=True, text=True,
                          timeout=120)
    return done, set(json.loads(done.stderr.strip().splitlines()[-1]))


def loaded(*args: str) -> tuple[str, set[str]]:
    """The output of a successful ``ripcli ARGS`` and the modules it imported."""
    done, modules = run(*args)
    assert done.returncode == 0, done.stderr
    return done.stdout, modules


def heavy(modules: set[str]) -> list[str]:
    return sorted(m for m in modules if m.split(".")[0] in ("numpy", "scipy", "matplotlib", "rich"))


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["-h"]])
def test_version_and_help_import_neither_numpy_nor_scipy(args: list[str]) -> None:
    output, modules = loaded(*args)
    assert heavy(modules) == []
    assert not any(m.startswith("ripcli.") and m not in ("ripcli.cli", "ripcli.cli.common", "ripcli.errors")
                   for m in modules)
    if args == ["--version"]:
        assert output.strip() == "ripcli, version 0.1.0"
    else:
        listed = [line.split()[0] for line in output.split("Commands:")[1].strip().splitlines()[:len(COMMANDS)]]
        assert listed == sorted(COMMANDS)


def test_the_listing_without_imports_equals_the_listing_of_the_loaded_commands() -> None:
    lazy, _ = loaded("--help")
    loaded_group = click.Group("ripcli", commands=[cli.get_command(click.Context(cli), name) for name in COMMANDS])
    ctx = click.Context(loaded_group, info_name="ripcli")
    formatter = ctx.make_formatter()
    loaded_group.format_commands(ctx, formatter)
    assert formatter.getvalue().strip() in lazy  # same rows, same truncation


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_stored_help_is_the_commands_own_first_paragraph(name: str) -> None:
    command = cli.get_command(click.Context(cli), name)
    first = " ".join(command.help.split("\n\n")[0].split())
    assert COMMANDS[name][2] == first


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_command_imports_only_its_own_module(name: str) -> None:
    output, modules = loaded(name, "--help")
    assert "Usage: ripcli " + name in output
    others = {COMMANDS[other][0] for other in COMMANDS if other != name}
    assert COMMANDS[name][0] in modules
    assert not modules & others
    if name in ("inspect", "recognise", "record", "characterise"):  # none of them reproduces a path
        assert not {"ripcli.reproduce", "scipy.optimize", "scipy.interpolate"} & modules
    if name in ("inspect", "recognise"):  # scoring needs numpy only: scipy is 0.3-0.5 s of a CI loop's every call
        assert not {m for m in modules if m.split(".")[0] == "scipy"}
    if name != "plot":
        assert "matplotlib" not in modules
    assert "scipy.stats" not in modules  # 0.4-0.5 s that no command needs before it runs


def test_unknown_command_is_a_usage_error_without_loading_any() -> None:
    done, modules = run("reproduse")
    assert done.returncode == 2 and "No such command 'reproduse'" in done.stderr
    assert not {spec[0] for spec in COMMANDS.values()} & modules
