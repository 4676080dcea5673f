#!/usr/bin/env bash
# The project's test command: install into .venv, lint, type-check, run the test suite
# (in file order; RANDOM_ORDER_SEED=<seed> shuffles it with pytest-random-order).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
. .venv/bin/activate
echo '== ruff'
ruff check uosc_ros test benchmarks tools scripts
echo '== mypy'
mypy
if [ -n "${RANDOM_ORDER_SEED:-}" ]; then
  # A shuffled run (pytest-random-order). Not CI's default yet: with the tests shuffled
  # across the classes of test_reliability.py, their class-scoped live nodes are set up
  # again and again and TestLockstep's transition test sees another test's leftovers.
  echo "== pytest (random order, seed $RANDOM_ORDER_SEED)"
  python -m pytest -q -p no:cacheprovider -p random_order \
    --random-order-seed="$RANDOM_ORDER_SEED" "$@"
else
  echo '== pytest (file order; RANDOM_ORDER_SEED=<n> shuffles)'
  python -m pytest -q -p no:cacheprovider "$@"
fi
