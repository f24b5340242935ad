"""Pools: one task per item (a log, a behaviour), here, in local processes, or on an existing Dask cluster.

Only the pools: the log lists and manifests that name the items are read by ripcli.io.manifest, and
the tasks are the callers' (ripcli.api.characterise's fits, recognise's scores).

Boundary module (no click, no rich). ``Pool.map(task, items, shared)`` runs ``task(item, shared)``
for every item and yields the results **in input order**, keeping at most ``window`` items in
flight or waiting for an earlier one, so memory stays flat however many items there are.
``shared`` (the models, say) travels once per worker: by the initializer of a local process, or
scattered to every Dask worker; items (log paths) travel one per task, and the workers read the
files themselves (shared storage, as on a cluster).

Which pool: ``open_pool(jobs, scheduler)``. The task must be a module-level function (it travels
by reference) and the same function runs whatever the pool, so results are identical by
construction. A task that raises is that item's failure (``on_error`` turns it into the item's
result); a Dask worker that dies is Dask's to handle (its tasks are rescheduled on the others),
and leaving ``map`` early (Ctrl-C, an error) cancels every task still pending.

Dask (``distributed``) is imported only when a scheduler address is given: it is the optional
``ripcli[dask]`` extra.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ripcli.errors import RipcliError, first_line

INSTALL_DASK = "pip install 'ripcli[dask]'"
CONNECT_TIMEOUT = 10.0  # s, to reach the scheduler and for a first worker to be there
TASKS_PER_THREAD = 8    # window per worker thread: enough queued that no worker waits on the client
# distributed keeps the last ``low-level-log-length`` (1000) batches a client sent the scheduler, for
# debugging comms; a batch is every message of a 10-ms interval, so with short tasks that is 10^4
# submit/release messages (about 1 KiB each) before the log is full. A batch run needs few of them.
CLIENT_MESSAGE_LOG = 16


class ClusterError(RipcliError):
    """The Dask cluster cannot be used: not installed, unreachable, no workers, or another ripcli."""


# --------------------------------------------------------------------------------------- lists of logs

class Pool:
    """Where tasks run; ``map`` is the same for every pool, the subclasses say how to submit and wait."""

    window = 1

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the pool's resources (workers, connections)."""

    def map(self, task: Callable[[Any, Any], Any], items: Iterable[Any], shared: Any, *,
            on_done: Callable[[int, Any], None] | None = None,
            on_error: Callable[[Any, BaseException], Any] | None = None) -> Iterator[Any]:
        """``task(item, shared)`` for every item, yielded in input order.

        ``on_done(index, result)`` is called as each item finishes, in whatever order they finish
        (progress, or writing a file as soon as it is ready). ``on_error(item, exc)`` turns a task's
        exception into that item's result; without it the exception ends the run.
        """
        handle = self._share(shared)
        pending: dict[Any, tuple[int, Any]] = {}
        ready: dict[int, Any] = {}
        todo = iter(enumerate(items))
        exhausted, next_out = False, 0
        try:
            while True:
                while not exhausted and len(pending) + len(ready) < self.window:
                    entry = next(todo, None)
                    if entry is None:
                        exhausted = True
                        break
                    index, item = entry
                    pending[self._submit(task, item, handle, index)] = entry
                while next_out in ready:
                    yield ready.pop(next_out)
                    next_out += 1
                if not pending:
                    if exhausted:
                        return
                    continue
                for future, outcome in self._wait(pending):
                    index, item = pending.pop(future)
                    result = self._result(future, outcome, item, on_error)
                    if on_done is not None:
                        on_done(index, result)
                    ready[index] = result
        finally:
            if pending:
                self._cancel(list(pending))

    # what a subclass provides

    def _share(self, shared: Any) -> Any:
        raise NotImplementedError

    def _submit(self, task: Callable[[Any, Any], Any], item: Any, handle: Any, index: int) -> Any:
        raise NotImplementedError

    def _wait(self, pending: dict[Any, Any]) -> list[tuple[Any, Any]]:
        """(future, outcome) for at least one finished future; outcome is the future itself here."""
        done, _ = concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)
        return [(future, future) for future in done]

    def _result(self, future: Any, outcome: Any, item: Any,
                on_error: Callable[[Any, BaseException], Any] | None) -> Any:
        try:
            return outcome.result()
        except concurrent.futures.process.BrokenProcessPool as exc:
            raise RipcliError(f"a worker process died ({exc}); the run is abandoned") from exc
        except Exception as exc:
            if on_error is None:
                raise
            return on_error(item, exc)

    def _cancel(self, futures: list[Any]) -> None:
        for future in futures:
            future.cancel()


