"""tools/module-cycles.py: the root crate's module graph has no cycles, and the tool finds one."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "module-cycles.py"


def run(src):
    return subprocess.run([sys.executable, str(SCRIPT), str(src)], capture_output=True, text=True)


def test_the_crate_has_no_module_cycles():
    r = run(ROOT / "src")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "cycles: none" in r.stdout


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
