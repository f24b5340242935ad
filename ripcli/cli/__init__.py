"""The ripcli command line: a thin layer of click commands over the library."""

from __future__ import annotations

import click

from ripcli import __version__
from ripcli.cli.common import EXIT_CODES_HELP, RipcliGroup, State

CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


@click.group(cls=RipcliGroup, context_settings=CONTEXT_SETTINGS, epilog=EXIT_CODES_HELP)
@click.version_option(__version__, "--version", prog_name="ripcli")
@click.option("-q", "--quiet", is_flag=True, help="Only results and errors; no progress or summaries.")
@click.option("-v", "--verbose", count=True, help="More detail on stderr (repeatable).")
@click.pass_context
def cli(ctx: click.Context, quiet: bool, verbose: int) -> None:
    """Learn a robot behaviour from a few demonstrations, then reproduce and recognise it.

    \b
    record        demonstrations into canonical MCAP logs (replay a trace, or synthesise)
    characterise  logs -> relational interest points + Gaussian mixtures -> model.json
    reproduce     model + a new scene -> the most likely path (and its simulated execution)
    recognise     score logs against models by log-likelihood
    inspect       show (and verify) a model file
    """
    ctx.obj = State(verbosity=-1 if quiet else verbose)


def _register() -> None:
    for name in ("record", "characterise", "reproduce", "recognise", "inspect", "plot"):
        try:
            module = __import__(f"ripcli.cli.{name}", fromlist=[name])
        except ModuleNotFoundError as exc:
            if exc.name != f"ripcli.cli.{name}":
                raise
            continue
        cli.add_command(getattr(module, name))


_register()


def main() -> None:
    """Console-script entry point."""
    cli.main(prog_name="ripcli")
