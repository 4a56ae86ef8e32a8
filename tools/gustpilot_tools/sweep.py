"""gustpilot-sweep: sweeps of `gustpilot train` over controllers x scenarios x seeds x settings on Ray Tune.

A sweep spec (TOML, see config/sweep.example.toml) names the grid; every point of it is a trial, one
`gustpilot train` process in its own run folder, <root>/sweep-<name>/<trial>. Ray Tune schedules the
trials, as many at once as the CPUs allow (a trial asks for `threads` CPUs), and each trial reports
its metrics to Tune from the run's CSV logs as they grow. An lb or mf trial always runs `gustpilot
train --resume`: it continues from the run folder's last checkpoint where there is one (bit for bit,
with the replay in the checkpoint), and a finished run only reports its final metrics, so `run
--resume` after a kill continues every unfinished trial and redoes none. A direct trial (its own
recipe, config/direct.example.toml) has no checkpoints: an unfinished one starts again from scratch
in a cleared folder. `report` writes the seeds table, the curves and the Table 1 evaluation of every
finished trial beside the PID baselines. docs/training.md describes it.

    tools/gustpilot-sweep run SPEC [--resume] [--address ADDR] [--cpus N]
    tools/gustpilot-sweep status SPEC
    tools/gustpilot-sweep report SPEC [--no-eval]

(or `.venv/bin/gustpilot-sweep ...`, `python -m gustpilot_tools.sweep ...`). The repository (its
config/train.example.toml and config/direct.example.toml, target/release/gustpilot, scenario paths relative to it) is
gustpilot_tools.repo_root(): found from the current directory, or $GUSTPILOT_ROOT.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from gustpilot_tools import RepoRootError, repo_root, seeds_table

CONTROLLERS = ("lb", "mf", "direct")
# The settings files whose keys and defaults are each controller's schema ([train], [grid]).
SCHEMA_FILES = {"lb": "config/train.example.toml", "mf": "config/train.example.toml",
                "direct": "config/direct.example.toml"}
# Controllers with checkpoints and `train --resume`; the others restart an unfinished run from scratch.
RESUMABLE = ("lb", "mf")
# The baselines every report evaluates beside the trials, on each trial's evaluation scenario.
BASELINES = ("pid", "pid-best")
SCENARIO_NAMES = ("lee-gust", "paper-literal", "paper")
TOP_KEYS = {"name", "root", "controllers", "scenarios", "seeds", "steps", "threads", "binary",
            "max_concurrent", "poll_s", "train", "grid", "report"}
REPORT_KEYS = {"episodes", "scenario", "threads", "budgets", "window"}
# Flags of `gustpilot train` that the spec sets itself: not a [train] or [grid] key.
OWN_TRAIN_KEYS = {"steps", "seed", "threads"}
STATE_FILE = "sweep-trial.json"
LOG_FILE = "train.log"
CONFIG_FILE = "sweep-train.toml"


class SpecError(Exception):
    """A sweep spec that cannot be run; the message says what is wrong."""


# ---------------------------------------------------------------------------------------------------
# The spec


_SCHEMAS: dict[str, dict[str, Any]] = {}


def _optional_settings(text: str) -> dict[str, Any]:
    """The settings a schema file lists commented out ("# max_steps = 1000": optional, no default),
    by their dotted keys, with the example value as the type to hold them to."""
    out, table = {}, ""
    for line in text.splitlines():
        if line.startswith("[") and not line.startswith("[["):
            table = line.strip("[] ") + "."
        elif line.startswith("[["):
            table = None  # inside an array of tables: nothing optional to take from there
        elif line.startswith("# ") and table is not None:
            try:
                one = tomllib.loads(line[2:])
            except tomllib.TOMLDecodeError:
                continue
            if len(one) == 1:
                (k, v), = one.items()
                if not isinstance(v, dict):
                    out[f"{table}{k}"] = v
    return out


def _train_schema(controller: str = "lb") -> dict[str, Any]:
    """Every `gustpilot train --controller C` setting with its default, by dotted key:
    config/train.example.toml for lb and mf, config/direct.example.toml for direct (Rust tests hold
    both equal to the defaults), with the settings they list commented out (optional ones)."""
    file = str(repo_root() / SCHEMA_FILES[controller])
    if file not in _SCHEMAS:
        with open(file) as f:
            text = f.read()
        schema = _optional_settings(text)
        schema.update(_flatten(tomllib.loads(text)))
        _SCHEMAS[file] = schema
    return _SCHEMAS[file]


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _check_train_key(key, value, controllers, where):
    """`value` of the train setting `key`, checked against the schema of every controller in
    `controllers` (a float setting given as an integer becomes a float)."""
    if key in OWN_TRAIN_KEYS:
        raise SpecError(f"{where}: '{key}' is set by the spec's top-level '{key}s' or '{key}' key, not here")
    for c in controllers:
        flat = _train_schema(c)
        if key not in flat:
            if len(controllers) == 1:
                others = sorted({o for o in CONTROLLERS if o != c and key in _train_schema(o)})
                hint = f" ('{key}' is a setting of {' and '.join(others)} trials)" if others else ""
                raise SpecError(f"{where}: unknown train setting '{key}' for {c} trials: "
                                f"{SCHEMA_FILES[c]} lists them{hint}")
            raise SpecError(f"{where}: '{key}' is not a train setting of {c} trials ({SCHEMA_FILES[c]} lists "
                            "them): a setting of only some of the controllers goes in [train.<controller>] "
                            "(a [grid] axis is every controller's)")
        default = flat[key]
        ok = (isinstance(value, bool) == isinstance(default, bool)
              and (isinstance(value, type(default)) or (isinstance(default, float) and isinstance(value, int))))
        if not ok:
            raise SpecError(f"{where}: '{key}' = {value!r} is not a {type(default).__name__} like {default!r} "
                            f"in {SCHEMA_FILES[c]}")
    return float(value) if isinstance(_train_schema(controllers[0])[key], float) else value


def _set_dotted(d, key, value):
    parts = key.split(".")
    for p in parts[:-1]:
        d = d.setdefault(p, {})
    d[parts[-1]] = value


def _scenario_label(s):
    if s in SCENARIO_NAMES:
        return s
    stem = pathlib.Path(s).stem
    return stem[len("scenario."):] if stem.startswith("scenario.") else stem


def _slug(v):
    text = json.dumps(v) if not isinstance(v, str) else v
    return "".join(c if c.isalnum() or c in ".-_" else "_" for c in text).strip("_") or "x"


def _list_of(spec, key, kind, default=None):
    v = spec.get(key, default)
    if v is None:
        raise SpecError(f"the spec needs '{key}' (a list)")
    if not isinstance(v, list) or not v:
        raise SpecError(f"'{key}' must be a non-empty list, not {v!r}")
    for x in v:
        if not isinstance(x, kind) or isinstance(x, bool):
            raise SpecError(f"'{key}': {x!r} is not a {kind.__name__}")
    if len(set(map(json.dumps, v))) != len(v):
        raise SpecError(f"'{key}' repeats a value: {v!r}")
    return v


def _positive_int(spec, key, default):
    v = spec.get(key, default)
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
        raise SpecError(f"'{key}' must be a positive integer, not {v!r}")
    return v


def load_spec(path: str | os.PathLike[str], binary: str | None = None) -> dict[str, Any]:
    """The sweep of the spec file `path`: its settings and its trials, every path absolute. Raises
    SpecError with a clear message on a broken or inconsistent spec."""
    path = pathlib.Path(path)
    try:
        with open(path, "rb") as f:
            spec = tomllib.load(f)
    except OSError as e:
        raise SpecError(f"cannot read the sweep spec {path}: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{path} is not valid TOML: {e}") from None
    unknown = sorted(set(spec) - TOP_KEYS)
    if unknown:
        raise SpecError(f"{path}: unknown key(s) {', '.join(unknown)} (config/sweep.example.toml lists them)")
    name = spec.get("name")
    if not isinstance(name, str) or not name or _slug(name) != name:
        raise SpecError(f"{path}: 'name' must be a non-empty string of letters, digits, '.', '-', '_', not {name!r}")
    controllers = _list_of(spec, "controllers", str)
    for c in controllers:
        if c not in CONTROLLERS:
            raise SpecError(f"{path}: unknown controller '{c}' (train knows: {', '.join(CONTROLLERS)})")
    scenarios = _list_of(spec, "scenarios", str, ["lee-gust"])
    resolved = []
    for s in scenarios:
        if s in SCENARIO_NAMES:
            resolved.append(s)
            continue
        p = (path.parent / s) if not os.path.isabs(s) else pathlib.Path(s)
        if not p.exists():
            p = repo_root() / s
        if not p.is_file():
            raise SpecError(f"{path}: scenario '{s}' is neither {', '.join(SCENARIO_NAMES)} nor a TOML file")
        resolved.append(str(p.resolve()))
    labels = [_scenario_label(s) for s in scenarios]
    if len(set(labels)) != len(labels):
        raise SpecError(f"{path}: two scenarios have the same name: {labels}")
    seeds = _list_of(spec, "seeds", int)
    if any(s < 0 for s in seeds):
        raise SpecError(f"{path}: 'seeds' must be non-negative")
    steps = _positive_int(spec, "steps", None) if "steps" in spec else None
    if steps is None:
        raise SpecError(f"{path}: the spec needs 'steps' (the budget of every trial, environment steps)")
    threads = _positive_int(spec, "threads", 1)
    max_concurrent = _positive_int(spec, "max_concurrent", 0) if "max_concurrent" in spec else None
    poll_s = spec.get("poll_s", 10.0)
    if not isinstance(poll_s, (int, float)) or isinstance(poll_s, bool) or poll_s <= 0:
        raise SpecError(f"{path}: 'poll_s' must be a positive number of seconds, not {poll_s!r}")

    train = spec.get("train", {})
    if not isinstance(train, dict):
        raise SpecError(f"{path}: [train] must be a table of train settings")
    # [train.<controller>]: settings of that controller's trials only, held to its schema.
    own = {c: train[c] for c in CONTROLLERS if c in train}
    for c, table in own.items():
        if c not in controllers:
            raise SpecError(f"{path}: [train.{c}] but '{c}' is not one of the spec's controllers")
        if not isinstance(table, dict):
            raise SpecError(f"{path}: [train.{c}] must be a table of {c} train settings")
    common = {k: v for k, v in train.items() if k not in own}
    checked = {}
    for k, v in _flatten(common).items():
        _set_dotted(checked, k, _check_train_key(k, v, controllers, f"{path} [train]"))
    per_controller = {}
    for c in controllers:
        cfg = json.loads(json.dumps(checked))
        for k, v in _flatten(own.get(c, {})).items():
            if k in _flatten(checked):
                raise SpecError(f"{path}: '{k}' is both in [train] and in [train.{c}]")
            _set_dotted(cfg, k, _check_train_key(k, v, [c], f"{path} [train.{c}]"))
        per_controller[c] = cfg
    grid = spec.get("grid", {})
    if not isinstance(grid, dict):
        raise SpecError(f"{path}: [grid] must be a table of 'setting' = [values]")
    axes = []
    for k, vs in _flatten(grid).items():
        if not isinstance(vs, list) or not vs:
            raise SpecError(f"{path} [grid]: '{k}' must be a non-empty list of values")
        vs = [_check_train_key(k, v, controllers, f"{path} [grid]") for v in vs]
        for c in controllers:
            if k in _flatten(per_controller[c]):
                where = "[train]" if k in _flatten(checked) else f"[train.{c}]"
                raise SpecError(f"{path}: '{k}' is both in {where} and in [grid]")
        axes.append((k, vs))
    report = spec.get("report", {})
    if not isinstance(report, dict) or set(report) - REPORT_KEYS:
        raise SpecError(f"{path}: [report] takes only {', '.join(sorted(REPORT_KEYS))}")

    root = spec.get("root", "runs")
    if not isinstance(root, str) or not root:
        raise SpecError(f"{path}: 'root' must be a folder")
    root = pathlib.Path(root)
    if not root.is_absolute():
        root = pathlib.Path.cwd() / root
    sweep_dir = (root / f"sweep-{name}").resolve()
    binary = binary or spec.get("binary") or os.environ.get("GUSTPILOT_BIN") or str(repo_root() / "target" / "release" / "gustpilot")
    binary = str(pathlib.Path(binary).resolve())

    trials = []
    settings = list(itertools.product(*[[(k, v) for v in vs] for k, vs in axes])) or [()]
    for c, (scen, label), setting, seed in itertools.product(controllers, zip(resolved, labels), settings, seeds):
        suffix = "".join(f"-{k.split('.')[-1]}-{_slug(v)}" for k, v in setting)
        tname = f"{c}-{label}{suffix}-s{seed}"
        cfg = json.loads(json.dumps(per_controller[c]))
        for k, v in setting:
            _set_dotted(cfg, k, v)
        run_dir = sweep_dir / tname
        trials.append({
            "name": tname,
            "controller": c,
            "scenario": scen,
            "scenario_label": label,
            "setting": {k: v for k, v in setting},
            "group": f"{c}-{label}{suffix}",
            "seed": seed,
            "steps": steps,
            "threads": threads,
            "train": cfg,
            "run_dir": str(run_dir),
            "binary": binary,
            "poll_s": float(poll_s),
        })
    return {
        "path": str(path.resolve()),
        "name": name,
        "sweep_dir": str(sweep_dir),
        "steps": steps,
        "threads": threads,
        "max_concurrent": max_concurrent,
        "binary": binary,
        "report": report,
        "trials": trials,
    }


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def to_toml(d: dict[str, Any]) -> str:
    """A TOML text of a table of scalars, lists (of scalars or of tables, such as the curriculum's
    stages, written inline) and sub-tables (enough for train settings)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in tables:
        sub = to_toml(v)
        lines += ["", f"[{k}]"] + [line if not line.startswith("[") else f"[{k}.{line[1:]}" for line in sub.splitlines() if line]
    return "\n".join(lines) + "\n"


