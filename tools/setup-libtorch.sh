#!/usr/bin/env bash
# Builds the small CPU-only libtorch that the `tch` crate links against, in <repo>/third_party/libtorch
# (git-ignored):
#   - the C++ pieces come from the PyPI torch wheel (libtorch's usual download host is not reachable here;
#     never enable torch-sys's `download-libtorch` feature);
#   - libtorch_cpu.so needs libcudart.so.13 and libcupti.so.13 beside it (found through its $ORIGIN RPATH),
#     taken from the two small nvidia wheels pinned by torch's own metadata;
#   - libtorch.so is only needed at link time (torch-sys always passes -ltorch) and the real one needs
#     libtorch_cuda.so, so an empty stub library stands in for it.
# Use the result with LIBTORCH=<repo>/third_party/libtorch (printed at the end).
# Idempotent: a stamp file inside the target folder, keyed on this script's hash and the versions, skips
# the work when nothing changed. FORCE=1 rebuilds anyway. Needs: python3 with pip, gcc, network to PyPI.
set -euo pipefail
SCRIPT="$(cd "$(dirname "$0")" && pwd)/$(basename "$0")"
cd "$(dirname "$SCRIPT")/.."
ROOT=$(pwd)
TARGET="$ROOT/third_party/libtorch"
LIB="$TARGET/lib"

# Versions that belong together: tch 0.26.0 expects PyTorch 2.13.0 exactly; torch 2.13.0 pins CUDA 13.0.3,
# whose runtime pieces are these two wheels.
TORCH_VERSION=2.13.0
CUDART_VERSION=13.0.96
CUPTI_VERSION=13.0.85
WHEEL_PYTHON=3.11 # only selects which torch wheel to take; the C++ libraries are the same in all of them

STAMP="$TARGET/.gustpilot-setup-stamp"
KEY="script=$(sha256sum "$SCRIPT" | cut -d' ' -f1) torch=$TORCH_VERSION cudart=$CUDART_VERSION cupti=$CUPTI_VERSION"
NEEDED_FILES=(
    "$TARGET/include/torch/csrc/api/include/torch/torch.h"
    "$LIB/libtorch.so" "$LIB/libtorch_cpu.so" "$LIB/libc10.so" "$LIB/libgomp.so.1"
    "$LIB/libcudart.so.13" "$LIB/libcupti.so.13"
)

up_to_date() {
    [[ -f "$STAMP" && "$(cat "$STAMP")" == "$KEY" ]] || return 1
    local f
    for f in "${NEEDED_FILES[@]}"; do [[ -f "$f" ]] || return 1; done
}

if [[ "${FORCE:-0}" != 1 ]] && up_to_date; then
    echo "setup-libtorch: $TARGET is up to date (torch $TORCH_VERSION), nothing to do"
    echo "LIBTORCH=$TARGET"
    exit 0
fi

log() { echo "setup-libtorch: $*"; }
die() {
    echo "setup-libtorch: ERROR: $*" >&2
    exit 1
}

[[ "$(uname -s)" == Linux && "$(uname -m)" == x86_64 ]] ||
    die "only Linux x86_64 is supported (this is $(uname -s) $(uname -m))"
command -v gcc >/dev/null || die "gcc not found (needed to build the stub libtorch.so)"

# Python: the repo's .venv if it has pip, else python3 (or $PYTHON). `pip download` needs no venv.
if [[ -n "${PYTHON:-}" ]]; then
    PY="$PYTHON"
elif [[ -x "$ROOT/.venv/bin/python" ]] && "$ROOT/.venv/bin/python" -m pip --version >/dev/null 2>&1; then
    PY="$ROOT/.venv/bin/python"
else
    PY=python3
fi
"$PY" -m pip --version >/dev/null 2>&1 || die "'$PY -m pip' does not work; install pip or set PYTHON"

START=$SECONDS
WORK=$(mktemp -d "${TMPDIR:-/tmp}/setup-libtorch.XXXXXX")
cleanup() { rm -rf "$WORK"; }
trap cleanup EXIT
trap 'echo "setup-libtorch: ERROR: failed at line $LINENO: $BASH_COMMAND" >&2' ERR

# 1. Download the three wheels (no cache: the torch wheel alone is about 530 MB). All three platform
#    tags are needed: with only one, pip 23 does not find the cudart wheel.
log "downloading torch==$TORCH_VERSION nvidia-cuda-runtime==$CUDART_VERSION nvidia-cuda-cupti==$CUPTI_VERSION (about 540 MB, with $PY)"
"$PY" -m pip download --quiet --no-cache-dir --disable-pip-version-check --no-deps --only-binary=:all: \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_25_x86_64 --platform manylinux2014_x86_64 \
    --python-version "$WHEEL_PYTHON" -d "$WORK/dl" \
    "torch==$TORCH_VERSION" "nvidia-cuda-runtime==$CUDART_VERSION" "nvidia-cuda-cupti==$CUPTI_VERSION" ||
    die "pip download failed"

