#!/usr/bin/env bash
# The project's test command: install into .venv, lint, type-check, run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
. .venv/bin/activate
echo '== ruff'
ruff check uosc_ros test benchmarks tools scripts
echo '== mypy'
mypy
echo '== pytest'
python -m pytest -q -p no:cacheprovider "$@"
