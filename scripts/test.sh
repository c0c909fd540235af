#!/usr/bin/env bash
# The test suite from a fresh clone: a virtual environment with the project and pytest, Debian's
# Chromium for the browser tests of the 3D preview and ArgyllCMS (argyll) for the ink
# calibration's ICC profile (installed with apt when missing and this runs as root; otherwise
# those tests are skipped with a note), then pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
missing=""
command -v chromium >/dev/null 2>&1 || missing="$missing chromium"
command -v colprof >/dev/null 2>&1 || missing="$missing argyll"
if [ -n "$missing" ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing Debian's$missing for the browser tests and the ink calibration's ICC profile" >&2
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
  else
    echo "note: no$missing (apt-get install$missing): the browser tests and the ICC profile test will be skipped" >&2
  fi
fi
if [ ! -x "$VENV/bin/pytest" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
fi
"$VENV/bin/python" -m pip install -q ".[test,hardware]"
"$VENV/bin/python" -m pytest -q "$@"
