#!/usr/bin/env python3
"""The house's size limits: Rust files over a line budget and functions over
a line budget, outside tests and generated code.

    tools/code-size.py [--top N] [--max-file 700] [--max-fn 120] [--check]

A function is counted from its `fn` line to its closing brace (comments and
string literals are skipped when braces are matched); functions after a
top-level `#[cfg(test)]` are tests. A file counts whole, its unit tests
included. Files under `tests/`, `benches/benches/`, `examples/` and `fuzz/`
are tests and not counted. With
`--check` the exit status is 1 when a limit is broken (used by `make lint`).
"""
import argparse
import os
import re
import sys

FN = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+)?(?:async\s+)?(?:unsafe\s+)?"
                r"(?:extern\s+\"[^\"]*\"\s+)?fn\s+([A-Za-z_][A-Za-z0-9_]*)")
SKIP_DIRS = {"target", ".deps", "runs", ".git", "tests", "examples", "fuzz", "node_modules"}


def code_chars(line, state):
    """Yields the characters of `line` that are code (not in a comment or a
    string); `state` carries an open block comment or string across lines."""
    i = 0
    out = []
    while i < len(line):
        if state["block"]:
            j = line.find("*/", i)
            if j < 0:
                return "".join(out)
            state["block"] = False
            i = j + 2
            continue
        if state["string"]:
            if line[i] == "\\":
                i += 2
                continue
            if line[i] == '"':
                state["string"] = False
            i += 1
            continue
        c = line[i]
        if line.startswith("//", i):
            break
        if line.startswith("/*", i):
            state["block"] = True
            i += 2
            continue
        m = re.match(r'r(#*)"', line[i:])
        if m and (i == 0 or not (line[i - 1].isalnum() or line[i - 1] == "_")):
            end = '"' + m.group(1)
            j = line.find(end, i + len(m.group(0)))
            if j < 0:
                state["raw_end"] = end
                return "".join(out)
            i = j + len(end)
            continue
        if c == '"':
            state["string"] = True
            i += 1
            continue
        if c == "'":
            m = re.match(r"'(\\.|[^\\'])'", line[i:]) or re.match(r"'\\u\{[0-9a-fA-F]+\}'", line[i:])
            if m:
                i += len(m.group(0))
                continue
        out.append(c)
        i += 1
    return "".join(out)


def functions(path):
    """(name, first line, length) of each non-test function in `path`, and
    the number of lines of the file (its test module included)."""
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    state = {"block": False, "string": False, "raw_end": None}
    found = []
    stack = []  # (name, start line, depth at which the body opened)
    depth = 0
    nest = 0  # ( and [ open, so that `[u8; 4]` in a signature is no `;`
    pending = None  # a fn signature seen, body not opened yet
    for n, line in enumerate(lines):
        if state.get("raw_end"):
            j = line.find(state["raw_end"])
            if j < 0:
                continue
            line = line[j + len(state["raw_end"]):]
            state["raw_end"] = None
        if re.match(r"^\s*#\[cfg\(test\)\]", line) and depth == 0:
            break
        m = FN.match(line)
        if m and not state["block"] and not state["string"]:
            pending = (m.group(1), n)
        for c in code_chars(line, state):
            if c == "{":
                depth += 1
                if pending:
                    stack.append((pending[0], pending[1], depth))
                    pending = None
            elif c == "}":
                if stack and stack[-1][2] == depth:
                    name, start, _ = stack.pop()
                    found.append((name, start + 1, n - start + 1))
                depth -= 1
            elif c in "([":
                nest += 1
            elif c in ")]":
                nest -= 1
            elif c == ";" and pending and nest == 0:
                pending = None  # a declaration without a body (a trait's)
    return found, len(lines) - (1 if lines and lines[-1] == "" else 0)


def rust_files(root):
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS]
        if os.sep + "benches" + os.sep + "benches" in dirpath + os.sep:
            continue
        for f in filenames:
            if f.endswith(".rs"):
                yield os.path.join(dirpath, f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=".")
    ap.add_argument("--top", type=int, default=10)
    ap.add_argument("--max-file", type=int, default=700)
    ap.add_argument("--max-fn", type=int, default=120)
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args()
    fns = []
    big_files = []
    for path in sorted(rust_files(a.root)):
        found, code_lines = functions(path)
        rel = os.path.relpath(path, a.root)
        fns += [(length, rel, start, name) for name, start, length in found]
        if code_lines > a.max_file:
            big_files.append((code_lines, rel))
    fns.sort(reverse=True)
    print(f"longest functions (limit {a.max_fn} lines):")
    for length, rel, start, name in fns[: a.top]:
        print(f"  {length:5d}  {rel}:{start}  {name}")
    print(f"files over {a.max_file} lines outside tests: {len(big_files)}")
    for n, rel in sorted(big_files, reverse=True):
        print(f"  {n:5d}  {rel}")
    broken = big_files or (fns and fns[0][0] > a.max_fn)
    if a.check and broken:
        print("code-size: a limit is broken (split the file or the function)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
