"""The paper's findings on hand-made metrics: each criterion both reproduced and not."""

from __future__ import annotations

import copy
import math

import pytest

from hydroarc_mj.reports import findings as F


def metrics_entry(err, tv=(1.0, 1.0, 1.0), m_L=None, diverged=None):
    m = {"max_abs_e_after_0.5s": list(err), "u_total_variation_per_s": list(tv), "diverged": diverged}
    if m_L is not None:
        m["theta_final"] = {"m_L": m_L}
    return m


def paper_like():
    """Numbers shaped like the paper's results: every finding reproduced."""
    return {
        "no_load": {"independent": metrics_entry([10e-3, 8e-3, 6e-3]),
                    "observer": metrics_entry([1.0e-3, 0.9e-3, 0.8e-3], m_L=1.0),
                    "overparam": metrics_entry([0.8e-3, 0.7e-3, 0.7e-3], m_L=3.0),
                    "pid": metrics_entry([20e-3, 20e-3, 20e-3])},
        "load": {"independent": metrics_entry([15e-3, 12e-3, 9e-3]),
                 "observer": metrics_entry([1.5e-3, 1.2e-3, 1.0e-3], m_L=29.0),
                 "overparam": metrics_entry([1.0e-3, 1.0e-3, 0.9e-3], m_L=12.0)},
        "noise": {"observer": metrics_entry([2.0e-3, 1.5e-3, 1.2e-3], tv=(900.0, 500.0, 400.0)),
                  "overparam": metrics_entry([1.0e-3, 0.9e-3, 0.8e-3], tv=(300.0, 200.0, 200.0))},
    }


def by_id(found):
    return {f["id"]: f for f in found}


def test_all_reproduced_on_paper_like_numbers():
    found = F.paper_findings(paper_like())
    assert len(found) == 10
    assert all(f["reproduced"] for f in found), [f["id"] for f in found if not f["reproduced"]]
    for f in found:
        assert f["claim"] and f["measured"] and f["runs"]


def test_coordinated_vs_independent_factor():
    m = paper_like()
    f = F.coordinated_vs_independent(m, "observer")
    assert f["measured"]["factor_independent_over_observer"] == pytest.approx(
        {"swing": 10.0, "boom": 8e-3 / 0.9e-3, "stick": 7.5})
    # 5x on two joints but only 4x on the stick: not an order of magnitude on every joint
    m["no_load"]["observer"]["max_abs_e_after_0.5s"][2] = 1.5e-3
    assert not F.coordinated_vs_independent(m, "observer")["reproduced"]
    # exactly the threshold counts
    m["no_load"]["observer"]["max_abs_e_after_0.5s"] = [2e-3, 1.6e-3, 1.2e-3]
    assert F.coordinated_vs_independent(m, "observer")["reproduced"]


def test_better_tracking_uses_geometric_mean():
    m = paper_like()
    # overparam worse on swing (1.2x) but better on boom and stick (0.5x): geometric mean 0.67 < 1
    m["no_load"]["overparam"]["max_abs_e_after_0.5s"] = [1.2e-3, 0.45e-3, 0.4e-3]
    f = F.better_tracking(m, "no_load", "overparam", "observer", "claim")
    assert f["measured"]["geometric_mean_ratio"] == pytest.approx((1.2 * 0.5 * 0.5) ** (1 / 3))
    assert f["reproduced"]
    m["no_load"]["overparam"]["max_abs_e_after_0.5s"] = [1.1e-3, 0.9e-3, 0.8e-3]
    assert not F.better_tracking(m, "no_load", "overparam", "observer", "claim")["reproduced"]


def test_load_robustness():
    m = paper_like()
    assert by_id(F.paper_findings(m))["load:observer_performance_robustness"]["reproduced"]
    m["load"]["observer"]["max_abs_e_after_0.5s"][1] = 2.1 * 0.9e-3   # boom error grew past 2x
    f = by_id(F.paper_findings(m))["load:observer_performance_robustness"]
    assert not f["reproduced"]
    assert f["measured"]["ratio_load_over_no_load"]["boom"] == pytest.approx(2.1)


