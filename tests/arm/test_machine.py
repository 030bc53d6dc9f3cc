"""A machine: its files, what hydroarc reads from its MJCF, and the errors a user meets building one."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from hydroarc_mj.arm.assets import MJCF_DIR
from hydroarc_mj.arm.hydraulics_file import HydraulicsFileError, read_bounds
from hydroarc_mj.arm.machine import load_machine, shipped
from hydroarc_mj.arm.params import JOINT_NAMES, ArmParams
from hydroarc_mj.arm.plant import HydraulicArm


def test_the_shipped_machines():
    assert sorted(shipped()) == ["arm", "excavator"]
    arm = load_machine()
    assert arm.name == "arm" and arm.joints == JOINT_NAMES and arm.kinds == ("cylinder",) * 3
    assert arm.scene.name == "arm_scene.xml" and arm.hydraulics.name == "arm.toml"
    assert arm.home == (0.0, 0.0, -1.57)
    exc = load_machine("excavator")
    assert exc.joints == ("swing", "boom", "arm", "bucket") and exc.scene == exc.xml
    assert load_machine(exc) is exc and load_machine(str(exc.xml)) == exc


def test_an_unknown_machine_names_the_shipped_ones():
    with pytest.raises(ValueError, match=r"machine 'digger' is neither a shipped machine \['arm', 'excavator'\]"):
        load_machine("digger")


def copy_machine(tmp_path, name="excavator", edit=None, edit_toml=None):
    xml, toml = (MJCF_DIR / f"{name}.xml").read_text(), (MJCF_DIR / f"{name}.toml").read_text()
    (tmp_path / "m.xml").write_text(edit(xml) if edit else xml)
    (tmp_path / "m.toml").write_text(edit_toml(toml) if edit_toml else toml)
    return tmp_path / "m.xml"


def test_a_users_machine_from_its_path_runs_as_the_shipped_one(tmp_path):
    path = copy_machine(tmp_path)
    mine, shipped_one = HydraulicArm(machine=path, payload=500.0), HydraulicArm(machine="excavator", payload=500.0)
    u = np.array([2.0, -1.0, 3.0, 1.0])
    for arm in (mine, shipped_one):
        arm.step(u, n=400)
    np.testing.assert_array_equal(mine.q, shipped_one.q)
    assert mine.machine.label() == str(path.resolve()) and shipped_one.machine.label() == "excavator"


def test_sensors_a_machine_lacks_are_added(tmp_path):
    import re

    path = copy_machine(tmp_path, edit=lambda x: re.sub(r"<sensor>.*?</sensor>", "", x, flags=re.S))
    arm = HydraulicArm(machine=path)
    arm.step(np.array([0.0, 2.0, 0.0, 0.0]), n=800)
    ref = HydraulicArm(machine="excavator")
    ref.step(np.array([0.0, 2.0, 0.0, 0.0]), n=800)
    np.testing.assert_array_equal(arm.q, ref.q)
    np.testing.assert_array_equal(arm.x, ref.x)


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("[motors.swing_motor]", "[cylinders.swing_motor]"),
     r"cylinders.swing_motor: no cylinder actuator of that name in the MJCF; its cylinder actuators are "
     r"\['boom_cyl', 'arm_cyl', 'bucket_cyl'\]"),
    (lambda t: t.replace("displacement =", "A1 ="),
     r"motors.swing_motor.A1: unknown field; a motor may set \['displacement', 'Vh1', 'Vh2'"),
    (lambda t: t.replace("payload_max = 3000.0", "payload_max = -1.0"),
     r"bounds.payload_max: must be a finite number > 0 kg; got -1.0"),
])
def test_a_bad_machine_file_names_the_actuator_and_the_field(tmp_path, edit, match):
    path = copy_machine(tmp_path, edit_toml=edit)
    with pytest.raises(HydraulicsFileError, match=match):
        ArmParams.from_file(path.with_suffix(".toml"))
        read_bounds(path.with_suffix(".toml"))


def test_a_cylinder_whose_pins_span_two_joints_is_refused(tmp_path):
    # the arm cylinder's base pin moved from the boom onto the turret: its length depends on two joints
    def edit(x):
        x = x.replace('<site name="arm_base_pin"', '<site name="arm_base_pin_unused"')
        boom = x.index('<site name="boom_base_pin"')
        return x[:boom] + '<site name="arm_base_pin" pos="1 0 0.3"/>\n' + x[boom:]

    path = copy_machine(tmp_path, edit=edit)
    with pytest.raises(ValueError, match=r"cylinder .arm_cyl.: its pins must be on two bodies with exactly one"):
        load_machine(path)


def test_the_bounds_of_the_adaptive_laws_come_from_the_machine():
    assert read_bounds(load_machine().hydraulics) == {"payload_max": 60.0, "disturbance_max": 200.0,
                                                       "coulomb_max": 1000.0, "viscous_max": 1e4}
    assert read_bounds(load_machine("excavator").hydraulics)["payload_max"] == 3000.0


def test_a_machine_without_its_hydraulics_file_is_refused(tmp_path):
    shutil.copy(MJCF_DIR / "excavator.xml", tmp_path / "lonely.xml")
    with pytest.raises(ValueError, match=r"no hydraulics file lonely.toml beside it"):
        load_machine(tmp_path / "lonely.xml")
