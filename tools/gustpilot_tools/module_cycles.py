"""Module graph of a crate: every `crate::<top>` path in its source tree (code lines, doc and comment
lines left out), grouped by top-level module (a module in a folder, `a/b.rs` or `a/b/mod.rs`, counts
as `a`); prints the edges and any cycle (strongly connected component with more than one module; a
self-loop is ignored).

    .venv/bin/gustpilot-module-cycles [SRC ...]      # or: python -m gustpilot_tools.module_cycles

Each SRC is one crate's source folder (default: every crate of the workspace, `src`, `bridge/src`
and `sim/src` of the repository, gustpilot_tools.repo_root()). The crate root (`lib.rs`, `main.rs`)
draws no edges, but its re-exports of modules (`pub use link::{codec, ports};`, `pub use a::b as c;`)
are followed: `crate::codec` counts as `link`. The root crate's `cli/` (the binary's command line) is
left out. Exits 1 if any crate has a cycle."""
from __future__ import annotations

import os
import re
import sys
from collections.abc import Sequence

from gustpilot_tools import RepoRootError, repo_root

CRATES = ['src', 'bridge/src', 'sim/src']


def module_aliases(root: str) -> dict[str, str]:
    """`pub use a::b;`, `pub use a::{b, c};` and `pub use a::b as c;` in the crate root, where b is
    a module: the alias (b or c) -> its top-level module a."""
    alias = {}
    for name in ('lib.rs', 'main.rs'):
        p = os.path.join(root, name)
        if not os.path.exists(p):
            continue
        text = open(p).read()
        for m in re.finditer(r'^\s*pub(?:\([^)]*\))?\s+use\s+(?:self::|crate::)?([a-z_]+)::([^;]*);', text, re.M):
            top, rest = m.group(1), m.group(2).strip()
            if rest.startswith('{'):
                names = [n.strip() for n in rest.strip('{}').split(',')]
            else:
                names = [rest]
            for n in names:
                parts = n.split(' as ')
                first = parts[0].strip().split('::')[0]
                target = parts[-1].strip()
                # Only lower-case names are modules; `self` re-exports the top module itself.
                if re.fullmatch(r'[a-z_]+', target) and re.fullmatch(r'[a-z_]+', first):
                    alias[target] = top
        for m in re.finditer(r'^\s*pub(?:\([^)]*\))?\s+use\s+(?:self::|crate::)?([a-z_]+)\s+as\s+([a-z_]+)\s*;', text, re.M):
            alias[m.group(2)] = m.group(1)
    return alias


def graph(root: str) -> dict[str, set[str]]:
    alias = module_aliases(root)
    edges = {}
    for dp, _, fs in os.walk(root):
        for f in fs:
            if not f.endswith('.rs'):
                continue
            p = os.path.join(dp, f)
            rel = os.path.relpath(p, root)
            if rel in ('main.rs', 'lib.rs') or rel.startswith('cli' + os.sep):
                continue
            top = rel.split(os.sep)[0].removesuffix('.rs')
            for line in open(p):
                s = line.strip()
                if s.startswith('//'):
                    continue
                s = s.split('//')[0]
                found = re.findall(r'\bcrate::([a-z_]+)', s)
                # `use crate::{a, b::c}` groups
                for g in re.findall(r'\bcrate::\{([^}]*)\}', s):
                    found += re.findall(r'(?:^|,)\s*([a-z_]+)', g)
                for m in found:
                    m = alias.get(m, m)
                    if m != top:
                        edges.setdefault(top, set()).add(m)
    return edges


def cycles_of(edges: dict[str, set[str]]) -> tuple[list[str], list[list[str]]]:
    nodes = sorted(set(edges) | {m for v in edges.values() for m in v})
    idx, low, on, st, sccs, c = {}, {}, set(), [], [], [0]

    def visit(v):
        idx[v] = low[v] = c[0]
        c[0] += 1
        st.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in idx:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], idx[w])
        if low[v] == idx[v]:
            comp = []
            while True:
                w = st.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            sccs.append(comp)

    for n in nodes:
        if n not in idx:
            visit(n)
    return nodes, [s for s in sccs if len(s) > 1]


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        workspace = str(repo_root())
    except RepoRootError as e:
        if not argv:
            print(f'module-cycles: {e}', file=sys.stderr)
            return 2
        workspace = None  # explicit folders: named as given
    roots = argv or [os.path.join(workspace, c) for c in CRATES]
    bad = False
    for root in roots:
        if len(roots) > 1:
            print(f'== {os.path.relpath(root, workspace) if workspace and root.startswith(workspace) else root}')
        edges = graph(root)
        nodes, cycles = cycles_of(edges)
        for n in nodes:
            print(f'{n:8} -> {", ".join(sorted(edges.get(n, ())))}')
        print('cycles:', cycles if cycles else 'none')
        bad = bad or bool(cycles)
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
