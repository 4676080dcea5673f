#!/usr/bin/env bash
# Create .venv-tsid (the TSID peer's interpreter, see uosc_ros/peers/tsid_server.py).
# TSID 1.7.1 is built against Pinocchio 3.4, the package runs on Pinocchio 4, so TSID
# lives in its own virtual environment. Idempotent: does nothing when the env works.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${UOSC_TSID_VENV:-.venv-tsid}
PY=${PYTHON:-python3}
# The versions known to install and import together (tsid 1.7.1 needs urdfdom < 5 and
# tinyxml2 < 11 at run time; the rest is what pip resolved when these pins were found).
PINS=(
  'tsid==1.7.1'
  'pin==3.4.0'
  'eigenpy==3.10.3'
  'coal-library==3.0.1'
  'cmeel-urdfdom==4.0.1'
  'cmeel-tinyxml2==10.0.0'
  'numpy>=1.26,<2.4'
)
check() {
  "$VENV/bin/python" -c 'import tsid.tsid_pywrap, pinocchio, numpy
assert pinocchio.__version__ == "3.4.0", pinocchio.__version__' >/dev/null 2>&1
}
if [ -x "$VENV/bin/python" ] && check; then
  exit 0
fi
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q "${PINS[@]}" 2>&1 | grep -v '^WARNING: Location' || true
if ! check; then
  echo "setup_tsid_env.sh: $VENV was built but 'import tsid.tsid_pywrap' fails:" >&2
  "$VENV/bin/python" -c 'import tsid.tsid_pywrap' >&2 || true
  exit 1
fi
echo "setup_tsid_env.sh: TSID ready in $VENV"
