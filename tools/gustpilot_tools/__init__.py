"""gustpilot's Python tools: the Ray Tune sweep of `gustpilot train` (`gustpilot_tools.sweep`), the seeds
table (`seeds_table`), McNemar's paired comparison (`paired`), the module-cycle check of the crates
(`module_cycles`) and the benchmark mirrors (`gustpilot_tools.bench`).

Installed into the repository's .venv by tools/setup-python.sh (`pip install ./tools`); each module runs
as `python -m gustpilot_tools.<module>` or as its console script (`gustpilot-sweep`, `gustpilot-paired`,
...). The tools are run from the repository: `repo_root()` finds it.
"""

from __future__ import annotations

import os
import pathlib

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["RepoRootError", "repo_root"]

ROOT_ENV = "GUSTPILOT_ROOT"


class RepoRootError(RuntimeError):
    """No gustpilot repository where the tools look for it; the message says where they looked."""


def _is_repo(d: pathlib.Path) -> bool:
    """True when `d` holds a Cargo.toml whose [package] is "gustpilot", and a config/ folder."""
    cargo = d / "Cargo.toml"
    if not cargo.is_file() or not (d / "config").is_dir():
        return False
    try:
        with open(cargo, "rb") as f:
            return tomllib.load(f).get("package", {}).get("name") == "gustpilot"
    except (OSError, tomllib.TOMLDecodeError, AttributeError):
        return False


def repo_root(start: str | os.PathLike[str] | None = None) -> pathlib.Path:
    """The gustpilot repository the tools work on (its config/, target/, the crates' sources): $GUSTPILOT_ROOT
    where it is set, else the first of `start` (default: the current directory) and its parents that holds
    a Cargo.toml of the package "gustpilot" and a config/ folder. Raises RepoRootError otherwise."""
    env = os.environ.get(ROOT_ENV)
    if env:
        root = pathlib.Path(env).resolve()
        if not _is_repo(root):
            raise RepoRootError(f"${ROOT_ENV}={env} is not the gustpilot repository "
                                "(no Cargo.toml of the package 'gustpilot' with a config/ folder there)")
        return root
    here = pathlib.Path(start if start is not None else os.getcwd()).resolve()
    for d in (here, *here.parents):
        if _is_repo(d):
            return d
    raise RepoRootError(f"{here} is not inside the gustpilot repository (no Cargo.toml of the package "
                        f"'gustpilot' with a config/ folder in it or above it): run the tools from the "
                        f"repository, or set ${ROOT_ENV}")
