"""Atomic outputs: write to a temporary file beside the target, then rename over it.

Boundary module. An interrupted run never leaves a half-written file under the target name, and
two processes writing one target leave one complete file (the last rename wins).

A process killed outright (SIGKILL, power loss) may leave its temporary file behind: a hidden
``.<target name>.<random>.part`` in the target's directory. It never shadows the target (no
reader looks for it, and the target only ever changes by rename) and is not cleaned up
automatically, because it may belong to a writer that is still running; delete stale ones at will.
Any exception, KeyboardInterrupt, or the SIGTERM the CLI turns into one, removes it.

A target that exists and is a character device or a FIFO (``-o /dev/null``, ``-o /dev/stdout``,
a named pipe) is written in place, with no rename, so it stays what it is; block devices and
sockets are refused.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import signal
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO

from ripcli.errors import OutputError, RipcliError


def output_suffix(path: str | os.PathLike[str], formats: tuple[str, ...], what: str) -> str:
    """The lower-case suffix of an output path if it is one of ``formats``; OutputError otherwise.

    An output of one format may also be an existing character device or FIFO of any name
    (``-o /dev/null``): it is written in place, and has no other file's content to lose.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in formats and len(formats) == 1 and _is_device_or_fifo(Path(path)):
        return formats[0]
    if suffix not in formats:
        shown = suffix or "no extension"
        choices = formats[0] if len(formats) == 1 else f"{', '.join(formats[:-1])} or {formats[-1]}"
        raise OutputError(f"{path}: unsupported {what} format ({shown}); use {choices}.")
    return suffix


def check_output_path(target: str | os.PathLike[str], inputs: Iterable[str | os.PathLike[str]] = (), *,
                      writable: bool = True) -> Path:
    """The target as a Path, after checking that its directory exists (and, with ``writable``, takes a
    new file) and it is not an input."""
    path = Path(target)
    written = written_path(path)
    parent = written.parent if str(written.parent) else Path(".")
    if not parent.is_dir():
        shown = parent if written == path else f"{parent} (of the link's target {written})"
        raise OutputError(f"{path}: output directory {shown} does not exist (create it first).")
    if written.is_dir():
        raise OutputError(f"{path}: is a directory; give a file name.")
    if not _special_file(path) and writable:  # (a block device or a socket is refused) before the work
        _check_writable(parent, f"{path}: cannot write in its directory {parent}", prefix=temporary_prefix(written))
    resolved = written.resolve()
    for source in inputs:
        source_path = Path(source).resolve()
        if source_path == resolved:
            raise OutputError(f"{path}: output would overwrite an input; choose another name.")
        if source_path.is_dir() and source_path in resolved.parents and os.path.lexists(resolved):
            # a file already inside an input directory may be part of it (a bag's storage file)
            raise OutputError(f"{path}: output would write inside the input directory {source}; "
                              f"choose another place.")
    return path


def written_path(path: Path) -> Path:
    """The file an output at ``path`` replaces: ``path`` itself, or, for a symbolic link (dangling or
    not, through any chain of links), the link's final target, so ``-o current.json`` with
    ``current.json -> v3.json`` writes v3.json and the link stays a link (docs/reliability.md).
    A loop of links is an OutputError."""
    if not path.is_symlink():
        return path
    try:
        resolved = Path(os.path.realpath(path, strict=False))
    except OSError as exc:
        raise OutputError(f"{path}: is a symbolic link that cannot be followed ({exc.strerror or exc}).") from exc
    if resolved.is_symlink():  # realpath gives up on a loop and returns a link
        raise OutputError(f"{path}: is a loop of symbolic links; give a file name.")
    return resolved


_PART_SUFFIX = ".part"
_RANDOM_CHARS = 8  # what tempfile.mkstemp puts between prefix and suffix


