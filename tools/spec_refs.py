#!/usr/bin/env python3
"""List, or rewrite, references to the internal specification and to the issue tracker.

A reader of the repository has neither the project's SPEC.md nor its issue tracker;
docs/model.md states the model, with the same section numbers (1-7) and stable anchors
(``<a id="section-4-2">``). This dev tool finds, in the repository's text files:

- ``rewrite``: a SPEC reference with a section number (``SPEC section 4``, ``SPEC 4.2``,
  ``SPEC §5``, ``(SPEC 7)``, ``SPEC sections 4 and 5``, ``section 3 of SPEC.md``) or a
  bare ``SPEC.md``. With ``--apply`` it becomes ``docs/model.md section 4.2`` (in
  Markdown outside code: a link to the anchor, relative to the file), or ``docs/model.md``;
- ``reword``: any other mention of SPEC (``the SPEC state``, ``SPEC-literal``,
  ``the spec leaves open``), or a section number docs/model.md does not have;
- ``issue``: a reference to the issue tracker (``issue 4``, ``the oracle issue``,
  ``closing note``, ``#12``).

Only ``rewrite`` entries are changed; the others are printed for a human to reword. In
Python files a rewrite that pushes a line past ruff's line length is reported as
``long``. Files that contain the marker ``spec-refs: skip-file`` are left alone.

Usage (from the repository root)::

    python tools/spec_refs.py                 # list everything, change nothing
    python tools/spec_refs.py --apply         # rewrite the `rewrite` entries in place
    python tools/spec_refs.py --check         # exit 1 if any reference is left
    python tools/spec_refs.py --root DIR PATH...   # other tree or paths

Exit codes: 0 done (``--check``: nothing found), 1 ``--check`` found references,
2 bad arguments (for example no docs/model.md under the root).
"""

# spec-refs: skip-file  (this file describes the patterns it looks for)

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

SKIP_MARKER = "spec-refs: skip-file"
DEFAULT_PATHS = ("src", "tests", "docs", "benchmarks", "configs", "README.md", "pyproject.toml")
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".cfg", ".ini", ".rst", ".sh"}
SKIP_DIRS = {".git", ".venv", "venv", "__pycache__", "node_modules", ".ruff_cache", "runs"}
MODEL_DOC = Path("docs/model.md")
ANCHOR = re.compile(r'<a id="section-(\d+(?:-\d+)?)"')

_NUM = r"\d+(?:\.\d+)?"
_SEP = r"(?:\s*,\s*(?:and\s+|or\s+)?|\s+and\s+|\s+or\s+|\s*[-\u2013]\s*|\s+to\s+)§?\s*"
_PATH = r"(?:[\w.\-]+/)*"
# "SPEC section 4", "SPEC 4.2", "SPEC §5", "SPEC.md section 7", "SPEC sections 4 and 5"
SPEC_NUMBERED = re.compile(
    rf"{_PATH}\bSPEC(?:\.md)?(?:'s)?\s*(?:§§?\s*|(?:sections?|sec\.)\s*§?\s*)?"
    rf"(?P<nums>{_NUM}(?:{_SEP}{_NUM})*)(?![\w.]\d)"
)
# "section 4 of SPEC", "sections 4 and 5 of the SPEC.md"
SPEC_OF = re.compile(
    rf"\b(?:sections?|§§?)\s*(?P<nums>{_NUM}(?:{_SEP}{_NUM})*)\s+of\s+(?:the\s+)?"
    rf"{_PATH}SPEC(?:\.md)?\b"
)
SPEC_FILE = re.compile(rf"{_PATH}\bSPEC\.md\b")
SPEC_OTHER = re.compile(r"(?<![\w])SPEC(?![\w])")
SPEC_LOWER = re.compile(r"(?i)\b(?:the|this)\s+spec(?:ification)?\b(?!\.\w|[\w(\[=:])")
ISSUE = re.compile(
    r"(?i)\bissues?(?:[\s-]*#?\d+)?\b|\bclosing note\b|\bissue tracker\b"
    r"|(?<![\w/&#])#\d{1,4}\b"
)


@dataclasses.dataclass(frozen=True)
class Ref:
    """One reference: where it is, what kind, the text found and (for rewrites) the new text."""

    path: Path  # relative to the root
    line: int  # 1-based
    col: int  # 1-based column of the start
    kind: str  # "rewrite" | "reword" | "issue" | "long"
    text: str
    new: str | None = None

    def describe(self) -> str:
        where = f"{self.path.as_posix()}:{self.line}:{self.col}"
        if self.kind == "rewrite":
            return f"{where}: rewrite: {self.text!r} -> {self.new!r}"
        return f"{where}: {self.kind}: {self.text!r}"


