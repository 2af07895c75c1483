"""The documentation holds together: every relative link and #anchor of every Markdown file
of the repository (generated reports included) resolves, and no text names a document the
repository does not contain."""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Folders that are not the project's own text (environments, caches, build metadata).
SKIP_DIRS = {".venv", ".git", ".pytest_cache", ".hypothesis", "__pycache__", "node_modules"}
TEXT_SUFFIXES = {".md", ".py", ".toml", ".txt", ".html", ".json", ".csv", ".cfg", ".yml", ".yaml", ".sto", ".mot", ""}


def _files(suffixes) -> list[Path]:
    out = []
    for path in sorted(ROOT.rglob("*")):
        rel = path.relative_to(ROOT)
        if any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts):
            continue
        if path.is_file() and path.suffix in suffixes:
            out.append(path)
    return out


MARKDOWN = _files({".md"})
TEXT = _files(TEXT_SUFFIXES)


def _ids(paths):
    return [str(p.relative_to(ROOT)) for p in paths]


# --------------------------------------------------------------------------- Markdown parsing

_FENCE = re.compile(r"^(```|~~~)")
_LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HTML_LINK = re.compile(r"""<(?:a|img)\s[^>]*?(?:href|src)=["']([^"']+)["']""", re.IGNORECASE)
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_INLINE_CODE = re.compile(r"`[^`]*`")


def _prose_lines(text: str):
    """(line number, line) outside fenced code blocks and indented code blocks."""
    fenced = False
    for no, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line.lstrip()):
            fenced = not fenced
            continue
        if fenced or line.startswith("    ") or line.startswith("\t"):
            continue
        yield no, line


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: the rendered text (links and code marks
    removed), lower case, punctuation and symbols dropped (letters, digits, '-', '_' and
    spaces kept), spaces as hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"<[^>]+>", "", text)
    out = []
    for ch in text.lower():
        cat = unicodedata.category(ch)
        if ch in "-_" or cat[0] in "LN" or cat == "Mn":
            out.append(ch)
        elif ch == " ":
            out.append("-")
    return "".join(out)


def anchors(path: Path) -> set[str]:
    """Every anchor of a Markdown file, with GitHub's -1, -2 … for repeated headings, and
    the explicit <a name|id="…"> anchors."""
    seen: dict[str, int] = {}
    out = set()
    text = path.read_text(encoding="utf-8")
    for _, line in _prose_lines(text):
        m = _HEADING.match(line)
        if m:
            slug = github_anchor(m.group(2))
            n = seen.get(slug, 0)
            out.add(slug if n == 0 else f"{slug}-{n}")
            seen[slug] = n + 1
    out.update(re.findall(r"""<a\s+(?:name|id)=["']([^"']+)["']""", text))
    return out


def relative_links(path: Path):
    """(line number, target) of every link that is not a URL, outside code."""
    text = path.read_text(encoding="utf-8")
    for no, line in _prose_lines(text):
        line = _INLINE_CODE.sub("", line)
        for m in list(_LINK.finditer(line)) + list(_HTML_LINK.finditer(line)):
            target = m.group(1)
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):  # http:, mailto:, data:
                continue
            yield no, target


# --------------------------------------------------------------------------- the parser itself


@pytest.mark.parametrize("heading, anchor", [
    ("6.2 The certificate", "62-the-certificate"),
    ("4. The reduced cost φ and the exact Hill inversion", "4-the-reduced-cost-φ-and-the-exact-hill-inversion"),
    ("6. Activation ↔ neural activation", "6-activation--neural-activation"),
    ("`report --out DIR`", "report---out-dir"),
    ("2. Units: N·m or N·mm", "2-units-nm-or-nmm"),
    ("Other outputs of `solve` and `validate`", "other-outputs-of-solve-and-validate"),
    ("9. The paper's numerical cases", "9-the-papers-numerical-cases"),
])
def test_github_anchor(heading, anchor):
    # Anchors as GitHub renders them for these headings (checked on github.com).
    assert github_anchor(heading) == anchor


def test_anchor_parser_sees_repeated_headings_and_skips_code(tmp_path):
    md = ".md"  # the made-up documents' names are built, so that no text here names one
    doc = tmp_path / f"page{md}"
    doc.write_text("# A\n\n```\n# not a heading\n```\n\n## A\n\n    # indented code\n", encoding="utf-8")
    assert anchors(doc) == {"a", "a-1"}
    doc.write_text(f"[ok](#a) `[no](#b)` [far](other{md}#c) <a href=\"third{md}\">z</a> [web](https://x.org/#q)\n",
                   encoding="utf-8")
    assert [t for _, t in relative_links(doc)] == ["#a", f"other{md}#c", f"third{md}"]


# --------------------------------------------------------------------------- the repository


