#!/usr/bin/env python3
"""Module graph of the root crate: every `crate::<top>` path in src/ (code lines, doc and comment
lines left out), grouped by top-level module; prints the edges and any cycle (strongly connected
component with more than one module, or a self-loop is ignored)."""
import os, re, sys
root = sys.argv[1] if len(sys.argv) > 1 else 'src'
alias = {}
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
            for m in re.findall(r'\bcrate::([a-z_]+)', s):
                m = alias.get(m, m)
                if m != top:
                    edges.setdefault(top, set()).add(m)
            # `use crate::{a, b::c}` groups
            for g in re.findall(r'\bcrate::\{([^}]*)\}', s):
                for m in re.findall(r'(?:^|,)\s*([a-z_]+)', g):
                    m = alias.get(m, m)
                    if m != top:
                        edges.setdefault(top, set()).add(m)
nodes = sorted(set(edges) | {m for v in edges.values() for m in v})
for n in nodes:
    print(f'{n:8} -> {", ".join(sorted(edges.get(n, ())))}')
# Tarjan
idx, low, on, st, sccs, c = {}, {}, set(), [], [], [0]
def visit(v):
    idx[v] = low[v] = c[0]; c[0] += 1; st.append(v); on.add(v)
    for w in edges.get(v, ()):
        if w not in idx:
            visit(w); low[v] = min(low[v], low[w])
        elif w in on:
            low[v] = min(low[v], idx[w])
    if low[v] == idx[v]:
        comp = []
        while True:
            w = st.pop(); on.discard(w); comp.append(w)
            if w == v: break
        sccs.append(comp)
for n in nodes:
    if n not in idx: visit(n)
cycles = [s for s in sccs if len(s) > 1]
print('cycles:', cycles if cycles else 'none')
sys.exit(1 if cycles else 0)
