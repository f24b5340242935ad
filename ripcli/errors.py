"""One error tree. Every ripcli error is shown by the CLI as one line, exit code 1, no traceback.

Messages follow *thing - constraint - value seen - remedy*, for example
``demos/d2.mcap: no pose topic; found /tf, /imu (use --topic)``.
"""


class RipcliError(Exception):
    """Base of every error ripcli reports to a user."""


class InputError(RipcliError, ValueError):
    """An input file or value is unusable (names the file)."""


class LogError(InputError):
    """A log is unreadable, truncated, or has the wrong layout or schema."""


class TraceError(InputError):
    """A CSV trace is malformed."""


class SceneError(InputError):
    """A fiducial or scene file is malformed."""


class ModelFileError(InputError):
    """A model file is malformed, from a newer version, or fails validation."""


class DataError(RipcliError, ValueError):
    """The demonstrations cannot support the requested computation (too few, no RIP, ...)."""


class NotApplicableError(DataError):
    """A log is of another kind than a model describes (its dimensions, a fiducial it lacks): among
    other models the pair is skipped, on its own it is an error."""


class OutputError(RipcliError, OSError):
    """An output cannot be written where asked."""


class RipcliWarning(UserWarning):
    """A condition the user should know about; the CLI shows it on stderr."""


class ConvergenceWarning(RipcliWarning):
    """An iterative algorithm stopped at its iteration limit before converging."""


def first_line(exc: BaseException, limit: int = 120) -> str:
    """The first line of an exception's message (its type's name when it has none), at most ``limit``
    characters: what a one-line error quotes of a foreign library's exception."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0][:limit]
