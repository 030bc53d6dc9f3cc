"""``hydroarc bench --laws``: the laws' cost per sample, timed interleaved, written where its markers are."""

from __future__ import annotations

import pytest

from hydroarc_mj.run.build import run_case
from hydroarc_mj.verify import bench


def test_the_laws_are_timed_round_by_round_on_their_own_runs():
    runs = {c: run_case("no_load", c, duration=0.05) for c in ("pid", "independent")}
    t = bench.law_times(runs, 3)
    assert set(t) == set(runs)
    for v in t.values():
        assert 0.0 < v["best"] <= v["median"]


def test_the_laws_block_is_refused_where_no_page_has_its_markers(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text("<!-- hydroarc:scheme-bench begin -->\n<!-- hydroarc:scheme-bench end -->\n")
    with pytest.raises(ValueError, match="block 'law-bench'"):
        bench.main(["--laws", "--docs", str(tmp_path)])
    block = "<!-- hydroarc:law-bench begin -->\nold\n<!-- hydroarc:law-bench end -->\n"
    (tmp_path / "README.md").write_text(block)
    bench.write_law_docs(tmp_path, ["control laws alone", "  pid 2.00 (2.10)"])
    text = (tmp_path / "README.md").read_text()
    assert "old" not in text and "  pid 2.00 (2.10)\n```" in text and "cores" in text
