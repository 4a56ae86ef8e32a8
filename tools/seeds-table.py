#!/usr/bin/env python3
"""Table 1 per training seed, with the mean and spread over seeds: results/seeds.md and .json.

Seed 0's rows come from results/table1 (the shipped policies); seed N > 0 from
results/seeds/table1-<controller>-s<N>, which `tools/training-runs.sh publish N` writes. Every row
names the training steps its policy saw (results/training/train-<controller>-s<N>/checkpoint.json).
The PID has no seed: it is one row. The mean and the spread (the sample standard deviation; with one
seed there is none) are over the seeds whose run has finished its protocol (steps >= `train.steps` in
the run's config.json); an unfinished seed is listed with its steps and left out of them. Runs from
the repository root:

    python3 tools/seeds-table.py
"""

import glob
import json
import os
import re
import statistics
import sys

METRICS = [
    ("success_rate_pct", "success", "{:.1f}%"),
    ("mean_steps", "mean steps", "{:.1f}"),
    ("mean_reward_per_step", "reward/step", "{:.3f}"),
]


def summary_row(path, controller):
    with open(path) as f:
        data = json.load(f)
    for row in data["summaries"]:
        if row["controller"] == controller:
            return row
    raise SystemExit(f"seeds-table: {path} has no row for {controller}")


def run_field(controller, seed, name, *keys):
    """A field of results/training/train-<controller>-s<seed>/<name>, or None where it is missing."""
    try:
        with open(f"results/training/train-{controller}-s{seed}/{name}") as f:
            value = json.load(f)
        for k in keys:
            value = value[k]
        return value
    except (OSError, ValueError, KeyError, TypeError):
        return None


def as_int(value):
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def steps_seen(controller, seed):
    return as_int(run_field(controller, seed, "checkpoint.json", "step"))


def protocol_steps(controller, seed):
    return as_int(run_field(controller, seed, "config.json", "train", "steps"))


def convention(controller, seed):
    """The SAC action convention of the seed's run: unit-box (`sac.unit_actions`) or scaled."""
    sac = run_field(controller, seed, "config.json", "train", "sac")
    if not isinstance(sac, dict):
        return "unknown"
    return "unit-box" if sac.get("unit_actions", False) else "scaled"


def finished(controller, seed):
    """True when the seed's run has seen every step of its protocol; unknown counts as unfinished."""
    steps, total = steps_seen(controller, seed), protocol_steps(controller, seed)
    return steps is not None and total is not None and steps >= total


def main():
    table1 = "results/table1/summary.json"
    if not os.path.exists(table1):
        sys.exit("seeds-table: results/table1/summary.json is missing: run tools/training-runs.sh publish")
    rows = {"pid": [(None, summary_row(table1, "pid"))]}
    for c in ("lb", "mf"):
        rows[c] = [(0, summary_row(table1, c))]
        for path in sorted(glob.glob(f"results/seeds/table1-{c}-s*/summary.json")):
            seed = int(re.search(r"-s(\d+)/summary.json$", path).group(1))
            rows[c].append((seed, summary_row(path, c)))

    lines = [
        "# Table 1 per training seed",
        "",
        "Made by `python3 tools/seeds-table.py` from `results/table1` (seed 0) and `results/seeds/`",
        "(seeds 1 and up, written by `tools/training-runs.sh publish SEED`). The same 500 evaluation",
        "episodes for every row. Mean and spread (the sample standard deviation) over the seeds whose",
        "run has finished its protocol; an unfinished seed is marked and left out of them.",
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
        cells = []
        convs = sorted({convention(c, s) for s, _ in entries})
        conv = "-" if not convs else convs[0] if len(convs) == 1 else "mixed: " + ", ".join(convs)
        agg = {"controller": c, "seeds": [s for s, _ in entries], "sac_actions": conv}
        for key, _, fmt in METRICS:
            vals = [r[key] for _, r in entries]
            mean = statistics.fmean(vals) if vals else None
            sd = statistics.stdev(vals) if len(vals) > 1 else None
            cells.append("-" if mean is None else fmt.format(mean) + ("" if sd is None else " +- " + fmt.format(sd).rstrip("%")))
            agg[key] = {"mean": mean, "sd": sd}
        lines.append(f"| {c} | {len(entries)} | {conv} | " + " | ".join(cells) + " |")
        out["over_seeds"].append(agg)
    os.makedirs("results", exist_ok=True)
    for name, text in (("results/seeds.md", "\n".join(lines) + "\n"), ("results/seeds.json", json.dumps(out, indent=2) + "\n")):
        with open(name + ".tmp", "w") as f:
            f.write(text)
        os.replace(name + ".tmp", name)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
