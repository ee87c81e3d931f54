"""What users run is what is checked: the tests marked ``defaults`` (resume after a kill, chunk
invariance, the host runner against the compiled one, fast decoding against its definition) run
here with XLA's own optimisations and CPU emitters, not the fast flags of the other tests
(conftest.py), by pytest in a subprocess whose environment holds none of the session's JAX and
XLA settings and a compilation cache of its own."""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MARKED = ("tests/test_data.py", "tests/test_maddpg.py", "tests/test_planning.py", "tests/test_train.py")


def test_the_claims_hold_with_xlas_defaults(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "XLA_", "PYTEST_"))}
    env |= {"MATSM_TESTS_XLA": "defaults", "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-m", "pytest", "-m", "defaults", "-n", "0", "-q", "-p", "no:cacheprovider",
                           *MARKED], cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    counts = dict((k, int(n)) for n, k in re.findall(r"(\d+) (passed|failed|skipped|deselected)", done.stdout))
    assert counts.get("passed", 0) >= 8 and not counts.get("skipped"), done.stdout[-2000:]  # every marked test