def test_payload_estimates_both_ways():
    m = paper_like()
    got = by_id(F.paper_findings(m))
    assert got["load:observer_payload_estimate_converges"]["reproduced"]
    assert got["load:overparam_payload_estimate_does_not_converge"]["reproduced"]
    assert got["load:observer_payload_estimate_converges"]["measured"]["relative_error"] == pytest.approx(1 / 30)
    # the opposite outcome: observer 10.1% off, overparam right on
    m["load"]["observer"]["theta_final"]["m_L"] = 30 * 1.101
    m["load"]["overparam"]["theta_final"]["m_L"] = 30.5
    got = by_id(F.paper_findings(m))
    assert not got["load:observer_payload_estimate_converges"]["reproduced"]
    assert not got["load:overparam_payload_estimate_does_not_converge"]["reproduced"]
    # explicit estimates override the metrics
    got = by_id(F.paper_findings(m, payload_estimates={"observer": 30.2, "overparam": 5.0}))
    assert got["load:observer_payload_estimate_converges"]["reproduced"]
    assert got["load:overparam_payload_estimate_does_not_converge"]["reproduced"]


def test_missing_estimate_is_not_reproduced_either_way():
    m = paper_like()
    del m["load"]["overparam"]["theta_final"]
    f = by_id(F.paper_findings(m))["load:overparam_payload_estimate_does_not_converge"]
    assert math.isnan(f["measured"]["final_estimate_kg"])
    assert not f["reproduced"]


def test_noise_findings():
    m = paper_like()
    got = by_id(F.paper_findings(m))
    assert got["noise:observer_valve_noisier_than_overparam"]["measured"]["swing_ratio"] == pytest.approx(3.0)
    assert got["noise:overparam_tracks_better_than_observer"]["reproduced"]
    m["noise"]["observer"]["u_total_variation_per_s"][0] = 250.0   # observer's swing input now the quieter
    m["noise"]["observer"]["max_abs_e_after_0.5s"] = [0.5e-3, 0.5e-3, 0.5e-3]
    got = by_id(F.paper_findings(m))
    assert not got["noise:observer_valve_noisier_than_overparam"]["reproduced"]
    assert not got["noise:overparam_tracks_better_than_observer"]["reproduced"]


def test_only_findings_of_selected_runs():
    m = paper_like()
    only_no_load = {"no_load": {k: m["no_load"][k] for k in ("independent", "observer")}}
    assert [f["id"] for f in F.paper_findings(only_no_load)] == ["no_load:observer_vs_independent"]
    assert F.paper_findings({"noise": {"pid": m["no_load"]["pid"]}}) == []
    # load robustness needs the no-load run of the same controller
    load_only = {"load": copy.deepcopy(m["load"])}
    ids = [f["id"] for f in F.paper_findings(load_only)]
    assert "load:observer_performance_robustness" not in ids
    assert "load:observer_payload_estimate_converges" in ids


def test_diverged_or_short_runs_are_not_reproduced():
    m = paper_like()
    m["no_load"]["overparam"]["diverged"] = "simulation diverged at t = 1.2 s"
    got = by_id(F.paper_findings(m))
    f = got["no_load:overparam_vs_independent"]
    assert not f["reproduced"]
    assert "no_load-overparam" in f["measured"]["diverged"]
    assert not got["no_load:overparam_tracks_better_than_observer"]["reproduced"]
    assert got["no_load:observer_vs_independent"]["reproduced"]
    # a run shorter than 0.5 s has no error after 0.5 s (NaN): nothing can be claimed
    nan = float("nan")
    short = {"no_load": {"independent": metrics_entry([nan] * 3), "observer": metrics_entry([nan] * 3)}}
    assert not F.paper_findings(short)[0]["reproduced"]
