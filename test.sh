#!/usr/bin/env bash
# Run the test suite (installs what it needs into .venv first).
set -euo pipefail
cd "$(dirname "$0")"
source scripts/setup-env.sh
exec python -m pytest -q "$@"
