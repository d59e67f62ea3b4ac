#!/usr/bin/env python3
"""Fails when the modules of core/src import each other in a cycle (issue 15: arrows point
down the data flow only, DESIGN.md).

A module is a file: core/src/lib.rs is the crate root, a/mod.rs is `a`, a/b.rs is `a::b`.
Every `crate::...` path of a file (in `use` trees, braces expanded, and inline in code; not in
comments or string literals; test modules included) is an edge to the longest module prefix of
the path. A path that ends in a facade (lib.rs or a mod.rs) at a name the facade re-exports
(`pub use child::Name`) is followed to the child. The facades' own `use child::...` lines are
re-exports, not imports, and make no edge. Prints every cycle (one per strongly connected
group of modules) and exits 1 if there is one, else prints the module and edge counts.

Usage: scripts/check-imports.py [SRC_DIR]   (default: core/src next to this script)
"""

import re
import sys
from pathlib import Path


def strip(text):
    """The text without comments, string and char literals (each replaced by a space)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    i += 1
            out.append(" ")
        elif c == "r" and re.match(r'r#*"', text[i:]) and not (i and (text[i - 1].isalnum() or text[i - 1] == "_")):
            hashes = re.match(r"r(#*)\"", text[i:]).group(1)
            end = text.find('"' + hashes, i + 2 + len(hashes))
            i = n if end < 0 else end + 1 + len(hashes)
            out.append(" ")
        elif c == '"':
            i += 1
            while i < n and text[i] != '"':
                i += 2 if text[i] == "\\" else 1
            i += 1
            out.append(" ")
        elif c == "'" and re.match(r"'(\\.|[^\\'])'", text[i:]):
            i += len(re.match(r"'(\\.|[^\\'])'", text[i:]).group(0))
            out.append(" ")
        else:
            out.append(c)
            i += 1
    return "".join(out)


TOKEN = re.compile(r"\s*(::|[A-Za-z_][A-Za-z0-9_]*|\{|\}|,|\*)")


def use_tree(code, pos, prefix):
    """Parses the use tree (or inline path) at `pos`, after `prefix::`: (full paths, end)."""
    path = list(prefix)
    while True:
        # A segment: a name, a `{...}` group or `*`.
        m = TOKEN.match(code, pos)
        if not m or m.group(1) in ("::", "}", ","):
            return [path], pos
        tok = m.group(1)
        if tok == "*":
            return [path], m.end()
        if tok == "{":
            paths, pos = [], m.end()
            while True:
                m = TOKEN.match(code, pos)
                if not m:
                    return paths or [path], pos
                if m.group(1) == "}":
                    return paths or [path], m.end()
                if m.group(1) == ",":
                    pos = m.end()
                    continue
                if m.group(1) == "as":
                    alias = TOKEN.match(code, m.end())
                    pos = alias.end() if alias else m.end()
                    continue
                sub, end = use_tree(code, pos, path)
                paths += sub
                if end == pos:
                    pos = m.end()
                else:
                    pos = end
        if tok != "self":
            path.append(tok)
        pos = m.end()
        # A path goes on only through `::` (`crate::a::f(x) as u8` ends at `f`).
        m = TOKEN.match(code, pos)
        if not m or m.group(1) != "::":
            return [path], pos
        pos = m.end()


def module_name(src, f):
    rel = f.relative_to(src).with_suffix("")
    parts = list(rel.parts)
    if parts == ["lib"]:
        return ""
    if parts[-1] == "mod":
        parts = parts[:-1]
    return "::".join(parts)


def main():
    src = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "core" / "src"
    files = sorted(src.rglob("*.rs"))
    if not files:
        print(f"check-imports: no .rs files under {src}", file=sys.stderr)
        return 2
    code = {module_name(src, f): strip(f.read_text()) for f in files}
    facades = {module_name(src, f) for f in files if f.name in ("lib.rs", "mod.rs")}
    # The names each facade re-exports from its children: name -> child module.
    reexport = {}
    for m in facades:
        for u in re.finditer(r"\bpub\s+use\s+", code[m]):
            paths, _ = use_tree(code[m], u.end(), [])
            for p in paths:
                if p and p[0] != "crate" and len(p) >= 2:
                    child = "::".join(([m] if m else []) + p[:-1])
                    reexport.setdefault(m, {})[p[-1]] = child

    def resolve(path):
        """The module a `crate::...` path (without `crate`) lands in."""
        best, i = "", 0
        for k in range(1, len(path) + 1):
            if "::".join(path[:k]) in code:
                best, i = "::".join(path[:k]), k
        seen = 0
        while best in facades and i < len(path) and path[i] in reexport.get(best, {}) and seen < 16:
            best, i, seen = reexport[best][path[i]], i + 1, seen + 1
        return best

    edges = {m: set() for m in code}
    for m, text in code.items():
        for hit in re.finditer(r"(?<![\w$])crate\s*::", text):
            paths, _ = use_tree(text, hit.end(), [])
            for p in paths:
                target = resolve(p)
                if target != m:
                    edges[m].add(target)

    # Tarjan's strongly connected components, iteratively.
    index, low, on, stack, comps, counter = {}, {}, set(), [], [], [0]
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter[0]
                    counter[0] += 1
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(edges[nxt]))))
                elif nxt in on:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    comps.append(sorted(comp))

    name = lambda m: "crate" if m == "" else m  # noqa: E731
    for comp in comps:
        members = set(comp)
        # One cycle through the group: a shortest path back to its first module.
        start, prev, queue = comp[0], {comp[0]: None}, [comp[0]]
        cycle = None
        while queue and cycle is None:
            v = queue.pop(0)
            for w in sorted(edges[v] & members):
                if w == start:
                    cycle = [v]
                    while prev[cycle[-1]] is not None:
                        cycle.append(prev[cycle[-1]])
                    cycle = cycle[::-1]
                    break
                if w not in prev:
                    prev[w] = v
                    queue.append(w)
        print(
            "check-imports: import cycle in {}: {} (group: {})".format(
                src, " -> ".join(name(m) for m in cycle + [start]), ", ".join(name(m) for m in comp)
            ),
            file=sys.stderr,
        )
    if comps:
        return 1
    print(f"check-imports: {len(code)} modules, {sum(len(e) for e in edges.values())} edges, no cycle")
    return 0


if __name__ == "__main__":
    sys.exit(main())