def temporary_prefix(path: Path) -> str:
    """The prefix of an output's temporary (``.<name>.`` before mkstemp's 8 random characters and
    ``.part``), within the directory's longest file name: a name of up to NAME_MAX bytes is writable.
    A name too long for ``.<name>.XXXXXXXX.part`` is cut and given 8 hex digits of its SHA-256
    (``.<cut>~<digest>.``), so two long names sharing a start get different temporaries."""
    name = os.fsencode(path.name)
    try:
        name_max = os.pathconf(path.parent if str(path.parent) else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    if len(name) + 2 + _RANDOM_CHARS + len(_PART_SUFFIX) <= name_max:
        return f".{path.name}."
    digest = hashlib.sha256(name).hexdigest()[:8]
    keep = max(0, name_max - (3 + len(digest) + _RANDOM_CHARS + len(_PART_SUFFIX)))
    return f".{os.fsdecode(name[:keep])}~{digest}."


def make_output_directory(directory: str | os.PathLike[str]) -> Path:
    """Create ``directory`` (and its parents) if need be and check that a file can be written in it.

    For commands that write many files into one directory: an uncreatable or read-only directory is
    one OutputError before any work, not one error per file after all of it. The check writes and
    removes a temporary file, as atomic_output would (permission bits say nothing of a read-only mount).
    """
    path = Path(directory)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent that is a regular file, a read-only file system, no permission
        raise OutputError(f"{path}: cannot create the output directory ({exc.strerror or exc}); "
                          f"choose another directory") from exc
    _check_writable(path, f"{path}: cannot write in the output directory")
    return path


def _check_writable(directory: Path, what: str, prefix: str = ".ripcli-probe.") -> None:
    """OutputError ``what (reason); choose another directory`` unless a file can be created in
    ``directory``: written and removed as atomic_output's temporary would be (permission bits say
    nothing of a read-only mount, and nothing to root). Named like that temporary (``prefix``), so a
    probe a kill leaves behind is the kind of file docs/reliability.md says may be deleted.

    Where the file system has O_TMPFILE (Linux: ext4, xfs, btrfs, tmpfs) the probe is an unnamed
    file that never appears in the directory, so nothing that lists it (a ``recognise -m DIR``, a
    watcher, a glob in the next command) can meet a half-made file there."""
    unnamed = getattr(os, "O_TMPFILE", 0)
    if unnamed:
        try:
            os.close(os.open(directory, unnamed | os.O_WRONLY, 0o600))
            return
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.EISDIR):
                raise OutputError(f"{what} ({exc.strerror or exc}); choose another directory") from exc
    try:
        fd, probe = tempfile.mkstemp(prefix=prefix, suffix=".part", dir=directory)
    except OSError as exc:
        raise OutputError(f"{what} ({exc.strerror or exc}); choose another directory") from exc
    os.close(fd)
    os.unlink(probe)


