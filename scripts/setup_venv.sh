#!/usr/bin/env bash
# Create .venv (if missing) and install everything the package, its nodes and its tests need.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q -r requirements.txt -r requirements-ros.txt -r requirements-dev.txt
# The editable install's build prints setuptools notices; show them only if it fails.
log=$(mktemp)
if ! python -m pip install -q --no-deps -e . >"$log" 2>&1; then
  cat "$log" >&2
  rm -f "$log"
  exit 1
fi
rm -f "$log"