class SerialPool(Pool):
    """Every task in this process, one at a time (``--jobs 1``)."""

    def _share(self, shared: Any) -> Any:
        return shared

    def _submit(self, task: Callable[[Any, Any], Any], item: Any, handle: Any, index: int) -> Any:
        future: concurrent.futures.Future = concurrent.futures.Future()
        try:
            future.set_result(task(item, handle))
        except Exception as exc:  # noqa: BLE001 - the item's failure, handed to on_error like a worker's
            future.set_exception(exc)
        return future


_SHARED: dict[str, Any] = {}


def _keep_shared(shared: Any) -> None:
    _SHARED["shared"] = shared


def _call_with_shared(task: Callable[[Any, Any], Any], item: Any) -> Any:
    return task(item, _SHARED["shared"])


class ProcessPool(Pool):
    """``jobs`` local worker processes (``--jobs N``); ``shared`` reaches each once, by its initializer."""

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs
        self.window = TASKS_PER_THREAD * jobs
        self.executor: concurrent.futures.ProcessPoolExecutor | None = None

    def _share(self, shared: Any) -> Any:
        self.close()
        self.executor = concurrent.futures.ProcessPoolExecutor(
            max_workers=self.jobs, initializer=_keep_shared, initargs=(shared,))
        return None

    def _submit(self, task: Callable[[Any, Any], Any], item: Any, handle: Any, index: int) -> Any:
        assert self.executor is not None
        return self.executor.submit(_call_with_shared, task, item)

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(wait=True, cancel_futures=True)
            self.executor = None


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ClusterError(f"--scheduler needs Dask's distributed package, which is not installed "
                           f"({INSTALL_DASK})") from exc
    return distributed


class DaskPool(Pool):
    """The workers of an existing Dask cluster, reached through its scheduler (``--scheduler``).

    The shared value is scattered to every worker once (``broadcast``); each item is one task, keyed
    ``ripcli-<run>-<index>`` so the dashboard shows whose tasks they are. Dask reschedules the tasks
    of a worker that dies; a task whose workers keep dying (Dask's ``allowed-failures``) fails as
    that item's ``KilledWorker``. Every worker must run the client's ripcli version.
    """

    def __init__(self, address: str, *, timeout: float | None = None) -> None:
        timeout = CONNECT_TIMEOUT if timeout is None else timeout
        self.distributed = _import_distributed()
        self.address = address
        # distributed logs connection chatter (a worker lost, a retry, a task rescheduled) at WARNING
        # and ERROR, through handlers of its own on "distributed" and "distributed.client" (which do
        # not propagate): the client's messages are ripcli's own, so only CRITICAL ones get through
        # while the pool is open (every such logger, not the parent only: a child's level is its own)
        self._levels = _quiet_loggers(("distributed", "tornado"))
        # for the pool's lifetime: the setting is read whenever the client (re)connects
        import dask.config  # distributed's own dependency

        self._config: Any = dask.config.set({"distributed.admin.low-level-log-length": CLIENT_MESSAGE_LOG})
        try:
            self.client = self._connect(timeout)
            self._check_workers(timeout)
        except BaseException:
            self.close()
            raise
        self.window = max(64, TASKS_PER_THREAD * sum(self.client.nthreads().values()))
        self.run_id = uuid.uuid4().hex[:8]
        self.completed: Any = None

    def _connect(self, timeout: float) -> Any:
        """A client of the scheduler, once ``_check_scheduler`` has seen it answer as one."""
        _check_scheduler(self.address, timeout)
        try:
            return self.distributed.Client(self.address, timeout=timeout, set_as_default=False)
        except (OSError, ValueError) as exc:  # TimeoutError is an OSError
            raise _unreachable(self.address, _first_line(exc)) from exc

    def _check_workers(self, timeout: float) -> None:
        import importlib.metadata  # here, not at import: it costs ~0.1 s of every command's start

        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except TimeoutError as exc:
            raise ClusterError(f"{self.address}: no Dask worker joined the scheduler within {timeout:g} s "
                               "(start some: dask worker ADDRESS)") from exc
        mine = importlib.metadata.version("ripcli")
        try:
            versions = self.client.run(importlib.metadata.version, "ripcli")
        except importlib.metadata.PackageNotFoundError as exc:
            raise ClusterError(f"{self.address}: ripcli is not installed on every Dask worker "
                               f"(install ripcli {mine} where the workers run)") from exc
        for worker, version in sorted(versions.items()):
            if version != mine:
                raise ClusterError(f"{worker}: the Dask worker has ripcli {version}, this client {mine} "
                                   f"(install ripcli {mine} on every worker: results must not depend "
                                   "on where they ran)")

    def _share(self, shared: Any) -> Any:
        self.completed = self.distributed.as_completed(loop=self.client.loop, with_results=True,
                                                       raise_errors=False)
        [future] = self.client.scatter([shared], broadcast=True, hash=False)
        return future

    def _submit(self, task: Callable[[Any, Any], Any], item: Any, handle: Any, index: int) -> Any:
        future = self.client.submit(task, item, handle, key=f"ripcli-{self.run_id}-{index}")
        self.completed.add(future)
        return future

    def _wait(self, pending: dict[Any, Any]) -> list[tuple[Any, Any]]:
        return self.completed.next_batch(block=True)

    def _result(self, future: Any, outcome: Any, item: Any,
                on_error: Callable[[Any, BaseException], Any] | None) -> Any:
        if future.status == "cancelled" or isinstance(outcome, BaseException):
            # cancelled by someone else: the scheduler was lost, restarted or shut down
            raise ClusterError(f"{self.address}: the Dask scheduler cancelled the run "
                               f"({_first_line(outcome) if isinstance(outcome, BaseException) else 'cancelled'})")
        if future.status == "error":
            exc = outcome[1]  # (type, exception, traceback): the task raised, or its workers kept dying
            if on_error is None:
                raise exc
            return on_error(item, exc)
        return outcome

    def _cancel(self, futures: list[Any]) -> None:
        with contextlib.suppress(Exception):  # leaving anyway; a scheduler gone away cancels them too
            self.client.cancel(futures, force=True)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        self._restore()

    def _restore(self) -> None:
        if self._config is not None:
            self._config.__exit__(None, None, None)
            self._config = None
            for name, level in self._levels.items():
                logging.getLogger(name).setLevel(level)


