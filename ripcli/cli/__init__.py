"""The ripcli command line: a thin layer of click commands over the library."""

from __future__ import annotations

import click

from ripcli import __version__
from ripcli.cli import characterise, inspect, plot, recognise, record, reproduce
from ripcli.cli.common import EXIT_CODES_HELP, RipcliGroup, State, exit_after

CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


@click.group(cls=RipcliGroup, context_settings=CONTEXT_SETTINGS, epilog=EXIT_CODES_HELP)
@click.version_option(__version__, "--version", prog_name="ripcli")
@click.option("-q", "--quiet", is_flag=True, help="Only results and errors; no progress or summaries.")
@click.option("-v", "--verbose", count=True, help="More detail on stderr (repeatable).")
@click.pass_context
def cli(ctx: click.Context, quiet: bool, verbose: int) -> None:
    """Learn a robot behaviour from a few demonstrations, then reproduce and recognise it.

    The pipeline: record -> characterise -> reproduce / recognise (docs/cli.md).
    """
    ctx.obj = State(verbosity=-1 if quiet else verbose)


for _command in (record.record, characterise.characterise, reproduce.reproduce, recognise.recognise,
                 inspect.inspect, plot.plot):
    cli.add_command(_command)


def main() -> None:
    """Console-script entry point (a late Ctrl-C still exits 130: see ``exit_after``)."""
    exit_after(lambda: cli.main(prog_name="ripcli"))
