"""BENCHMARKS.md's SAC update table from tools/bench/sac-update.sh's outputs: for each size, variant and
thread count, the Rust update (fused, and its reference form), the sgemm floor of its matrix products,
the PyTorch mirror, and the ratios (median over rounds, with the range when there are several).

Usage: .venv/bin/gustpilot-sac-update-table DIR ROUNDS   (or python -m gustpilot_tools.bench.sac_update_table)
DIR holds rust-R-T/ (criterion's sac_update group of round R at T threads) and torch-R.json.
"""

from __future__ import annotations

import json
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

SIZES = {"lb": ("lb_276_9", "LB 276 -> 9"), "mf": ("mf_114_3", "MF 114 -> 3")}


def criterion_ms(dir_: Path, name: str) -> float:
    """The mean of one criterion benchmark, in ms."""
    est = json.loads((dir_ / name / "new" / "estimates.json").read_text())
    return est["mean"]["point_estimate"] / 1e6


def cell(values: Sequence[float], fmt: str = "{:.1f}") -> str:
    """The median, and the range when there are several values."""
    med = statistics.median(values)
    if len(values) == 1:
        return fmt.format(med)
    return f"{fmt.format(med)} ({fmt.format(min(values))}-{fmt.format(max(values))})"


def table(root: Path, rounds: int) -> str:
    rows = [
        "| size | variant | threads | Rust update, ms | reference form, ms | sgemm floor, ms | PyTorch, ms "
        "| Rust / PyTorch | floor / update |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    torch = [json.loads((root / f"torch-{r}.json").read_text()) for r in range(1, rounds + 1)]
    for size, (tag, label) in SIZES.items():
        for variant in ("original", "v2"):
            for threads in (1, 2):
                upd, ref, floor, py = [], [], [], []
                for r in range(1, rounds + 1):
                    d = root / f"rust-{r}-{threads}"
                    key = f"{tag}_{variant}_{threads}t"
                    upd.append(criterion_ms(d, f"update_{key}"))
                    ref.append(criterion_ms(d, f"reference_{key}"))
                    floor.append(criterion_ms(d, f"sgemm_floor_{key}"))
                    py.append(next(x["mean_ms"] for x in torch[r - 1]
                                   if x["size"] == size and x["variant"] == variant and x["threads"] == threads))
                ratio = [p / u for p, u in zip(py, upd)]
                share = [f / u for f, u in zip(floor, upd)]
                rows.append(f"| {label} | {variant} | {threads} | {cell(upd)} | {cell(ref)} | {cell(floor)} | "
                            f"{cell(py)} | {cell(ratio, '{:.2f}x')} | {cell([100 * s for s in share], '{:.0f} %')} |")
    return "\n".join(rows)


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    print(table(Path(sys.argv[1]), int(sys.argv[2])))


if __name__ == "__main__":
    main()