def _quiet_loggers(prefixes: tuple[str, ...]) -> dict[str, int]:
    """Set every logger under ``prefixes`` (those that exist now) to CRITICAL; their levels before."""
    names = {name for name in logging.Logger.manager.loggerDict
             if any(name == prefix or name.startswith(prefix + ".") for prefix in prefixes)}
    levels = {}
    for name in sorted(names | set(prefixes)):
        logger = logging.getLogger(name)
        levels[name] = logger.level
        logger.setLevel(logging.CRITICAL)
    return levels


def _check_scheduler(address: str, timeout: float) -> None:
    """A ClusterError unless ``address`` accepts a connection and answers Dask's handshake in time.

    distributed's own connect retries a refused port for the whole timeout, waits for a handshake
    without any deadline (a port that accepts and never answers hung it forever), and reads
    another protocol's first bytes as a frame length (an HTTP server: a MemoryError).
    """
    import socket

    from distributed.comm import get_address_host_port

    try:
        host, port = get_address_host_port(address)
    except ValueError as exc:
        raise ClusterError(f"{address}: not a Dask scheduler address ({_first_line(exc)}); "
                           "give tcp://host:8786") from exc
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except TimeoutError as exc:
        raise _unreachable(address, f"no answer within {timeout:g} s") from exc
    except ConnectionRefusedError as exc:
        raise _unreachable(address, "connection refused") from exc
    except socket.gaierror as exc:
        raise _unreachable(address, f"unknown host {host!r}") from exc
    except OSError as exc:
        raise _unreachable(address, exc.strerror or _first_line(exc)) from exc
    _check_handshake(address, timeout)


def _check_handshake(address: str, timeout: float) -> None:
    """Dask's handshake with ``address``, on a connection of its own, within ``timeout``."""
    import asyncio

    from distributed.comm import connect

    async def handshake() -> None:
        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
        await comm.close()

    try:
        asyncio.run(handshake())
    except TimeoutError as exc:
        raise _unreachable(address, f"it accepts connections but sent no Dask handshake within {timeout:g} s"
                           ) from exc
    except OSError as exc:  # the connection closed, reset, ...
        raise _unreachable(address, _first_line(exc)) from exc
    except Exception as exc:  # noqa: BLE001 - any other answer (bytes misread as a frame) is not Dask's
        raise ClusterError(f"{address} is not a Dask scheduler (it answered in another protocol); give the "
                           "scheduler's port (tcp://host:8786), not its dashboard's (8787) or another server's"
                           ) from exc


def _unreachable(address: str, reason: str) -> ClusterError:
    return ClusterError(f"{address}: cannot reach a Dask scheduler ({reason}); "
                        "check the address (tcp://host:8786) and that the scheduler runs")


def open_pool(jobs: int = 1, scheduler: str | None = None) -> Pool:
    """The pool for ``--scheduler ADDRESS`` (a Dask cluster), else ``--jobs N`` local processes."""
    if scheduler:
        return DaskPool(scheduler)
    return SerialPool() if jobs <= 1 else ProcessPool(jobs)


def is_killed_worker(exc: BaseException) -> bool:
    """True for Dask's KilledWorker: every worker that ran the task died while running it."""
    return type(exc).__name__ == "KilledWorker"


def _first_line(exc: BaseException) -> str:
    return first_line(exc, 200)
