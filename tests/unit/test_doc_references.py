"""Every document a source file, a test, the README or a docs page cites exists.

The checked files are the Python and Markdown files under ``masenv``,
``controllers``, ``agents``, ``train``, ``tests`` and ``docs``, and ``README.md``.
A citation is dangling when it names

* the design notes the code was first written from (their name in any spelling,
  with a space, a hyphen or an underscore): they are not in the repository,
  ``docs/model.md`` replaces them;
* a ticket by number (with a space, a hyphen or a hash before the number): say
  what the requirement is instead;
* a ``docs/...`` path that does not exist, or a relative Markdown link target
  that does not exist next to the page that links it;
* a section (the section sign and a number) that is not a heading of
  ``docs/model.md``, or a section sign in a file that never names that document.

The checker is run on the repository and on planted files in ``tmp_path``, so that
each rule is shown to fire.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Directories whose ``.py`` and ``.md`` files are checked, and top-level files.
CHECKED_DIRS = ("masenv", "controllers", "agents", "train", "tests", "docs")
CHECKED_FILES = ("README.md",)
#: The model description every section sign refers to.
MODEL = Path("docs") / "model.md"
#: The section sign, spelled by code point so that this file cites no section.
SIGN = chr(0xA7)

_DESIGN_NOTES = re.compile(r"method[\s_-]?spec", re.IGNORECASE)
_TICKET = re.compile(r"\bissues?[\s_-]?#?\d+", re.IGNORECASE)
_DOCS_PATH = re.compile(r"(?<![\w/.])docs/[\w./-]*\w")
_SECTION = re.compile(SIGN + r"\s*(\d+(?:\.\d+)*)")
#: A path segment in capitals (``NAME``) stands for any name: not a citation.
_PLACEHOLDER = re.compile(r"/[A-Z][A-Z0-9_]*(?:/|$)")
_MD_LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")
_HEADING = re.compile(r"^#{1,6}\s+" + SIGN + r"(\d+(?:\.\d+)*)\s", re.MULTILINE)


def _checked_files(root: Path) -> list[Path]:
    """Files under ``root`` that the check reads, sorted."""
    files = [root / name for name in CHECKED_FILES if (root / name).is_file()]
    for top in CHECKED_DIRS:
        base = root / top
        if base.is_dir():
            files += [p for p in base.rglob("*") if p.suffix in (".py", ".md")]
    return sorted(p for p in files if ".venv" not in p.parts)


def model_sections(root: Path) -> set[str]:
    """Section numbers that are headings of ``docs/model.md`` under ``root``."""
    model = root / MODEL
    if not model.is_file():
        return set()
    return set(_HEADING.findall(model.read_text(encoding="utf-8")))


def dangling_references(root: Path) -> list[str]:
    """Every dangling citation under ``root`` as ``"path:line: reason"``.

    Parameters
    ----------
    root : Path
        Repository root (the directory holding ``README.md`` and ``docs/``).

    Returns
    -------
    list of str
        One entry per offending citation, empty when every citation resolves.
    """
    sections = model_sections(root)
    found: list[str] = []
    for path in _checked_files(root):
        text = path.read_text(encoding="utf-8")
        rel = path.relative_to(root).as_posix()
        names_model = rel == MODEL.as_posix() or MODEL.as_posix() in text
        for lineno, line in enumerate(text.splitlines(), start=1):
            where = f"{rel}:{lineno}"
            for m in _DESIGN_NOTES.finditer(line):
                found.append(f"{where}: cites the design notes {m.group(0)!r}")
            for m in _TICKET.finditer(line):
                found.append(f"{where}: cites a ticket {m.group(0)!r}")
            for m in _DOCS_PATH.finditer(line):
                if _PLACEHOLDER.search(m.group(0)):
                    continue  # a template such as docs/report/NAME/
                if not (root / m.group(0)).exists():
                    found.append(f"{where}: {m.group(0)} does not exist")
            if path.suffix == ".md":
                for m in _MD_LINK.finditer(line):
                    target = m.group(1)
                    if "://" in target or target.startswith(("mailto:", "docs/")):
                        continue  # external, or checked as a docs/ path above
                    if not (path.parent / target).exists():
                        found.append(f"{where}: link {target} does not exist")
            for m in _SECTION.finditer(line):
                if not names_model:
                    found.append(f"{where}: {SIGN}{m.group(1)} without naming {MODEL}")
                elif m.group(1) not in sections:
                    found.append(
                        f"{where}: {SIGN}{m.group(1)} is not a heading of {MODEL}"
                    )
    return found


def test_repository_cites_only_existing_documents() -> None:
    assert dangling_references(ROOT) == []


def test_model_sections_are_numbered() -> None:
    sections = model_sections(ROOT)
    # every top-level section from the first to the last, and no duplicates
    text = (ROOT / MODEL).read_text(encoding="utf-8")
    headings = _HEADING.findall(text)
    assert len(headings) == len(set(headings))
    tops = sorted(int(s) for s in sections if "." not in s)
    assert tops == list(range(1, len(tops) + 1))


# ------------------------------------------------------------ planted references
_MODEL_TEXT = f"# Model\n\n## {SIGN}1 Plant\n\n### {SIGN}1.2 Delays\n"
_GOOD = (
    f'"""Plant of docs/model.md {SIGN}1, delays in {SIGN}1.2 (docs/model.md)."""\n'
    f"# the table of docs/model.md {SIGN}1.2 lists them\n"
    "# outputs go to docs/report/NAME/, one directory per block\n"
)
#: (planted line, fragment of the expected complaint). Spelled in pieces so that
#: this file does not cite anything itself.
_BAD = (
    ("# see the method" + "-spec 3.1 table", "design notes"),
    ("# defaults of Method " + "spec 4.5", "design notes"),
    ("def test_matches_method" + "_spec() -> None: ...", "design notes"),
    ("# regression of issue" + " 9", "ticket"),
    ("# the issue" + "-11 targets", "ticket"),
    ("# Issue" + " #3 asked for it", "ticket"),
    ("# log in docs/" + "nowhere.md", "does not exist"),
    (f"# docs/model.md {SIGN}7 is missing", "not a heading"),
    (f"# docs/model.md {SIGN}1.3 is missing", "not a heading"),
)


def _plant(tmp_path: Path, source: str) -> Path:
    (tmp_path / "docs").mkdir()
    (tmp_path / MODEL).write_text(_MODEL_TEXT, encoding="utf-8")
    (tmp_path / "masenv").mkdir()
    (tmp_path / "masenv" / "mod.py").write_text(source, encoding="utf-8")
    return tmp_path


def test_planted_valid_references_pass(tmp_path: Path) -> None:
    root = _plant(tmp_path, _GOOD)
    (root / "README.md").write_text("See [the model](docs/model.md).\n")
    assert dangling_references(root) == []


@pytest.mark.parametrize(("line", "reason"), _BAD)
def test_planted_bad_reference_is_reported(
    tmp_path: Path, line: str, reason: str
) -> None:
    root = _plant(tmp_path, _GOOD + line + "\n")
    found = dangling_references(root)
    assert len(found) == 1
    assert found[0].startswith("masenv/mod.py:4: ")
    assert reason in found[0]


def test_section_sign_needs_the_model_named(tmp_path: Path) -> None:
    root = _plant(tmp_path, f"# the delays of {SIGN}1.2\n")
    assert dangling_references(root) == [
        f"masenv/mod.py:1: {SIGN}1.2 without naming {MODEL}"
    ]


def test_readme_and_docs_pages_are_checked(tmp_path: Path) -> None:
    root = _plant(tmp_path, _GOOD)
    (root / "README.md").write_text("Results: [here](docs/" + "results.md)\n")
    (root / "docs" / "log.md").write_text("# Log of issue" + " 4\n")
    missing, ticket = "docs/" + "results.md", "issue" + " 4"
    assert sorted(dangling_references(root)) == [
        f"README.md:1: {missing} does not exist",
        f"{'docs'}/log.md:1: cites a ticket {ticket!r}",
    ]


def test_relative_links_of_pages_resolve_next_to_the_page(tmp_path: Path) -> None:
    root = _plant(tmp_path, _GOOD)
    (root / "docs" / "page.md").write_text(
        "See [the model](model.md), [a run](https://example.org/x.md) and "
        "[the plot](" + "plot.png).\n"
    )
    page = "docs" + "/page.md"
    assert dangling_references(root) == [f"{page}:1: link plot.png does not exist"]


def test_missing_model_makes_every_section_dangling(tmp_path: Path) -> None:
    root = _plant(tmp_path, _GOOD)
    (root / MODEL).unlink()
    found = dangling_references(root)
    assert "masenv/mod.py:1: docs/model.md does not exist" in found
    assert any(f"{SIGN}1.2 is not a heading" in f for f in found)