def write_atomic(path: str | os.PathLike[str], text: str) -> None:
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------------
# A trial's state, from its run folder


def _read_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _csv_rows(path):
    """The complete rows of a CSV log (a torn last line, as a kill mid-write leaves it, is left out)."""
    try:
        with open(path, newline="") as f:
            text = f.read()
    except OSError:
        return []
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return list(csv.DictReader(text.splitlines()))


def checkpoint_step(run_dir: str | os.PathLike[str]) -> int | None:
    p = _read_json(pathlib.Path(run_dir) / "checkpoint.json")
    try:
        return int(p["step"])
    except (TypeError, KeyError, ValueError):
        return None


def run_total(run_dir: str | os.PathLike[str]) -> int | None:
    """The run's own length (config.json's train.steps), or None before the run wrote it."""
    c = _read_json(pathlib.Path(run_dir) / "config.json")
    try:
        return int(c["train"]["steps"])
    except (TypeError, KeyError, ValueError):
        return None


def direct_summary(run_dir: str | os.PathLike[str]) -> dict[str, Any] | None:
    """A direct run's summary.json (written when the run ends), or None before it."""
    d = _read_json(pathlib.Path(run_dir) / "summary.json")
    return d if isinstance(d, dict) else None


def is_finished(run_dir: str | os.PathLike[str], steps: int, controller: str = "lb") -> bool:
    """True when the run has done the trial's budget `steps`: for lb and mf, its last checkpoint has
    seen `steps` or more; for direct, its summary.json says `steps` or more, or a cut by max_minutes."""
    if controller not in RESUMABLE:
        s = direct_summary(run_dir)
        try:
            return s is not None and (int(s["env_steps"]) >= steps or s["cut_by_time"] is True)
        except (KeyError, TypeError, ValueError):
            return False
    s = checkpoint_step(run_dir)
    return s is not None and s >= steps


