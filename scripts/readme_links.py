"""Every relative link of the README, BENCHMARKS.md and CHANGELOG.md names a file of the repository
(the docs site checks its own pages' links: mkdocs build --strict)."""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
broken = [f"{name}: {target}" for name in ("README.md", "BENCHMARKS.md", "CHANGELOG.md")
          for target in re.findall(r"\]\(([^)\s#]+)[^)]*\)", (ROOT / name).read_text())
          if "://" not in target and not (ROOT / target).exists()]
print("\n".join(f"broken link: {b}" for b in broken) or "README links resolve")
sys.exit(1 if broken else 0)
