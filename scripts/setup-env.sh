#!/usr/bin/env bash
# Create .venv (Python >= 3.11) and install bonepipe with its dependencies from pyproject.toml.
# Sourced by run.sh and test.sh; safe to run again (it only installs what changed).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-python3}"
VENV="$ROOT/.venv"
if [ ! -x "$VENV/bin/python" ]; then
  if ! "$PY" -m venv "$VENV" 2>/dev/null; then
    # Debian's python3 ships venv separately
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
      rm -rf "$VENV"; "$PY" -m venv "$VENV"
    else
      echo "error: cannot create a virtual environment; install python3-venv" >&2; exit 1
    fi
  fi
fi
stamp="$VENV/.bonepipe-installed"
if [ ! -f "$stamp" ] || [ "$ROOT/pyproject.toml" -nt "$stamp" ]; then
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
  "$VENV/bin/python" -m pip install -q -e "$ROOT[test,dev,cluster]"
  touch "$stamp"
fi
# XCIST (the ct target's CT simulator) needs its build scripts fixed first: not a plain pip dependency
"$ROOT/scripts/install-xcist.sh" "$VENV/bin/python"
export PATH="$VENV/bin:$PATH"
