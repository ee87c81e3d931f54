"""One writer for every experiment's outputs: NAME.json, NAME.md, NAME.csv and figures,
each written atomically (``matsm.io.atomic_path``)."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Iterable
from pathlib import Path

from matsm.experiments.stats import jsonable
from matsm.io import atomic_path


def write(out: str | Path, name: str, result: dict, markdown: str, rows: list[list] | None = None,
          figures: Iterable[Callable] = ()) -> list[Path]:
    """The result as JSON, its markdown, ``rows`` as CSV and each figure, written in ``out``.

    Args:
        out: the folder.
        name: the files' stem (NAME.json, NAME.md, NAME.csv).
        result: the result (records as theirs: ``stats.jsonable``).
        markdown: the markdown.
        rows: the CSV's, a header then one list per line; None for no CSV.
        figures: functions figure(result, out) that draw and return a PNG path or a list of them.

    Returns:
        Every path written.
    """
    out = Path(out)
    paths = [out / f"{name}.json", out / f"{name}.md"]
    with atomic_path(paths[0]) as tmp:
        tmp.write_text(json.dumps(result, indent=2, default=jsonable))
    with atomic_path(paths[1]) as tmp:
        tmp.write_text(markdown)
    if rows is not None:
        paths.append(out / f"{name}.csv")
        with atomic_path(paths[-1]) as tmp, open(tmp, "w", newline="") as fh:
            csv.writer(fh).writerows(rows)
    for figure in figures:
        drawn = figure(result, out)
        paths += drawn if isinstance(drawn, list) else [drawn]
    return paths
