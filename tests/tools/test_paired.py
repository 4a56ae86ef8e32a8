"""gustpilot_tools.paired: McNemar's paired comparison of controllers on the same episodes."""

import subprocess
import sys



def write(path, outcomes):
    rows = ["controller,episode,outcome"] + [f"x,{i},{o}" for i, o in enumerate(outcomes)]
    path.write_text("\n".join(rows) + "\n")
    return path


def run(*args):
    return subprocess.run([sys.executable, "-m", "gustpilot_tools.paired", *args], capture_output=True, text=True)


def test_counts_discordant_episodes_and_z(tmp_path):
    # Learned reaches episodes 0-5, the baseline 4-9: only learned 4, only baseline 4 -> z = 0;
    # against an all-failure baseline: 6 / 0 -> z = 6 / sqrt(6).
    learned = write(tmp_path / "l.csv", ["success"] * 6 + ["failure"] * 4)
    base = write(tmp_path / "b.csv", ["failure"] * 4 + ["success"] * 6)
    none = write(tmp_path / "n.csv", ["truncated"] * 10)
    r = run("--baseline", f"pid={base}", "--baseline", f"zero={none}", f"lb={learned}")
    assert r.returncode == 0, r.stderr
    row = [line for line in r.stdout.splitlines() if line.startswith("| lb |")][0]
    assert "| 60.0% |" in row
    assert "4 / 4 (+0.0)" in row
    assert f"6 / 0 (+{6 / 6 ** 0.5:.1f})" in row


def test_different_episode_sets_are_refused(tmp_path):
    a = write(tmp_path / "a.csv", ["success"] * 3)
    b = write(tmp_path / "b.csv", ["success"] * 4)
    r = run("--baseline", f"pid={b}", f"lb={a}")
    assert r.returncode == 1
    assert "same episodes" in r.stderr


def test_a_file_that_is_not_an_eval_csv_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    good = write(tmp_path / "g.csv", ["success"])
    r = run("--baseline", f"pid={good}", f"lb={bad}")
    assert r.returncode == 1
    assert "not an episodes CSV" in r.stderr
    assert run("--baseline", "nonsense", f"lb={good}").returncode == 2
