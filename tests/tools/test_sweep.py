"""tools/gustpilot-sweep end to end on a local Ray: a 2x2 sweep of tiny trials, a kill and a resume that
ends where an uninterrupted trial ends, a failing trial that leaves the others alone, and bad specs;
direct trials (their own schema, no checkpoints, curve.csv and summary.json) end to end and on
hand-written run folders.

Needs a gustpilot built with the train feature ($GUSTPILOT_BIN; tools/pytest.sh builds it)."""

import csv
import json
import re
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
SWEEP = REPO / "tools" / "gustpilot-sweep"
BIN = os.environ.get("GUSTPILOT_BIN", str(REPO / "target" / "release" / "gustpilot"))
STEPS = 3000
CHECKPOINT_EVERY = 500

TINY = f"""
controllers = CONTROLLERS
seeds = SEEDS
steps = {STEPS}
threads = 1
poll_s = 0.5

[train]
checkpoint_every = {CHECKPOINT_EVERY}
eval_every = 1000
eval_episodes = 3
log_every = 100

[train.sac]
hidden = [16, 16]
batch = 32
replay_capacity = 5000
initial_random_steps = 200

[report]
episodes = 6
threads = 1
"""


def spec(tmp, name, controllers=("lb", "mf"), seeds=(0, 1), extra=""):
    text = (f'name = "{name}"\nroot = "{tmp}/runs"\n' + extra
            + TINY.replace("CONTROLLERS", json.dumps(list(controllers))).replace("SEEDS", json.dumps(list(seeds))))
    p = pathlib.Path(tmp) / f"{name}.toml"
    p.write_text(text)
    return p


def sweep(*args, **kw):
    return subprocess.run([sys.executable, str(SWEEP), *map(str, args), "--bin", BIN], capture_output=True,
                          text=True, cwd=REPO, **kw)


def run_files(run):
    """What must be equal between two runs of one trial: the logs, the checkpoint (networks, Adam
    moments, replay), the exported policies."""
    run = pathlib.Path(run)
    ckpt = json.loads((run / "checkpoint.json").read_text())["dir"]
    files = ["episodes.csv", "losses.csv", "eval.csv", "checkpoint.json", "policy.safetensors",
             "best.safetensors", f"{ckpt}/agent.safetensors", f"{ckpt}/replay.bin"]
    return {f: (run / f).read_bytes() for f in files}


def train_pids(run):
    """The `gustpilot train` processes of the run folder (not the sweep's supervisor around one)."""
    pids = []
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            args = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if args[0].endswith(b"gustpilot") and b"train" in args and str(run).encode() in args:
            pids.append(int(d.name))
    return pids


def wait_for_checkpoint(run, driver):
    """Until the trial's first checkpoint is published (a bound of 10 minutes against a hung sweep)."""
    deadline = time.monotonic() + 600
    while not (run / "checkpoint.json").exists():
        assert driver.poll() is None, "the sweep ended before its trial checkpointed"
        assert time.monotonic() < deadline, "no checkpoint after 10 minutes"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def train_binary():
    r = subprocess.run([BIN, "export", "--run", "/nonexistent-run"], capture_output=True, text=True)
    assert "without training" not in r.stderr, f"{BIN} lacks the train feature: build it with --features train"
    return BIN


@pytest.fixture(scope="module")
def two_by_two(tmp_path_factory, train_binary):
    tmp = tmp_path_factory.mktemp("sweep")
    p = spec(tmp, "grid")
    r = sweep("run", p)
    assert r.returncode == 0, r.stdout + r.stderr
    return tmp, p, r


