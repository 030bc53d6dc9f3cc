"""The comparison on another shipped machine: the excavator's cases and its held-out scenarios, its tuned
gains, its joints in the tables, its own documentation block."""

from __future__ import annotations

import pytest

from hydroarc_mj.experiments.compare import comparison_scenarios, docs_block, heldout_scenarios, run_compare
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import machine_cases
from hydroarc_mj.run.result import ERROR_KEY


def test_the_excavators_heldout_scenarios_are_its_own_and_none_is_a_training_case():
    held = heldout_scenarios("excavator")
    assert sorted(held) == ["disturbance", "noise-x3", "other-motion-800kg", "payload-2500kg"]
    scenarios = comparison_scenarios("excavator")
    training = [sc for split, sc in scenarios.values() if split == "training"]
    assert [n for n, (split, _) in scenarios.items() if split == "training"] == list(machine_cases("excavator"))
    for sc in held.values():
        assert sc.machine().label() == "excavator"
        assert all(sc.canonical_json() != t.canonical_json() for t in training)
    assert {sc.plant.payload for sc in held.values()} >= {800.0, 2500.0}
    assert any(any(sc.disturbance.torque or ()) for sc in held.values())
    assert set(heldout_scenarios()) & set(held) == {"disturbance", "noise-x3"}   # the arm's are others
    assert docs_block("excavator") == "excavator-compare-table" and docs_block() == "compare-table"


def test_a_short_comparison_on_the_excavator(tmp_path):
    report = run_compare(tmp_path, ["pid", "observer"], ["tuned"], None, ["load", "payload-2500kg"], 1.0,
                         machine="excavator")
    assert len(report.rows) == 4
    assert {r["resolved"] for r in report.rows} == {"tuned"}
    for r in report.rows:
        m = r["metrics"]
        assert m["machine"] == "excavator" and m["diverged"] is None
        sc = comparison_scenarios("excavator")[r["scenario"]][1]
        # the excavator's tuned gains (the arm's, sized for 3 joints, would not even build): the same numbers as a
        # run with them, not as one with its paper gains
        assert m[ERROR_KEY] == run_case(sc, r["controller"], duration=1.0, gains="tuned").metrics()[ERROR_KEY]
        assert m[ERROR_KEY] != run_case(sc, r["controller"], duration=1.0, gains="paper").metrics()[ERROR_KEY]
    md = (tmp_path / "compare.md").read_text()
    assert "comparison on excavator" in md and "max\\|e\\| swing, boom, arm, bucket" in md
    assert (tmp_path / "compare.csv").read_text().splitlines()[0].startswith(
        "scenario,split,controller,gain_set,max_e_after_0.5s_swing_rad,boom,arm,bucket,")
    with pytest.raises(ValueError, match="unknown scenario"):
        run_compare(tmp_path, ["pid"], ["tuned"], None, ["fast-motion-30kg-noise"], 0.2, machine="excavator")
