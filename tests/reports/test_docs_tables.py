"""The numbers in the documentation are the numbers the committed code measures: the study table in
README.md and docs/results.md is what ``hydroarc study --docs`` writes from the study's runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from hydroarc_mj.reports.docs_tables import doc_files, read_block, replace_block, study_table, write_block

ROOT = Path(__file__).resolve().parents[2]


def test_a_block_is_replaced_between_its_markers_and_nothing_else_changes(tmp_path):
    text = ("intro\n<!-- hydroarc:t begin (written by: x) -->\nold\n<!-- hydroarc:t end -->\noutro\n"
            "<!-- hydroarc:u begin -->\nkeep\n<!-- hydroarc:u end -->\n")
    new = replace_block(text, "t", "new 1\nnew 2")
    assert new == text.replace("old\n", "new 1\nnew 2\n")
    assert read_block(new, "u") == "keep\n" and read_block(new, "absent") is None
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text(text)
    (tmp_path / "docs" / "a.md").write_text("no markers here\n")
    assert write_block(tmp_path, "t", "x") == [tmp_path / "README.md"]
    assert (tmp_path / "docs" / "a.md").read_text() == "no markers here\n"
    with pytest.raises(ValueError, match="has the markers of block 'nope'"):
        write_block(tmp_path, "nope", "x")


def test_the_study_table_is_in_the_readme_and_the_results_page():
    files = {p.name: read_block(p.read_text(), "study-table") for p in doc_files(ROOT)}
    assert files["README.md"] is not None and files["results.md"] is not None
    assert files["README.md"] == files["results.md"]


@pytest.mark.slow
def test_the_committed_study_table_is_what_the_study_measures(study_runs, tuned_study_runs):
    """Every number of the committed table from the same runs as ``hydroarc study`` (the paper cases, the
    built-in controllers, tuned and paper gains): a change that moves a number fails here until the table
    is written again (``hydroarc study --docs``)."""
    by_set = {"tuned": {}, "paper": {}}
    for gain_set, runs in (("tuned", tuned_study_runs), ("paper", study_runs)):
        for (case, controller), r in runs.items():
            by_set[gain_set].setdefault(case, {})[controller] = r.metrics()
    expected = study_table(by_set)
    committed = read_block((ROOT / "README.md").read_text(), "study-table")
    assert committed == expected
