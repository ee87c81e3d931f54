"""Progress bars for long work (rich), silent when disabled."""

from __future__ import annotations

import sys
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class Bar:
    def __init__(self, progress: Progress, task):
        self._progress, self._task = progress, task

    def advance(self, n: float = 1, **fields) -> None:
        """Move on by ``n``; keyword fields show after the bar (e.g. loss terms).

        Args:
            n: how far, in the bar's units.
            **fields: values by name, shown after the bar (floats to 4 significant digits); none: the last kept.
        """
        info = "  ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in fields.items())
        if fields:
            self._progress.update(self._task, advance=n, info=info)
        else:
            self._progress.update(self._task, advance=n)


@contextmanager
def progress_bar(description: str, total: float, unit: str = "", enabled: bool = True):
    """A rich progress bar while the ``with`` lasts: the count, time elapsed and eta, then ``Bar.advance``'s
    fields (160 columns wide where stdout is not a terminal).

    Args:
        description: the text before the bar.
        total: the count when done.
        unit: the text after the count ("episodes").
        enabled: False: nothing is shown.

    Yields:
        The ``Bar`` to advance.
    """
    columns = [TextColumn("{task.description}"), BarColumn(bar_width=24), MofNCompleteColumn(), TextColumn(unit),
               TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(), TextColumn("{task.fields[info]}")]
    # Not a terminal (a log, CI): rich would assume 80 columns and cut the loss terms off.
    console = None if sys.stdout.isatty() else Console(width=160)
    with Progress(*columns, console=console, disable=not enabled, transient=False) as progress:
        yield Bar(progress, progress.add_task(description, total=total, info=""))
