"""Table 1 per training seed, with the mean and spread over seeds: results/seeds.md and .json.

Seed 0's rows come from results/table1 (the shipped policies); seed N > 0 from
results/seeds/table1-<controller>-s<N> (`gustpilot eval --controllers X --policy X=PATH --out
results/seeds/table1-X-sN`, docs/training.md). Every row
names the training steps its policy saw (results/training/train-<controller>-s<N>/checkpoint.json).
The PID has no seed: it is one row. The mean and the spread (the sample standard deviation; with one
seed there is none) are over the seeds whose run has finished its protocol (steps >= `train.steps` in
the run's config.json); an unfinished seed is listed with its steps and left out of them.

A second table compares the seeds at matched training budgets, from every run's periodic evaluations
(results/training/train-<controller>-s<N>/eval.csv: held-out episodes every 25,000 steps, seed 7
for every run, `train.eval_episodes` of them: 100, or 20 in the oldest runs): at each budget B, a seed's success is the mean of its
evaluations in (B - 100,000, B], so unfinished seeds count up to where they are. The same curves are
drawn in results/seeds_curves.svg. Runs from the repository root:

    .venv/bin/gustpilot-seeds-table      # or: .venv/bin/python -m gustpilot_tools.seeds_table
"""

from __future__ import annotations

import csv
import glob
import html
import json
import os
import re
import statistics
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

METRICS = [
    ("success_rate_pct", "success", "{:.1f}%"),
    ("mean_steps", "mean steps", "{:.1f}"),
    ("mean_reward_per_step", "reward/step", "{:.3f}"),
]


def summary_row(path: str, controller: str) -> dict[str, Any]:
    with open(path) as f:
        data = json.load(f)
    for row in data["summaries"]:
        if row["controller"] == controller:
            return row
    raise SystemExit(f"seeds-table: {path} has no row for {controller}")


def run_field(controller: str, seed: int | str, name: str, *keys: str) -> Any:
    """A field of results/training/train-<controller>-s<seed>/<name>, or None where it is missing."""
    try:
        with open(f"results/training/train-{controller}-s{seed}/{name}") as f:
            value = json.load(f)
        for k in keys:
            value = value[k]
        return value
    except (OSError, ValueError, KeyError, TypeError):
        return None


def as_int(value: Any) -> int | None:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def steps_seen(controller: str, seed: int | str) -> int | None:
    return as_int(run_field(controller, seed, "checkpoint.json", "step"))


def protocol_steps(controller: str, seed: int | str) -> int | None:
    return as_int(run_field(controller, seed, "config.json", "train", "steps"))


def convention(controller: str, seed: int | str) -> str:
    """The SAC action convention of the seed's run: unit-box (`sac.unit_actions`) or scaled."""
    sac = run_field(controller, seed, "config.json", "train", "sac")
    if not isinstance(sac, dict):
        return "unknown"
    return "unit-box" if sac.get("unit_actions", False) else "scaled"


def finished(controller: str, seed: int | str) -> bool:
    """True when the seed's run has seen every step of its protocol; unknown counts as unfinished."""
    steps, total = steps_seen(controller, seed), protocol_steps(controller, seed)
    return steps is not None and total is not None and steps >= total


EVAL_EVERY = 25_000
WINDOW = 100_000  # a budget's success: the mean of the periodic evaluations in (B - WINDOW, B]
BUDGETS = [100_000, 250_000, 500_000, 750_000, 1_000_000]


def seeds_of(controller: str) -> list[int]:
    """The seeds with a run snapshot of the controller (variants such as train-lb-carry-s0 are not seeds)."""
    seeds = []
    for path in glob.glob(f"results/training/train-{controller}-s*"):
        m = re.fullmatch(rf"train-{controller}-s(\d+)", os.path.basename(path))
        if m:
            seeds.append(int(m.group(1)))
    return sorted(seeds)