@dataclasses.dataclass(frozen=True)
class _Match:
    start: int
    end: int
    kind: str
    new: str | None


def model_sections(root: Path) -> set[str]:
    """Section ids of docs/model.md under `root` ("4", "4.2", ...) from its anchors."""
    doc = root / MODEL_DOC
    if not doc.is_file():
        raise FileNotFoundError(f"{MODEL_DOC}: not found under {root}")
    return {m.group(1).replace("-", ".") for m in ANCHOR.finditer(doc.read_text("utf-8"))}


def iter_files(root: Path, paths: Iterable[str]) -> Iterator[Path]:
    """Text files under the given paths (relative to `root`), sorted, skipping build dirs."""
    for p in paths:
        full = root / p
        if full.is_file():
            yield full
        elif full.is_dir():
            for dirpath, dirnames, filenames in os.walk(full):
                dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
                for name in sorted(filenames):
                    f = Path(dirpath) / name
                    if f.suffix in TEXT_SUFFIXES:
                        yield f


def _valid_prefix(nums: str, sections: set[str]) -> tuple[int, list[str]]:
    """Length of the longest prefix of `nums` ("4 and 5", "4.2") whose numbers are all
    sections of docs/model.md, and those numbers."""
    end, found = 0, []
    for m in re.finditer(_NUM, nums):
        if m.group(0) not in sections:
            break
        found.append(m.group(0))
        end = m.end()
    return end, found


def _anchor(number: str) -> str:
    return "section-" + number.replace(".", "-")


def _label(nums: str, count: int) -> str:
    numbers = re.sub(r"§\s*", "", nums)
    return f"docs/model.md {'sections' if count > 1 else 'section'} {numbers}"


def _in_code_span(line: str, pos: int) -> bool:
    return line[:pos].count("`") % 2 == 1


def _in_link_text(line: str, start: int, end: int) -> bool:
    before, after = line[:start], line[end:]
    return before.rfind("[") > before.rfind("]") and re.match(r"[^\[\]]*\]\(", after) is not None


def _format(label: str, target: str, line: str, start: int, end: int, markdown: bool, rel: str):
    """Plain text, or a Markdown link when the match is in Markdown prose."""
    if not markdown or _in_code_span(line, start) or _in_link_text(line, start, end):
        return label
    if line[end:].startswith("]("):  # the match is itself a link target
        return label
    return f"[{label}]({rel}{target})"


def scan_line(
    line: str, sections: set[str], markdown: bool, rel: str, in_fence: bool
) -> list[_Match]:
    """Every reference in one line, non-overlapping, left to right."""
    md = markdown and not in_fence
    found: list[_Match] = []

    def taken(s: int, e: int) -> bool:
        return any(s < m.end and m.start < e for m in found)

    for pattern in (SPEC_NUMBERED, SPEC_OF):
        for m in pattern.finditer(line):
            start = m.start()
            n0 = m.start("nums")
            length, numbers = _valid_prefix(m.group("nums"), sections)
            if not numbers:
                if not taken(start, m.end()):
                    found.append(_Match(start, m.end(), "reword", None))
                continue
            if pattern is SPEC_NUMBERED:
                end = n0 + length
                nums = line[n0:end]
            else:  # "section 4 of SPEC": the whole phrase goes
                end = m.end()
                nums = m.group("nums")[:length]
                if length < len(m.group("nums").rstrip()):
                    found.append(_Match(start, end, "reword", None))
                    continue
            if taken(start, end):
                continue
            label = _label(nums, len(numbers))
            new = _format(label, "#" + _anchor(numbers[0]), line, start, end, md, rel)
            found.append(_Match(start, end, "rewrite", new))
    for m in SPEC_FILE.finditer(line):
        if taken(m.start(), m.end()):
            continue
        if md and line[: m.start()].endswith("]("):  # a link target: point it at model.md
            new = rel
        else:
            new = _format("docs/model.md", "", line, m.start(), m.end(), md, rel)
        found.append(_Match(m.start(), m.end(), "rewrite", new))
    for pattern, kind in ((SPEC_OTHER, "reword"), (SPEC_LOWER, "reword"), (ISSUE, "issue")):
        for m in pattern.finditer(line):
            if not taken(m.start(), m.end()):
                found.append(_Match(m.start(), m.end(), kind, None))
    return sorted(found, key=lambda m: m.start)


