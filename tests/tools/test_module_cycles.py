"""gustpilot_tools.module_cycles: no crate of the workspace (the root crate, the bridge, the simulator) has a
module cycle, and the tool finds one (through folder modules and the crate root's re-exports)."""

import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
MODULE = ["-m", "gustpilot_tools.module_cycles"]


def run(src):
    return subprocess.run([sys.executable, *MODULE, str(src)], capture_output=True, text=True)


def test_the_crate_has_no_module_cycles():
    r = run(ROOT / "src")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "cycles: none" in r.stdout


def test_the_bridge_and_sim_crates_have_no_module_cycles():
    for src in ("bridge/src", "sim/src"):
        r = run(ROOT / src)
        assert r.returncode == 0, src + "\n" + r.stdout + r.stderr
        assert "cycles: none" in r.stdout, src


def test_every_crate_is_checked_by_default():
    r = subprocess.run([sys.executable, *MODULE], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    for src in ("src", "bridge/src", "sim/src"):
        assert f"== {src}" in r.stdout
    assert r.stdout.count("cycles: none") == 3


def test_the_default_crates_are_the_repositorys_wherever_it_runs_from_inside_it():
    # From a subfolder of the repository, and from anywhere with $GUSTPILOT_ROOT.
    inside = subprocess.run([sys.executable, *MODULE], capture_output=True, text=True, cwd=ROOT / "sim" / "src")
    env = dict(os.environ, GUSTPILOT_ROOT=str(ROOT))
    anywhere = subprocess.run([sys.executable, *MODULE], capture_output=True, text=True, cwd="/", env=env)
    reference = subprocess.run([sys.executable, *MODULE], capture_output=True, text=True, cwd=ROOT)
    assert inside.returncode == anywhere.returncode == 0, inside.stderr + anywhere.stderr
    assert inside.stdout == anywhere.stdout == reference.stdout


def test_outside_the_repository_the_default_is_a_clear_error(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "GUSTPILOT_ROOT"}
    r = subprocess.run([sys.executable, *MODULE], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.returncode == 2
    assert "not inside the gustpilot repository" in r.stderr and "GUSTPILOT_ROOT" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    env["GUSTPILOT_ROOT"] = str(tmp_path)
    r = subprocess.run([sys.executable, *MODULE], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.returncode == 2 and "is not the gustpilot repository" in r.stderr, r.stderr


def test_a_cycle_through_a_nested_module_and_a_re_export_is_found(tmp_path):
    # `crate::codec` is `link::codec` re-exported by lib.rs; link/codec.rs counts as `link`.
    (tmp_path / "lib.rs").write_text("pub mod link;\npub mod app;\npub use link::{codec, ports};\n")
    (tmp_path / "link").mkdir()
    (tmp_path / "link" / "mod.rs").write_text("pub mod codec;\n")
    (tmp_path / "link" / "codec.rs").write_text("use crate::app::Thing;\n")
    (tmp_path / "app.rs").write_text("use crate::codec::parse;\n")
    r = run(tmp_path)
    assert r.returncode == 1, r.stdout
    assert "codec" not in r.stdout.split("cycles:", 1)[-1], r.stdout
    assert "link" in r.stdout.split("cycles:", 1)[-1] and "app" in r.stdout.split("cycles:", 1)[-1]


def test_a_cycle_through_a_folder_module_is_found(tmp_path):
    (tmp_path / "a.rs").write_text("use crate::b::thing;\n// crate::c in a comment is no edge\n")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "mod.rs").write_text("pub fn thing() { crate::a::f() }\n")
    (tmp_path / "c.rs").write_text("use crate::{a, b::thing};\n")
    r = run(tmp_path)
    assert r.returncode == 1, r.stdout
    assert "cycles: none" not in r.stdout
    cycle_lines = [line for line in r.stdout.splitlines() if "cycle" in line]
    assert any("a" in line and "b" in line and "c" not in line.split(":", 1)[-1] for line in cycle_lines), r.stdout


def test_an_acyclic_graph_passes(tmp_path):
    (tmp_path / "a.rs").write_text("use crate::b::thing;\n")
    (tmp_path / "b.rs").write_text("pub fn thing() {}\n")
    r = run(tmp_path)
    assert r.returncode == 0, r.stdout
