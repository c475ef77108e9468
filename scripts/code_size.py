#!/usr/bin/env python3
"""Reports non-test Rust code over the size limits of the house style: functions over
MAX_FN lines and files over MAX_FILE lines (test modules, tests/ and benches/ not counted).

Usage: scripts/code_size.py [--max-fn N] [--max-file N] [--top K] [paths...]
Exits 1 when anything is over a limit, so CI can keep the limits once they are met.
"""
import argparse
import os
import re
import sys

MAX_FN = 150
MAX_FILE = 800


def blank_literals(src: str) -> str:
    """Replaces comments, strings and char literals by spaces, keeping newlines, so braces
    inside them do not count."""
    out = []
    i, n = 0, len(src)
    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif src.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if src.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif src.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', src[i:i + 260]) and not (i and (src[i - 1].isalnum() or src[i - 1] == "_")):
            m = re.match(r'r(#*)"', src[i:])
            end = '"' + m.group(1)
            j = src.find(end, i + len(m.group(0)))
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == '"' or (c == "b" and src.startswith('b"', i)):
            j = i + (2 if c == "b" else 1)
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            j += 1
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == "'":
            m = re.match(r"'(\\(x[0-9a-fA-F]{2}|u\{[0-9a-fA-F]+\}|.)|[^\\'])'", src[i:i + 12])
            if m:
                out.append(" " * len(m.group(0)))
                i += len(m.group(0))
            else:  # a lifetime
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def matching_brace(code: str, open_at: int) -> int:
    depth = 0
    for j in range(open_at, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(code) - 1


def test_spans(code: str):
    """(start, end) offsets of `#[cfg(test)] mod x { .. }` blocks."""
    spans = []
    for m in re.finditer(r"#\[cfg\(test\)\]\s*(pub(\([^)]*\))?\s+)?mod\s+\w+\s*\{", code):
        spans.append((m.start(), matching_brace(code, m.end() - 1)))
    return spans


def line_of(code: str, offset: int) -> int:
    return code.count("\n", 0, offset) + 1


def functions(code: str):
    """(name, first line, line count) of every fn with a body."""
    for m in re.finditer(r"\bfn\s+(\w+)", code):
        # the body opens at the first `{` not inside the signature's parentheses/generics
        depth, j = 0, m.end()
        while j < len(code):
            ch = code[j]
            if ch in "(<[":
                depth += 1
            elif ch in ")>]":
                depth -= 1 if not (ch == ">" and code[j - 1] == "-") else 0
            elif ch == ";" and depth <= 0:
                j = -1
                break
            elif ch == "{" and depth <= 0:
                break
            j += 1
        if j < 0 or j >= len(code):
            continue
        end = matching_brace(code, j)
        first, last = line_of(code, m.start()), line_of(code, end)
        yield m.group(1), first, last - first + 1


def is_test_path(path: str) -> bool:
    parts = path.split(os.sep)
    return (
        "tests" in parts[:-1]
        or "benches" in parts
        or "target" in parts
        or os.path.basename(path) in ("tests.rs",)
        or os.path.basename(path).endswith("_tests.rs")
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-fn", type=int, default=MAX_FN)
    ap.add_argument("--max-file", type=int, default=MAX_FILE)
    ap.add_argument("--top", type=int, default=0, help="also list the K longest functions")
    ap.add_argument("paths", nargs="*", default=["."])
    args = ap.parse_args()
    files = []
    for root in args.paths:
        if os.path.isfile(root):
            files.append(root)
            continue
        for d, dirs, names in os.walk(root):
            dirs[:] = [x for x in dirs if x not in ("target", "node_modules", ".git")]
            files += [os.path.join(d, x) for x in names if x.endswith(".rs")]
    over, all_fns = [], []
    for f in sorted(files):
        if is_test_path(os.path.relpath(f)):
            continue
        code = blank_literals(open(f, encoding="utf-8").read())
        spans = test_spans(code)
        test_lines = sum(line_of(code, e) - line_of(code, s) + 1 for s, e in spans)
        lines = code.count("\n") + (0 if code.endswith("\n") else 1) - test_lines
        if lines > args.max_file:
            over.append(f"{f}: {lines} lines of non-test code (limit {args.max_file})")
        for name, first, count in functions(code):
            if any(line_of(code, s) <= first <= line_of(code, e) for s, e in spans):
                continue
            all_fns.append((count, f"{f}:{first} fn {name}"))
            if count > args.max_fn:
                over.append(f"{f}:{first}: fn {name} is {count} lines (limit {args.max_fn})")
    for o in over:
        print(o)
    if args.top:
        for count, where in sorted(all_fns, reverse=True)[: args.top]:
            print(f"{count:5} {where}")
    if over:
        print(f"{len(over)} over the limits", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
