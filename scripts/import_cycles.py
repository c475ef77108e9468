#!/usr/bin/env python3
"""Lists import circles between the top-level modules of each crate (`use crate::a` in module
b and `use crate::b` in module a, or longer loops), from the `crate::` paths in non-test code.

Usage: scripts/import_cycles.py [crate_src_dir ...]   (default: every crate's src/, the root's too)
Exits 1 when a crate has a circle.
"""
import os
import re
import sys

sys.path.insert(0, os.path.dirname(__file__))
from code_size import blank_literals, test_spans  # noqa: E402


def module_of(src_dir, path):
    rel = os.path.relpath(path, src_dir)
    first = rel.split(os.sep)[0]
    name = first[:-3] if first.endswith(".rs") else first
    return None if name in ("lib", "main") else name


def edges(src_dir):
    graph = {}
    for d, _, names in os.walk(src_dir):
        for n in names:
            if not n.endswith(".rs"):
                continue
            path = os.path.join(d, n)
            mod = module_of(src_dir, path)
            if mod is None:
                continue
            text = open(path, encoding="utf-8").read()
            # Comments and strings out (doc links are not imports), test modules out.
            code = blank_literals(text)
            for s, e in reversed(test_spans(code)):
                code = code[:s] + code[e + 1:]
            # `super::` paths stay within a module's own tree: only `crate::` paths count.
            for m in re.finditer(r"\bcrate::(\w+)", code):
                if m.group(1) != mod:
                    graph.setdefault(mod, set()).add(m.group(1))
    return graph


def cycles(graph):
    found, state, stack = [], {}, []

    def visit(v):
        state[v] = 1
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                found.append(stack[stack.index(w):] + [w])
            elif w not in state:
                visit(w)
        stack.pop()
        state[v] = 2

    for v in sorted(graph):
        if v not in state:
            visit(v)
    return found


def main():
    # The workspace root is a crate too (the daemon): "." is listed with its members.
    dirs = sys.argv[1:] or sorted(
        os.path.join(c, "src")
        for c in ["."] + os.listdir(".")
        if os.path.isfile(os.path.join(c, "Cargo.toml")) and os.path.isdir(os.path.join(c, "src"))
    )
    bad = False
    for d in dirs:
        for c in cycles(edges(d)):
            bad = True
            print(f"{d}: {' → '.join(c)}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
