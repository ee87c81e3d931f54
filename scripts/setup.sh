#!/usr/bin/env bash
# Create .venv if needed and install matsm into it with the tested versions (constraints.txt).
# Usage: scripts/setup.sh [EXTRA]   e.g. "test" also installs the test dependencies.
# Re-running is cheap: nothing is installed when pyproject.toml and constraints.txt are unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."
extra=${1:-}
python=${PYTHON:-$(command -v python3.11 || command -v python3)}
[ -x .venv/bin/python ] || "$python" -m venv .venv
stamp=.venv/.matsm-installed-${extra:-base}
want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "installing matsm${extra:+[$extra]} into .venv (first run: a few minutes)"
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".${extra:+[$extra]}"
  echo "$want" > "$stamp"
fi