def test_a_2x2_sweep_runs_every_trial_to_its_budget_and_reports_its_metrics_to_tune(two_by_two):
    tmp, p, r = two_by_two
    root = tmp / "runs" / "sweep-grid"
    names = sorted(f"{c}-lee-gust-s{s}" for c in ("lb", "mf") for s in (0, 1))
    for n in names:
        run = root / n
        ckpt = json.loads((run / "checkpoint.json").read_text())
        assert ckpt["step"] >= STEPS, n
        cfg = json.loads((run / "config.json").read_text())
        assert cfg["controller"] == n[:2] and cfg["train"]["seed"] == int(n[-1])
        assert cfg["train"]["sac"]["hidden"] == [16, 16] and cfg["train"]["eval_every"] == 1000
        # What Tune got: the trial's metrics as its logs grew, the last one the finished run's.
        results = [json.loads(line) for line in (root / "tune" / n / "result.json").read_text().splitlines()]
        steps = [m["step"] for m in results]
        assert steps == sorted(steps) and len(results) >= 2, steps
        last = results[-1]
        episodes = (run / "episodes.csv").read_text().splitlines()[1:]
        assert last["finished"] and last["episodes"] == len(episodes)
        assert last["step"] == int(episodes[-1].split(",")[1])
        assert last["evaluations"] == len((run / "eval.csv").read_text().splitlines()) - 1 >= 2
        assert 0.0 <= last["eval_success"] <= 1.0
    st = sweep("status", p)
    assert st.returncode == 0
    assert sum(line.split()[1] == "finished" for line in st.stdout.splitlines()[2:]) == 4, st.stdout


def test_resuming_a_finished_sweep_redoes_nothing(two_by_two):
    tmp, p, _ = two_by_two
    root = tmp / "runs" / "sweep-grid"
    before = {n.name: run_files(n) for n in root.iterdir() if (n / "checkpoint.json").exists()}
    logs = {n: (root / n / "train.log").read_text() for n in before}
    # Without --resume a sweep with runs is refused.
    r = sweep("run", p)
    assert r.returncode == 2 and "--resume" in r.stderr, r.stderr
    r = sweep("run", p, "--resume")
    assert r.returncode == 0, r.stdout + r.stderr
    for n, files in before.items():
        assert run_files(root / n) == files, n
        assert (root / n / "train.log").read_text() == logs[n], f"{n} was started again"


def test_report_writes_the_seeds_table_curves_and_table1_of_each_trial(two_by_two):
    tmp, p, _ = two_by_two
    r = sweep("report", p)
    assert r.returncode == 0, r.stdout + r.stderr
    root = tmp / "runs" / "sweep-grid"
    out = json.loads((root / "report" / "seeds.json").read_text())
    assert len(out["per_trial"]) == 4
    for row in out["per_trial"]:
        summary = json.loads((root / row["trial"] / "table1" / "summary.json").read_text())
        assert summary["summaries"][0]["controller"] == row["controller"]
        assert row["table1"] == summary["summaries"][0]
        assert summary["summaries"][0]["episodes"] == 6
    for g in out["over_seeds"]:
        rows = [t["table1"]["success_rate_pct"] for t in out["per_trial"] if t["group"] == g["group"]]
        assert g["seeds"] == [0, 1]
        assert g["success_rate_pct"]["mean"] == pytest.approx(sum(rows) / 2)
        assert g["success_rate_pct"]["sd"] == pytest.approx(abs(rows[0] - rows[1]) / 2 ** 0.5)
    assert {(b["group"], b["budget"]) for b in out["at_budget"]} >= {("lb-lee-gust", STEPS), ("mf-lee-gust", STEPS)}
    md = (root / "report" / "seeds.md").read_text()
    assert "| lb-lee-gust | 2 |" in md and "| mf-lee-gust-s1 | finished | " in md
    assert (root / "report" / "curves.svg").read_text().startswith("<svg")
    assert sorted(f.name for f in (root / "report" / "trials").iterdir()) == sorted(
        f"{c}-lee-gust-s{s}.svg" for c in ("lb", "mf") for s in (0, 1))