def has_run(run_dir: str | os.PathLike[str], controller: str = "lb") -> bool:
    """True when a train has started in the folder (lb, mf: a checkpoint; direct: its config.json)."""
    return (pathlib.Path(run_dir) / ("checkpoint.json" if controller in RESUMABLE else "config.json")).exists()


def metrics(run_dir: str | os.PathLike[str], steps: int, controller: str = "lb") -> dict[str, Any]:
    """What a trial reports. lb, mf: training progress (episodes.csv), its success and reward over the
    last 100 episodes, and the last periodic evaluation (eval.csv). direct: the last held-out
    evaluation (curve.csv: its env steps, success in [0, 1], mean reward, seconds of training)."""
    if controller not in RESUMABLE:
        return _direct_metrics(run_dir, steps)
    run_dir = pathlib.Path(run_dir)
    eps = _csv_rows(run_dir / "episodes.csv")
    ev = _csv_rows(run_dir / "eval.csv")
    last = eps[-100:]
    m = {
        "step": int(eps[-1]["step"]) if eps else 0,
        "episodes": len(eps),
        "train_success": statistics.fmean(r["outcome"] == "success" for r in last) if last else 0.0,
        "train_reward": statistics.fmean(float(r["reward"]) for r in last) if last else 0.0,
        "d_reached": float(eps[-1]["d_reached"]) if eps else 0.0,
        "evaluations": len(ev),
        "eval_step": int(ev[-1]["step"]) if ev else 0,
        "eval_success": float(ev[-1]["success"]) if ev else float("nan"),
        "eval_reward": float(ev[-1]["mean_reward"]) if ev else float("nan"),
        "checkpoint_step": checkpoint_step(run_dir) or 0,
    }
    m["finished"] = m["checkpoint_step"] >= steps
    return m