def test_markdown_files_found():
    names = {p.relative_to(ROOT).as_posix() for p in MARKDOWN}
    assert {"README.md", "docs/model.md", "docs/contract.md", "docs/method.md", "reports/table2/report.md"} <= names


@pytest.mark.parametrize("path", MARKDOWN, ids=_ids(MARKDOWN))
def test_relative_links_resolve(path):
    broken = []
    for no, target in relative_links(path):
        file_part, _, anchor = target.partition("#")
        dest = path if not file_part else (path.parent / file_part).resolve()
        if not dest.exists():
            broken.append(f"line {no}: {target}: no such file")
            continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"line {no}: {target}: no heading with anchor #{anchor} in {dest.relative_to(ROOT)}")
    assert not broken, "\n".join(broken)


# A name like `docs/model.md`, `report.md` or ../sweep.md in running text or code.
_MD_NAME = re.compile(r"(?<![\w/.-])((?:\.{1,2}/)?[\w.-]+(?:/[\w.-]+)*\.md)\b")
_BASENAMES = {p.name for p in MARKDOWN}
_RELPATHS = {p.relative_to(ROOT).as_posix() for p in MARKDOWN}


def _names_of_documents(path: Path):
    text = path.read_text(encoding="utf-8")
    for no, line in enumerate(text.splitlines(), 1):
        line = re.sub(r"[a-z][a-z0-9+.-]*://\S+", "", line, flags=re.IGNORECASE)  # URLs name other sites
        for m in _MD_NAME.finditer(line):
            yield no, m.group(1)


def _exists(path: Path, name: str) -> bool:
    if "/" not in name:
        return name in _BASENAMES
    if (path.parent / name).resolve().is_file():
        return True
    return name.lstrip("./") in _RELPATHS


# This file names documents in patterns and examples of its own parser (in the comments above).
NAMING = [p for p in TEXT if p.suffix in (".md", ".py", ".toml") and p != Path(__file__).resolve()]


@pytest.mark.parametrize("path", NAMING, ids=_ids(NAMING))
def test_named_documents_exist(path):
    missing = [f"line {no}: {name}" for no, name in _names_of_documents(path) if not _exists(path, name)]
    assert not missing, "names documents the repository lacks:\n" + "\n".join(missing)


# Documents that were never part of the repository. Written as parts, so that this file
# does not name them itself.
_FOREIGN = re.compile(r"\b(?:" + "|".join(("MODEL", "CONTRACT", "params", "activation")) + r")" + r"\.md\b"
                      + "|" + "work" + "/shared")


@pytest.mark.parametrize("path", TEXT, ids=_ids(TEXT))
def test_no_foreign_documents_named(path):
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        pytest.skip("not text")
    hits = [f"line {no}: {m.group(0)}" for no, line in enumerate(text.splitlines(), 1) for m in _FOREIGN.finditer(line)]
    assert not hits, "names documents outside the repository:\n" + "\n".join(hits)


def test_foreign_pattern_matches_what_it_must():
    assert _FOREIGN.search("see " + "MODEL" + ".md §3")
    assert _FOREIGN.search("(" + "params" + ".md §6)")
    assert not _FOREIGN.search("docs/model.md §3 and docs/contract.md")


# --------------------------------------------------------------------------- docs/contract.md


def _contract() -> str:
    return (ROOT / "docs" / "contract.md").read_text(encoding="utf-8")


def test_contract_names_every_option_of_every_command():
    import argparse

    from relaxfinger.cli import COMMANDS, _build_parser

    parser = _build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    contract = _contract()
    assert set(sub.choices) == set(COMMANDS)
    for name, p in sub.choices.items():
        assert f"### `{name}`" in contract, name
        section = contract.split(f"### `{name}`", 1)[1].split("\n### ", 1)[0]
        for action in p._actions:
            for opt in action.option_strings:
                if opt.startswith("--") and opt != "--help":
                    assert f"`{opt}" in section, f"{name} {opt}"


def test_contract_names_every_key_of_the_result_json(tmp_path):
    from relaxfinger.io.problem import load_problem
    from relaxfinger.methods.base import NlpOptions, Options
    from relaxfinger.pipeline import solve

    contract = _contract()
    problem = load_problem(ROOT / "problems" / "table2.toml")
    doc = solve(problem, "slsqp", Options(nlp=NlpOptions(starts=2))).to_json()
    keys = set(doc) | set(doc["postures"][0]) | set(doc["postures"][0]["certificate"] or {})
    keys |= set(doc["multistart_summary"][0]) | set(doc["multistart"][0][0]) | set(doc["summary"])
    missing = sorted(k for k in keys
                     if f"`{k}`" not in contract and f"{k}," not in contract and f"{k}}}" not in contract)
    assert not missing, f"docs/contract.md does not name {missing}"
    validate = problem.to_validate_json()
    assert all(f"`{k}`" in contract for k in validate), sorted(k for k in validate if f"`{k}`" not in contract)
