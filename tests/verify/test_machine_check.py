"""hydroarc check-machine: the shipped arm passes; a machine a user got wrong is named by actuator and field."""

from __future__ import annotations

import pytest

from hydroarc_mj import cli
from hydroarc_mj.arm.assets import ARM_XML, MJCF_DIR
from hydroarc_mj.verify.machine_check import MODEL_RTOL, MachineError, check_machine

TOML = ARM_XML.with_suffix(".toml")


@pytest.fixture
def machine(tmp_path):
    """A copy of the paper arm's two files, ``edit(xml=..., toml=...)`` to break one: returns the MJCF path."""
    def make(xml=lambda t: t, toml=lambda t: t):
        (tmp_path / "arm.xml").write_text(xml(ARM_XML.read_text()))
        (tmp_path / "arm.toml").write_text(toml(TOML.read_text()))
        return tmp_path / "arm.xml"

    return make


def test_the_shipped_arm_passes_every_check():
    r = check_machine(ARM_XML)
    assert r.ok and r.problems == [] and r.model_error <= MODEL_RTOL
    assert [row.actuator for row in r.rows] == ["swing_cyl", "boom_cyl", "stick_cyl"]
    for row in r.rows:
        lo, hi = row.end_stops
        assert lo <= min(row.length_at_limits) and max(row.length_at_limits) <= hi
        assert min(row.volumes_min) > 0 and 0 < min(row.holding) and max(row.holding) < 6.9e6
        assert row.stroke[0] == pytest.approx(0.010)   # x = 0 lies stroke_margin below the shortest length


def test_a_rod_side_volume_that_runs_out_names_the_actuator_and_field(machine):
    r = check_machine(machine(toml=lambda t: t.replace("Vh2 = 8.7237e-4", "Vh2 = 2.0e-4")))
    assert len(r.problems) == 1 and r.problems[0].startswith("boom_cyl: cylinders.boom_cyl.Vh2: the rod-side volume")
    assert "must stay > 0 (Vh2 > 0.0003586 m^3)" in r.problems[0]


def test_a_cylinder_that_bottoms_out_before_its_joint_limit(machine):
    r = check_machine(machine(xml=lambda t: t.replace('range="0.4417 0.7770"', 'range="0.4600 0.7770"')))
    assert len(r.problems) == 1
    assert r.problems[0].startswith("boom_cyl: end stops: the cylinder bottoms out before the joint's lower limit "
                                    "(pin distance 0.4515 m there, end stop 0.4600 m)")


def test_a_supply_too_low_to_hold_the_machine_at_home(machine):
    r = check_machine(machine(toml=lambda t: t.replace("Ps = 6.9e6 ", "Ps = 2.0e5 ")))
    held = [p for p in r.problems if "holding pressure" in p]
    assert held and all("the supply cannot hold the machine there (supply.Ps" in p for p in held)
    # at home only the boom carries gravity (the swing none, the stick hangs with its cylinder at no load)
    assert {p.split(":")[0] for p in held} == {"boom_cyl"}


def test_a_machine_that_cannot_be_built_is_an_error(machine, tmp_path):
    with pytest.raises(MachineError, match="no keyframe <key name=\"home\">"):
        check_machine(machine(xml=lambda t: t.replace('<key name="home"', '<key name="rest"')))
    with pytest.raises(MachineError, match="no such MJCF file"):
        check_machine(tmp_path / "none.xml")
    with pytest.raises(ValueError, match=r"arm.toml: cylinders.boom_cyl.A1: must be > 0 m\^2; got -0.002"):
        check_machine(machine(toml=lambda t: t.replace("A1 = 2.0268e-3\nA2 = 1.0688e-3\nVh1 = 5.2125e-4",
                                                       "A1 = -2.0e-3\nA2 = 1.0688e-3\nVh1 = 5.2125e-4")))


def test_the_command_exits_0_on_the_shipped_arm_and_2_on_a_broken_one(machine, capsys):
    assert cli.main(["check-machine", "arm"]) == 0
    out = capsys.readouterr().out
    assert "boom_cyl (cylinder, joint boom)" in out and "ok: no problem found" in out
    assert cli.main(["check-machine", str(machine(toml=lambda t: t.replace("Vh2 = 8.7237e-4", "Vh2 = 2.0e-4")))]) == 2
    assert "1 problem(s):\n  boom_cyl: cylinders.boom_cyl.Vh2" in capsys.readouterr().out
    assert cli.main(["check-machine", str(machine(toml=lambda t: t.replace("Pr = 0.0 ", "Pr = 8.0e6 ")))]) == 2
    assert "arm.toml: supply.Ps: must be > Pr" in capsys.readouterr().err


def test_the_excavator_passes_through_its_bucket_linkage_and_a_broken_loop_exits_2(tmp_path, capsys):
    """The excavator's four-bar: the model check projects MuJoCo's tree through the loop (measured 3.6e-15), the
    bucket cylinder's row is the linkage's (its length over the joint range); a weld in place of the connect
    exits 2 naming the equality."""
    r = check_machine(MJCF_DIR / "excavator.xml")
    assert r.ok and r.model_error <= MODEL_RTOL
    bucket = r.rows[3]
    assert bucket.actuator == "bucket_cyl" and bucket.length_at_limits == pytest.approx((3.1900, 2.3099), abs=1e-4)
    text = (MJCF_DIR / "excavator.xml").read_text().replace('<connect name="bucket_linkage"', '<weld name="weld"')
    (tmp_path / "weld.xml").write_text(text)
    (tmp_path / "weld.toml").write_text((MJCF_DIR / "excavator.toml").read_text())
    assert cli.main(["check-machine", str(tmp_path / "weld.xml")]) == 2
    assert "equality 'weld' is not a connect" in capsys.readouterr().err