def direct_curve(run_dir: str | os.PathLike[str]) -> list[dict[str, float]]:
    """A direct run's held-out evaluations (curve.csv) as numbers, in order."""
    out = []
    for r in _csv_rows(pathlib.Path(run_dir) / "curve.csv"):
        try:
            out.append({"train_s": float(r["train_s"]), "env_steps": int(r["env_steps"]), "updates": int(r["updates"]),
                        "success": float(r["success_pct"]) / 100.0, "mean_reward": float(r["mean_reward"])})
        except (KeyError, TypeError, ValueError):
            break  # not a curve.csv row: what came before it stands
    return out


def _direct_metrics(run_dir, steps):
    curve = direct_curve(run_dir)
    last = curve[-1] if curve else None
    summary = direct_summary(run_dir)
    best = (summary or {}).get("best") or {}
    m = {
        "step": last["env_steps"] if last else 0,
        "train_s": last["train_s"] if last else 0.0,
        "updates": last["updates"] if last else 0,
        "evaluations": len(curve),
        "eval_step": last["env_steps"] if last else 0,
        "eval_success": last["success"] if last else float("nan"),
        "eval_reward": last["mean_reward"] if last else float("nan"),
        "best_success": float(best["success_pct"]) / 100.0 if "success_pct" in best else float("nan"),
        "episodes": int(summary["episodes"]) if summary and "episodes" in summary else 0,
        "cut_by_time": bool(summary and summary.get("cut_by_time") is True),
    }
    m["finished"] = is_finished(run_dir, steps, "direct")
    return m


def train_command(t: dict[str, Any]) -> list[str]:
    cmd = [t["binary"], "train", "--controller", t["controller"], "--scenario", t["scenario"],
           "--seed", str(t["seed"]), "--steps", str(t["steps"]), "--threads", str(t["threads"]),
           "--config", str(pathlib.Path(t["run_dir"]) / CONFIG_FILE), "--out", t["run_dir"], "--quiet"]
    return cmd + ["--resume"] if t["controller"] in RESUMABLE else cmd


def clear_run(run_dir: str | os.PathLike[str]) -> None:
    """Empties the folder of a direct trial that starts (again) from scratch: every file and folder in
    it but the sweep's own train.log (appended to) and sweep-trial.json."""
    for p in pathlib.Path(run_dir).iterdir():
        if p.name in (LOG_FILE, STATE_FILE):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


# The supervisor between a trial and its `gustpilot train`: it asks for SIGTERM when the trial's thread
# or worker goes (a killed sweep, a stopped trial) and passes exactly one SIGTERM on (train checkpoints
# at its next episode end and exits; a second signal would end it at once, and a worker's threads
# ending one by one deliver the parent-death signal once per thread), then exits with train's status.
SUPERVISOR = r"""
import ctypes, os, signal, subprocess, sys
def pdeathsig(sig):
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, sig)  # PR_SET_PDEATHSIG
    except OSError:
        pass
pdeathsig(signal.SIGTERM)
if os.getppid() != int(sys.argv[1]):
    sys.exit(143)  # the trial is already gone
asked, sent, child = [], [], None
def forward(sig, frame):
    asked.append(sig)
    if child is not None and not sent:
        sent.append(sig)
        child.send_signal(signal.SIGTERM)
signal.signal(signal.SIGTERM, forward)
signal.signal(signal.SIGINT, forward)
child = subprocess.Popen(sys.argv[2:], preexec_fn=lambda: pdeathsig(signal.SIGTERM))
if asked and not sent:  # asked to stop while train was starting
    sent.append(asked[0])
    child.send_signal(signal.SIGTERM)
rc = child.wait()
sys.exit(rc if rc >= 0 else 128 - rc)
"""


def _own_session():
    os.setsid()


def _wait_for_earlier(run_dir):
    """Waits for a `gustpilot train` of this run folder that an earlier, stopped sweep left finishing
    its last checkpoint (it exits at its next episode end), so that two never share a run folder."""
    st = _read_json(pathlib.Path(run_dir) / STATE_FILE) or {}
    if st.get("state") != "running" or st.get("host") != os.uname().nodename:
        return
    while _alive(st.get("pid"), run_dir):
        time.sleep(0.5)


def _write_state(run_dir, **state):
    write_atomic(pathlib.Path(run_dir) / STATE_FILE, json.dumps(state, indent=2) + "\n")


