#!/usr/bin/env bash
# Installs PyTorch 2.13.0 for Python into <repo>/.venv (git-ignored; created if missing, its other
# packages kept), CPU-only and small, for gustpilot_tools.bench.sac_update_torch.
#
# PyPI's Linux torch wheel is the CUDA build: its dependencies are several GB of nvidia-* wheels, and
# the CPU wheels' host is not reachable here. So, as tools/setup-libtorch.sh does for the C++ side:
#   - torch, and the pure-Python modules it imports, go in with --no-deps (versions pinned);
#   - libtorch_cpu.so needs libcudart.so.13 and libcupti.so.13: the two small nvidia wheels that
#     torch's metadata pins (through cuda-toolkit 13.0.3) provide them;
#   - unlike libtorch alone, `import torch` also loads libtorch_cuda.so, which links cuBLAS, cuDNN,
#     NCCL, cuFFT, cuSPARSE(Lt), cuRAND, cuFile, NVRTC and NVSHMEM (over 2 GB of wheels). None of
#     them is called on a machine without a GPU, so each is replaced by a stub library that defines
#     the symbols torch references (with their symbol versions); a stub that is called anyway prints
#     its name and aborts. The stubs lie in site-packages/nvidia/cu13/lib, where torch's RPATH looks
#     and where the real wheels would install (and overwrite them).
# Idempotent: does nothing when torch 2.13.0 already imports. Needs python3, gcc, readelf, PyPI.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
log() { echo "setup-torch-python: $*"; }

TORCH_VERSION=2.13.0
# torch 2.13.0's Requires-Dist (pure Python, and what they need in turn); the CUDA ones are below.
PURE_DEPS=(filelock==4.5.1 typing-extensions==4.16.0 sympy==1.14.0 mpmath==1.3.0 networkx==3.6.1
    jinja2==3.1.6 MarkupSafe==3.0.4 fsspec==2026.9.0)
# cuda-toolkit 13.0.3's cudart and cupti: libcudart.so.13 and libcupti.so.13.
NVIDIA_WHEELS=(nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85)

imports() {
    "$PY" -c "import sys, torch; sys.exit(torch.__version__.split('+')[0] != '$TORCH_VERSION')" 2>/dev/null
}
if [[ -x "$PY" ]] && imports; then
    log "torch $TORCH_VERSION already imports in $VENV, nothing to do"
    exit 0
fi

if [[ ! -x "$PY" ]]; then
    log "creating $VENV"
    python3 -m venv "$VENV"
fi
PIP=("$PY" -m pip --disable-pip-version-check install --quiet --no-cache-dir --no-deps --only-binary=:all:)
log "installing torch==$TORCH_VERSION (--no-deps, a 527 MB download) ${PURE_DEPS[*]} ${NVIDIA_WHEELS[*]}"
"${PIP[@]}" "torch==$TORCH_VERSION" "${PURE_DEPS[@]}" "${NVIDIA_WHEELS[@]}"

SITE=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
STUBS="$SITE/nvidia/cu13/lib"
log "building stubs of the CUDA libraries that import torch loads, in $STUBS"
"$PY" - "$SITE/torch" "$STUBS" <<'EOF'
# Follows NEEDED from torch/_C and libtorch_global_deps.so (what `import torch` loads); for each
# library that is not there, writes a stub defining every symbol the loaded libraries take from it:
# versioned references by their version's file, unversioned ones that nothing real defines into
# every stub without versions (duplicates are harmless).
import glob, os, re, subprocess, sys, tempfile
torch_dir, stub_dir = sys.argv[1], sys.argv[2]
search = [os.path.join(torch_dir, "lib"), stub_dir]
system = dict(re.findall(r"^\s*(\S+) \(libc6,x86-64.*=> (\S+)$",
                         subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout, re.M))
def readelf(*args):
    return subprocess.run(["readelf", "-W", *args], capture_output=True, text=True, check=True).stdout
