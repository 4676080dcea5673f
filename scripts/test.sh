#!/usr/bin/env bash
# The project's test command: install into .venv, lint, type-check, run the test suite in a
# random order (pytest-random-order: the files shuffled, and the tests within each file).
# The seed is printed; RANDOM_ORDER_SEED=<seed> runs that order again.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
. .venv/bin/activate
echo '== ruff'
ruff check uosc_ros test benchmarks tools scripts
echo '== mypy'
mypy
seed="${RANDOM_ORDER_SEED:-$(python -c 'import random; print(random.randrange(1, 10**6))')}"
echo "== pytest (random order, seed $seed; again: RANDOM_ORDER_SEED=$seed scripts/test.sh)"
python -m pytest -q -p no:cacheprovider -p random_order --random-order-seed="$seed" "$@"
