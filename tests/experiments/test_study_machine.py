"""The study on another shipped machine: its cases, its joints in the summary, no paper findings."""

from __future__ import annotations

import pytest


def test_the_study_runs_on_the_excavator(tmp_path):
    from hydroarc_mj.experiments.study import run_study

    report = run_study(tmp_path, cases=["load"], controllers=["pid"], duration=0.3, jobs=1, record=False,
                       progress=False, gain_sets=["paper"], machine="excavator")
    m = report.metrics["load"]["pid"]
    assert m["joints"] == ["swing", "boom", "arm", "bucket"] and m["machine"] == "excavator"
    assert report.findings == [] and report.info["machine"] == "excavator"
    assert "swing" in (tmp_path / "summary.csv").read_text() and "bucket" in (tmp_path / "summary.csv").read_text()
    with pytest.raises(ValueError, match=r"unknown case 'nope'"):
        run_study(tmp_path / "y", cases=["nope"], controllers=["pid"], machine="excavator")
