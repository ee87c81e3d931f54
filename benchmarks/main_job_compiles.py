"""What the main job compiles: every XLA compilation of ``matsm demo`` (in this process), its
count and seconds against the job's wall time, the programs that took longest, and every
name compiled more than once (BENCHMARKS.md, "Compile once per structure").

    .venv/bin/python benchmarks/main_job_compiles.py --out runs/demo_compiles [matsm demo's arguments]

Writes OUT/compiles.json (every event) beside the demo's outputs, and prints the summary.
"""

import json
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> None:
    from matsm.cli import main as matsm
    from matsm.compiles import Compiles

    out = Path(argv[argv.index("--out") + 1]) if "--out" in argv else Path("runs/demo")
    t = time.perf_counter()
    with Compiles() as c:
        code = matsm(["demo", *argv])
    wall = time.perf_counter() - t
    out.mkdir(parents=True, exist_ok=True)
    (out / "compiles.json").write_text(json.dumps({"wall_s": wall, "events": c.events}))
    print(f"\nmatsm demo exited {code} after {wall:.0f} s")
    for stage in ("trace", "lower", "compile"):
        print(f"{stage:>8}: {len(c.of(stage)):5d} events, {c.seconds(stage):7.1f} s ({c.seconds(stage) / wall:.0%})")
    rows = c.by_name()
    print("\nlongest XLA compilations by name (count, seconds):")
    for name, n, s in rows[:15]:
        print(f"  {n:4d} {s:7.1f}  {name}")
    again = [(name, n, s) for name, n, s in rows if n > 1 and s / n > 0.5]
    print("\nnames compiled more than once, over 0.5 s each (count, seconds):")
    for name, n, s in again or [("(none)", 0, 0.0)]:
        print(f"  {n:4d} {s:7.1f}  {name}")


if __name__ == "__main__":
    main(sys.argv[1:])
