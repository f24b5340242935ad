"""The options of commands over many logs: ``--logs-from``, ``-`` for stdin, ``--scheduler``."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click

from ripcli.api import fleet
from ripcli.errors import InputError
from ripcli.io import manifest
from ripcli.io.files import read_errors

LOGS_FROM_HELP = ("A file listing logs, one path a line (blank lines and # comments skipped); "
                  "'-' reads the list from stdin.")
SCHEDULER_HELP = ("Run on an existing Dask cluster, e.g. tcp://host:8786 [env RIPCLI_SCHEDULER]. Workers "
                  f"read the logs by path (shared storage). Needs {fleet.INSTALL_DASK}.")


def logs_from_option(command: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("--logs-from", "logs_from", metavar="FILE", default=None,
                        type=click.Path(dir_okay=False, allow_dash=True, path_type=str),
                        help=LOGS_FROM_HELP)(command)


def scheduler_option(command: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("--scheduler", metavar="ADDRESS", default=None, envvar="RIPCLI_SCHEDULER",
                        show_envvar=False, help=SCHEDULER_HELP)(command)


def gather_logs(args: Sequence[Path], logs_from: str | None, *, allow_dash: bool = True) -> list[str]:
    """The logs named on the command line, a ``-`` among them replaced by the paths on stdin, then
    those listed in ``--logs-from`` (in that order). stdin can be read once; no logs at all is a
    usage error."""
    logs: list[str] = []
    stdin_by = None
    for arg in args:
        if allow_dash and str(arg) == "-":
            if stdin_by is not None:
                raise click.UsageError("'-' (the log list on stdin) can be given once")
            stdin_by = "'-'"
            logs.extend(_read_list("-"))
        else:
            logs.append(str(arg))
    if logs_from is not None:
        if logs_from == "-" and stdin_by is not None:
            raise click.UsageError("stdin can be read once: give '-' or --logs-from -, not both")
        logs.extend(_read_list(logs_from))
    if not logs:
        where = " (the list was empty)" if logs_from is not None or stdin_by else ""
        raise click.UsageError(f"no logs given{where}: name LOG files, '-' or --logs-from FILE")
    return logs


def _read_list(source: str) -> list[str]:
    if source == "-":
        return manifest.read_log_list(sys.stdin.buffer, "stdin")
    with read_errors(source, InputError, what="log list", expected="a log list"), open(source, "rb") as handle:
        return manifest.read_log_list(handle, source)
