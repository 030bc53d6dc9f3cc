"""The real-valve comparison (hydroarc valves): its scenarios put the spool in the plant and nothing else, a
run with an 80 Hz valve is measurably worse than with the ideal one, and its tables name every row and
failure."""

from __future__ import annotations

import numpy as np

from hydroarc_mj.experiments import valves


def test_the_scenarios_put_the_spool_in_the_plant():
    ideal = valves.scenario("pid", "tuned", valves.valve_fields(0.0))
    real = valves.scenario("pid", "tuned", valves.valve_fields(80.0))
    assert ideal.plant_params().valve_bandwidth_hz == 0.0
    p = real.plant_params()
    assert p.valve_bandwidth_hz == 80.0 and p.valve_damping == valves.DAMPING
    assert real.controller.gain_set == ideal.controller.gain_set == "tuned"
    # the rest of the plant is the case's
    assert real.plant.params.keys() - ideal.plant.params.keys() == {"valve_bandwidth_hz", "valve_damping"}


def test_an_80_hz_valve_costs_the_pid_its_stick():
    """Measured (tuned gains, case 1): the stick's max|e| after 0.5 s 0.458 mrad with the ideal valve, 11.95 with an
    80 Hz one (26x); bound 10x."""
    ideal = valves.run_one(valves.scenario("pid", "tuned", {}))
    real = valves.run_one(valves.scenario("pid", "tuned", valves.valve_fields(80.0)))
    assert ideal["failure"] is None and real["failure"] is None
    assert real["error"][2] > 10 * ideal["error"][2], (real, ideal)


def test_the_tables_name_every_row_and_a_failure():
    ideal, valve = valves.VARIANTS[0], valves.VARIANTS[1]
    res = {("sweep", bw, "pid", v): {"error": [1e-3, 2e-3, 3e-3], "failure": None}
           for bw in valves.TABLE_BANDWIDTHS for v in (ideal, valve)}
    res["sweep", 80.0, "pid", valve] = {"error": [], "failure": "diverged at t = 1.2 s"}
    text = valves.table(res, ["pid"])
    assert "| pid | ideal-valve, tuned | 1, 2, 3 | 1, 2, 3 | 1, 2, 3 | 1, 2, 3 |" in text
    assert "| pid | ideal-valve, tuned_valve | 1, 2, 3 | 1, 2, 3 | 1, 2, 3 | failed (diverged at t = 1.2 s) |" in text
    assert "valve-aware" not in text     # no row for a variant that did not run
    assert np.isnan(valves.geometric(res["sweep", 80.0, "pid", valve]))


def test_the_valve_aware_variants_tell_the_controller_the_plants_spool():
    """The valve-aware runs put the plant's spool (or the held-out belief) in controller.nominal, the others
    nothing; every built-in controller has a valve-aware variant (a valve step)."""
    work = valves.jobs(["observer", "pid"])
    assert {k[2] for k in work if k[3].aware} == {"observer", "pid"}
    for key, sc in work.items():
        told = sc.nominal_valve()
        if not key[3].aware or (key[0] == "sweep" and key[1] == 0.0):
            assert told == {}, key
        elif key[0] == "sweep":
            assert told == valves.valve_fields(key[1]) == {k: sc.plant.params[k] for k in told}, key
    k = ("heldout", "80 Hz believed 64 Hz", "observer", valves.Variant(True, "tuned"))
    assert work[k].nominal_valve()["valve_bandwidth_hz"] == 64.0 and work[k].plant.params["valve_bandwidth_hz"] == 80.0


