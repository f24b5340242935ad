"""The documentation tells the truth about the commands: each one is documented and has help."""

from __future__ import annotations

from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from ripcli.cli import cli

ROOT = Path(__file__).parents[2]


def commands(group: click.Group, prefix: str = "") -> list[tuple[str, click.Command]]:
    found = []
    ctx = click.Context(group)  # list_commands / get_command: the top-level group loads commands lazily
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        found.append((f"{prefix}{name}", command))
        if isinstance(command, click.Group):
            found += commands(command, f"{prefix}{name} ")
    return found


@pytest.mark.parametrize("name, command", commands(cli), ids=lambda value: str(value))
def test_every_command_is_documented_and_has_help(name: str, command: click.Command) -> None:
    assert f"ripcli {name}" in (ROOT / "docs" / "cli.md").read_text()
    assert command.help and len(command.help) > 20
    result = CliRunner().invoke(cli, [*name.split(), "--help"])
    assert result.exit_code == 0 and "Usage:" in result.output


def test_exit_codes_are_the_documented_ones() -> None:
    text = (ROOT / "docs" / "cli.md").read_text()
    for code in ("| 0 |", "| 1 |", "| 2 |", "| 3 |"):
        assert code in text
    help_text = " ".join(CliRunner().invoke(cli, ["--help"]).output.split())
    assert "3 not recognised" in help_text


def test_readme_gives_the_two_setup_commands() -> None:
    readme = (ROOT / "README.md").read_text()
    assert "make demo" in readme and "make test" in readme
