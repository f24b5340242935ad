"""What every command shares: the two consoles, exit codes, and turning errors into one line.

Shell module: click and rich live here and in the command modules only.
"""

from __future__ import annotations

import atexit
import json
import logging
import math
import os
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from typing import TYPE_CHECKING, Any, NoReturn

import click

if TYPE_CHECKING:  # rich loads when a command runs, not for --help / --version
    from rich.console import Console

from ripcli.errors import RipcliError, RipcliWarning

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_NOT_RECOGNISED = 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_PIPE = 141         # 128 + SIGPIPE: stdout's reader went away before every result was written (`| head`)
EXIT_TERMINATED = 143   # 128 + SIGTERM

EXIT_CODES_HELP = (
    "Exit codes: 0 ok; 1 error (bad input, unwritable output); 2 usage error; "
    "3 not recognised (recognise) or changed (diff)."
)


def _console(*, stderr: bool) -> Console:
    """A plain console; off a terminal (CI logs, pipes) tables get 120 columns rather than 80."""
    from rich.console import Console

    console = Console(stderr=stderr, markup=False, highlight=False, soft_wrap=True)
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console.width = 120
    console.on_broken_pipe = _reraise  # type: ignore[method-assign]  # rich exits 1; RipcliGroup decides
    return console


def _reraise() -> NoReturn:
    """Called by rich inside its ``except BrokenPipeError``: pass the error on."""
    raise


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
        self.stderr.print(f"ripcli: warning: {printable(message)}")

    def error(self, message: str) -> None:
        """``ripcli: error: message`` on stderr (the exit code is the caller's)."""
        self.stderr.print(f"ripcli: error: {printable(message)}")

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
    """Show the warnings raised while a command runs on stderr, one ``ripcli: warning:`` line each.

    ripcli's own warnings are shown every time; a library's (matplotlib's missing glyph, numpy's
    overflow) once per distinct message, cut to one short line. They are shown after the
    recording context has ended: showing one inside it would record it again, forever.
    """
    caught: list[warnings.WarningMessage] = []
    handler = _LibraryLog()
    root = logging.getLogger()
    root.addHandler(handler)  # a library's log records (matplotlib's, with no handler of their own)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RipcliWarning)
            yield
    finally:
        root.removeHandler(handler)
        show_warnings([item for item in caught if not (state().quiet and item.category is LibraryLog)])


class LibraryLog(UserWarning):
    """A library's log record (WARNING or above), shown as a foreign warning: one line, once each;
    hidden by -q (it is about the library's own set-up, not about the data)."""


class _LibraryLog(logging.Handler):
    """Turns the log records that reach the root logger into LibraryLog warnings, so they are shown
    in ripcli's form (``ripcli: warning: LibraryLog: matplotlib: ...``), never as raw lines."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)

    def emit(self, record: logging.LogRecord) -> None:
        with suppress(Exception):  # a record whose arguments do not format: dropped, never raised
            warnings.warn_explicit(f"{record.name}: {record.getMessage()}", LibraryLog,
                                   record.pathname, record.lineno)


def show_warnings(recorded: list[warnings.WarningMessage]) -> None:
    """ripcli's own warnings every time; a library's once per distinct message."""
    shown: set[tuple[type, str]] = set()
    for item in recorded:
        if issubclass(item.category, RipcliWarning):
            state().warn(str(item.message))
            continue
        key = (item.category, str(item.message))
        if key not in shown:
            shown.add(key)
            state().warn(foreign_warning(item))


def printable(text: str) -> str:
    """A message as it may reach a terminal: control and format characters escaped (an ESC, a bidi
    override or a zero-width space in a path from the command line would otherwise colour, reverse
    or hide what follows), line breaks too, so one message stays one line."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")
                   for c in text)


def foreign_warning(item: warnings.WarningMessage) -> str:
    """A library's warning as one printable line: its category, its message, where it came from."""
    text = " ".join(str(item.message).split())
    text = printable(text)
    if len(text) > 200:
        text = text[:197] + "..."
    origin = os.path.basename(str(item.filename))
    return f"{item.category.__name__}: {text} ({origin}:{item.lineno})"