def test_the_valve_aware_observer_recovers_its_ideal_valve_error_at_80_hz():
    """Case 1, tuned gains (not retuned): the ideal-valve design at 80 Hz measured (0.925, 2.63, 7.83) mrad, the
    valve-aware one (0.059, 0.0186, 0.0126), its ideal-valve error (0.0597, 0.019, 0.0133) within 2 % (15.7, 141 and
    623x better than the ideal-valve design); bounds: within 1.5x of the ideal valve's error and 10x better than the
    ideal-valve design on every joint."""
    fields = valves.valve_fields(80.0)
    ideal = valves.run_one(valves.scenario("observer", "tuned", {}))
    unaware = valves.run_one(valves.scenario("observer", "tuned", fields))
    aware = valves.run_one(valves.scenario("observer", "tuned", fields, told=fields))
    e0, e1, e2 = (np.array(r["error"]) for r in (ideal, unaware, aware))
    assert np.all(e2 < 1.5 * e0) and np.all(e2 < e1 / 10), (e0, e1, e2)


def test_told_of_the_excavators_10_hz_valves_the_backstepping_beats_its_ideal_valve_design():
    """The excavator's case 1 with its own valves (10 Hz, damping 1), the backstepping's tuned gains and the valve
    step's defaults: measured max|e| after 0.5 s 0.285, 0.530, 0.473, 16.0 mrad told of the valves against 0.442,
    0.795, 0.659, 26.9 not told (with a direct bucket link and the robust term in the spool target, its earlier form:
    19.9, 9.89, 11.1, 129, every valve chattering). Bound: told below 0.8x not told on every joint (measured
    0.60-0.72x)."""
    fields = valves.valve_fields(10.0, 1.0)
    untold = valves.run_one(valves.scenario("backstepping", "tuned", fields, machine="excavator"))
    told = valves.run_one(valves.scenario("backstepping", "tuned", fields, machine="excavator", told=fields))
    e_untold, e_told = np.array(untold["error"]), np.array(told["error"])
    assert e_told.shape == (4,) and np.all(e_told < 0.8 * e_untold), (e_told, e_untold)


def test_the_command_names_a_missing_docs_block_before_running(tmp_path, capsys):
    from hydroarc_mj import cli

    (tmp_path / "docs").mkdir()
    code = cli.main(["valves", "--out", str(tmp_path / "out"), "--serial", "--docs", str(tmp_path)])
    assert code == 2 and "valve-table" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_real_valve_example_holds_with_noise():
    """scenarios/examples/observer-real-valve.toml (case 3, an 80 Hz valve, the observer told of it, hand-set
    gains): measured 0.192, 0.340, 0.264 mrad; the same gains not told of the valve 0.204, 0.857, 3.61 mrad. Bounds:
    1.5x the measured error per joint, and the stick 5x better than not told."""
    from pathlib import Path

    from hydroarc_mj.run.scenario import load_scenario

    sc = load_scenario(Path(__file__).parents[2] / "scenarios" / "examples" / "observer-real-valve.toml")
    told = np.array(valves.run_one(sc)["error"])
    untold = np.array(valves.run_one(sc.override({"controller.nominal": {}}))["error"])
    assert np.all(told < 1.5 * np.array([0.192e-3, 0.340e-3, 0.264e-3])), told
    assert told[2] < untold[2] / 5, (told, untold)


def test_told_of_deadband_and_delay_the_pid_recovers_its_80_hz_error():
    """Case 1, the PID's tuned_valve gains, valve-aware, 80 Hz with a 0.05 V deadband and a 2 ms delay: told of the
    spool only, measured (3.09, 6.61, 21.4) mrad; told of the deadband and delay too (2.837, 2.845, 0.567), against
    (2.834, 2.826, 0.613) with neither in the plant; bounds: within 2 % of that on every joint (measured -7.4 to
    +0.7 %), and the spool-only belief 1.05x worse on every joint and 10x on the stick (measured 1.09x, 2.3x, 38x).
    (The backstepping's tuned_valve set does not recover so: docs/valves.md.)"""
    spool = valves.valve_fields(80.0)
    both = {**spool, "valve_deadband": 0.05, "valve_delay": 2e-3}
    plain = valves.run_one(valves.scenario("pid", "tuned_valve", spool, told=spool))
    partly = valves.run_one(valves.scenario("pid", "tuned_valve", both, told=spool))
    fully = valves.run_one(valves.scenario("pid", "tuned_valve", both, told=both))
    e0, e1, e2 = (np.array(r["error"]) for r in (plain, partly, fully))
    assert np.all(e2 < 1.02 * e0) and np.all(e1 > 1.05 * e2) and e1[2] > 10 * e2[2], (e0, e1, e2)


