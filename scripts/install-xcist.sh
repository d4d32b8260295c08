#!/usr/bin/env bash
# Install XCIST (gecatsim, BSD-3), the CT simulator of the ct target, into the Python given as $1
# (default: python). Its published source package builds its C library with scripts that have
# Windows line endings, which bash on Linux refuses; they are converted before `pip install`.
set -euo pipefail
PY="${1:-python}"
VERSION=1.6.9
if "$PY" -c "import gecatsim, importlib.metadata as m; assert m.version('gecatsim') == '$VERSION'" 2>/dev/null; then
  exit 0
fi
# its C library is compiled at install: a C compiler and make (Debian: build-essential)
if ! command -v make >/dev/null || ! command -v gcc >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && apt-get install -y -qq build-essential >/dev/null
  else
    echo "error: XCIST needs gcc and make to build; install build-essential" >&2; exit 1
  fi
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
echo "installing XCIST (gecatsim $VERSION)" >&2
"$PY" -m pip download -q --no-deps --no-binary :all: "gecatsim==$VERSION" -d "$work" >"$work/log" 2>&1 \
  || { cat "$work/log" >&2; exit 1; }
tar -xzf "$work/gecatsim-$VERSION.tar.gz" -C "$work"
find "$work/gecatsim-$VERSION/gecatsim/clib_build" -type f \
  \( -name BuildLinux64 -o -name 'Makefile*' -o -name 'MakeVariables*' \) -exec sed -i 's/\r$//' {} +
"$PY" -m pip install -q "$work/gecatsim-$VERSION" >"$work/log" 2>&1 || { cat "$work/log" >&2; exit 1; }
