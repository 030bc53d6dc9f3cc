"""Scenarios on another machine: ``[plant] machine``, its cases, and the errors that name the key path."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from hydroarc_mj import cli
from hydroarc_mj.arm.assets import MJCF_DIR, SCENARIO_DIR
from hydroarc_mj.run.build import run_scenario
from hydroarc_mj.run.cases import case_machines, get_case, machine_cases
from hydroarc_mj.run.scenario import ScenarioError, load_scenario, scenario_from_dict


def test_the_excavator_has_its_cases():
    assert case_machines() == ("arm", "excavator")
    assert machine_cases("excavator") == ("no_load", "load", "noise")
    load = get_case("load", "excavator")
    assert load.plant.machine == "excavator" and load.plant.payload == 1500.0
    assert load.machine().joints == ("swing", "boom", "arm", "bucket")
    with pytest.raises(ValueError, match=r"machine 'crane' has no cases"):
        machine_cases("crane")


def test_a_scenario_names_its_machine_by_a_path_relative_to_the_file(tmp_path):
    (tmp_path / "machines").mkdir()
    for suffix in (".xml", ".toml"):
        shutil.copy(MJCF_DIR / f"excavator{suffix}", tmp_path / "machines" / f"digger{suffix}")
    text = (SCENARIO_DIR / "excavator" / "no_load.toml").read_text().replace('machine = "excavator"',
                                                                           'machine = "machines/digger.xml"')
    (tmp_path / "dig.toml").write_text(text)
    # the same gains on both (a machine named by its path has the paper set only)
    same = {"controller.name": "pid", "controller.gain_set": "paper", "duration": 0.2}
    s = load_scenario(tmp_path / "dig.toml").override(same)
    assert s.machine().xml == (tmp_path / "machines" / "digger.xml").resolve()
    mine, shipped = run_scenario(s), run_scenario(get_case("no_load", "excavator").override(same))
    np.testing.assert_array_equal(mine.q, shipped.q)
    assert mine.machine == str((tmp_path / "machines" / "digger.xml").resolve()) and shipped.machine == "excavator"


@pytest.mark.parametrize("changes, where, message", [
    ({"plant": {"machine": "digger"}}, "plant.machine", "is neither a shipped machine ['arm', 'excavator']"),
    ({"plant": {"machine": "excavator"}}, "motion.q_start",
     "must have 4 angles [rad], one per joint of machine excavator (swing, boom, arm, bucket); got 3"),
    ({"plant": {"machine": "excavator"}, "motion": {"q_start": [0, 0.3, -1.87, 0.8], "q_goal": [0, 0.3, -1.87, 3.0]}},
     "motion.q_goal", "bucket 3 rad is outside its joint range [-0.109, 2.113] rad"),
    ({"plant": {"machine": "excavator", "params": {"kq1": [1e-7, 1e-7]}},
      "motion": {"q_start": [0, 0.3, -1.87, 0.8], "q_goal": [0.4, 0, -2.25, 0]}},
     "plant.params.kq1", "must have 4 values (swing, boom, arm, bucket); got shape (2,)"),
])
def test_a_bad_machine_scenario_names_the_key_path(changes, where, message):
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(changes)
    assert exc.value.text().startswith(where + ":"), exc.value.text()
    assert message in exc.value.text(), exc.value.text()


def test_the_run_command_takes_a_machine(tmp_path, capsys):
    rc = cli.main(["run", "load", "--machine", "excavator", "--controller", "pid", "--duration", "0.2",
                   "--out", str(tmp_path)])
    assert rc == 0
    assert (tmp_path / "load-pid.npz").is_file()
    assert '"machine": "excavator"' in capsys.readouterr().out
    assert cli.main(["run", "load", "--machine", "digger", "--controller", "pid", "--out", str(tmp_path / "x")]) == 2
    assert "hydroarc run: --machine: machine 'digger' is neither" in capsys.readouterr().err


def test_a_users_machine_does_not_take_a_shipped_machines_tuned_gains(tmp_path):
    """Gain sets belong to a shipped machine: a user's MJCF whose file is also called excavator.xml gets the
    paper gains (sized for it), the shipped excavator its tuned ones."""
    for suffix in (".xml", ".toml"):
        shutil.copy(MJCF_DIR / f"excavator{suffix}", tmp_path / f"excavator{suffix}")
    shipped = get_case("load", "excavator").override({"controller.name": "observer", "duration": 0.05})
    mine = shipped.override({"plant.machine": str(tmp_path / "excavator.xml")})
    assert run_scenario(shipped).gain_set == "tuned"
    assert run_scenario(mine).gain_set == "paper"
