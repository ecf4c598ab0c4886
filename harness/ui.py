"""Terminal output shared by the commands and the library entry points: consoles and
progress bars for work longer than a few seconds. Imports no stage of the package."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator


def console(stderr: bool = True, quiet: bool = False):
    """A rich console; logs and pipes get a wide one instead of 80 squeezed columns."""
    from rich.console import Console

    c = Console(stderr=stderr, quiet=quiet)
    return c if c.is_terminal else Console(stderr=stderr, quiet=quiet, width=160)


@contextlib.contextmanager
def progress_task(con, description: str, total: int | None = None,
                  unit: str = "") -> Iterator[Callable[[int, int], None]]:
    """A progress bar on ``con`` (``None``: silent); yields ``update(done, total)``."""
    if con is None or getattr(con, "quiet", False):
        yield lambda done, total: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    cols = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn(unit), TimeElapsedColumn(), TimeRemainingColumn()]
    with Progress(*cols, console=con, transient=False) as prog:
        task = prog.add_task(description, total=total)

        def update(done: int, tot: int) -> None:
            prog.update(task, completed=done, total=tot)

        yield update
