"""The numbers in the documentation are the numbers the committed code measures: the study table in
README.md and docs/results.md is what ``hydroarc study --docs`` writes from the study's runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from hydroarc_mj.reports.docs_tables import (
    compare_table,
    doc_files,
    read_block,
    replace_block,
    study_table,
    write_block,
)
from hydroarc_mj.run.result import ERROR_KEY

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


def test_the_comparison_matrix_gives_ratios_to_the_tuned_baseline_and_marks_who_does_not_beat_it():
    def row(scenario, controller, gain_set, errors, **more):
        return dict(scenario=scenario, split="training", controller=controller, gain_set=gain_set,
                    metrics={ERROR_KEY: errors, "diverged": None, **more})

    rows = [row("a", "base", "tuned", [1e-3, 1e-3, 1e-3]), row("a", "arc", "tuned", [2e-3, 2e-3, 2e-3]),
            row("a", "arc", "paper", [5e-4, 5e-4, 5e-4]), row("b", "base", "tuned", [1e-3, 4e-3, 2e-3]),
            row("b", "arc", "tuned", [1e-4, 4e-4, 2e-4]), row("b", "arc", "paper", [1e-3, 1e-3, 1e-3], diverged="x")]
    table = compare_table(rows, "base").splitlines()
    assert table[0] == "| controller | gains | `a` (training) | `b` (training) |"
    assert table[2] == "| base | tuned | 1 | 2 |"          # geometric means [mrad]: 1 and (1 * 4 * 2)^(1/3)
    assert table[4] == "| arc | tuned | **2 (2x)** | 0.2 (0.1x) |"   # bold: a tuned controller not beating it
    assert table[5] == "| arc | paper | 0.5 (0.5x) | n/a |"    # a diverged run has no error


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
