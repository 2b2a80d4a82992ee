"""tools/spec_refs.py on temporary trees: what it rewrites, what it only lists, and that
docs/model.md has the anchors the rewrites point to.

spec-refs: skip-file  (the fixtures below are the references the tool looks for)
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load_tool():
    spec = importlib.util.spec_from_file_location("spec_refs", REPO / "tools" / "spec_refs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["spec_refs"] = module
    spec.loader.exec_module(module)
    return module


spec_refs = _load_tool()

MODEL = "".join(f'<a id="section-{s}"></a>\n## {s}\n' for s in ("1", "2", "4", "4-2", "5", "7"))


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "model.md").write_text(MODEL)
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


def _apply(root: Path, *paths: str):
    return spec_refs.run(root, paths or ("src", "docs", "README.md"), apply=True)


def test_python_references_become_model_sections(tmp_path):
    root = _tree(
        tmp_path,
        {
            "src/a.py": (
                '"""The world of SPEC section 1 and SPEC 4.2; see SPEC §5 and (SPEC 7)."""\n'
                "# SPEC sections 4 and 5, section 2 of SPEC.md, and SPEC.md itself.\n"
                "x = 1  # SPEC 4's mask, SPEC 5; the rest.\n"
            )
        },
    )
    refs = _apply(root)
    assert (root / "src/a.py").read_text() == (
        '"""The world of docs/model.md section 1 and docs/model.md section 4.2; see '
        'docs/model.md section 5 and (docs/model.md section 7)."""\n'
        "# docs/model.md sections 4 and 5, docs/model.md section 2, and docs/model.md itself.\n"
        "x = 1  # docs/model.md section 4's mask, docs/model.md section 5; the rest.\n"
    )
    assert sum(r.kind == "rewrite" for r in refs) == 9
    long = [r for r in refs if r.kind == "long"]
    assert [r.line for r in long] == [1]  # the docstring now exceeds 100 characters


def test_markdown_gets_relative_links_outside_code(tmp_path):
    root = _tree(
        tmp_path,
        {
            "docs/rules.md": (
                "# Rules (SPEC section 4)\n"
                "The mask of SPEC 4.2; the contract is [the spec](../shared/SPEC.md).\n"
                "In code: `SPEC 4.2` stays text.\n"
                "```\n"
                "SPEC section 5 in a fence\n"
                "```\n"
            ),
            "README.md": "Instance files (SPEC section 7).\n",
        },
    )
    _apply(root)
    assert (root / "docs/rules.md").read_text() == (
        "# Rules ([docs/model.md section 4](model.md#section-4))\n"
        "The mask of [docs/model.md section 4.2](model.md#section-4-2); the contract is "
        "[the spec](model.md).\n"
        "In code: `docs/model.md section 4.2` stays text.\n"
        "```\n"
        "docs/model.md section 5 in a fence\n"
        "```\n"
    )
    assert (root / "README.md").read_text() == (
        "Instance files ([docs/model.md section 7](docs/model.md#section-7)).\n"
    )


def test_other_mentions_are_listed_not_changed(tmp_path):
    text = (
        "# The SPEC state, SPEC-literal, the spec leaves open.\n"
        "# SPEC 9 and SPEC 4.7 do not exist in model.md.\n"
        "# See issue 4, the oracle issue, its closing note and #12.\n"
        "NetSpec = spec = SPEC_X = 1  # identifiers are no references\n"
    )
    root = _tree(tmp_path, {"src/b.py": text})
    refs = _apply(root)
    assert (root / "src/b.py").read_text() == text
    kinds = [(r.line, r.kind, r.text) for r in refs]
    assert kinds == [
        (1, "reword", "SPEC"),
        (1, "reword", "SPEC"),
        (1, "reword", "the spec"),
        (2, "reword", "SPEC 9"),
        (2, "reword", "SPEC 4.7"),
        (3, "issue", "issue 4"),
        (3, "issue", "issue"),
        (3, "issue", "closing note"),
        (3, "issue", "#12"),
    ]


def test_a_second_pass_finds_nothing_to_rewrite(tmp_path):
    root = _tree(
        tmp_path,
        {"src/c.py": "# SPEC section 2, SPEC 4.2\n", "docs/d.md": "See SPEC 5 and SPEC.md.\n"},
    )
    first = _apply(root)
    after = {p: (root / p).read_text() for p in ("src/c.py", "docs/d.md")}
    second = _apply(root)
    assert sum(r.kind == "rewrite" for r in first) == 4
    assert [r for r in second if r.kind == "rewrite"] == []
    assert {p: (root / p).read_text() for p in after} == after


def test_listing_changes_nothing_and_skip_marker_is_honoured(tmp_path):
    root = _tree(
        tmp_path,
        {"src/e.py": "# SPEC section 1\n", "src/f.py": "# spec-refs: skip-file\n# SPEC 1\n"},
    )
    refs = spec_refs.run(root, ("src",), apply=False)
    assert (root / "src/e.py").read_text() == "# SPEC section 1\n"
    assert [(r.path.as_posix(), r.kind) for r in refs] == [("src/e.py", "rewrite")]


def test_main_exit_codes(tmp_path, capsys):
    root = _tree(tmp_path, {"src/g.py": "# SPEC section 1\n"})
    assert spec_refs.main(["--root", str(root), "--check", "src"]) == 1
    assert spec_refs.main(["--root", str(root), "--apply", "src"]) == 0
    assert spec_refs.main(["--root", str(root), "--check", "src"]) == 0
    assert "0 references in 0 files" in capsys.readouterr().out
    assert spec_refs.main(["--root", str(root), "nowhere"]) == 2
    bare = tmp_path / "bare"
    (bare / "src").mkdir(parents=True)
    assert spec_refs.main(["--root", str(bare), "src"]) == 2
    assert "docs/model.md: not found" in capsys.readouterr().err


def test_model_doc_has_a_stable_anchor_for_every_section():
    text = (REPO / "docs" / "model.md").read_text()
    anchors = re.findall(r'<a id="(section-[\d-]+)"></a>', text)
    assert len(anchors) == len(set(anchors))
    sections = spec_refs.model_sections(REPO)
    assert {str(n) for n in range(1, 8)} <= sections
    # Every subsection anchor sits right above a heading with the same number.
    for anchor in anchors:
        number = anchor.removeprefix("section-").replace("-", ".")
        heading = re.search(rf'<a id="{anchor}"></a>\n(#+) (\S+)', text)
        assert heading is not None, anchor
        assert heading.group(2).rstrip(".") == number, (anchor, heading.group(0))


@pytest.mark.parametrize("number", ["4.2", "4.4", "5.3", "5.4", "7.1"])
def test_sections_cited_in_the_code_exist(number):
    assert number in spec_refs.model_sections(REPO)
