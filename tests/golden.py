"""The results of the tiny main job (tests/conftest.py's DEMO) that must not change when
code is reorganised: the data's arrays, the eval-model table, Table 1's episode values (its
statistics are derived from them) and box bumper's cells (but their ``stats``, derived from
their per-start values), and the disentanglement table.

``tests/golden.json`` holds them as recorded, with the XLA target they were recorded on
(``target``). ``python tests/golden.py DEMO_FOLDER > tests/golden.json`` records them again
(only after a change that is meant to change results, said in its commit)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

ARRAYS = ("obs", "actions", "rewards", "dones")
# The spread of the recorded floats across machines, measured under the tests' XLA flags (conftest.py):
# an Intel Xeon (skylake-avx512) against an AMD EPYC (znver4), the same jax. The data, the eval-model
# table, Table 1's values and the disentanglement table were equal bit for bit; box bumper's costs
# and distances differed by up to 2.4e-6 relative (achieved cost 30.15149279 against 30.15149286).
# The tolerance is 40 times that; near-zero values (a frozen latent's spread, 5e-15) get the absolute one.
RTOL, ATOL = 1e-4, 1e-8
TRIPLE = re.compile(rb"(x86_64|aarch64|arm64|i686)(-[\w.]+)+")


def target() -> dict:
    """What the floats depend on: the jax version, the CPU that XLA compiles for (LLVM's CPU name
    and its enabled features, read from a compiled executable's ``xla.CpuTopologyProto``: target
    triple, then CPU name, then features), and whether XLA optimises (off in the tests, conftest.py)
    and with which flags."""
    import jax
    import jax.numpy as jnp
    from jax.extend.backend import get_backend

    exe = jax.jit(lambda x: x + 1).lower(jnp.ones(2)).compile().runtime_executable()
    blob = get_backend().serialize_executable(exe)
    found = TRIPLE.search(blob)
    cpu, features = fields(blob, found.end(), 2) if found else ("unknown", "")
    return {"jax": jax.__version__, "cpu": cpu, "features": sorted(f for f in features.split(",") if f.startswith("+")),
            "xla_optimizations": not jax.config.read("jax_disable_most_optimizations"),
            "xla_flags": " ".join(sorted(os.environ.get("XLA_FLAGS", "").split()))}


def fields(blob: bytes, at: int, n: int) -> list[str]:
    """The ``n`` length-delimited protobuf fields (tag, varint length, bytes) from ``at``, as text."""
    out = []
    for _ in range(n):
        at += 1  # the field's tag
        size = shift = 0
        while True:
            byte = blob[at]
            at += 1
            size |= (byte & 0x7F) << shift
            shift += 7
            if byte < 0x80:
                break
        out.append(blob[at:at + size].decode())
        at += size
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
        "data": {"predator_prey": digest(folder / "predator_prey.npz"),
                 "box_bumper": digest(folder / "box_bumper" / "conditional" / "data.npz")},
        "eval": {k: eval_[k] for k in ("per_step", "held_out", "gauges")},
        "table1": {"values": {prey: {row: {col: c["values"] for col, c in cells.items()}
                                     for row, cells in rows.items()} for prey, rows in table["cells"].items()},
                   "chase": table["figure3"]["chase"]},
        "box_bumper": {name: {k: v for k, v in m.items() if k != "stats"} for name, m in bumper["models"].items()},
        "disentanglement": [{k: v for k, v in m.items() if k not in ("run", "figure")} for m in dis["models"]],
    }


def differences(now, recorded, path: str = "") -> list[str]:
    """Where ``now`` departs from ``recorded`` by more than the spread across machines: floats
    beyond RTOL/ATOL, anything else (digests, counts, shapes, booleans, names) at all."""
    if isinstance(recorded, dict) and isinstance(now, dict):
        if now.keys() != recorded.keys():
            return [f"{path}: keys {sorted(now)} against {sorted(recorded)}"]
        return [d for k in recorded for d in differences(now[k], recorded[k], f"{path}/{k}")]
    if isinstance(recorded, list) and isinstance(now, list):
        if len(now) != len(recorded):
            return [f"{path}: {len(now)} items against {len(recorded)}"]
        return [d for i, (a, b) in enumerate(zip(now, recorded)) for d in differences(a, b, f"{path}[{i}]")]
    if isinstance(recorded, float) and isinstance(now, (int, float)) and not isinstance(now, bool):
        same = math.isclose(now, recorded, rel_tol=RTOL, abs_tol=ATOL) or (math.isnan(now) and math.isnan(recorded))
        return [] if same else [f"{path}: {now!r} against {recorded!r}"]
    return [] if now == recorded and type(now) is type(recorded) else [f"{path}: {now!r} against {recorded!r}"]


if __name__ == "__main__":
    import conftest  # noqa: F401  (the tests' XLA flags, before jax)

    json.dump({"target": target(), "results": results(sys.argv[1])}, sys.stdout, indent=1, sort_keys=True)
    print()
