"""Closed chains (hydroarc_mj/arm/loops.py): what the loader refuses, each with the equality or joint named, on
variants of the shipped excavator's MJCF (its bucket four-bar)."""

from __future__ import annotations

import shutil

import pytest

from hydroarc_mj.arm.assets import MJCF_DIR
from hydroarc_mj.arm.dynamics import ArmDynamics
from hydroarc_mj.arm.machine import load_machine

XML = (MJCF_DIR / "excavator.xml").read_text()


def variant(tmp_path, old: str, new: str, name: str = "variant"):
    """The excavator with one piece of its MJCF replaced (its hydraulics file beside it)."""
    assert old in XML, old
    path = tmp_path / f"{name}.xml"
    path.write_text(XML.replace(old, new))
    shutil.copy(MJCF_DIR / "excavator.toml", tmp_path / f"{name}.toml")
    return path


def build(path):
    machine = load_machine(path)
    return ArmDynamics(machine.build(machine.params()))


def test_a_weld_is_refused_naming_it(tmp_path):
    path = variant(tmp_path, '<connect name="bucket_linkage" site1="link_end" site2="bucket_link_pin"',
                   '<weld name="bucket_weld" site1="link_end" site2="bucket_link_pin"')
    with pytest.raises(ValueError, match="equality 'bucket_weld' is not a connect"):
        build(path)


def test_a_passive_joint_in_no_loop_is_refused_naming_it(tmp_path):
    start = XML.index("  <equality>")
    end = XML.index("</equality>") + len("</equality>")
    path = variant(tmp_path, XML[start:end], "")
    with pytest.raises(ValueError, match=r"\['rocker', 'link'\] are driven by no hydraulic actuator and close no loop"):
        build(path)


def test_a_linkage_drawn_open_is_refused(tmp_path):
    path = variant(tmp_path, '<site name="link_end" class="pin" pos="0.6002 0 -0.3059"/>',
                   '<site name="link_end" class="pin" pos="0.6502 0 -0.3059"/>')
    with pytest.raises(ValueError, match=r"equality .bucket_linkage.: its points are 0.05003 m apart in the home pose"):
        build(path)


def test_a_linkage_out_of_its_plane_is_refused(tmp_path):
    path = variant(tmp_path, '<joint name="link" type="hinge" axis="0 -1 0"/>',
                   '<joint name="link" type="hinge" axis="0.1 -1 0"/>')
    with pytest.raises(ValueError, match="hinges 'rocker' and 'link' must have parallel axes"):
        build(path)


def test_a_named_joint_that_does_not_exist_is_refused(tmp_path):
    path = variant(tmp_path, '<text name="joint:bucket_cyl" data="bucket"/>',
                   '<text name="joint:bucket_cyl" data="buckett"/>')
    with pytest.raises(ValueError, match="cylinder 'bucket_cyl'.*names joint 'buckett'"):
        load_machine(path)


def test_without_the_joint_named_the_cylinder_drives_the_rocker_and_the_bucket_is_refused(tmp_path):
    """The text is what makes the bucket a machine joint: without it the cylinder drives the rocker (the one
    joint between its pins' bodies) and the bucket, the link and no loop the loader takes remain."""
    path = variant(tmp_path, '<text name="joint:bucket_cyl" data="bucket"/>', "")
    assert load_machine(path).joints[-1] == "rocker"
    with pytest.raises(ValueError, match="equality 'bucket_linkage': one of its points must be on a body moved by "
                                         "two passive hinges"):
        build(path)
