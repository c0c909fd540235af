#!/usr/bin/env bash
# The test suite from a fresh clone: a virtual environment with the project and pytest, then pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
if [ ! -x "$VENV/bin/pytest" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
fi
"$VENV/bin/python" -m pip install -q ".[test,hardware]"
"$VENV/bin/python" -m pytest -q "$@"