one_wheel() { # the single wheel matching a glob, or die
    local matches=("$WORK"/dl/$1)
    [[ ${#matches[@]} == 1 && -f "${matches[0]}" ]] || die "expected one wheel matching $1 in $WORK/dl, found: ${matches[*]}"
    echo "${matches[0]}"
}
TORCH_WHL=$(one_wheel "torch-$TORCH_VERSION-*.whl")
CUDART_WHL=$(one_wheel "nvidia_cuda_runtime-$CUDART_VERSION-*.whl")
CUPTI_WHL=$(one_wheel "nvidia_cuda_cupti-$CUPTI_VERSION-*.whl")
log "got $(basename "$TORCH_WHL"), $(basename "$CUDART_WHL"), $(basename "$CUPTI_WHL")"

# 2. Unpack only what is needed (Python's zipfile, so `unzip` need not be installed). Each wanted entry
#    is a prefix (ending in /) or an exact member name, extracted to DEST/<rename or basename-relative>.
extract() { # extract WHEEL DEST MEMBER_PREFIX:DEST_SUBDIR...
    "$PY" - "$@" <<'EOF'
import os, shutil, sys, zipfile
whl, dest, specs = sys.argv[1], sys.argv[2], sys.argv[3:]
with zipfile.ZipFile(whl) as z:
    names = z.namelist()
    for spec in specs:
        member, sub = spec.split(":", 1)
        if member.endswith("/"):
            picked = [n for n in names if n.startswith(member) and not n.endswith("/")]
        else:
            picked = [n for n in names if n == member]
        if not picked:
            sys.exit(f"setup-libtorch: ERROR: {os.path.basename(whl)} has no {member!r}")
        for n in picked:
            rel = n[len(member):] if member.endswith("/") else os.path.basename(n)
            out = os.path.join(dest, sub, rel)
            os.makedirs(os.path.dirname(out), exist_ok=True)
            with z.open(n) as src, open(out, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
        print(f"  {member}: {len(picked)} file(s)")
EOF
}

log "unpacking into $TARGET"
rm -rf "$TARGET" # the stamp goes in last, so an interrupted build is redone by the next run
mkdir -p "$LIB"
extract "$TORCH_WHL" "$TARGET" \
    torch/include/:include \
    torch/lib/libtorch_cpu.so:lib torch/lib/libc10.so:lib torch/lib/libgomp.so.1:lib \
    torch/version.py:.
extract "$CUDART_WHL" "$TARGET" nvidia/cu13/lib/libcudart.so.13:lib
extract "$CUPTI_WHL" "$TARGET" nvidia/cu13/lib/libcupti.so.13:lib
chmod 0755 "$LIB"/*.so*

# build-version makes torch-sys check the version (it strips the "+cu130" suffix).
VERSION=$(sed -n "s/^__version__ = '\(.*\)'$/\1/p" "$TARGET/version.py")
rm -f "$TARGET/version.py"
[[ "${VERSION%%+*}" == "$TORCH_VERSION" ]] || die "the torch wheel says version '$VERSION', expected $TORCH_VERSION"
echo "$VERSION" >"$TARGET/build-version"

# 3. The stub libtorch.so: an empty library that pulls in libtorch_cpu and libc10.
log "building the stub libtorch.so"
cat >"$WORK/stub.c" <<'EOF'
/* Stand-in for libtorch.so (the real one needs libtorch_cuda.so); see tools/setup-libtorch.sh. */
int gustpilot_libtorch_stub(void) { return 0; }
EOF
gcc -shared -fPIC -o "$LIB/libtorch.so" -Wl,-soname,libtorch.so -Wl,--no-as-needed "$WORK/stub.c" \
    -L"$LIB" -ltorch_cpu -lc10 -Wl,-rpath,'$ORIGIN' || die "gcc failed to build the stub libtorch.so"

# 4. Check that every library resolves from this folder alone.
log "checking that the libraries load"
if LD_LIBRARY_PATH= ldd "$LIB/libtorch.so" | grep -q 'not found'; then
    LD_LIBRARY_PATH= ldd "$LIB/libtorch.so" >&2
    die "some libraries of $LIB/libtorch.so are not found"
fi
for f in "${NEEDED_FILES[@]}"; do [[ -f "$f" ]] || die "missing $f"; done

echo "$KEY" >"$STAMP"
log "done in $((SECONDS - START)) s, $(du -sh "$TARGET" | cut -f1) in $TARGET (torch $VERSION)"
echo "LIBTORCH=$TARGET"
