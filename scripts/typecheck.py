"""mypy on src/ against a baseline: fails on any error that mypy-baseline.txt does not list.

The baseline holds the errors of the code as it was when the checker came in (2026-12-21),
one per line without its line number, so that edits elsewhere in a file do not move them.
An error fixed leaves the baseline stale: ``--update`` rewrites it (do so in the fixing
commit). Usage: python scripts/typecheck.py [--update]
"""

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASELINE = ROOT / "mypy-baseline.txt"


def errors() -> Counter:
    run = subprocess.run([sys.executable, "-m", "mypy", "src", "--no-error-summary", "--no-pretty"],
                         cwd=ROOT, capture_output=True, text=True)
    if run.returncode not in (0, 1):  # 2: mypy itself failed
        sys.exit(run.stdout + run.stderr)
    found = (re.sub(r"^([^:]+):\d+(:\d+)?: ", r"\1: ", line) for line in run.stdout.splitlines())
    return Counter(line for line in found if ": error: " in line)


def main() -> int:
    now = errors()
    if "--update" in sys.argv:
        BASELINE.write_text("".join(f"{e}\n" for e in sorted(now.elements())))
        print(f"mypy-baseline.txt: {sum(now.values())} errors")
        return 0
    known = Counter(BASELINE.read_text().splitlines())
    new, fixed = now - known, known - now
    for e in sorted(new.elements()):
        print(f"new: {e}")
    if fixed:
        print(f"{sum(fixed.values())} baseline errors are fixed: run python scripts/typecheck.py --update")
    print(f"mypy: {sum(now.values())} errors, {sum(new.values())} new (baseline {sum(known.values())})")
    return 1 if new else 0


if __name__ == "__main__":
    sys.exit(main())
