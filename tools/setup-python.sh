#!/usr/bin/env bash
# Creates the Python environment of tests/pymavlink, tests/tools, tests/python (the gustpilot package's
# tests: Gymnasium, Stable-Baselines3 on a CPU-only torch) and tools/gustpilot-sweep (Ray Tune) in
# <repo>/.venv (git-ignored), and the tools package (tools/pyproject.toml: gustpilot_tools, the
# gustpilot-sweep, gustpilot-seeds-table, gustpilot-paired, ... console scripts) into it on every run.
# The gustpilot package itself is installed by tools/pytest.sh (`pip install .`, rebuilt whenever the
# sources change).
# Idempotent: a stamp file keyed on this script's own hash skips the third-party installs when nothing
# changed (the tools package is reinstalled all the same: its sources may have changed).
# A lean install: MAVProxy goes in with --no-deps (its full dependency set pulls OpenCV/wxPython/VTK,
# about 1.3 GB); the few pure-Python modules it imports headless are installed explicitly.
set -euo pipefail
SCRIPT="$(cd "$(dirname "$0")" && pwd)/$(basename "$0")"
cd "$(dirname "$SCRIPT")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"

# Pinned versions (checked against PyPI with `pip index versions`).
PYTEST_VERSION=9.2.0
PYMAVLINK_VERSION=2.4.50
PYSERIAL_VERSION=3.5
MAVPROXY_VERSION=1.8.75
MAVSDK_VERSION=4.1.0
# tools/gustpilot-sweep: Ray Tune (a manylinux x86_64 wheel for CPython 3.10-3.13; pulls numpy, pandas,
# pyarrow, about 600 MB).
RAY_VERSION=2.61.0
# The gustpilot package's runtime and test dependencies: Gymnasium, and Stable-Baselines3 with
# --no-deps (its Requires-Dist: cloudpickle, gymnasium, numpy, torch; torch comes CPU-only from
# tools/bench/setup-torch-python.sh, as PyPI's default torch pulls several GB of CUDA wheels).
GYMNASIUM_VERSION=1.4.0
SB3_VERSION=2.9.2
CLOUDPICKLE_VERSION=3.1.3

STAMP="$VENV/.gustpilot-setup-stamp"
HASH=$(sha256sum "$SCRIPT" | cut -d' ' -f1)

install_tools() {
    echo "setup-python: installing the tools package (pip install ./tools: gustpilot_tools)"
    "$VENV/bin/python" -m pip install --quiet ./tools
}

if [[ -f "$STAMP" && "$(cat "$STAMP")" == "$HASH" && -x "$VENV/bin/python" ]] &&
    "$VENV/bin/python" -c 'import pytest, pymavlink, serial, MAVProxy, mavsdk, ray.tune, gymnasium, stable_baselines3, torch' 2>/dev/null; then
    echo "setup-python: $VENV is up to date (stamp $HASH), nothing else to do"
    install_tools
    exit 0
fi

if [[ ! -x "$VENV/bin/python" ]]; then
    echo "setup-python: creating $VENV with $("$PY" --version 2>&1)"
    if ! "$PY" -m venv "$VENV" 2>/dev/null; then
        # No ensurepip (e.g. Debian without python3-venv): fall back to virtualenv.
        echo "setup-python: 'python3 -m venv' failed, falling back to virtualenv"
        rm -rf "$VENV"
        "$PY" -m pip install --user --quiet virtualenv || "$PY" -m pip install --quiet virtualenv
        "$PY" -m virtualenv "$VENV"
    fi
else
    echo "setup-python: reusing $VENV"
fi

PIP=("$VENV/bin/python" -m pip --disable-pip-version-check)
echo "setup-python: installing pytest==$PYTEST_VERSION pymavlink==$PYMAVLINK_VERSION pyserial==$PYSERIAL_VERSION"
"${PIP[@]}" install --quiet \
    "pytest==$PYTEST_VERSION" \
    "pymavlink==$PYMAVLINK_VERSION" \
    "pyserial==$PYSERIAL_VERSION"
echo "setup-python: installing mavproxy==$MAVPROXY_VERSION (--no-deps)"
"${PIP[@]}" install --quiet --no-deps "mavproxy==$MAVPROXY_VERSION"
echo "setup-python: installing mavsdk==$MAVSDK_VERSION (wheel with its bundled C library)"
"${PIP[@]}" install --quiet --only-binary=:all: "mavsdk==$MAVSDK_VERSION"

echo "setup-python: installing ray[tune]==$RAY_VERSION (wheels only)"
"${PIP[@]}" install --quiet --only-binary=:all: "ray[tune]==$RAY_VERSION"

echo "setup-python: installing gymnasium==$GYMNASIUM_VERSION stable-baselines3==$SB3_VERSION (--no-deps) cloudpickle==$CLOUDPICKLE_VERSION"
"${PIP[@]}" install --quiet --only-binary=:all: "gymnasium==$GYMNASIUM_VERSION"
"${PIP[@]}" install --quiet --no-deps "stable-baselines3==$SB3_VERSION" "cloudpickle==$CLOUDPICKLE_VERSION"
tools/bench/setup-torch-python.sh
install_tools

echo "setup-python: checking imports and 'mavproxy.py --help'"
"$VENV/bin/python" -c 'import pytest, pymavlink.mavutil, serial, MAVProxy, mavsdk, gymnasium, stable_baselines3, torch, gustpilot_tools.sweep'
"$VENV/bin/mavproxy.py" --help >/dev/null

echo "$HASH" >"$STAMP"
echo "setup-python: done:"
"${PIP[@]}" list 2>/dev/null | grep -iE '^(pytest|pymavlink|pyserial|mavproxy|mavsdk|ray|gymnasium|stable.baselines3|torch|gustpilot.tools) ' | sed 's/^/  /'
