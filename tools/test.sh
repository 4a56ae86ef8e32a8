#!/usr/bin/env bash
# The test command (README): every Rust test (with the `train` feature, so the SAC code is tested
# too: tools/setup-libtorch.sh provides libtorch), then the Python tests (tools/pytest.sh): pymavlink,
# MAVProxy and MAVSDK against the real `gustpilot sim` binary, PX4's MAVSDK tests ported (tests/px4),
# and the Python tools (seeds table, the
# Ray Tune sweep tool with tiny training runs); tools/setup-python.sh provides the venv.
set -euo pipefail
cd "$(dirname "$0")/.."

tools/setup-libtorch.sh
cargo test --workspace --features train
tools/pytest.sh "$@"
