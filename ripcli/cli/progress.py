"""A rich progress bar fed by the library's callbacks, shown only when stderr is a terminal."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from ripcli.cli.common import State


@contextmanager
def progress_callback(st: State) -> Iterator[Callable[[Any], None]]:
    """A callback taking objects with ``stage``, ``done``, ``total`` and ``detail``."""
    if not st.show_progress:
        yield lambda progress: None
        return
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeElapsedColumn(), console=st.stderr, transient=True)
    tasks: dict[str, Any] = {}

    def update(progress: Any) -> None:
        if progress.stage not in tasks:
            tasks[progress.stage] = bar.add_task(progress.stage, total=progress.total)
        bar.update(tasks[progress.stage], completed=progress.done, total=progress.total,
                   description=f"{progress.stage}: {progress.detail}" if progress.detail else progress.stage)

    with bar:
        yield update


@contextmanager
def counter(st: State, label: str, total: int) -> Iterator[Callable[[], None]]:
    """A bar counting finished items (``advance()`` each), in whatever order they finish."""
    if not st.show_progress:
        yield lambda: None
        return
    bar = Progress(TextColumn(label), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TimeElapsedColumn(), console=st.stderr, transient=True)
    with bar:
        task = bar.add_task(label, total=total)
        yield lambda: bar.advance(task)
