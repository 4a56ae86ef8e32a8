"""gustpilot_tools.seeds_table: Table 1 per training seed, with the mean and the spread over seeds."""

import json
import os
import subprocess
import sys

import pytest



def summary(rows):
    return {"summaries": [
        {"controller": c, "success_rate_pct": s, "mean_steps": n, "mean_reward_per_step": r}
        for c, s, n, r in rows
    ]}


def write(root, rel, data):
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(data))


def run(cwd):
    return subprocess.run([sys.executable, "-m", "gustpilot_tools.seeds_table"], cwd=cwd, capture_output=True, text=True)


def trained(root, controller, seed, step, total=1_000_000, unit_actions=True):
    """A run snapshot that has seen `step` of its protocol's `total` steps."""
    write(root, f"results/training/train-{controller}-s{seed}/checkpoint.json", {"dir": f"ckpt-{step:09}", "step": step})
    write(root, f"results/training/train-{controller}-s{seed}/config.json",
          {"train": {"steps": total, "sac": {"unit_actions": unit_actions}}})


def test_mean_and_sample_spread_over_finished_seeds(tmp_path):
    write(tmp_path, "results/table1/summary.json",
          summary([("pid", 45.6, 287.1, 3.4), ("lb", 30.0, 300.0, 2.0), ("mf", 50.0, 400.0, 8.0)]))
    write(tmp_path, "results/seeds/table1-lb-s1/summary.json", summary([("lb", 40.0, 280.0, 3.0)]))
    write(tmp_path, "results/seeds/table1-lb-s2/summary.json", summary([("lb", 50.0, 260.0, 4.0)]))
    write(tmp_path, "results/seeds/table1-lb-s3/summary.json", summary([("lb", 90.0, 200.0, 9.0)]))
    write(tmp_path, "results/seeds/table1-mf-s1/summary.json", summary([("mf", 10.0, 100.0, 1.0)]))
    trained(tmp_path, "lb", 0, 1_000_077, unit_actions=False)
    for seed in (1, 2):
        trained(tmp_path, "lb", seed, 1_000_077)
    trained(tmp_path, "lb", 3, 1234)        # unfinished: listed, not averaged
    trained(tmp_path, "mf", 0, 1_000_000)   # mf seed 1 has no snapshot: unknown, not averaged
    r = run(tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "results/seeds.json").read_text())
    lb = next(a for a in out["over_seeds"] if a["controller"] == "lb")
    assert lb["seeds"] == [0, 1, 2]
    assert lb["sac_actions"] == "mixed: scaled, unit-box"
    assert lb["success_rate_pct"]["mean"] == pytest.approx(40.0)
    assert lb["success_rate_pct"]["sd"] == pytest.approx(10.0)  # sample sd of 30, 40, 50
    assert lb["subset"] is None
    # Mixed conventions: each convention's seeds also on their own.
    subsets = {a["subset"]: a for a in out["over_seeds"] if a["controller"] == "lb" and a["subset"]}
    assert sorted(subsets) == ["scaled", "unit-box"]
    assert subsets["unit-box"]["seeds"] == [1, 2]
    assert subsets["unit-box"]["success_rate_pct"]["mean"] == pytest.approx(45.0)
    assert subsets["unit-box"]["success_rate_pct"]["sd"] == pytest.approx(7.0711, abs=1e-3)
    assert subsets["scaled"]["seeds"] == [0] and subsets["scaled"]["success_rate_pct"]["sd"] is None
    mf = next(a for a in out["over_seeds"] if a["controller"] == "mf")
    assert [a["subset"] for a in out["over_seeds"] if a["controller"] == "mf"] == [None]   # one convention: no subset rows
    assert mf["seeds"] == [0] and mf["success_rate_pct"]["sd"] is None
    assert mf["sac_actions"] == "unit-box"
    assert mf["success_rate_pct"]["mean"] == pytest.approx(50.0)
    per = {(p["controller"], p["seed"]): p for p in out["per_seed"]}
    assert per[("lb", 3)]["training_steps"] == 1234 and not per[("lb", 3)]["finished"]
    assert per[("mf", 1)]["training_steps"] is None and not per[("mf", 1)]["finished"]
    assert per[("lb", 0)]["finished"]
    md = (tmp_path / "results/seeds.md").read_text()
    assert "| lb | 3 | mixed: scaled, unit-box | 40.0% +- 10.0 |" in md
    assert "| lb | 2 | unit-box only | 45.0% +- 7.1 |" in md
    assert "| lb | 1 | scaled only | 30.0% |" in md
    assert "| lb | 0 | 1,000,077 | scaled | 30.0% |" in md
    assert "| lb | 3 | 1,234 (unfinished) | unit-box | 90.0% |" in md
    assert "| mf | 1 | unknown (unfinished) | unknown |" in md
    assert not any(name.endswith(".tmp") for name in os.listdir(tmp_path / "results"))