def _line_length_limit(root: Path) -> int:
    py = root / "pyproject.toml"
    if py.is_file():
        m = re.search(r"(?m)^line-length\s*=\s*(\d+)", py.read_text("utf-8"))
        if m:
            return int(m.group(1))
    return 100


def process_file(
    root: Path, path: Path, sections: set[str], limit: int
) -> tuple[list[Ref], str | None]:
    """The references of one file and its rewritten text (None when nothing changes)."""
    try:
        text = path.read_text("utf-8")
    except (UnicodeDecodeError, OSError):
        return [], None
    if SKIP_MARKER in text:
        return [], None
    rel_path = path.relative_to(root)
    markdown = path.suffix == ".md"
    rel = os.path.relpath(root / MODEL_DOC, path.parent).replace(os.sep, "/")
    if rel_path == MODEL_DOC:
        rel = ""
    refs: list[Ref] = []
    out_lines = []
    in_fence = False
    changed = False
    for number, line in enumerate(text.splitlines(keepends=True), start=1):
        body = line.rstrip("\r\n")
        if markdown and body.lstrip().startswith(("```", "~~~")):
            in_fence = not in_fence
            out_lines.append(line)
            continue
        matches = scan_line(body, sections, markdown, rel, in_fence)
        new_body = body
        for m in reversed(matches):
            if m.kind == "rewrite":
                new_body = new_body[: m.start] + m.new + new_body[m.end :]
        for m in matches:
            refs.append(Ref(rel_path, number, m.start + 1, m.kind, body[m.start : m.end], m.new))
        if new_body != body:
            changed = True
            if path.suffix == ".py" and len(new_body) > limit:
                refs.append(
                    Ref(rel_path, number, 1, "long", f"{len(new_body)} > {limit} characters")
                )
        out_lines.append(new_body + line[len(body) :])
    return refs, ("".join(out_lines) if changed else None)


def _write_atomic(path: Path, text: str) -> None:
    mode = path.stat().st_mode
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.chmod(tmp, mode & 0o7777)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def run(root: Path, paths: Iterable[str], apply: bool) -> list[Ref]:
    """Scan (and with `apply` rewrite) the files; every reference found, in file order."""
    sections = model_sections(root)
    limit = _line_length_limit(root)
    refs: list[Ref] = []
    for path in iter_files(root, paths):
        file_refs, new_text = process_file(root, path, sections, limit)
        refs.extend(file_refs)
        if apply and new_text is not None:
            _write_atomic(path, new_text)
    return refs


def summary(refs: list[Ref]) -> str:
    """One line: how many references of each kind, in how many files."""
    count = {k: sum(r.kind == k for r in refs) for k in ("rewrite", "reword", "issue", "long")}
    files = len({r.path for r in refs if r.kind != "long"})
    return (
        f"{count['rewrite'] + count['reword'] + count['issue']} references in {files} files: "
        f"{count['rewrite']} to rewrite, {count['reword']} to reword by hand, "
        f"{count['issue']} to the issue tracker; {count['long']} Python lines too long "
        "after the rewrite"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="*", help=f"paths under the root (default: {DEFAULT_PATHS})")
    parser.add_argument("--root", default=".", help="repository root (default: .)")
    parser.add_argument("--apply", action="store_true", help="rewrite the `rewrite` entries")
    parser.add_argument("--check", action="store_true", help="exit 1 if any reference is found")
    args = parser.parse_args(argv)
    root = Path(args.root).resolve()
    paths = args.paths or [p for p in DEFAULT_PATHS if (root / p).exists()]
    for p in paths:
        if not (root / p).exists():
            print(f"spec_refs: path {p!r} does not exist under {root}", file=sys.stderr)
            return 2
    try:
        refs = run(root, paths, args.apply)
    except FileNotFoundError as err:
        print(f"spec_refs: {err}", file=sys.stderr)
        return 2
    for ref in refs:
        print(ref.describe())
    verb = "rewrote" if args.apply else "found"
    print(f"spec_refs: {verb} {summary(refs)}")
    return 1 if args.check and any(r.kind != "long" for r in refs) else 0


if __name__ == "__main__":
    sys.exit(main())
