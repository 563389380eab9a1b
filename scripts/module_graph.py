#!/usr/bin/env python3
"""The module graph of each crate of the workspace, and its cycles.

    scripts/module_graph.py            check: exit 1 and name every cycle
    scripts/module_graph.py --print    also print each module's imports

An edge A -> B means that module A's file names an item of module B in code: `use crate::b::…`,
`use super::…`, `crate::b::x(…)`, or a child's name from its parent (`child::x`). A parent's
`mod child;` and `pub use child::…` re-exports are not edges: they place items, they do not use
them. Inline `#[cfg(test)] mod … { … }` blocks are left out (test code may look anywhere).
"""

import re
import sys
from pathlib import Path

CRATES = ["src", "filter/src", "vision/src", "replay/src"]
IDENT = r"[A-Za-z_][A-Za-z0-9_]*"


def module_files(root: Path):
    """Module path (tuple) -> file, for the files under one crate's src/."""
    mods = {}
    for f in sorted(root.rglob("*.rs")):
        rel = f.relative_to(root).with_suffix("")
        parts = list(rel.parts)
        if parts in (["lib"], ["main"]):
            parts = []
        elif parts[-1] == "mod":
            parts = parts[:-1]
        mods[tuple(p.removeprefix("r#") for p in parts)] = f
    return mods


def strip(text: str) -> str:
    """The code of a file without comments, strings and inline test modules."""
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r'r#*"(?:.|\n)*?"#*', '""', text)
    text = re.sub(r'"(?:\\.|[^"\\])*"', '""', text)
    out, i = [], 0
    for m in re.finditer(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+\w+\s*\{", text):
        if m.start() < i:
            continue
        out.append(text[i : m.start()])
        depth, j = 1, m.end()
        while j < len(text) and depth:
            depth += {"{": 1, "}": -1}.get(text[j], 0)
            j += 1
        i = j
    out.append(text[i:])
    return "".join(out)


def expand_use(tree: str):
    """`a::{b, c::{d, e}}` -> ['a::b', 'a::c::d', 'a::c::e']."""
    tree = re.sub(r"\s+", "", tree)
    depth = 0
    for k, ch in enumerate(tree):
        if ch == "{":
            if depth == 0:
                prefix, inner = tree[:k], tree[k + 1 : tree.rindex("}")]
                parts, d, start = [], 0, 0
                for n, c in enumerate(inner):
                    d += {"{": 1, "}": -1}.get(c, 0)
                    if c == "," and d == 0:
                        parts.append(inner[start:n])
                        start = n + 1
                parts.append(inner[start:])
                return [p for q in parts if q for p in expand_use(prefix + q)]
            depth += 1
    return [tree]


def resolve(module, path, mods):
    """The module a path names, seen from `module`, or None outside the crate."""
    segs = path.split("::")
    if segs[0] == "crate":
        base, segs = (), segs[1:]
    elif segs[0] in ("super", "self"):
        base = module
        while segs and segs[0] in ("super", "self"):
            if segs[0] == "super":
                base = base[:-1]
            segs = segs[1:]
    elif module + (segs[0],) in mods:
        base = module
    else:
        return None
    best = base if base in mods else None
    cur = base
    for s in segs:
        cur = cur + (s.removeprefix("r#"),)
        if cur in mods:
            best = cur
        else:
            break
    return best


def edges_of(module, text, mods):
    code = strip(text)
    found = set()
    code_wo_use = re.sub(r"\buse\s+[^;]+;", "", code)
    code_wo_use = re.sub(r"\bmod\s+" + IDENT + r"\s*;", "", code_wo_use)
    for m in re.finditer(r"\b(pub(?:\([^)]*\))?\s+)?use\s+([^;]+);", code):
        reexport = m.group(1) is not None
        for path in expand_use(m.group(2)):
            path = re.sub(r"as\w+$", "", path.split(" as ")[0])
            target = resolve(module, path.rstrip(":*"), mods)
            # A parent's re-export of its own descendants places items, it does not use them,
            # unless the parent's own code uses the name too.
            if reexport and target and target[: len(module)] == module:
                item = path.rstrip(":*").split("::")[-1]
                if item and not re.search(r"\b" + re.escape(item) + r"\b", code_wo_use):
                    continue
            if target is not None:
                found.add(target)
    for m in re.finditer(r"\b((?:crate|super|self)(?:::" + IDENT + r")+)", code_wo_use):
        target = resolve(module, m.group(1), mods)
        if target is not None:
            found.add(target)
    children = {k[-1] for k in mods if len(k) == len(module) + 1 and k[:-1] == module}
    for m in re.finditer(r"(?<![:\w])(r#)?(" + IDENT + r")::", code_wo_use):
        if m.group(2) in children:
            found.add(module + (m.group(2),))
    found.discard(module)
    return found


def cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def name(crate, module):
    return crate + ("::" + "::".join(module) if module else "")


def main():
    root = Path(__file__).resolve().parent.parent
    show = "--print" in sys.argv
    bad = 0
    for crate_dir in CRATES:
        mods = module_files(root / crate_dir)
        crate = crate_dir.split("/")[0]
        graph = {m: edges_of(m, f.read_text(), mods) for m, f in mods.items()}
        if show:
            for m in sorted(graph):
                deps = ", ".join(sorted("::".join(t) or "(root)" for t in graph[m]))
                print(f"{name(crate, m)} -> {deps}")
        for comp in cycles(graph):
            bad += 1
            print("cycle in " + crate + ": " + " <-> ".join(sorted(name(crate, m) for m in comp)))
    if bad:
        sys.exit(1)
    print("module graph: no cycle in " + ", ".join(CRATES))


if __name__ == "__main__":
    main()
