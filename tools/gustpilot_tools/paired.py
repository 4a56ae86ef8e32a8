"""Paired comparison (McNemar) of controllers flown on the same evaluation episodes.

    .venv/bin/gustpilot-paired --baseline pid=A.csv --baseline lb-script=B.csv NAME=C.csv [NAME=D.csv ...]

Each CSV is an `episodes_*.csv` that `gustpilot eval` writes (one row per episode: `episode`,
`outcome`). For every learned controller NAME and every baseline, the table gives the episodes only
NAME reaches (b), the episodes only the baseline reaches (c), and McNemar's z = (b - c) / sqrt(b + c):
|z| > 1.96 is a difference outside the noise at the 5 % level (two-sided). The files must hold the
same episodes, or the comparison is refused.

Also `python -m gustpilot_tools.paired ...`.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Sequence


def successes(path: str) -> dict[int, bool]:
    """{episode index: reached?} from an eval CSV."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "episode" not in rows[0] or "outcome" not in rows[0]:
        raise ValueError(f"{path}: not an episodes CSV of `gustpilot eval` (needs episode, outcome)")
    return {int(r["episode"]): r["outcome"] == "success" for r in rows}


def mcnemar(a: dict[int, bool], b: dict[int, bool]) -> tuple[int, int, float]:
    """(only a, only b, z) over the episodes both hold; z is 0 when they never differ."""
    if a.keys() != b.keys():
        raise ValueError("the two controllers were not flown on the same episodes")
    only_a = sum(1 for k in a if a[k] and not b[k])
    only_b = sum(1 for k in a if b[k] and not a[k])
    n = only_a + only_b
    z = (only_a - only_b) / math.sqrt(n) if n else 0.0
    return only_a, only_b, z


def named(arg: str) -> tuple[str, str]:
    name, sep, path = arg.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"expected NAME=PATH, got {arg!r}")
    return name, path


def table(baselines: Sequence[tuple[str, str]], learned: Sequence[tuple[str, str]]) -> str:
    head = "| controller | success |" + "".join(
        f" vs {b}: only it / only {b} (z) |" for b, _ in baselines
    )
    lines = [head, "|---|---|" + "---|" * len(baselines)]
    for name, path in learned:
        mine = successes(path)
        cells = []
        for _, bpath in baselines:
            x, y, z = mcnemar(mine, successes(bpath))
            cells.append(f" {x} / {y} ({z:+.1f}) |")
        rate = 100.0 * sum(mine.values()) / len(mine)
        lines.append(f"| {name} | {rate:.1f}% |" + "".join(cells))
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=named, action="append", required=True, metavar="NAME=CSV")
    p.add_argument("learned", type=named, nargs="+", metavar="NAME=CSV")
    args = p.parse_args(argv)
    try:
        sys.stdout.write(table(args.baseline, args.learned))
    except (OSError, ValueError) as e:
        print(f"paired.py: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
