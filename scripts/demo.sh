#!/usr/bin/env bash
# One command from a fresh machine to a running demo: both nodes, a shoulder-pitch failure
# after a second, the disturbance terms of eq. 25 printed live.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
. .venv/bin/activate
exec python -m uosc_ros.nodes.demo "$@"