def json_text(document: Any, *, indent: int | None = None) -> str:
    """``--json`` output: strict JSON, with any non-finite number as null (JSON has no NaN)."""
    return json.dumps(_finite_or_null(document), indent=indent, allow_nan=False)


def _finite_or_null(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _finite_or_null(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_null(item) for item in value]
    return value


class FiniteFloatRange(click.FloatRange):
    """click's FloatRange that also refuses NaN and the infinities: a usage error (exit 2) at parse
    time, in click's message form (``--rate nan`` compares false with every bound, so FloatRange
    passes it; every float option of ripcli is one of these, which tests/cli/test_options.py checks)."""

    name = "float"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = click.types.FLOAT.convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{number} is not a finite number.", param, ctx)
        return super().convert(number, param, ctx)



def fail(message: str, code: int = EXIT_ERROR) -> None:
    """Print ``ripcli: error: message`` on stderr and exit with ``code``."""
    state().error(message)
    raise SystemExit(code)


class ReportedError(click.ClickException):
    """A RipcliError on its way out: one line on stderr, exit code 1."""

    exit_code = EXIT_ERROR

    def show(self, file: Any = None) -> None:
        from rich.console import Console

        Console(stderr=True, markup=False, highlight=False, soft_wrap=True).print(
            f"ripcli: error: {printable(self.message)}")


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


def exit_after(run: Callable[[], Any]) -> NoReturn:
    """Run the CLI and exit with its code; a Ctrl-C at any moment, even one landing after the
    command has finished (its output renamed into place), exits 130 with one line.

    Python's own exit would finalise the interpreter, which restores SIGINT's default action
    while library threads (BLAS) still run: a late Ctrl-C then killed the process outright (exit
    -2, no message). So once the command is done a Ctrl-C is only noted, the work finalisation
    does for a CLI -- atexit callbacks, flushing stdout and stderr -- is done here, and the
    process ends by ``os._exit``; outputs are fsynced and renamed long before.
    """
    try:
        try:
            run()
            code = EXIT_OK
        except SystemExit as exc:
            code = _exit_code(exc.code)
        noted: list[int] = []
        with suppress(ValueError):  # not the main thread: nothing to note with
            signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum))
        atexit._run_exitfuncs()
        _flush_stdio()
        if noted:
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        _stderr().print("ripcli: interrupted")
        _flush_stdio()
        code = EXIT_INTERRUPTED
    os._exit(code)


def _exit_code(code: int | str | None) -> int:
    if code is None:
        return EXIT_OK
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)  # what sys.exit("message") does
    return EXIT_ERROR


def _flush_stdio() -> None:
    for stream in (sys.stdout, sys.stderr):
        with suppress(OSError, ValueError):  # a closed pipe (`| head`) or a closed stream
            stream.flush()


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
        except BrokenPipeError as exc:
            if not stdout_closed():  # another pipe (a worker's, a socket): not the reader's doing
                raise internal_error(ctx, exc) from exc
            ctx.exit(EXIT_PIPE)  # `ripcli ... | head`: quietly, as a process killed by SIGPIPE would
        except MemoryError as exc:
            raise ReportedError("out of memory - the input is larger than this machine can hold") from exc
        except Exception as exc:  # noqa: BLE001 - a bug, but CI logs still get one line, not a traceback
            raise internal_error(ctx, exc) from exc


def internal_error(ctx: click.Context, exc: BaseException) -> ReportedError:
    """A bug in ripcli as one line (``-v`` prints the traceback first)."""
    if isinstance(ctx.obj, State) and ctx.obj.verbosity > 0:
        _stderr().print("".join(traceback.format_exception(exc)), end="")
    message = (str(exc).strip().splitlines() or [""])[0][:200]
    return ReportedError(f"internal error ({type(exc).__name__}: {message}) - this is a bug in ripcli; please "
                         f"report it with the command line (-v shows the traceback)")


def stdout_closed() -> bool:
    """True when stdout is a pipe (or socket) whose reader has gone: it polls as an error or hang-up."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), no descriptor (a test's stdout)
        return False


def _stderr() -> Console:
    from rich.console import Console

    return Console(stderr=True, markup=False, highlight=False, soft_wrap=True)
