#!/usr/bin/env python3
"""Every citation of docs/design.md in the source tree names sections that exist.

A citation is `docs/design.md` followed by one or more quoted section names, as the code writes them:
    // The plan format (docs/design.md "Plan file (LNCP)"): ...
    # ... (docs/design.md "Reaching", "Throwing: the knot planner", "Throw primitives"; thesis ...)
    ... in docs/design.md ("Formats", "Time", "Safety") ...
A comment that goes on over the next line (// or # continuation) is read as one text. A section is any heading of
docs/design.md (#, ##, ###, ...), compared exactly. Also fails when no citation is found at all (the scan itself
would be broken) or a file names the brief that is not in the repository (DESIGN.md).
Usage: check_design_citations.py SOURCE_ROOT
"""
import os
import re
import sys

SKIP_DIRS = {".git", "build", "out", "corpus", "graph", "results"}
TEXT_SUFFIXES = (".cpp", ".hpp", ".h", ".txt", ".cmake", ".sh", ".py", ".md", ".toml", ".in", ".dbc", "Makefile",
                 "with-vcan", "with-stack", "run")
CITATION = re.compile(r'docs/design\.md`?,?\s*\(?((?:"[^"\n]+"(?:\s*(?:,|and)\s*)?)+)')
CONTINUATION = re.compile(r"\n[ \t]*(?://|#)[ \t]*")


def headings(path):
    out = set()
    with open(path, encoding="utf-8") as f:
        for line in f:
            m = re.match(r"^#+\s+(.*?)\s*$", line)
            if m:
                out.add(m.group(1))
    return out


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    root = os.path.abspath(sys.argv[1])
    design = os.path.join(root, "docs", "design.md")
    sections = headings(design)
    problems, found = [], 0
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
        for name in sorted(filenames):
            path = os.path.join(dirpath, name)
            rel = os.path.relpath(path, root)
            if rel in (os.path.join("docs", "design.md"), os.path.relpath(os.path.abspath(__file__), root)) or \
                    not name.endswith(TEXT_SUFFIXES):
                continue
            try:
                text = open(path, encoding="utf-8").read()
            except (UnicodeDecodeError, OSError):
                continue
            if "DESIGN.md" in text:
                line = text[: text.index("DESIGN.md")].count("\n") + 1
                problems.append(f"{rel}:{line}: cites DESIGN.md, which is not in the repository (docs/design.md is)")
            flat = CONTINUATION.sub(" ", text)
            for m in CITATION.finditer(flat):
                for section in re.findall(r'"([^"]+)"', m.group(1)):
                    found += 1
                    if section not in sections:
                        problems.append(f"{rel}: cites docs/design.md \"{section}\": no such section")
    if found == 0:
        problems.append("no citation of docs/design.md found: the scan is broken")
    for p in problems:
        print(p)
    if problems:
        return 1
    print(f"check_design_citations: {found} citations, every section exists in docs/design.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
