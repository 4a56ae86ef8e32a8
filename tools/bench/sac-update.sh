#!/usr/bin/env bash
# The SAC update benchmark of BENCHMARKS.md in one command: the Rust update (criterion, fused and
# reference forms, and the sgemm floor of its matrix products) at 1 and 2 torch threads, then the
# PyTorch mirror at 1 and 2 threads, then the table with the ratios (gustpilot_tools.bench.sac_update_table).
# Run it on an otherwise idle machine; ROUNDS=n repeats the whole sequence n times (interleaved), and
# the table gives the median and the range over rounds.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROUNDS=${ROUNDS:-1}
OUT=${OUT:-target/sac-update-bench}
mkdir -p "$OUT"
tools/bench/setup-torch-python.sh >/dev/null
cargo bench --features train --bench sac_update --no-run 2>/dev/null
for r in $(seq 1 "$ROUNDS"); do
    for t in 1 2; do
        SAC_BENCH_THREADS=$t cargo bench --features train --bench sac_update -- --noplot >/dev/null 2>&1
        cp -r target/criterion/sac_update "$OUT/rust-$r-$t"
    done
    .venv/bin/python -m gustpilot_tools.bench.sac_update_torch --threads 1 2 --iters 200 --warmup 20 \
        --json "$OUT/torch-$r.json" >/dev/null
done
.venv/bin/python -m gustpilot_tools.bench.sac_update_table "$OUT" "$ROUNDS"