def run_trial(t: dict[str, Any], report: Callable[[dict[str, Any]], Any] = print) -> None:
    """One trial (what Tune runs): `gustpilot train` in the trial's run folder (lb, mf: `--resume`,
    from its last checkpoint; direct: from scratch, the folder cleared first), its metrics passed to
    `report` each time its CSV logs grow; nothing to run where the run has finished. Raises
    RuntimeError, with the log's last lines, where train fails."""
    run_dir = pathlib.Path(t["run_dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    c = t["controller"]
    if is_finished(run_dir, t["steps"], c):
        report(metrics(run_dir, t["steps"], c))
        _write_state(run_dir, state="finished", returncode=0, command=train_command(t))
        return
    _wait_for_earlier(run_dir)
    if c not in RESUMABLE:
        clear_run(run_dir)
    write_atomic(run_dir / CONFIG_FILE, to_toml(t["train"]))
    cmd = train_command(t)
    log_path = run_dir / LOG_FILE
    env = dict(os.environ, NO_COLOR="1")
    with open(log_path, "ab") as log:
        log.write(f"\n== gustpilot-sweep: {' '.join(cmd)}\n".encode())
        log.flush()
        # Its own session: a signal to the sweep's terminal or to the worker's process group (Ray's
        # clean-up) does not reach it.
        proc = subprocess.Popen([sys.executable, "-c", SUPERVISOR, str(os.getpid())] + cmd, stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=_own_session,
                                env=env)
    _write_state(run_dir, state="running", pid=proc.pid, host=os.uname().nodename, command=cmd)
    # Where this loop ends early (Tune stops the trial, the sweep is killed), the end of this thread or
    # process has the supervisor send train its SIGTERM.
    last = None
    while True:
        try:
            rc = proc.wait(timeout=t["poll_s"])
        except subprocess.TimeoutExpired:
            rc = None
        m = metrics(run_dir, t["steps"], c)
        key = (m["step"], m["evaluations"], m.get("checkpoint_step"), m["finished"])
        if rc is not None or key != last:
            if rc is None or rc == 0:
                report(m)
            last = key
        if rc is not None:
            break
    if rc != 0:
        _write_state(run_dir, state="failed", returncode=rc, command=cmd, log=str(log_path))
        raise RuntimeError(f"{t['name']}: gustpilot train exited with {rc}; log {log_path}:\n{log_tail(log_path)}")
    _write_state(run_dir, state="finished" if m["finished"] else "stopped", returncode=0, command=cmd)


def log_tail(path: str | os.PathLike[str], lines: int = 15) -> str:
    try:
        with open(path, errors="replace") as f:
            return "".join(f.readlines()[-lines:])
    except OSError:
        return "(no log)"


def _tune_trial(config, trials):
    """Tune's function trainable: config['trial'] names the trial, `trials` holds every trial's settings."""
    from ray import tune
    run_trial(trials[config["trial"]], report=tune.report)


# ---------------------------------------------------------------------------------------------------
# Commands


def trial_state(t: dict[str, Any]) -> str:
    """not started, running, stopped (unfinished, not running), finished or failed; a trial that
    another node of a cluster runs shows as "running on HOST" (its process is not visible here)."""
    run_dir = pathlib.Path(t["run_dir"])
    if is_finished(run_dir, t["steps"], t["controller"]):
        return "finished"
    st = _read_json(run_dir / STATE_FILE) or {}
    if st.get("state") == "running" and st.get("host") not in (None, os.uname().nodename):
        return f"running on {st['host']}"  # another node of a cluster: not checked from here
    if st.get("state") == "running" and _alive(st.get("pid"), run_dir):
        return "running"
    if st.get("state") == "failed":
        return "failed"
    logs = ("checkpoint.json", "episodes.csv") if t["controller"] in RESUMABLE else ("config.json", "curve.csv")
    return "stopped" if any((run_dir / f).exists() for f in logs) else "not started"


def _alive(pid, run_dir):
    """True when `pid` is a gustpilot train of this run folder (on this host)."""
    try:
        with open(f"/proc/{int(pid)}/cmdline", "rb") as f:
            args = f.read().split(b"\0")
    except (OSError, TypeError, ValueError):
        return False
    return b"train" in args and str(run_dir).encode() in args


def _me() -> str:
    """How this tool was started, for the hints it prints: the wrapper's or console script's path as
    given, or `python -m gustpilot_tools.sweep`."""
    return "python -m gustpilot_tools.sweep" if sys.argv[0].endswith(".py") else sys.argv[0]


def cmd_run(args: argparse.Namespace) -> int:
    sweep = load_spec(args.spec, args.bin)
    if not os.access(sweep["binary"], os.X_OK):
        raise SpecError(f"no gustpilot binary at {sweep['binary']}: build it with "
                        "`cargo build --release --features train --bin gustpilot` (or pass --bin)")
    sweep_dir = pathlib.Path(sweep["sweep_dir"])
    started = [t["name"] for t in sweep["trials"] if has_run(t["run_dir"], t["controller"])]
    if started and not args.resume:
        raise SpecError(f"{sweep_dir} already holds runs ({', '.join(started[:4])}{', ...' if len(started) > 4 else ''}): "
                        "pass --resume to continue them, or change the sweep's name or root")
    sweep_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(sweep_dir / "sweep.json", json.dumps({k: v for k, v in sweep.items()}, indent=2) + "\n")

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    # A worker that exits (a stopped trial, Ctrl-C) leaves its `gustpilot train` to the supervisor's
    # SIGTERM (a checkpoint at the next episode end) instead of Ray's SIGKILL.
    os.environ.setdefault("RAY_kill_child_processes_on_worker_exit", "false")
    import ray
    from ray import tune
    from ray import cloudpickle

    # Local workers import gustpilot_tools from the venv (tools/setup-python.sh installs it there);
    # workers of a cluster whose nodes lack it get this module by value.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    if args.address:
        ray.init(address=args.address, logging_level="WARNING", log_to_driver=False)
    else:
        ray.init(address="local", num_cpus=args.cpus or os.cpu_count(), include_dashboard=False,
                 logging_level="WARNING", log_to_driver=False)
    cpus = int(ray.cluster_resources().get("CPU", 0))
    if cpus < sweep["threads"]:
        raise SpecError(f"a trial asks for {sweep['threads']} CPUs ('threads'), the Ray cluster has {cpus}")
    print(f"gustpilot-sweep: {len(sweep['trials'])} trials of {sweep['steps']:,} steps, {sweep['threads']} CPU each, "
          f"on {cpus} CPUs ({'cluster ' + args.address if args.address else 'local Ray'}); run folders in {sweep_dir}",
          flush=True)
    by_name = {t["name"]: t for t in sweep["trials"]}
    tuner = tune.Tuner(
        tune.with_resources(tune.with_parameters(_tune_trial, trials=by_name), {"cpu": sweep["threads"]}),
        param_space={"trial": tune.grid_search(list(by_name))},
        tune_config=tune.TuneConfig(
            max_concurrent_trials=sweep["max_concurrent"],
            reuse_actors=False,
            trial_name_creator=lambda tr: tr.config["trial"],
            trial_dirname_creator=lambda tr: tr.config["trial"],
        ),
        run_config=tune.RunConfig(
            name="tune",
            storage_path=str(sweep_dir),
            verbose=args.verbose,
            failure_config=tune.FailureConfig(max_failures=0, fail_fast=False),
        ),
    )
    results = tuner.fit()
    failed = []
    for r in results:
        name = r.config["trial"] if r.config else "?"
        if r.error is not None:
            failed.append(name)
    ray.shutdown()
    print_status(sweep)
    for name in failed:
        t = by_name[name]
        log = pathlib.Path(t["run_dir"]) / LOG_FILE
        print(f"\ngustpilot-sweep: trial {name} FAILED; log {log}:\n{log_tail(log)}", file=sys.stderr)
    unfinished = [t["name"] for t in sweep["trials"] if not is_finished(t["run_dir"], t["steps"], t["controller"])]
    if failed or unfinished:
        print(f"gustpilot-sweep: {len(failed)} failed, {len(unfinished)} unfinished trial(s); "
              f"`{_me()} run {args.spec} --resume` continues them", file=sys.stderr)
        return 1
    print(f"gustpilot-sweep: all {len(sweep['trials'])} trials finished; `{_me()} report {args.spec}` next")
    return 0


def print_status(sweep: dict[str, Any]) -> None:
    rows = [("trial", "state", "step", "episodes", "last 100 success", "last evaluation")]
    for t in sweep["trials"]:
        m = metrics(t["run_dir"], t["steps"], t["controller"])
        ev = "-" if not m["evaluations"] else f"{100 * m['eval_success']:.0f}% at {m['eval_step']:,}"
        if t["controller"] in RESUMABLE:
            rows.append((t["name"], trial_state(t), f"{m['checkpoint_step']:,}/{t['steps']:,}", str(m["episodes"]),
                         f"{100 * m['train_success']:.0f}%" if m["episodes"] else "-", ev))
        else:  # direct: where its last held-out evaluation was (no training-episode log)
            if m["evaluations"]:
                ev += f" ({m['train_s'] / 60:.1f} min)" + (", cut by max_minutes" if m["cut_by_time"] else "")
            rows.append((t["name"], trial_state(t), f"{m['step']:,}/{t['steps']:,}",
                         str(m["episodes"]) if m["finished"] else "-", "-", ev))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())


def cmd_status(args: argparse.Namespace) -> int:
    sweep = load_spec(args.spec, args.bin)
    print(f"sweep {sweep['name']}: {sweep['sweep_dir']}")
    print_status(sweep)
    return 0


def _table1(t, binary, rep, threads):
    """The Table 1 evaluation of a finished trial's policy (lb, mf: the last, policy.safetensors;
    direct: the best held-out one, best.safetensors): <run>/table1/summary.json (made once per policy:
    redone only where the policy is newer)."""
    run_dir = pathlib.Path(t["run_dir"])
    out = run_dir / "table1"
    policy = run_dir / trial_policy(t)
    summary = out / "summary.json"
    if summary.exists() and summary.stat().st_mtime >= policy.stat().st_mtime:
        return _read_json(summary)
    tmp = run_dir / "table1.tmp"
    subprocess.run(["rm", "-rf", str(tmp)], check=True)
    scenario = rep.get("scenario", t["scenario"])
    cmd = [binary, "eval", "--controllers", t["controller"], "--policy", f"{t['controller']}={policy}",
           "--scenario", scenario, "--threads", str(threads), "--out", str(tmp)]
    if "episodes" in rep:
        cmd += ["--episodes", str(rep["episodes"])]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{t['name']}: `{' '.join(cmd)}` failed:\n{r.stderr[-2000:]}")
    subprocess.run(["rm", "-rf", str(out)], check=True)
    os.replace(tmp, out)
    return _read_json(summary)


def trial_policy(t: dict[str, Any]) -> str:
    """The policy file of a trial that `report` evaluates, in its run folder."""
    return "policy.safetensors" if t["controller"] in RESUMABLE else "best.safetensors"


def _baselines(scenario, label, binary, rep, threads, out):
    """The Table 1 evaluation of the PID baselines on `scenario` (the report's episodes):
    <report>/baselines/<label>/summary.json, made again only where its command changes."""
    cmd = [binary, "eval", "--controllers", ",".join(BASELINES), "--scenario", scenario, "--threads", str(threads)]
    if "episodes" in rep:
        cmd += ["--episodes", str(rep["episodes"])]
    folder = out / "baselines" / label
    made = _read_json(folder / "sweep-eval.json")
    if made == {"command": cmd} and (folder / "summary.json").exists():
        return _read_json(folder / "summary.json")
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(label + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    r = subprocess.run(cmd + ["--out", str(tmp)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"the baselines on {label}: `{' '.join(cmd)}` failed:\n{r.stderr[-2000:]}")
    write_atomic(tmp / "sweep-eval.json", json.dumps({"command": cmd}) + "\n")
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    return _read_json(folder / "summary.json")


def cmd_report(args: argparse.Namespace) -> int:
    """The seeds table (Markdown and JSON), the curves of every group and trial (SVG; direct trials'
    success over minutes of training also in direct_curves.csv) and the Table 1 evaluation of every
    finished trial beside the PID baselines', in <sweep>/report/."""
    sweep = load_spec(args.spec, args.bin)
    st = seeds_table
    rep = sweep["report"]
    out = pathlib.Path(sweep["sweep_dir"]) / "report"
    out.mkdir(parents=True, exist_ok=True)
    steps = sweep["steps"]
    budgets = rep.get("budgets") or sorted({max(1, steps * k // 4) for k in (1, 2, 3, 4)})
    threads = rep.get("threads", os.cpu_count())
    groups = {}
    for t in sweep["trials"]:
        groups.setdefault(t["group"], []).append(t)
    metric_keys = [("success_rate_pct", "success", "{:.1f}%"), ("mean_steps", "mean steps", "{:.1f}"),
                   ("mean_reward_per_step", "reward/step", "{:.3f}")]
    per_trial, over, at_budgets = [], [], []
    for g, ts in groups.items():
        for t in ts:
            resumable = t["controller"] in RESUMABLE
            m = metrics(t["run_dir"], t["steps"], t["controller"])
            row = {"trial": t["name"], "group": g, "controller": t["controller"], "scenario": t["scenario_label"],
                   "setting": t["setting"], "seed": t["seed"], "state": trial_state(t),
                   "training_steps": m["checkpoint_step"] if resumable else m["step"], "finished": m["finished"],
                   "train_success": m["train_success"] if resumable else None,
                   "policy": trial_policy(t), "table1": None}
            if not resumable:
                row.update(train_minutes=m["train_s"] / 60, cut_by_time=m["cut_by_time"],
                           held_out_best=None if math.isnan(m["best_success"]) else m["best_success"])
            if m["finished"] and not args.no_eval:
                s = _table1(t, sweep["binary"], rep, threads)
                row["table1"] = next(r for r in s["summaries"] if r["controller"] == t["controller"])
            per_trial.append(row)
    # The PID baselines on every scenario the trials are evaluated on.
    baselines = []
    if not args.no_eval:
        for scen, label in dict.fromkeys((rep.get("scenario", t["scenario"]),
                                          _scenario_label(rep.get("scenario", t["scenario"])))
                                         for t in sweep["trials"]):
            s = _baselines(scen, label, sweep["binary"], rep, threads, out)
            baselines += [{"controller": r["controller"], "scenario": label, "table1": r}
                          for r in s["summaries"] if r["controller"] in BASELINES]
    direct = any(t["controller"] not in RESUMABLE for t in sweep["trials"])
    lines = [
        f"# Sweep {sweep['name']}: Table 1 per trial, mean +- sd over seeds",
        "",
        f"Made by `tools/gustpilot-sweep report {os.path.relpath(sweep['path'])}`. Each trial's policy at the end of its",
        f"{steps:,}-step budget on the Table 1 episodes of its scenario"
        + (f" ({rep['episodes']} episodes)" if "episodes" in rep else "") + "; the mean and the sample sd are over",
        "the finished seeds of a group (an unfinished trial is listed with its steps and left out).",
    ]
    if direct:
        lines += ["A direct trial's policy is its best on the held-out evaluations (best.safetensors); a trial cut by",
                  "its `max_minutes` is finished at the steps it reached."]
    if baselines:
        lines += ["The PID baselines (`pid`: nominal poles, `pid-best`: the scenario's best constant poles) fly the same",
                  "episodes."]
    lines += [
        "",
        "| trial | state | training steps | train success (last 100) | " + " | ".join(k[1] for k in metric_keys) + " |",
        "|---|---|---|---|" + "---|" * len(metric_keys),
    ]
    for r in per_trial:
        cells = ["-" if r["table1"] is None else f.format(r["table1"][k]) for k, _, f in metric_keys]
        train = "-" if r["train_success"] is None else f"{100 * r['train_success']:.1f}%"
        lines.append(f"| {r['trial']} | {r['state']} | {r['training_steps']:,} | {train} | " + " | ".join(cells) + " |")
    for b in baselines:
        cells = [f.format(b["table1"][k]) for k, _, f in metric_keys]
        lines.append(f"| {b['controller']}-{b['scenario']} | baseline | - | - | " + " | ".join(cells) + " |")
    lines += ["", "| group | finished seeds | " + " | ".join(f"{k[1]} (mean +- sd)" for k in metric_keys) + " |",
              "|---|---|" + "---|" * len(metric_keys)]
    for g in groups:
        done = [r for r in per_trial if r["group"] == g and r["table1"] is not None]
        agg = {"group": g, "seeds": [r["seed"] for r in done]}
        cells = []
        for k, _, f in metric_keys:
            vals = [r["table1"][k] for r in done]
            mean = statistics.fmean(vals) if vals else None
            sd = statistics.stdev(vals) if len(vals) > 1 else None
            agg[k] = {"mean": mean, "sd": sd}
            cells.append("-" if mean is None else f.format(mean) + ("" if sd is None else " +- " + f.format(sd).rstrip("%")))
        over.append(agg)
        lines.append(f"| {g} | {len(done)} | " + " | ".join(cells) + " |")

    # Matched budgets, from the periodic evaluations (gustpilot_tools.seeds_table's at_budget).
    lines += ["", "## Periodic evaluation at matched training budgets", "",
              "Success on train's periodic held-out evaluation (the mean of a trial's evaluations in the window",
              "up to each budget; unfinished trials count up to where they are); mean +- sample sd over seeds.", "",
              "| group | budget | " + " | ".join(f"seed {s}" for s in sorted({t['seed'] for t in sweep['trials']}))
              + " | mean +- sd |", "|---|---|" + "---|" * (len({t['seed'] for t in sweep['trials']}) + 1)]
    all_seeds = sorted({t["seed"] for t in sweep["trials"]})
    curves_group, curves_trial, minutes = {}, {}, []
    for g, ts in groups.items():
        curves_group[g] = {}
        for t in ts:
            if t["controller"] not in RESUMABLE:  # direct: its held-out evaluations, over env steps and minutes
                curve = direct_curve(t["run_dir"])
                ev = [(p["env_steps"], p["success"]) for p in curve]
                curves_group[g][t["seed"]] = ev
                curves_trial[t["name"]] = {"held-out evaluation": ev}
                minutes += [{"trial": t["name"], "group": g, "seed": t["seed"], "train_min": p["train_s"] / 60,
                             "env_steps": p["env_steps"], "success_pct": 100 * p["success"]} for p in curve]
                continue
            ev = [(int(r["step"]), float(r["success"])) for r in _csv_rows(pathlib.Path(t["run_dir"]) / "eval.csv")]
            curves_group[g][t["seed"]] = ev
            eps = _csv_rows(pathlib.Path(t["run_dir"]) / "episodes.csv")
            ok = [r["outcome"] == "success" for r in eps]
            rolling = [(int(r["step"]), statistics.fmean(ok[max(0, i - 99): i + 1])) for i, r in enumerate(eps)]
            curves_trial[t["name"]] = {"periodic evaluation": ev, "training (last 100 episodes)": rolling}
        for b in budgets:
            vals = {}
            for t in ts:
                cfg = _read_json(pathlib.Path(t["run_dir"]) / "config.json") or {}
                resumable = t["controller"] in RESUMABLE
                # A direct run's config.json is its settings themselves; lb's and mf's hold them in "train".
                every = int((cfg.get("train", {}) if resumable else cfg).get("eval_every", 0) or 0)
                if every <= 0:
                    vals[t["seed"]] = None
                    continue
                window = rep.get("window", 4 * every)
                seen = checkpoint_step(t["run_dir"]) if resumable else (curves_group[g][t["seed"]] or [(None, 0)])[-1][0]
                vals[t["seed"]] = st.at_budget(curves_group[g][t["seed"]], seen, b, eval_every=every, window=window)
            row = st.budget_row(vals, all_seeds)
            if row is None:
                continue
            cells, agg, (mean, sd, n) = row
            lines.append(f"| {g} | {b:,} | " + " | ".join(cells) + f" | {agg} |")
            at_budgets.append({"group": g, "budget": b, "per_seed": {str(s): v for s, v in vals.items()},
                               "mean": mean, "sd": sd, "seeds": n})
    st.curves_svg(curves_group, str(out / "curves.svg"), xmax=steps,
                  title=f"Sweep {sweep['name']}: periodic evaluation success per group, a line per seed")
    (out / "trials").mkdir(exist_ok=True)
    for name, c in curves_trial.items():
        st.curves_svg({name: c}, str(out / "trials" / f"{name}.svg"), xmax=steps, label=str,
                      title=f"{name}: success over training steps")
    lines += ["", "Curves: `curves.svg` (per group, a line per seed), `trials/<trial>.svg` (per trial: periodic",
              "evaluation and training success), and each run folder's own `training_curve.svg`."]
    if direct:
        keys = ["trial", "group", "seed", "train_min", "env_steps", "success_pct"]
        write_atomic(out / "direct_curves.csv", ",".join(keys) + "\n" + "".join(
            ",".join(f"{r[k]:.3f}" if k == "train_min" else f"{r[k]:.2f}" if k == "success_pct" else str(r[k])
                     for k in keys) + "\n" for r in minutes))
        lines += ["Direct trials: `direct_curves.csv` (held-out success over minutes of training, a row per evaluation),",
                  "and each run folder's own `curve.svg`."]
    write_atomic(out / "seeds.md", "\n".join(lines) + "\n")
    write_atomic(out / "seeds.json", json.dumps({"per_trial": per_trial, "over_seeds": over, "at_budget": at_budgets,
                                                 "baselines": baselines}, indent=2) + "\n")
    print("\n".join(lines))
    print(f"\ngustpilot-sweep: report in {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="gustpilot-sweep", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name, help_ in (("run", "run (or with --resume continue) every trial of the sweep"),
                        ("status", "every trial's state, steps and success"),
                        ("report", "seeds table, curves and the Table 1 evaluation of each finished trial")):
        p = sub.add_parser(name, help=help_)
        p.add_argument("spec", help="the sweep spec (TOML; config/sweep.example.toml)")
        p.add_argument("--bin", help="the gustpilot binary (default: the spec's 'binary', $GUSTPILOT_BIN, "
                                     "or target/release/gustpilot)")
        if name == "run":
            p.add_argument("--resume", action="store_true",
                           help="continue the sweep: unfinished trials from their last checkpoint, finished ones kept")
            p.add_argument("--address", help="join this Ray cluster (e.g. ray://head:10001 or head:6379) "
                                             "instead of starting a local Ray; run folders must be on storage every node shares")
            p.add_argument("--cpus", type=int, help="CPUs of the local Ray (default: all of this machine's)")
            p.add_argument("--verbose", type=int, default=1, choices=(0, 1, 2, 3), help="Tune's verbosity")
        if name == "report":
            p.add_argument("--no-eval", action="store_true", help="leave out the Table 1 evaluations")
    args = ap.parse_args(argv)
    try:
        return {"run": cmd_run, "status": cmd_status, "report": cmd_report}[args.cmd](args)
    except (SpecError, RepoRootError) as e:
        print(f"gustpilot-sweep: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