def evaluations(controller: str, seed: int | str) -> list[tuple[int, float]]:
    """The run's periodic evaluations as (step, success in [0, 1]); [] where there are none."""
    path = f"results/training/train-{controller}-s{seed}/eval.csv"
    try:
        with open(path) as f:
            rows = list(csv.DictReader(f))
        return [(int(r["step"]), float(r["success"])) for r in rows]
    except OSError:
        return []
    except (KeyError, TypeError, ValueError) as e:
        sys.exit(f"seeds-table: {path} is not a periodic-evaluation log: {e}")


def at_budget(evals: Iterable[tuple[int, float]], steps: int | None, budget: int, eval_every: int = EVAL_EVERY,
              window: int = WINDOW) -> float | None:
    """Mean success (%) of the evaluations due in (budget - window, budget] (each is due at a multiple
    of `eval_every` steps and runs at the first episode end after it), or None where the run has not
    seen `budget` steps (`steps`, from its checkpoint) or has no evaluation in the window.
    tools/gustpilot-sweep's report uses it too, with its trials' own `eval_every`."""
    if steps is None or steps < budget:
        return None
    vals = [ok for step, ok in evals if budget - window < step // eval_every * eval_every <= budget]
    return 100.0 * statistics.fmean(vals) if vals else None



def budget_row(vals: Mapping[Any, float | None], all_seeds: Sequence[Any]
               ) -> tuple[list[str], str, tuple[float, float | None, int]] | None:
    """One matched-budget row from {seed: success % or None}: the per-seed cells, the
    "mean% +- sd (n=k)" aggregate and (mean, sd, k); None when no seed has a value."""
    have = [v for v in vals.values() if v is not None]
    if not have:
        return None
    mean = statistics.fmean(have)
    sd = statistics.stdev(have) if len(have) > 1 else None
    cells = ["-" if vals.get(s) is None else f"{vals[s]:.1f}%" for s in all_seeds]
    agg = f"{mean:.1f}%" + ("" if sd is None else f" +- {sd:.1f}") + f" (n={len(have)})"
    return cells, agg, (mean, sd, len(have))

def budget_table(curves: Mapping[str, Mapping[int, list[tuple[int, float]]]]) -> tuple[list[str], list[dict[str, Any]]]:
    """Markdown lines and JSON rows of success at matched budgets, per controller."""
    all_seeds = sorted({s for c in curves for s in curves[c]})
    lines = [
        "",
        "## Periodic evaluation at matched training budgets",
        "",
        "Success on the periodic evaluation's held-out episodes (evaluation area, seed 7, 1 m, 1000 steps),",
        f"the mean of a run's evaluations in the last {WINDOW:,} steps up to each budget; mean +- sample sd over",
        "the seeds that have reached it. Not Table 1's episodes: this compares seeds at equal budgets,",
        "unfinished ones included. Episodes per evaluation (`train.eval_episodes`): "
        + (", ".join(f"{c} seed {s} {run_field(c, s, 'config.json', 'train', 'eval_episodes') or 'unknown'}"
                     for c in curves for s in curves[c]) or "no runs") + ".",
        "",
        "| controller | budget | " + " | ".join(f"seed {s}" for s in all_seeds) + " | mean +- sd |",
        "|---|---|" + "---|" * len(all_seeds) + "---|",
    ]
    rows = []
    for c, by_seed in curves.items():
        for b in BUDGETS:
            vals = {s: at_budget(ev, steps_seen(c, s), b) for s, ev in by_seed.items()}
            row = budget_row(vals, all_seeds)
            if row is None:
                continue
            cells, agg, (mean, sd, n) = row
            lines.append(f"| {c} | {b:,} | " + " | ".join(cells) + f" | {agg} |")
            rows.append({"controller": c, "budget": b, "per_seed": {str(s): v for s, v in vals.items()},
                         "mean": mean, "sd": sd, "seeds": n})
    return lines, rows


def curves_svg(curves: Mapping[str, Mapping[Any, Sequence[tuple[int, float]]]], path: str, title: str | None = None,
               xmax: int = 1_000_000, label: Callable[[Any], str] = lambda s: f"seed {s}") -> None:
    """Success over training steps: one panel per key of `curves` (a controller), a line per key of
    its value (a seed: `label` names it), each line a list of (step, success in [0, 1]). The x axis
    runs to `xmax` or the last step drawn. tools/gustpilot-sweep draws its group and trial curves
    with it."""
    w, h, ml, mr, mt, mb = 900, 300, 60, 170, 30, 40
    colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"]
    xmax = max([xmax] + [st for by in curves.values() for ev in by.values() for st, _ in ev])
    if title is None:
        title = ("Periodic evaluation (held-out episodes of the evaluation area, 1 m) per training seed; "
                 "made by .venv/bin/gustpilot-seeds-table")
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h * len(curves) + 30}" font-family="sans-serif" font-size="12">',
           '<rect width="100%" height="100%" fill="white"/>',
           f'<text x="{w / 2}" y="18" text-anchor="middle" font-size="14">{html.escape(title)}</text>']
    for i, (c, by_seed) in enumerate(curves.items()):
        top = 30 + i * h
        pw, ph = w - ml - mr, h - mt - mb
        x = lambda st: ml + pw * st / xmax
        y = lambda ok: top + mt + ph * (1 - ok)
        out.append(f'<text x="{ml}" y="{top + mt - 8}" font-size="13">{html.escape(c.upper())}</text>')
        out.append(f'<rect x="{ml}" y="{top + mt}" width="{pw}" height="{ph}" fill="none" stroke="black"/>')
        for k in range(0, 11, 2):
            yy = y(k / 10)
            out.append(f'<line x1="{ml}" x2="{ml + pw}" y1="{yy:.1f}" y2="{yy:.1f}" stroke="#ddd"/>')
            out.append(f'<text x="{ml - 6}" y="{yy + 4:.1f}" text-anchor="end">{10 * k}%</text>')
        tick = next(t for t in (250_000, 100_000, 50_000, 25_000, 10_000, 5_000, 2_000, 1_000, 500, 100, 1)
                    if xmax // t >= 4 or t == 1)
        for k in range(0, xmax + 1, tick):
            xx = x(k)
            text = f"{k // 1000}k" if tick >= 1000 else f"{k / 1000:g}k"
            out.append(f'<text x="{xx:.1f}" y="{top + mt + ph + 16}" text-anchor="middle">{text}</text>')
        out.append(f'<text x="{ml + pw / 2}" y="{top + h - 4}" text-anchor="middle">training step</text>')
        for j, (s, ev) in enumerate(sorted(by_seed.items())):
            col = colours[j % len(colours)]
            pts = " ".join(f"{x(st):.1f},{y(ok):.1f}" for st, ok in ev)
            if pts:
                out.append(f'<polyline points="{pts}" fill="none" stroke="{col}" stroke-width="1.5"/>')
            ly = top + mt + 16 * j + 10
            out.append(f'<line x1="{ml + pw + 10}" x2="{ml + pw + 30}" y1="{ly}" y2="{ly}" stroke="{col}" stroke-width="2"/>')
            last = ("" if not ev else f", {ev[-1][0] // 1000}k" if ev[-1][0] >= 10_000 else f", {ev[-1][0]}") or ", none"
            out.append(f'<text x="{ml + pw + 35}" y="{ly + 4}">{html.escape(label(s))}{last}</text>')
    out.append("</svg>")
    with open(path + ".tmp", "w") as f:
        f.write("\n".join(out) + "\n")
    os.replace(path + ".tmp", path)


def over_seeds(c: str, entries: Sequence[tuple[int, dict[str, Any]]], only: str | None) -> tuple[str, dict[str, Any]]:
    """The mean +- sample sd row (Markdown, JSON) of controller c over the finished seeds `entries`;
    `only` names their common convention where the row is one convention's subset of mixed seeds."""
    convs = sorted({convention(c, s) for s, _ in entries})
    conv = "-" if not convs else convs[0] if len(convs) == 1 else "mixed: " + ", ".join(convs)
    if only is not None:
        conv += " only"
    agg = {"controller": c, "seeds": [s for s, _ in entries], "sac_actions": conv, "subset": only}
    cells = []
    for key, _, fmt in METRICS:
        vals = [r[key] for _, r in entries]
        mean = statistics.fmean(vals) if vals else None
        sd = statistics.stdev(vals) if len(vals) > 1 else None
        cells.append("-" if mean is None else fmt.format(mean) + ("" if sd is None else " +- " + fmt.format(sd).rstrip("%")))
        agg[key] = {"mean": mean, "sd": sd}
    return f"| {c} | {len(entries)} | {conv} | " + " | ".join(cells) + " |", agg


def main() -> None:
    table1 = "results/table1/summary.json"
    if not os.path.exists(table1):
        sys.exit("seeds-table: results/table1/summary.json is missing: run gustpilot eval --controllers pid,lb,mf --out results/table1")
    rows = {"pid": [(None, summary_row(table1, "pid"))]}
    for c in ("lb", "mf"):
        rows[c] = [(0, summary_row(table1, c))]
        for path in sorted(glob.glob(f"results/seeds/table1-{c}-s*/summary.json")):
            seed = int(re.search(r"-s(\d+)/summary.json$", path).group(1))
            rows[c].append((seed, summary_row(path, c)))

    lines = [
        "# Table 1 per training seed",
        "",
        "Made by `.venv/bin/gustpilot-seeds-table` from `results/table1` (seed 0) and `results/seeds/`",
        "(seeds 1 and up, written by `gustpilot eval ... --out results/seeds/table1-X-sSEED`). The same 500 evaluation",
        "episodes for every row. Mean and spread (the sample standard deviation) over the seeds whose",
        "run has finished its protocol; an unfinished seed is marked and left out of them. Where a",
        "controller's finished seeds mix SAC action conventions, a row per convention (\"X only\") follows.",
        "",
        "| controller | seed | training steps | SAC actions | " + " | ".join(m[1] for m in METRICS) + " |",
        "|---|---|---|---|" + "---|" * len(METRICS),
    ]
    out = {"per_seed": [], "over_seeds": []}
    for c, entries in rows.items():
        for seed, r in entries:
            steps = steps_seen(c, seed) if seed is not None else None
            done = seed is None or finished(c, seed)
            steps_cell = ("-" if seed is None else "unknown") if steps is None else f"{steps:,}"
            if not done:
                steps_cell += " (unfinished)"
            conv = "-" if seed is None else convention(c, seed)
            cells = [m[2].format(r[m[0]]) for m in METRICS]
            lines.append(
                f"| {c} | {'-' if seed is None else seed} | {steps_cell} | {conv} | "
                + " | ".join(cells)
                + " |"
            )
            out["per_seed"].append({"controller": c, "seed": seed, "training_steps": steps, "finished": done,
                                    "sac_actions": conv,
                                    **{m[0]: r[m[0]] for m in METRICS}})
    lines += ["", "| controller | finished seeds | SAC actions | " + " | ".join(f"{m[1]} (mean +- sd)" for m in METRICS) + " |",
              "|---|---|---|" + "---|" * len(METRICS)]
    for c in ("lb", "mf"):
        entries = [(s, r) for s, r in rows[c] if finished(c, s)]
        convs = sorted({convention(c, s) for s, _ in entries})
        groups = [(None, entries)]
        if len(convs) > 1:
            # Mixed conventions: also each convention's seeds on their own, a consistent comparison.
            groups += [(v, [(s, r) for s, r in entries if convention(c, s) == v]) for v in convs]
        for only, group in groups:
            line, agg = over_seeds(c, group, only)
            lines.append(line)
            out["over_seeds"].append(agg)
    curves = {c: {s: evaluations(c, s) for s in seeds_of(c)} for c in ("lb", "mf")}
    more, out["at_budget"] = budget_table(curves)
    lines += more
    os.makedirs("results", exist_ok=True)
    curves_svg(curves, "results/seeds_curves.svg")
    for name, text in (("results/seeds.md", "\n".join(lines) + "\n"), ("results/seeds.json", json.dumps(out, indent=2) + "\n")):
        with open(name + ".tmp", "w") as f:
            f.write(text)
        os.replace(name + ".tmp", name)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
