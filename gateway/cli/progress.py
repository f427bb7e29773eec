"""One progress bar for every long command (rich), on stderr, only in a terminal."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any, Protocol


class Update(Protocol):
    def __call__(self, completed: float, **info: Any) -> None: ...


def _nothing(completed: float, **info: Any) -> None:
    """Piped, or asked for JSON: no bar."""


@contextlib.contextmanager
def progress(
    description: str, total: float | None, unit: str = "", *, show: bool | None = None
) -> Iterator[Update]:
    """A bar with its total and ETA (a spinner and a count when the total is unknown);
    ``show`` defaults to stderr being a terminal. Yields ``update(completed, **info)``,
    the ``info`` shown beside the bar as ``name value, ...``."""
    if show is None:
        show = sys.stderr.isatty()
    if not show:
        yield _nothing
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        Progress,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    count = "{task.completed:,.0f}" + (f" {unit}" if unit else "")
    columns = [TextColumn("{task.description}")]
    if total is None:
        columns = [SpinnerColumn(), *columns, TextColumn(count)]
    else:
        columns += [BarColumn(), TextColumn(count + " of {task.total:,.0f}")]
    columns += [TextColumn("{task.fields[info]}"), TimeElapsedColumn()]
    if total is not None:
        columns.append(TimeRemainingColumn())
    bar = Progress(*columns, console=Console(stderr=True), transient=True)
    with bar:
        task = bar.add_task(description, total=total, info="")

        def update(completed: float, **info: Any) -> None:
            text = ", ".join(f"{name} {value}" for name, value in info.items())
            bar.update(task, completed=completed, info=text)

        yield update