def test_the_readme_table_has_a_row_per_case_and_controller():
    """Each of the study's cases, the ideal valve, 80 Hz with the ideal-valve design and 80 Hz with the controller's
    realistic variant (case 1's runs are the sweep's); a run that is missing is n/a, never a wrong number."""
    v0, real = valves.VARIANTS[0], valves.realistic("pid")
    assert real == valves.Variant(True, "tuned_valve")
    res = {valves.readme_key(case, bw, "pid", v): {"error": [k * 1e-3, 2e-3, 3e-3], "failure": None}
           for k, case in enumerate(valves.README_CASES, 1) for bw, v in ((0.0, v0), (80.0, v0), (80.0, real))}
    del res[valves.readme_key("noise", 80.0, "pid", real)]
    lines = valves.readme_table(res, ["pid"]).splitlines()
    assert lines[2] == "| 1 no load | pid | 1, 2, 3 | 1, 2, 3 | 1, 2, 3 | valve-aware, tuned_valve |"
    assert lines[3] == "| 2 load 30 kg | pid | 2, 2, 3 | 2, 2, 3 | 2, 2, 3 | valve-aware, tuned_valve |"
    assert lines[4] == "| 3 sensor noise | pid | 3, 2, 3 | 3, 2, 3 | n/a | valve-aware, tuned_valve |"
    assert valves.readme_key("no_load", 80.0, "pid", v0) == ("sweep", 80.0, "pid", v0)
    assert set(valves.jobs(["pid"])) >= {valves.readme_key(c, 80.0, "pid", real) for c in valves.README_CASES}


def test_the_targets_table_computes_its_ratios_by_hand():
    """Geometric means of equal joints are the joint's error: ideal tuned 0.1, ideal tuned_valve 0.2, at 80 Hz 4.0
    (ideal-valve, tuned), 1.0 (ideal-valve, tuned_valve), 0.05 (valve-aware, tuned), 0.4 (valve-aware, tuned_valve)
    mrad; the realistic variant is valve-aware, tuned_valve: 0.4 / 0.2 = 2, 0.4 / 0.1 = 4, 4.0 / 0.4 = 10, 0.2 /
    0.1 = 2, 1.0 / 4.0 = 0.25, 0.4 / 0.05 = 8. A run that is missing reads n/a, and so does each ratio of it."""
    errors = {(0.0, 0): 0.1, (0.0, 1): 0.2, (0.0, 3): 0.2, (80.0, 0): 4.0, (80.0, 1): 1.0, (80.0, 2): 0.05,
              (80.0, 3): 0.4}
    res = {("sweep", bw, "observer", valves.VARIANTS[k]): {"error": [1e-3 * e] * 3, "failure": None}
           for (bw, k), e in errors.items()}
    res |= {("sweep", bw, "pid", valves.VARIANTS[k]): {"error": [1e-3 * e] * 3, "failure": None}
            for (bw, k), e in errors.items() if (bw, k) != (80.0, 2)}
    lines = valves.targets_table(res, ["observer", "pid"]).splitlines()
    assert len(lines) == 4 and lines[0].count("|") == lines[2].count("|") == 15
    assert lines[2] == ("| observer | valve-aware, tuned_valve | 0.1 | 0.2 | 4 | 1 | 0.05 | 0.4 | 2 | 4 | 10 | 2 "
                        "| 0.25 | 8 |")
    assert lines[3] == ("| pid | valve-aware, tuned_valve | 0.1 | 0.2 | 4 | 1 | n/a | 0.4 | 2 | 4 | 10 | 2 | 0.25 "
                        "| n/a |")
