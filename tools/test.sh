#!/usr/bin/env bash
# The test command (README): every Rust test, then the Python client tests (pymavlink, MAVProxy,
# MAVSDK) against the real `gustpilot sim` binary. Installs what it needs (tools/setup-python.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

cargo test --workspace
tools/pytest.sh "$@"
