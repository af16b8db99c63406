"""``masenv report``: README tables are stored command outputs; the check sees it."""

from __future__ import annotations

from pathlib import Path

import pytest

from train.cli import main
from train.report import command as report
from train.report.blocks import BLOCKS, ReportBlock
from train.report.markers import find_blocks, render, replace_blocks

ROOT = Path(__file__).resolve().parents[2]
BLOCK = ReportBlock("t-bench", ("bench", "--controllers", "pid", "--seeds", "0"))


def _repo(tmp_path: Path, shown: str, body: str | None = None) -> Path:
    out = BLOCK.out_dir(tmp_path)
    out.mkdir(parents=True)
    (out / "results.md").write_text(shown)
    text = render(BLOCK.command(), shown) if body is None else body
    (tmp_path / "README.md").write_text(
        f"# t\n\n<!-- report:t-bench -->\n{text}<!-- /report:t-bench -->\n\nend\n"
    )
    (tmp_path / "docs").mkdir(exist_ok=True)
    return tmp_path


@pytest.fixture
def one_block(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(report, "BLOCKS", (BLOCK,))
    monkeypatch.setattr("train.report.command.block_names", lambda: (BLOCK.name,))


def test_the_repository_tables_are_the_stored_command_outputs() -> None:
    assert report.check(ROOT) == []


def test_every_block_names_a_masenv_command() -> None:
    assert {b.argv[0] for b in BLOCKS} <= {"bench", "speed", "simulate"}
    assert len({b.name for b in BLOCKS}) == len(BLOCKS)


@pytest.mark.usefixtures("one_block")
def test_a_matching_block_passes(tmp_path: Path) -> None:
    assert report.check(_repo(tmp_path, "| a | 1.00 |\n")) == []


@pytest.mark.usefixtures("one_block")
def test_an_edited_number_is_found(tmp_path: Path) -> None:
    good = render(BLOCK.command(), "| a | 1.00 |\n")
    root = _repo(tmp_path, "| a | 1.00 |\n", body=good.replace("1.00", "1.01"))
    (problem,) = report.check(root)
    assert "t-bench" in problem
    assert "differs" in problem
    assert "line 1" in problem


@pytest.mark.usefixtures("one_block")
def test_unknown_marker_and_unmarked_block_are_found(tmp_path: Path) -> None:
    root = _repo(tmp_path, "x\n")
    (root / "README.md").write_text("<!-- report:nope -->\nx\n<!-- /report:nope -->\n")
    problems = report.check(root)
    assert any("'nope': no such block" in p for p in problems)
    assert any("'t-bench' is marked in no document" in p for p in problems)


@pytest.mark.usefixtures("one_block")
def test_missing_stored_output_is_found(tmp_path: Path) -> None:
    root = _repo(tmp_path, "x\n")
    (BLOCK.out_dir(root) / "results.md").unlink()
    (problem,) = report.check(root)
    assert "no stored output" in problem


def test_unpaired_marker_is_an_error(tmp_path: Path) -> None:
    doc = tmp_path / "a.md"
    doc.write_text("<!-- report:a -->\nx\n")
    with pytest.raises(ValueError, match="unpaired"):
        find_blocks(doc)


def test_replace_rewrites_only_the_named_block(tmp_path: Path) -> None:
    doc = tmp_path / "a.md"
    doc.write_text(
        "top\n<!-- report:a -->\nold a\n<!-- /report:a -->\n"
        "mid\n<!-- report:b -->\nold b\n<!-- /report:b -->\nend\n"
    )
    assert replace_blocks(doc, {"a": "new a\n"})
    assert doc.read_text() == (
        "top\n<!-- report:a -->\nnew a\n<!-- /report:a -->\n"
        "mid\n<!-- report:b -->\nold b\n<!-- /report:b -->\nend\n"
    )
    assert not replace_blocks(doc, {"a": "new a\n"})


def test_unknown_only_is_refused_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", "--only", "nope", "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--only" in err
    assert "nope" in err
    assert not (tmp_path / "docs").exists()


@pytest.mark.usefixtures("one_block")
def test_check_exit_codes(tmp_path: Path) -> None:
    root = _repo(tmp_path, "| a |\n")
    assert main(["report", "--check", "--root", str(root)]) == 0
    (root / "README.md").write_text((root / "README.md").read_text().replace("a", "b"))
    assert main(["report", "--check", "--root", str(root)]) == 1
