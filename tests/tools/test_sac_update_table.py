"""gustpilot_tools.bench.sac_update_table: the SAC update table from criterion's and the PyTorch mirror's outputs."""

import json
import subprocess
import sys

MODULE = ["-m", "gustpilot_tools.bench.sac_update_table"]


def fake_round(root, r, scale):
    """One round: every Rust benchmark at `scale` x a base time, PyTorch at fixed times."""
    torch = []
    for size, tag in (("lb", "lb_276_9"), ("mf", "mf_114_3")):
        for variant in ("original", "v2"):
            for threads in (1, 2):
                key = f"{tag}_{variant}_{threads}t"
                for bench, ms in (("update", 10.0), ("reference", 12.0), ("sgemm_floor", 6.0)):
                    d = root / f"rust-{r}-{threads}" / f"{bench}_{key}" / "new"
                    d.mkdir(parents=True)
                    est = {"mean": {"point_estimate": ms * scale * 1e6}}
                    (d / "estimates.json").write_text(json.dumps(est))
                torch.append(dict(size=size, variant=variant, threads=threads, mean_ms=15.0))
    (root / f"torch-{r}.json").write_text(json.dumps(torch))


def test_ratios_and_floor_share_with_their_range_over_rounds(tmp_path):
    fake_round(tmp_path, 1, 1.0)
    fake_round(tmp_path, 2, 1.5)
    fake_round(tmp_path, 3, 1.2)
    r = subprocess.run([sys.executable, *MODULE, str(tmp_path), "3"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    row = [line for line in r.stdout.splitlines() if line.startswith("| LB 276 -> 9 | original | 1 |")][0]
    cells = [c.strip() for c in row.strip("|").split("|")]
    # Update 10, 15, 12 ms -> median 12.0 (10.0-15.0); PyTorch 15 -> 1.25x (1.00x-1.50x); floor 60 %.
    assert cells[3] == "12.0 (10.0-15.0)"
    assert cells[7] == "1.25x (1.00x-1.50x)"
    assert cells[8] == "60 % (60 %-60 %)"
    assert len([line for line in r.stdout.splitlines() if line.startswith("| ")]) == 1 + 8  # header + rows


def test_refuses_a_missing_round(tmp_path):
    fake_round(tmp_path, 1, 1.0)
    r = subprocess.run([sys.executable, *MODULE, str(tmp_path), "2"], capture_output=True, text=True)
    assert r.returncode != 0
