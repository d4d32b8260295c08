#!/usr/bin/env bash
# Run the tests (installs what they need into .venv first).
#   ./test.sh          the fast unit tests (the default tier, a few minutes)
#   ./test.sh --all    every tier: also the slow tests and the workflow runs (what CI runs)
# Other arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")"
source scripts/setup-env.sh
if [ "${1:-}" = "--all" ]; then
  shift
  exec python -m pytest -q -m "" "$@"
fi
exec python -m pytest -q "$@"
