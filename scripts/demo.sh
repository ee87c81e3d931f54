#!/usr/bin/env bash
# The main job on a small default: see README.md. Extra arguments go to `matsm demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/matsm demo "$@"
