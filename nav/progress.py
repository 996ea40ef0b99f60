"""Progress bars (rich) that disappear when not wanted (tests, workers). Here, not in sim/, so that
models/ (which never imports sim/) trains with the same bars."""
from __future__ import annotations

import contextlib
from typing import Iterator

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class _Silent:
    def add_task(self, *args, **kwargs) -> int:
        return 0

    def update(self, *args, **kwargs) -> None:
        pass

    def advance(self, *args, **kwargs) -> None:
        pass


@contextlib.contextmanager
def progress_bar(enabled: bool = True) -> Iterator[Progress | _Silent]:
    """A rich progress bar, or a do-nothing stand-in when `enabled` is false."""
    if not enabled:
        yield _Silent()
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:g}/{task.total:g}"),
                  TimeElapsedColumn(), TimeRemainingColumn(), transient=False) as bar:
        yield bar
