#!/usr/bin/env bash
# The project's test command: install into .venv, lint, type-check, run the test suite
# in a random order whose seed it prints (RANDOM_ORDER_SEED=<seed> repeats one, =off: file order).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
. .venv/bin/activate
echo '== ruff'
ruff check uosc_ros test benchmarks tools scripts
echo '== mypy'
mypy
# Shuffled (pytest-random-order: the files, and the tests within each file) with a seed of
# its own each run unless RANDOM_ORDER_SEED gives one; RANDOM_ORDER_SEED=off keeps file order.
seed=${RANDOM_ORDER_SEED:-$(( (RANDOM * 32768 + RANDOM) % 1000000 ))}
if [ "$seed" = off ]; then
  echo '== pytest (file order)'
  python -m pytest -q -rfER -p no:cacheprovider "$@"
else
  echo "== pytest (random order, seed $seed: RANDOM_ORDER_SEED=$seed repeats this order)"
  python -m pytest -q -rfER -p no:cacheprovider -p random_order --random-order-seed="$seed" "$@"
fi
echo '== mutation check (CI subset: each mutation must fail its tests)'
python tools/mutation_check.py --subset ci
