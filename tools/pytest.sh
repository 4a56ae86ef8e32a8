#!/usr/bin/env bash
# Runs the Python tests against the real binaries: the pymavlink / MAVProxy / MAVSDK clients against the
# vehicle (tests/pymavlink), PX4's MAVSDK tests ported (tests/px4), the Python tools (tests/tools: gustpilot_tools' seeds table, paired test, module cycles, and
# tools/gustpilot-sweep on a local Ray with tiny `gustpilot train` trials) and the gustpilot package
# (tests/python: its Gymnasium envs, evaluate(), the MAVLink backend, Stable-Baselines3):
#   tools/pytest.sh [pytest args...]
# 1. tools/setup-python.sh (the .venv, idempotent), 2. `pip install .`: the gustpilot package into it
# (maturin builds the extension), 3. tools/setup-libtorch.sh (idempotent) and
# cargo build --release --features train --bin gustpilot (the sweep tests train; the same binary runs
# the vehicle), 4. .venv/bin/python -m pytest tests/pymavlink tests/px4 tests/tools tests/python -v "$@"
# (tests/px4: PX4-Autopilot's MAVSDK tests, ported: docs/vehicle.md).
# GUSTPILOT_BIN set beforehand names another binary (it must have the train feature) and skips step 2.
# Exits with pytest's status; "no tests collected" (pytest's 5) is a failure too.
set -euo pipefail
cd "$(dirname "$0")/.."

tools/setup-python.sh
echo "pytest.sh: installing the gustpilot package (pip install .)"
.venv/bin/python -m pip install --quiet --disable-pip-version-check .
if [[ -z "${GUSTPILOT_BIN:-}" ]]; then
    tools/setup-libtorch.sh
    cargo build --release --features train --bin gustpilot
fi

export GUSTPILOT_BIN="${GUSTPILOT_BIN:-$PWD/target/release/gustpilot}"
set +e
.venv/bin/python -m pytest tests/pymavlink tests/px4 tests/tools tests/python -v "$@"
rc=$?
set -e
if [[ $rc -eq 5 ]]; then
    echo "tools/pytest.sh: pytest collected no tests (exit 5): failing" >&2
fi
exit "$rc"
