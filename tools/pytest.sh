#!/usr/bin/env bash
# Runs the Python (pymavlink / MAVProxy / MAVSDK) tests against the real vehicle:
#   tools/pytest.sh [pytest args...]
# 1. tools/setup-python.sh (the .venv, idempotent), 2. cargo build --release --bin gustpilot,
# 3. .venv/bin/python -m pytest tests/pymavlink tests/tools -v "$@".
# Exits with pytest's status; "no tests collected" (pytest's 5) is a failure too.
set -euo pipefail
cd "$(dirname "$0")/.."

tools/setup-python.sh
cargo build --release --bin gustpilot

export GUSTPILOT_BIN="${GUSTPILOT_BIN:-$PWD/target/release/gustpilot}"
set +e
.venv/bin/python -m pytest tests/pymavlink tests/tools -v "$@"
rc=$?
set -e
if [[ $rc -eq 5 ]]; then
    echo "tools/pytest.sh: pytest collected no tests (exit 5): failing" >&2
fi
exit "$rc"