def find(name):
    for d in search:
        if os.path.exists(os.path.join(d, name)):
            return os.path.join(d, name)
    return system.get(name)
todo = glob.glob(os.path.join(torch_dir, "_C*.so")) + [os.path.join(torch_dir, "lib/libtorch_global_deps.so")]
# The interpreter and its libraries (libpython) define the Python C API that torch/_C uses.
with open("/proc/self/maps") as maps:
    todo += sorted({l.split()[-1] for l in maps if l.split()[-1].startswith("/") and ".so" in l})
todo.append(os.path.realpath(sys.executable))
real, missing = {}, set()
while todo:
    path = todo.pop()
    if path in real.values():
        continue
    real[os.path.basename(path)] = path
    for n in re.findall(r"\(NEEDED\).*\[(.*)\]", readelf("-d", path)):
        p = find(n)
        if p is None:
            missing.add(n)
        elif n not in real:
            todo.append(p)
defined, wanted, loose = set(), {n: set() for n in missing}, set()
for path in real.values():
    # Which file each needed symbol version comes from: readelf -V prints "File: X", then the
    # names of the versions needed from it, one a line.
    files, cur = {}, None
    for line in readelf("-V", path).splitlines():
        m = re.search(r"File: (\S+)", line)
        if m:
            cur = m.group(1)
        m = re.search(r"Name: (\S+)", line)
        if m and cur:
            files[m.group(1)] = cur
    for line in readelf("--dyn-syms", path).splitlines():
        f = line.split()
        if len(f) < 8 or not f[0].endswith(":"):
            continue
        name, _, ver = f[7].partition("@")
        if f[6] != "UND":
            defined.add(name)
        elif name and f[4] != "WEAK":
            lib = files.get(ver.lstrip("@"))
            (wanted[lib] if lib in wanted else loose).add((name, ver.lstrip("@")))
loose = {n for n, _ in loose if n not in defined}
os.makedirs(stub_dir, exist_ok=True)
with tempfile.TemporaryDirectory() as tmp:
    for lib in sorted(missing):
        syms = {n for n, _ in wanted[lib]}
        versions = {v for _, v in wanted[lib]}
        if not syms:
            syms = loose
        c = os.path.join(tmp, lib + ".c")
        with open(c, "w") as out:
            out.write("#include <stdio.h>\n#include <stdlib.h>\n"
                      f"static void die(const char *f) {{ fprintf(stderr, \"{lib} is a CPU-only stub "
                      "(tools/bench/setup-torch-python.sh): %s called\\n\", f); abort(); }\n")
            for s in sorted(syms):
                out.write(f'void {s}(void) {{ die("{s}"); }}\n')
        cmd = ["gcc", "-shared", "-fPIC", "-O1", "-o", os.path.join(stub_dir, lib), f"-Wl,-soname,{lib}", c]
        if versions:
            vs = os.path.join(tmp, lib + ".map")
            with open(vs, "w") as out:
                for v in sorted(versions):
                    mine = sorted(n for n, w in wanted[lib] if w == v)
                    out.write(f"{v} {{ global: {' '.join(s + ';' for s in mine)} }};\n")
            cmd.append(f"-Wl,--version-script={vs}")
        subprocess.run(cmd, check=True)
        print(f"  stub {lib}: {len(syms)} symbols" + (f", versions {sorted(versions)}" if versions else ""))
EOF

log "checking: import torch"
"$PY" -W ignore -c "import torch
print('  torch', torch.__version__, 'threads', torch.get_num_threads(), 'cuda', torch.cuda.is_available())"
imports || {
    echo "setup-torch-python: ERROR: torch $TORCH_VERSION does not import" >&2
    exit 1
}
size() { du -sh "$1" | cut -f1; }
log "done: $(size "$SITE/torch") torch, $(size "$SITE/nvidia") nvidia with the stubs, $(size "$VENV") in $VENV"