@contextlib.contextmanager
def atomic_output(target: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file in the target's directory; on success fsync and rename onto the target.

    On any exception (or KeyboardInterrupt) the temporary file is removed and the target untouched;
    an OSError on the way (disk full, file system gone read-only) becomes an OutputError.
    """
    path = written_path(check_output_path(target, writable=False))  # its own temporary is the test
    if _special_file(path):
        with _written_through(path, mode) as handle:
            yield handle
        return
    # SIGTERM (which the CLI turns into an exception) is held off until the temporary file is under
    # the try below; otherwise one arriving just after mkstemp would leave the file behind
    held = _hold_termination()
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=temporary_prefix(path), suffix=_PART_SUFFIX, dir=path.parent)
    except OSError as exc:
        _release_termination(held)
        raise OutputError(f"{path}: cannot write in {path.parent} ({exc.strerror}).") from exc
    try:
        _release_termination(held)
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
        text_options = {} if "b" in mode else {"encoding": "utf-8", "newline": ""}
        with os.fdopen(fd, mode, **text_options) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        if isinstance(exc, OSError) and not isinstance(exc, RipcliError):
            raise OutputError(f"{path}: cannot write ({exc.strerror or exc}); nothing was written.") from exc
        raise
    _sync_directory(path.parent)


def _is_device_or_fifo(path: Path) -> bool:
    try:
        kind = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISCHR(kind) or stat.S_ISFIFO(kind)


def _special_file(path: Path) -> bool:
    """True when ``path`` (through any symlink) is a character device or a FIFO, which is written in
    place: a rename would replace the node itself (as root, ``-o /dev/null`` would replace /dev/null).
    Block devices and sockets are refused; a regular file, or nothing, is False."""
    try:
        kind = os.stat(path).st_mode
    except OSError:  # absent, or a dangling symlink: an ordinary new file
        return False
    if stat.S_ISCHR(kind) or stat.S_ISFIFO(kind):
        return True
    if stat.S_ISBLK(kind) or stat.S_ISSOCK(kind):
        what = "a block device" if stat.S_ISBLK(kind) else "a socket"
        raise OutputError(f"{path}: is {what}; ripcli writes regular files, character devices and FIFOs "
                          f"only (give a file name).")
    return False


@contextlib.contextmanager
def _written_through(path: Path, mode: str) -> Iterator[IO]:
    """Collect the output in memory; on success write it to the existing node, which stays what it is.

    Nothing reaches the node when the command fails; the node is opened without O_CREAT, and a
    regular file found there after all (replaced meanwhile) is refused rather than overwritten."""
    buffer = io.BytesIO()
    handle: IO = buffer if "b" in mode else io.TextIOWrapper(buffer, encoding="utf-8", newline="")
    yield handle
    handle.flush()
    data = memoryview(buffer.getvalue())
    try:
        fd = os.open(path, os.O_WRONLY | getattr(os, "O_NOCTTY", 0))
        try:
            if stat.S_ISREG(os.fstat(fd).st_mode):
                raise OutputError(f"{path}: became a regular file while ripcli ran; nothing was written.")
            while data:
                data = data[os.write(fd, data):]
        finally:
            os.close(fd)
    except OSError as exc:
        if isinstance(exc, RipcliError):
            raise
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc}).") from exc


def _hold_termination() -> bool:
    """Block SIGTERM for this thread (POSIX); True if it was blocked here and must be released."""
    if not hasattr(signal, "pthread_sigmask"):
        return False
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    return signal.SIGTERM not in previous


def _release_termination(held: bool) -> None:
    """Unblock SIGTERM again; a signal that arrived meanwhile is delivered now, inside the try."""
    if held:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})


def _sync_directory(directory: Path) -> None:
    """Make the rename itself durable (best effort: not every file system can fsync a directory)."""
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def read_errors(path: str | os.PathLike[str], error: type[Exception], *, what: str = "file",
                expected: str = "a file", end: str = "", action: str = "read") -> Iterator[None]:
    """While reading ``path``, turn the OSErrors a user can cause into one-line ``error``s.

    ``{path}: no such {what}``, ``{path}: is a directory, not {expected}``, ``{path}: cannot
    {action} (reason)``, each followed by ``end``.
    """
    try:
        yield
    except FileNotFoundError as exc:
        raise error(f"{path}: no such {what}{end}") from exc
    except IsADirectoryError as exc:
        raise error(f"{path}: is a directory, not {expected}{end}") from exc
    except OSError as exc:
        raise error(f"{path}: cannot {action} ({exc.strerror or exc}){end}") from exc


def read_bounded(path: str | os.PathLike[str], limit: int) -> bytes | None:
    """The bytes of ``path``, or None when it holds more than ``limit`` bytes.

    The size is checked before reading and at most ``limit + 1`` bytes are read, so a sparse
    1 GB file, /dev/zero or a growing file cost no more than the limit. OSErrors pass through.
    """
    with open(path, "rb") as handle:
        size = os.fstat(handle.fileno()).st_size
        if size > limit:
            return None
        # read(limit + 1) would allocate the whole limit up front (2 GiB for a log), which fails
        # under an address-space limit (ulimit -v); read what the file holds, then in pieces
        parts, total, want = [], 0, size + 1
        while total <= limit:
            part = handle.read(min(want, limit + 1 - total))
            if not part:
                break
            parts.append(part)
            total += len(part)
            want = 1 << 20
    if total > limit:
        return None
    return parts[0] if len(parts) == 1 else b"".join(parts)


READ_BLOCK = 1 << 20  # bytes one read of a stream asks for: no read allocates a whole limit up front
MAX_STDIN_BYTES = 2 * 1024**3  # like the largest input file ripcli reads


def read_at_most(read: Callable[[int], bytes], limit: int) -> bytes:
    """Up to ``limit`` bytes from ``read(n)`` (a stream's read, a decompressor's), in blocks of at most
    READ_BLOCK bytes until it gives no more: the one bounded reader of streams (stdin, decompressors)."""
    parts, total = [], 0
    while total < limit:
        part = read(min(READ_BLOCK, limit - total))
        if not part:
            break
        parts.append(part)
        total += len(part)
    return parts[0] if len(parts) == 1 else b"".join(parts)


def read_stdin_bounded(limit: int = MAX_STDIN_BYTES) -> bytes | None:
    """All of stdin's bytes, or None when it holds more than ``limit`` bytes (at most ``limit + 1`` read)."""
    data = read_at_most(sys.stdin.buffer.read, limit + 1)
    return None if len(data) > limit else data


def write_bytes_atomic(target: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``target`` atomically."""
    with atomic_output(target, "wb") as handle:
        handle.write(data)


def write_text_atomic(target: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` to ``target`` atomically."""
    write_bytes_atomic(target, text.encode("utf-8"))