def test_no_finished_seed_gives_no_mean(tmp_path):
    write(tmp_path, "results/table1/summary.json",
          summary([("pid", 45.6, 287.1, 3.4), ("lb", 30.0, 300.0, 2.0), ("mf", 50.0, 400.0, 8.0)]))
    trained(tmp_path, "lb", 0, 500_000)
    r = run(tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "results/seeds.json").read_text())
    lb = next(a for a in out["over_seeds"] if a["controller"] == "lb")
    assert lb["seeds"] == [] and lb["success_rate_pct"]["mean"] is None
    assert "| lb | 0 | - | - | - | - |" in (tmp_path / "results/seeds.md").read_text()


def test_a_missing_table1_is_a_clear_error(tmp_path):
    r = run(tmp_path)
    assert r.returncode != 0
    assert "results/table1/summary.json is missing" in r.stderr


def evals(root, controller, seed, rows):
    p = root / f"results/training/train-{controller}-s{seed}/eval.csv"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("step,episode,success,mean_steps,mean_reward\n"
                 + "".join(f"{st},{i},{ok},300.0,0.0\n" for i, (st, ok) in enumerate(rows)))


def test_matched_budgets_average_each_seeds_last_window(tmp_path):
    write(tmp_path, "results/table1/summary.json",
          summary([("pid", 45.6, 287.1, 3.4), ("lb", 30.0, 300.0, 2.0), ("mf", 50.0, 400.0, 8.0)]))
    # Seed 0 saw 260k steps, seed 1 only 110k: each evaluation runs at the first episode end after
    # its 25,000-step multiple.
    trained(tmp_path, "lb", 0, 260_000)
    evals(tmp_path, "lb", 0, [(25_000 * k + 113, 0.1 * k) for k in range(1, 11)])
    trained(tmp_path, "lb", 1, 110_000)
    evals(tmp_path, "lb", 1, [(25_050, 0.0), (50_020, 0.2), (75_300, 0.2), (100_001, 0.4)])
    # A variant of seed 0 is not a seed.
    evals(tmp_path, "lb", "0-legacy", [(100_000, 1.0)])
    r = run(tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "results/seeds.json").read_text())
    rows = {(a["controller"], a["budget"]): a for a in out["at_budget"]}
    at100 = rows[("lb", 100_000)]
    assert at100["per_seed"]["0"] == pytest.approx(25.0)   # 10, 20, 30, 40 %
    assert at100["per_seed"]["1"] == pytest.approx(20.0)   # 0, 20, 20, 40 %
    assert at100["seeds"] == 2 and at100["mean"] == pytest.approx(22.5)
    assert at100["sd"] == pytest.approx(3.5355, abs=1e-3)
    at250 = rows[("lb", 250_000)]
    assert at250["per_seed"] == {"0": pytest.approx(85.0), "1": None}   # 70, 80, 90, 100 %; seed 1 not there yet
    assert at250["seeds"] == 1 and at250["sd"] is None
    assert ("lb", 500_000) not in rows and not any(a["controller"] == "mf" for a in out["at_budget"])
    md = (tmp_path / "results/seeds.md").read_text()
    assert "| lb | 100,000 | 25.0% | 20.0% | 22.5% +- 3.5 (n=2) |" in md
    assert "| lb | 250,000 | 85.0% | - | 85.0% (n=1) |" in md
    svg = (tmp_path / "results/seeds_curves.svg").read_text()
    assert svg.count("<polyline") == 2 and "seed 1, 100k" in svg


def test_a_broken_eval_log_is_a_clear_error(tmp_path):
    write(tmp_path, "results/table1/summary.json",
          summary([("pid", 45.6, 287.1, 3.4), ("lb", 30.0, 300.0, 2.0), ("mf", 50.0, 400.0, 8.0)]))
    trained(tmp_path, "lb", 0, 100_000)
    p = tmp_path / "results/training/train-lb-s0/eval.csv"
    p.write_text("step,success\n25000,not-a-number\n")
    r = run(tmp_path)
    assert r.returncode != 0
    assert "train-lb-s0/eval.csv is not a periodic-evaluation log" in r.stderr
