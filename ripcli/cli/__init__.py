"""The ripcli command line: a thin layer of click commands over the library.

Commands load on first use: ``ripcli --version`` and ``--help`` import click and nothing of numpy or
scipy, and each command imports only its own module (``LazyGroup``).
"""

from __future__ import annotations

import importlib
import io
import sys

import click

from ripcli import __version__
from ripcli.cli.common import EXIT_CODES_HELP, RipcliGroup, State, exit_after

__all__ = ["COMMANDS", "main"]

CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"], "max_content_width": 100}

# name -> (module, attribute, the first paragraph of its help). The text is the command's own
# docstring head, kept here so `ripcli --help` can list the commands without importing them;
# tests/system/test_cli_start.py checks it against the loaded command.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "characterise": ("ripcli.cli.characterise", "characterise",
                     "Learn a behaviour model from two or more demonstration logs (paper section 2.1)."),
    "diff": ("ripcli.cli.diff", "diff",
             "Compare two behaviour models: RIPs, segments and reproduced behaviour; exit 3 if changed (- reads "
             "stdin)."),
    "inspect": ("ripcli.cli.inspect", "inspect",
                "Show a model's RIPs, segments, components and size in doubles (paper section 4); - reads stdin."),
    "plot": ("ripcli.cli.plot", "plot",
             "Draw one of the paper's figures for your own logs, model and scene (--fiducials - reads stdin)."),
    "recognise": ("ripcli.cli.recognise", "recognise",
                  "Score LOG files against behaviour models by log-likelihood and name the behaviour of each."),
    "record": ("ripcli.cli.record", "record",
               "Make canonical demonstration logs (docs/log-format.md): replay a trace, or synthesise."),
    "reproduce": ("ripcli.cli.reproduce", "reproduce",
                  "Reproduce a behaviour in a new scene: the most likely path through its RIPs (paper "
                  "section 2.2)."),
}


class LazyGroup(RipcliGroup):
    """A RipcliGroup whose commands (``COMMANDS``) are imported when they run or show their own help."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*self.commands, *COMMANDS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in COMMANDS:
            module, attribute, _ = COMMANDS[cmd_name]
            self.add_command(getattr(importlib.import_module(module), attribute), cmd_name)
        return self.commands.get(cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """click's listing, with the short help of commands not yet loaded taken from ``COMMANDS``."""
        names = self.list_commands(ctx)
        shown = {name: self.commands[name] if name in self.commands else click.Command(name, help=COMMANDS[name][2])
                 for name in names}
        rows = [(name, command) for name, command in shown.items() if not command.hidden]
        if rows:
            limit = formatter.width - 6 - max(len(name) for name, _ in rows)
            with formatter.section("Commands"):
                formatter.write_dl([(name, command.get_short_help_str(limit)) for name, command in rows])


@click.group(cls=LazyGroup, context_settings=CONTEXT_SETTINGS, epilog=EXIT_CODES_HELP)
@click.version_option(__version__, "--version", prog_name="ripcli")
@click.option("-q", "--quiet", is_flag=True, help="Only results, warnings and errors; no progress or summaries.")
@click.option("-v", "--verbose", count=True, help="More detail on stderr (repeatable).")
@click.pass_context
def cli(ctx: click.Context, quiet: bool, verbose: int) -> None:
    """Learn a robot behaviour from a few demonstrations, then reproduce and recognise it.

    The pipeline: record -> characterise -> reproduce / recognise (docs/cli.md).
    """
    ctx.obj = State(verbosity=-1 if quiet else verbose)


def main() -> None:
    """Console-script entry point (a late Ctrl-C still exits 130: see ``exit_after``)."""
    buffer_stdout()
    exit_after(lambda: cli.main(prog_name="ripcli"))


def buffer_stdout() -> None:
    """Give stdout a buffer again when PYTHONUNBUFFERED (or -u) took it away, line by line as before.

    Unbuffered, text goes straight to the file descriptor and a partial write is not retried: a pipe
    closed mid-write (`| head -c 10`) lost the rest of a document, nothing raised, and the command
    exited with its own code. A buffered writer retries partial writes and raises BrokenPipeError
    (exit EXIT_PIPE).
    """
    if isinstance(getattr(sys.stdout, "buffer", None), io.RawIOBase):
        sys.stdout = open(sys.stdout.fileno(), "w", buffering=1, encoding=sys.stdout.encoding,
                          errors=sys.stdout.errors, closefd=False)