@pytest.mark.parametrize("how", ["sigkill-everything", "ctrl-c"])
def test_a_killed_sweep_resumes_to_where_an_uninterrupted_trial_ends(tmp_path, two_by_two, how):
    ref_tmp, _, _ = two_by_two
    reference = ref_tmp / "runs" / "sweep-grid" / "lb-lee-gust-s0"
    p = spec(tmp_path, "kill", controllers=("lb",), seeds=(0,))
    run = tmp_path / "runs" / "sweep-kill" / "lb-lee-gust-s0"
    driver = subprocess.Popen([sys.executable, str(SWEEP), "run", str(p), "--bin", BIN], cwd=REPO,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        # Once the trial has its first checkpoint: SIGKILL to the driver and the Ray it started, or
        # SIGINT to the driver (Ctrl-C: Tune stops the trial).
        wait_for_checkpoint(run, driver)
        if how == "ctrl-c":
            driver.send_signal(signal.SIGINT)
            assert driver.wait(timeout=600) == 1   # unfinished trials: not a success
        else:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
        # The trial's gustpilot train does not outlive its sweep: it checkpoints and exits.
        deadline = time.monotonic() + 300
        while train_pids(run) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not train_pids(run), "gustpilot train outlived the killed sweep"
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        for pid in train_pids(run):
            os.kill(pid, signal.SIGKILL)
    step = json.loads((run / "checkpoint.json").read_text())["step"]
    assert CHECKPOINT_EVERY <= step < STEPS, f"the kill did not land mid-run (checkpoint at {step})"
    # Either way train got one SIGTERM: a checkpoint at its next episode end, then a clean exit.
    log = (run / "train.log").read_text()
    assert "stopping on request: writing a checkpoint" in log and "stopped: continue with --resume" in log, log
    st = sweep("status", p)
    assert " stopped " in st.stdout, st.stdout

    r = sweep("run", p, "--resume")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "--resume" in (run / "train.log").read_text().split("== gustpilot-sweep:")[-1]
    resumed, full = run_files(run), run_files(reference)
    for f in full:
        assert resumed[f] == full[f], f"{f} differs from the uninterrupted trial's"


def test_a_trial_killed_outright_is_reported_failed_and_resumes_to_where_an_uninterrupted_trial_ends(tmp_path, two_by_two):
    ref_tmp, _, _ = two_by_two
    reference = ref_tmp / "runs" / "sweep-grid" / "mf-lee-gust-s1"
    p = spec(tmp_path, "killtrial", controllers=("mf",), seeds=(1,))
    run = tmp_path / "runs" / "sweep-killtrial" / "mf-lee-gust-s1"
    driver = subprocess.Popen([sys.executable, str(SWEEP), "run", str(p), "--bin", BIN], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for_checkpoint(run, driver)
        pids = train_pids(run)
        assert len(pids) == 1, pids
        os.kill(pids[0], signal.SIGKILL)   # no checkpoint on the way out: the resume takes the last published one
        out, err = driver.communicate(timeout=600)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
    assert driver.returncode == 1, out + err
    assert "trial mf-lee-gust-s1 FAILED" in err and "run " in err and "--resume" in err, err
    step = json.loads((run / "checkpoint.json").read_text())["step"]
    assert CHECKPOINT_EVERY <= step < STEPS, f"the kill did not land mid-run (checkpoint at {step})"
    st = sweep("status", p)
    assert re.search(r"mf-lee-gust-s1 +failed", st.stdout), st.stdout

    r = sweep("run", p, "--resume")
    assert r.returncode == 0, r.stdout + r.stderr
    resumed, full = run_files(run), run_files(reference)
    for f in full:
        assert resumed[f] == full[f], f"{f} differs from the uninterrupted trial's"


def test_a_failing_trial_is_reported_with_its_log_and_the_others_finish(tmp_path, train_binary):
    broken = tmp_path / "scenario.broken.toml"
    broken.write_text("[task]\nno_such_setting = 1\n")
    p = spec(tmp_path, "fail", controllers=("mf",), seeds=(0,),
             extra=f'scenarios = ["paper-literal", "{broken}"]\n')
    r = sweep("run", p)
    assert r.returncode == 1
    assert "trial mf-broken-s0 FAILED" in r.stderr and "train.log" in r.stderr, r.stderr
    good = tmp_path / "runs" / "sweep-fail" / "mf-paper-literal-s0"
    assert json.loads((good / "checkpoint.json").read_text())["step"] >= STEPS
    state = json.loads((tmp_path / "runs" / "sweep-fail" / "mf-broken-s0" / "sweep-trial.json").read_text())
    assert state["state"] == "failed" and state["returncode"] != 0
    st = sweep("status", p)
    assert re.search(r"mf-broken-s0 +failed", st.stdout), st.stdout
    assert re.search(r"mf-paper-literal-s0 +finished", st.stdout), st.stdout


@pytest.mark.parametrize("text,message", [
    ('name = "x"\ncontrollers = ["lb"\n', "is not valid TOML"),
    ('name = "x"\ncontrollers = ["pid"]\nseeds = [0]\nsteps = 10\n', "unknown controller 'pid'"),
    ('name = "x"\ncontrollers = ["lb"]\nseeds = [0]\nsteps = 10\n[train]\nnot_a_setting = 1\n',
     "unknown train setting 'not_a_setting'"),
    ('name = "x"\ncontrollers = ["lb"]\nseeds = [0]\nsteps = 10\n[train.sac]\nlr = "fast"\n', "'sac.lr' = 'fast'"),
    ('name = "x"\ncontrollers = ["lb"]\nseeds = [0]\nsteps = 10\n[train]\nseed = 3\n', "'seed' is set by"),
    ('name = "x"\ncontrollers = ["lb"]\nseeds = [0]\nsteps = 10\n[grid]\n"sac.variant" = []\n', "non-empty list"),
    ('name = "x"\ncontrollers = ["lb"]\nseeds = [0]\nsteps = 10\nscenarios = ["nowhere.toml"]\n',
     "scenario 'nowhere.toml'"),
    ('name = "x"\ncontrollers = ["lb"]\nseeds = [0]\n', "needs 'steps'"),
    ('name = "x"\ncontrollers = ["lb"]\nseeds = [0]\nsteps = 10\nsteeps = 3\n', "unknown key(s) steeps"),
    ('name = "a b"\ncontrollers = ["lb"]\nseeds = [0]\nsteps = 10\n', "'name' must be"),
])
def test_a_bad_spec_is_refused_with_a_clear_message(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    for cmd in ("status", "run"):
        r = sweep(cmd, p)
        assert r.returncode == 2, r.stdout + r.stderr
        assert message in r.stderr, r.stderr
        assert "Traceback" not in r.stderr


def test_a_missing_binary_is_refused(tmp_path):
    p = spec(tmp_path, "nobin", controllers=("lb",), seeds=(0,))
    r = subprocess.run([sys.executable, str(SWEEP), "run", str(p), "--bin", str(tmp_path / "nope")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no gustpilot binary" in r.stderr, r.stderr


def test_the_shipped_specs_load(tmp_path):
    # From outside the repository, which $GUSTPILOT_ROOT names (the sweeps' root folders are relative to
    # the current directory, the train settings' schema is the repository's).
    env = dict(os.environ, GUSTPILOT_ROOT=str(REPO))
    for name, trials in (("sweep.example.toml", 8), ("sweep.paper.toml", 12), ("sweep.lee-gust-lb.toml", 3),
                         ("sweep.paper-literal-lb.toml", 3), ("sweep.lee-gust-mf.toml", 3), ("sweep.lee-gust-lb-far.toml", 3)):
        r = subprocess.run([sys.executable, str(SWEEP), "status", str(REPO / "config" / name)], capture_output=True,
                           text=True, cwd=tmp_path, env=env)
        assert r.returncode == 0, r.stderr
        assert len(r.stdout.splitlines()) == 2 + trials, r.stdout


def test_outside_the_repository_without_gustpilot_root_is_a_clear_error(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "GUSTPILOT_ROOT"}
    r = subprocess.run([sys.executable, "-m", "gustpilot_tools.sweep", "status", str(REPO / "config" / "sweep.example.toml")],
                       capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "not inside the gustpilot repository" in r.stderr and "GUSTPILOT_ROOT" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_the_module_and_the_console_script_are_the_wrapper(tmp_path):
    # `python -m gustpilot_tools.sweep` and .venv/bin/gustpilot-sweep (the console script beside this
    # Python) answer as tools/gustpilot-sweep does.
    p = REPO / "config" / "sweep.example.toml"
    ref = sweep("status", p)
    mod = subprocess.run([sys.executable, "-m", "gustpilot_tools.sweep", "status", str(p), "--bin", BIN],
                         capture_output=True, text=True, cwd=REPO)
    script = pathlib.Path(sys.executable).parent / "gustpilot-sweep"
    cs = subprocess.run([str(script), "status", str(p), "--bin", BIN], capture_output=True, text=True, cwd=REPO)
    assert ref.returncode == mod.returncode == cs.returncode == 0, ref.stderr + mod.stderr + cs.stderr
    assert ref.stdout == mod.stdout == cs.stdout


def test_train_settings_with_stage_lists_and_tables_round_trip_through_the_trial_config():
    import tomllib

    from gustpilot_tools import sweep as gustpilot_sweep

    d = {
        "eval_every": 0,
        "curriculum": [{"from": 0.0, "d_reached_m": 2.0}, {"from": 0.5, "d_reached_m": 1.0}],
        "warm_start": {"teacher": "lb-script", "steps": 500},
        "sac": {"alpha": 1.0, "hidden": [16, 16]},
    }
    assert tomllib.loads(gustpilot_sweep.to_toml(d)) == d


# ---------------------------------------------------------------------------------------------------
# direct trials: their own recipe (config/direct.example.toml), no checkpoints, curve.csv and summary.json

DIRECT_STEPS = 3000
DIRECT_TINY = f"""
controllers = ["direct"]
seeds = [0]
steps = {DIRECT_STEPS}
threads = 1
poll_s = 0.5

[train]
num_envs = 4
eval_every = 1500
eval_episodes = 2
max_minutes = 0.0

[train.sac]
initial_random_steps = 1000
batch = 32
hidden = [16, 16]
replay_capacity = 10000

[report]
episodes = 6
threads = 1
"""


def direct_spec(tmp, name, extra=""):
    p = pathlib.Path(tmp) / f"{name}.toml"
    p.write_text(f'name = "{name}"\nroot = "{tmp}/runs"\n' + extra + DIRECT_TINY)
    return p


def load(tmp_path, text):
    from gustpilot_tools import sweep as gustpilot_sweep

    p = tmp_path / "spec.toml"
    p.write_text(f'name = "x"\nroot = "{tmp_path}/runs"\nseeds = [0]\nsteps = 10\n' + text)
    return gustpilot_sweep.load_spec(p, binary=BIN)


def test_direct_settings_are_held_to_config_direct_example_toml(tmp_path):
    sweep = load(tmp_path, 'controllers = ["direct"]\n[train]\nnum_envs = 4\nmax_minutes = 1\narea = "train"\n'
                           'eval_seed = 3\nmax_steps = 500\n[train.sac]\nhidden = [16, 16]\n'
                           '[[train.curriculum]]\nfrom = 0.0\nd_reached_m = 1.0\n'
                           '[grid]\nupdates_per_env_step = [0.125, 0.25]\n')
    names = [t["name"] for t in sweep["trials"]]
    assert names == ["direct-lee-gust-updates_per_env_step-0.125-s0", "direct-lee-gust-updates_per_env_step-0.25-s0"]
    cfg = sweep["trials"][1]["train"]
    # max_minutes, a float setting given as an integer, is a float; eval_seed and max_steps are the
    # optional settings direct.example.toml lists commented out.
    assert cfg == {"num_envs": 4, "max_minutes": 1.0, "area": "train", "eval_seed": 3, "max_steps": 500,
                   "sac": {"hidden": [16, 16]}, "curriculum": [{"from": 0.0, "d_reached_m": 1.0}],
                   "updates_per_env_step": 0.25}
    assert isinstance(cfg["max_minutes"], float)


@pytest.mark.parametrize("text,message", [
    ('controllers = ["direct"]\n[train]\nlb_taus = "carry"\n',
     "[train]: unknown train setting 'lb_taus' for direct trials: config/direct.example.toml lists them "
     "('lb_taus' is a setting of lb and mf trials)"),
    ('controllers = ["direct"]\n[train]\ncheckpoint_every = 100\n', "unknown train setting 'checkpoint_every' for direct"),
    ('controllers = ["direct"]\n[grid]\nlog_every = [10, 20]\n', "[grid]: unknown train setting 'log_every' for direct"),
    ('controllers = ["direct"]\n[train]\nnum_envs = "many"\n',
     "'num_envs' = 'many' is not a int like 32 in config/direct.example.toml"),
    ('controllers = ["direct"]\n[train]\neval_seed = "x"\n', "'eval_seed' = 'x' is not a int"),
    ('controllers = ["direct"]\n[train]\nsteps = 5\n', "'steps' is set by"),
    ('controllers = ["lb"]\n[train]\nnum_envs = 4\n',
     "unknown train setting 'num_envs' for lb trials: config/train.example.toml lists them ('num_envs' is a setting of direct trials)"),
    ('controllers = ["lb", "direct"]\n[train]\nnum_envs = 4\n',
     "[train]: 'num_envs' is not a train setting of lb trials (config/train.example.toml lists them): "
     "a setting of only some of the controllers goes in [train.<controller>]"),
    ('controllers = ["lb", "direct"]\n[grid]\ndecision_steps = [1, 10]\n', "'decision_steps' is not a train setting of direct trials"),
    ('controllers = ["lb", "direct"]\n[train.direct]\nlb_taus = "carry"\n',
     "[train.direct]: unknown train setting 'lb_taus' for direct trials"),
    ('controllers = ["direct"]\n[train.mf]\nlog_every = 10\n', "[train.mf] but 'mf' is not one of the spec's controllers"),
    ('controllers = ["lb", "direct"]\n[train]\neval_every = 10\n[train.direct]\neval_every = 20\n',
     "'eval_every' is both in [train] and in [train.direct]"),
    ('controllers = ["direct"]\n[train.direct]\neval_every = 20\n[grid]\neval_every = [10, 20]\n',
     "'eval_every' is both in [train.direct] and in [grid]"),
])
def test_a_bad_direct_spec_is_refused_with_a_clear_message(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\nseeds = [0]\nsteps = 10\n' + text)
    r = sweep("status", p)
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"gustpilot-sweep: {p}" in r.stderr and message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_direct_mixed_with_lb_takes_each_controllers_settings_from_its_own_table(tmp_path):
    sweep = load(tmp_path, 'controllers = ["lb", "direct"]\n[train]\neval_every = 1000\neval_episodes = 5\n'
                           '[train.lb]\nlb_taus = "carry"\ncheckpoint_every = 500\n'
                           '[train.direct]\nnum_envs = 8\nmax_minutes = 2.5\n[train.direct.sac]\nhidden = [16, 16]\n'
                           '[grid]\n"sac.batch" = [32, 64]\n')
    by = {t["name"]: t for t in sweep["trials"]}
    assert sorted(by) == sorted(f"{c}-lee-gust-batch-{b}-s0" for c in ("lb", "direct") for b in (32, 64))
    assert by["lb-lee-gust-batch-64-s0"]["train"] == {"eval_every": 1000, "eval_episodes": 5, "lb_taus": "carry",
                                                      "checkpoint_every": 500, "sac": {"batch": 64}}
    assert by["direct-lee-gust-batch-32-s0"]["train"] == {"eval_every": 1000, "eval_episodes": 5, "num_envs": 8,
                                                          "max_minutes": 2.5, "sac": {"hidden": [16, 16], "batch": 32}}
    from gustpilot_tools import sweep as gustpilot_sweep

    # A direct trial has no --resume (train refuses it); lb keeps it.
    assert "--resume" not in gustpilot_sweep.train_command(by["direct-lee-gust-batch-32-s0"])
    assert "--resume" in gustpilot_sweep.train_command(by["lb-lee-gust-batch-32-s0"])


def write_direct_run(run, rows, summary=None, torn=""):
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.json").write_text(json.dumps({"steps": 4000, "eval_every": 1000}))
    (run / "curve.csv").write_text("train_s,env_steps,updates,success_pct,mean_reward\n"
                                   + "".join(",".join(map(str, r)) + "\n" for r in rows) + torn)
    if summary is not None:
        (run / "summary.json").write_text(json.dumps(summary))


def test_direct_metrics_come_from_curve_csv_and_summary_json(tmp_path):
    from gustpilot_tools import sweep as gustpilot_sweep

    run = tmp_path / "run"
    assert gustpilot_sweep.metrics(run, 4000, "direct")["evaluations"] == 0
    # Mid-run: the last complete row of curve.csv (a torn last line, as a kill mid-write leaves it, is left out).
    write_direct_run(run, [(30.5, 1000, 100, 12.5, -500.0), (61.0, 2000, 225, 40.0, -120.5)], torn="90.2,30")
    m = gustpilot_sweep.metrics(run, 4000, "direct")
    assert m["step"] == m["eval_step"] == 2000 and m["evaluations"] == 2 and m["updates"] == 225
    assert m["eval_success"] == pytest.approx(0.40) and m["eval_reward"] == pytest.approx(-120.5)
    assert m["train_s"] == pytest.approx(61.0)
    assert not m["finished"] and m["episodes"] == 0 and m["best_success"] != m["best_success"]  # nan: no summary yet
    # The end: summary.json, with the best held-out evaluation and the episodes.
    best = {"train_s": 61.0, "env_steps": 2000, "updates": 225, "success_pct": 40.0, "mean_reward": -120.5}
    summary = {"env_steps": 4000, "episodes": 77, "updates": 450, "train_s": 120.0, "best": best,
               "pid_best_pct": 50.0, "cut_by_time": False}
    write_direct_run(run, [(30.5, 1000, 100, 12.5, -500.0), (61.0, 2000, 225, 40.0, -120.5),
                           (120.0, 4000, 450, 25.0, -300.0)], summary)
    m = gustpilot_sweep.metrics(run, 4000, "direct")
    assert m["finished"] and m["step"] == 4000 and m["episodes"] == 77
    assert m["eval_success"] == pytest.approx(0.25) and m["best_success"] == pytest.approx(0.40)
    # lb's and mf's files mean nothing to a direct trial, and the other way round.
    assert not gustpilot_sweep.is_finished(run, 4000, "lb")


@pytest.mark.parametrize("summary,steps,finished", [
    (None, 4000, False),                                        # running, or killed: no summary.json
    ({"env_steps": 4000, "cut_by_time": False}, 4000, True),    # the budget done
    ({"env_steps": 4000, "cut_by_time": False}, 8000, False),   # a larger budget than the run's: again from scratch
    ({"env_steps": 2500, "cut_by_time": True}, 4000, True),     # cut by max_minutes: finished where it stopped
    ({"env_steps": "x"}, 4000, False),                          # not a summary
])
def test_a_direct_trial_is_finished_by_its_summary(tmp_path, summary, steps, finished):
    from gustpilot_tools import sweep as gustpilot_sweep

    run = tmp_path / "run"
    write_direct_run(run, [(1.0, 2500, 10, 0.0, -1.0)], summary)
    assert gustpilot_sweep.is_finished(run, steps, "direct") is finished
    t = {"run_dir": str(run), "steps": steps, "controller": "direct"}
    assert gustpilot_sweep.trial_state(t) == ("finished" if finished else "stopped")
    assert gustpilot_sweep.trial_state(dict(t, run_dir=str(tmp_path / "none"))) == "not started"


def test_the_direct_spec_loads():
    env = dict(os.environ, GUSTPILOT_ROOT=str(REPO))
    r = subprocess.run([sys.executable, str(SWEEP), "status", str(REPO / "config" / "sweep.direct.toml")],
                       capture_output=True, text=True, cwd=REPO, env=env)
    assert r.returncode == 0, r.stderr
    names = [line.split()[0] for line in r.stdout.splitlines()[2:]]
    assert names == [f"direct-{s}-s{n}" for s in ("lee-gust", "paper-literal") for n in (0, 1, 2)]
    from gustpilot_tools import sweep as gustpilot_sweep

    spec = gustpilot_sweep.load_spec(REPO / "config" / "sweep.direct.toml", binary=BIN)
    assert spec["steps"] == 2_500_000 and spec["threads"] == 1 and spec["max_concurrent"] == 2
    assert spec["report"] == {"episodes": 500}
    assert all(t["train"] == {"max_minutes": 15.0, "updates_per_env_step": 0.0625} for t in spec["trials"])


def curve_rows(run):
    """curve.csv's rows by column name."""
    with open(run / "curve.csv", newline="") as f:
        return list(csv.DictReader(f))


def curve_columns(run):
    """curve.csv without its seconds (wall_s, train_s: the machine's, not the run's)."""
    return [{k: v for k, v in r.items() if k not in ("wall_s", "train_s")} for r in curve_rows(run)]


@pytest.fixture(scope="module")
def direct_sweep(tmp_path_factory, train_binary):
    tmp = tmp_path_factory.mktemp("direct")
    p = direct_spec(tmp, "direct")
    r = sweep("run", p)
    assert r.returncode == 0, r.stdout + r.stderr
    return tmp, p


def test_a_direct_trial_runs_to_its_budget_and_reports_curve_csv_to_tune(direct_sweep):
    tmp, p = direct_sweep
    root = tmp / "runs" / "sweep-direct"
    run = root / "direct-lee-gust-s0"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["env_steps"] >= DIRECT_STEPS and not summary["cut_by_time"]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["num_envs"] == 4 and cfg["sac"]["hidden"] == [16, 16] and cfg["threads"] == 1 and cfg["seed"] == 0
    for f in ("best.safetensors", "policy.safetensors", "curve.svg"):
        assert (run / f).exists(), f
    log = (run / "train.log").read_text()
    assert "--controller direct" in log and "--resume" not in log
    results = [json.loads(line) for line in (root / "tune" / "direct-lee-gust-s0" / "result.json").read_text().splitlines()]
    curve = curve_rows(run)
    last = results[-1]
    assert last["finished"] and last["evaluations"] == len(curve) >= 2
    assert last["step"] == int(curve[-1]["env_steps"]) >= DIRECT_STEPS
    assert last["eval_success"] == pytest.approx(float(curve[-1]["success_pct"]) / 100)
    assert last["train_s"] == pytest.approx(float(curve[-1]["train_s"]))
    st = sweep("status", p)
    # A batch of 4 vehicles ends the run on the batch step that reaches the budget.
    assert re.search(r"direct-lee-gust-s0 +finished +3,00\d/3,000", st.stdout), st.stdout


def test_a_direct_sweep_resumed_redoes_finished_trials_never_and_unfinished_ones_from_scratch(direct_sweep):
    tmp, p = direct_sweep
    run = tmp / "runs" / "sweep-direct" / "direct-lee-gust-s0"
    best, curve, log = (run / "best.safetensors").read_bytes(), curve_columns(run), (run / "train.log").read_text()
    r = sweep("run", p)
    assert r.returncode == 2 and "--resume" in r.stderr, r.stderr
    r = sweep("run", p, "--resume")
    assert r.returncode == 0, r.stdout + r.stderr
    assert (run / "train.log").read_text() == log, "a finished direct trial was started again"
    # A run killed before its end (no summary.json) restarts from scratch in a cleared folder, and
    # ends where the first run ended (the same settings, seed and threads, no max_minutes cut).
    (run / "summary.json").unlink()
    (run / "stale.txt").write_text("from the killed run")
    st = sweep("status", p)
    assert re.search(r"direct-lee-gust-s0 +stopped", st.stdout), st.stdout
    r = sweep("run", p, "--resume")
    assert r.returncode == 0, r.stdout + r.stderr
    assert not (run / "stale.txt").exists()
    assert (run / "train.log").read_text().startswith(log) and (run / "train.log").read_text().count("== gustpilot-sweep:") == 2
    assert curve_columns(run) == curve and (run / "best.safetensors").read_bytes() == best


def test_the_report_gives_a_direct_trials_table1_beside_the_baselines_and_its_curve_over_minutes(direct_sweep):
    tmp, p = direct_sweep
    r = sweep("report", p)
    assert r.returncode == 0, r.stdout + r.stderr
    root = tmp / "runs" / "sweep-direct"
    run = root / "direct-lee-gust-s0"
    out = json.loads((root / "report" / "seeds.json").read_text())
    (row,) = out["per_trial"]
    summary = json.loads((run / "table1" / "summary.json").read_text())
    assert [s["controller"] for s in summary["summaries"]] == ["direct"] and summary["summaries"][0]["episodes"] == 6
    assert row["table1"] == summary["summaries"][0] and row["policy"] == "best.safetensors"
    assert row["training_steps"] >= DIRECT_STEPS and row["train_success"] is None and row["cut_by_time"] is False
    assert [b["controller"] for b in out["baselines"]] == ["pid", "pid-best"]
    assert all(b["scenario"] == "lee-gust" and b["table1"]["episodes"] == 6 for b in out["baselines"])
    assert out["over_seeds"][0]["group"] == "direct-lee-gust" and out["over_seeds"][0]["seeds"] == [0]
    md = (root / "report" / "seeds.md").read_text()
    assert re.search(r"\| direct-lee-gust-s0 \| finished \| 3,00\d \| - \|", md), md
    assert "| pid-best-lee-gust | baseline | - | - |" in md and "| direct-lee-gust | 1 |" in md
    curve = curve_rows(run)
    rows = (root / "report" / "direct_curves.csv").read_text().splitlines()
    assert rows[0] == "trial,group,seed,train_min,env_steps,success_pct" and len(rows) == 1 + len(curve)
    for line, c in zip(rows[1:], curve):
        trial, group, seed, minutes, steps, pct = line.split(",")
        assert (trial, group, seed, steps) == ("direct-lee-gust-s0", "direct-lee-gust", "0", c["env_steps"])
        assert float(minutes) == pytest.approx(float(c["train_s"]) / 60, abs=1e-3)
        assert float(pct) == pytest.approx(float(c["success_pct"]))
    assert (root / "report" / "trials" / "direct-lee-gust-s0.svg").read_text().startswith("<svg")
    assert {(b["group"], b["budget"]) for b in out["at_budget"]} >= {("direct-lee-gust", DIRECT_STEPS)}
