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
    res = {("sweep", bw, "pid", g): {"error": [1e-3, 2e-3, 3e-3], "failure": None}
           for bw in valves.TABLE_BANDWIDTHS for g in valves.GAIN_SETS}
    res["sweep", 80.0, "pid", "tuned_valve"] = {"error": [], "failure": "diverged at t = 1.2 s"}
    text = valves.table(res, ["pid"])
    assert "| ideal | 1, 2, 3 | 1, 2, 3 |" in text and "| 80 Hz | 1, 2, 3 | failed (diverged at t = 1.2 s) |" in text
    assert np.isnan(valves.geometric(res["sweep", 80.0, "pid", "tuned_valve"]))


def test_the_command_names_a_missing_docs_block_before_running(tmp_path, capsys):
    from hydroarc_mj import cli

    (tmp_path / "docs").mkdir()
    code = cli.main(["valves", "--out", str(tmp_path / "out"), "--serial", "--docs", str(tmp_path)])
    assert code == 2 and "valve-table" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
