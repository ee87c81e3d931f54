"""The results of the tiny main job (tests/conftest.py's DEMO) that must not change when
code is reorganised: the data's arrays, the eval-model table, Table 1's episode values (its
statistics are derived from them) and box bumper's cells (but their ``stats``, derived from
their per-start values), and the disentanglement table. ``tests/golden.json`` holds them as recorded;
``python tests/golden.py DEMO_FOLDER > tests/golden.json`` records them again (only after
a change that is meant to change results, said in its commit)."""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

ARRAYS = ("obs", "actions", "rewards", "dones")


def machine() -> dict:
    """What the floats depend on: XLA compiles for the host's CPU features, so another CPU
    may round differently, and so may XLA without its optimisations (the tests' default,
    conftest.py); the results are checked bit for bit only where this matches."""
    import jax

    with open("/proc/cpuinfo") as fh:
        flags = next((ln for ln in fh if ln.startswith("flags")), "").split()
    out = {"jax": jax.__version__, "cpu_features": sorted(f for f in flags if f.startswith(("avx", "fma", "sse")))}
    if jax.config.read("jax_disable_most_optimizations"):
        out["xla_optimizations"] = False
    if os.environ.get("XLA_FLAGS"):
        out["xla_flags"] = os.environ["XLA_FLAGS"]
    return out


def digest(path: Path) -> str:
    """sha256 of a dataset's arrays (not its metadata, which may gain fields)."""
    h = hashlib.sha256()
    with np.load(path, allow_pickle=False) as f:
        for key in ARRAYS:
            h.update(np.ascontiguousarray(f[key]).tobytes())
    return h.hexdigest()


def results(folder: str | Path) -> dict:
    folder = Path(folder)
    read = lambda *p: json.loads(folder.joinpath(*p).read_text())  # noqa: E731
    eval_ = read("eval", "prediction_error.json")
    table = read("table1", "table1.json")
    bumper = read("box_bumper", "box_bumper.json")
    dis = read("box_bumper", "disentanglement.json")
    return {
        "machine": machine(),
        "data": {"predator_prey": digest(folder / "predator_prey.npz"),
                 "box_bumper": digest(folder / "box_bumper" / "conditional" / "data.npz")},
        "eval": {k: eval_[k] for k in ("per_step", "held_out", "gauges")},
        "table1": {"values": {prey: {row: {col: c.values for col, c in cells.items()}
                                     for row, cells in rows.items()} for prey, rows in table["cells"].items()},
                   "chase": {name: {k: v for k, v in c.items()} for name, c in
                                                      table["figure3"]["chase"].items()}},
        "box_bumper": {name: {k: v for k, v in m.items() if k != "stats"} for name, m in bumper["models"].items()},
        "disentanglement": [{k: v for k, v in m.items() if k not in ("run", "figure")} for m in dis["models"]],
    }


if __name__ == "__main__":
    json.dump(results(sys.argv[1]), sys.stdout, indent=1, sort_keys=True)
    print()
