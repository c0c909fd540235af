#!/usr/bin/env bash
# The test suite from a fresh clone: a virtual environment with the project and pytest, Debian's
# Chromium for the browser tests of the 3D preview (installed with apt when missing and this runs
# as root; otherwise those tests are skipped with a note), then pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing Debian's chromium for the browser tests" >&2
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "note: no chromium (apt-get install chromium): the browser tests will be skipped" >&2
  fi
fi
if [ ! -x "$VENV/bin/pytest" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
fi
"$VENV/bin/python" -m pip install -q ".[test,hardware]"
"$VENV/bin/python" -m pytest -q "$@"
