"""Lists of logs and manifests of behaviours: the inputs of commands over many logs.

Boundary module: a log list (one path a line) and a manifest (``{"behaviour": ["log", ...]}``), read
strictly; relative paths are resolved from the manifest's directory.
"""

from __future__ import annotations

import codecs
import os
from typing import BinaryIO

from ripcli.errors import InputError


def read_log_list(stream: BinaryIO, source: str) -> list[str]:
    """The paths listed in ``stream``, one a line, in order (``source`` names it in errors).

    Lines are decoded as file names are (``os.fsdecode``, so any path the file system allows comes
    through); the line ending is dropped, and a UTF-8 BOM before the first line (Windows editors write
    one), nothing else is stripped. Blank lines and lines whose first non-blank character is ``#`` are
    skipped (a path that starts with ``#`` is written ``./#...``).
    """
    paths = []
    for number, raw in enumerate(stream, start=1):
        line = raw.rstrip(b"\r\n") if raw.endswith(b"\n") else raw
        if number == 1:
            line = line.removeprefix(codecs.BOM_UTF8)
        if b"\0" in line:
            raise InputError(f"{source}: line {number} holds a NUL byte; give one path a line "
                             "(find -print, not -print0)")
        stripped = line.strip()
        if not stripped or stripped.startswith(b"#"):
            continue
        paths.append(os.fsdecode(line))
    return paths


# ---------------------------------------------------------------------------------------------- pools


def resolve(path: str, cwd: str) -> str:
    """``path`` as seen from ``cwd`` (the client's working directory) by a worker that may run elsewhere."""
    if os.path.isabs(path) or os.getcwd() == cwd:
        return path
    return os.path.join(cwd, path)


# ------------------------------------------------------------------------------------------ manifests

def read_manifest(path: str) -> list[tuple[str, list[str]]]:
    """(behaviour name, its logs) in file order, from ``{"name": ["log", ...], ...}``.

    Relative log paths are read from the manifest's directory (stdin's ``-``: the working directory),
    so a manifest moves with its logs. A name becomes a file name (``NAME.json``): no path separators,
    no leading dot.
    """
    import json

    from ripcli.io import strict_json

    base = "" if path == "-" else os.path.dirname(path)
    try:
        if path == "-":
            from ripcli.io.files import MAX_STDIN_BYTES, read_stdin_bounded

            data = read_stdin_bounded(MAX_STDIN_BYTES)
            if data is None:
                raise InputError(f"-: stdin holds more than {MAX_STDIN_BYTES} bytes - not a manifest")
            text = strict_json.decode_text(data)  # a BOM (Windows editors) is dropped
        else:
            from ripcli.io.files import read_errors

            with read_errors(path, InputError, what="manifest", expected="a manifest"), open(path, "rb") as handle:
                text = strict_json.decode_text(handle.read())
        document = strict_json.loads(text, duplicate=lambda key: InputError(
            f"{path}: behaviour {key!r} appears twice in the manifest"))
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: manifest is not UTF-8 text") from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: manifest is not JSON ({exc.msg} at line {exc.lineno})") from exc
    if not isinstance(document, dict) or not document:
        raise InputError(f'{path}: a manifest is a non-empty JSON object {{"behaviour": ["log", ...]}}')
    behaviours = []
    for name, logs in document.items():
        if not name or name.startswith(".") or any(c in name for c in "/\\\0") or len(name) > 200:
            raise InputError(f"{path}: behaviour name {name!r} cannot be a file name (no '/', no leading '.')")
        if not isinstance(logs, list) or not all(isinstance(log, str) and log for log in logs):
            raise InputError(f"{path}: behaviour {name!r} must list its logs as strings, got {logs!r:.80}")
        behaviours.append((name, [os.path.join(base, log) for log in logs]))
    return behaviours
