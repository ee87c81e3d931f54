#!/usr/bin/env bash
# The checks beyond the tests: lint (ruff), types (mypy on src/, every function body checked), and the
# docs site built with --strict (every link and cross-reference resolved). CI runs it after the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh check
.venv/bin/ruff check src tests benchmarks scripts
.venv/bin/python -m mypy src
.venv/bin/python scripts/readme_links.py
# not --quiet: it silences the warnings that --strict counts (a docstring naming a parameter that the
# signature lacks passed so); its INFO lines shown only when it fails
if ! docs=$(NO_MKDOCS_2_WARNING=1 .venv/bin/mkdocs build --strict --site-dir "$(mktemp -d)" 2>&1); then
    echo "$docs" | grep -v -e "^INFO" -e "^  - "
    exit 1
fi
echo "checks passed"
