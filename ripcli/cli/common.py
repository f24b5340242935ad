"""What every command shares: the two consoles, exit codes, and turning errors into one line.

Shell module: click and rich live here and in the command modules only.
"""

from __future__ import annotations

import os
import signal
import threading
import traceback
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import click
from rich.console import Console

from ripcli.errors import RipcliError, RipcliWarning

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_NOT_RECOGNISED = 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_TERMINATED = 143   # 128 + SIGTERM

EXIT_CODES_HELP = (
    "Exit codes: 0 ok; 1 error (bad input, unwritable output); 2 usage error; "
    "3 not recognised (recognise only)."
)


def _console(*, stderr: bool) -> Console:
    """A plain console; off a terminal (CI logs, pipes) tables get 120 columns rather than 80."""
    console = Console(stderr=stderr, markup=False, highlight=False, soft_wrap=True)
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console.width = 120
    return console


class State:
    """Options of the top-level group, reachable from every command through the click context."""

    def __init__(self, verbosity: int = 0) -> None:
        self.verbosity = verbosity  # -1 quiet, 0 normal, 1+ verbose
        self.stdout = _console(stderr=False)
        self.stderr = _console(stderr=True)

    @property
    def quiet(self) -> bool:
        return self.verbosity < 0

    def info(self, message: str) -> None:
        """Progress and summaries for people: stderr, silenced by -q."""
        if not self.quiet:
            self.stderr.print(message)

    def debug(self, message: str) -> None:
        if self.verbosity > 0:
            self.stderr.print(message)

    def warn(self, message: str) -> None:
        self.stderr.print(f"ripcli: warning: {message}")

    @property
    def show_progress(self) -> bool:
        """Progress bars only on a terminal, so CI logs stay clean."""
        return self.stderr.is_terminal and not self.quiet


def state() -> State:
    """The State of the running command (a default one outside click, for library callers)."""
    ctx = click.get_current_context(silent=True)
    while ctx is not None:
        if isinstance(ctx.obj, State):
            return ctx.obj
        ctx = ctx.parent
    return State()


@contextmanager
def shown_warnings() -> Iterator[None]:
    """Route ripcli warnings raised by the library to stderr as one line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RipcliWarning)
        try:
            yield
        finally:
            for item in caught:
                if issubclass(item.category, RipcliWarning):
                    state().warn(str(item.message))
                else:
                    warnings.showwarning(item.message, item.category, item.filename, item.lineno)


def fail(message: str, code: int = EXIT_ERROR) -> None:
    """Print ``ripcli: error: message`` on stderr and exit with ``code``."""
    state().stderr.print(f"ripcli: error: {message}")
    raise SystemExit(code)


class ReportedError(click.ClickException):
    """A RipcliError on its way out: one line on stderr, exit code 1."""

    exit_code = EXIT_ERROR

    def show(self, file: Any = None) -> None:
        Console(stderr=True, markup=False, highlight=False, soft_wrap=True).print(
            f"ripcli: error: {self.message}")


class Terminated(KeyboardInterrupt):
    """SIGTERM (a cancelled CI job) as an exception, so temporary outputs are removed on the way out."""


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated()


@contextmanager
def terminate_cleanly() -> Iterator[None]:
    """While a command runs, SIGTERM unwinds like Ctrl-C (atomic_output deletes its temporary file).

    Only from the main thread and only over the default action, so a host program's own handler
    (or a library caller's) is left alone.
    """
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


class RipcliGroup(click.Group):
    """A click group that reports errors and interrupts as one line, never a traceback.

    ripcli errors are the expected kind (exit 1). Anything else escaping a command is a bug in
    ripcli: it is still one line (exit 1) saying so, and ``-v`` prints the traceback for a report.
    """

    def invoke(self, ctx: click.Context) -> Any:
        try:
            with terminate_cleanly(), shown_warnings():
                return super().invoke(ctx)
        except RipcliError as exc:
            raise ReportedError(str(exc)) from exc
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except Terminated:
            _stderr().print("ripcli: terminated")
            ctx.exit(EXIT_TERMINATED)
        except KeyboardInterrupt:
            _stderr().print("ripcli: interrupted")
            ctx.exit(EXIT_INTERRUPTED)
        except BrokenPipeError:  # e.g. `ripcli inspect m.json | head`
            ctx.exit(EXIT_OK)
        except MemoryError as exc:
            raise ReportedError("out of memory - the input is larger than this machine can hold") from exc
        except Exception as exc:  # noqa: BLE001 - a bug, but CI logs still get one line, not a traceback
            if isinstance(ctx.obj, State) and ctx.obj.verbosity > 0:
                _stderr().print("".join(traceback.format_exception(exc)), end="")
            message = (str(exc).strip().splitlines() or [""])[0][:200]
            raise ReportedError(f"internal error ({type(exc).__name__}: {message}) - this is a bug in "
                                f"ripcli; please report it with the command line (-v shows the "
                                f"traceback)") from exc


def _stderr() -> Console:
    return Console(stderr=True, markup=False, highlight=False, soft_wrap=True)
