"""A machine's hydraulics file (mjcf/<stem>.toml beside mjcf/<stem>.xml): tables keyed by actuator name,
section defaults any actuator may override, and errors that name the file, the actuator and the field."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_mj.arm.assets import ARM_XML
from hydroarc_mj.arm.hydraulics_file import (
    FIELDS,
    HydraulicsFileError,
    cylinder_actuators,
    hydraulics_file,
    read_hydraulics,
)
from hydroarc_mj.arm.params import PARAM_FILE, ArmParams, field_names, required_field_names

ACTUATORS = ["swing_cyl", "boom_cyl", "stick_cyl"]
TEXT = PARAM_FILE.read_text()


def write(tmp_path, text: str):
    path = tmp_path / "machine.toml"
    path.write_text(text)
    return path


def test_the_paper_arms_file_is_beside_its_mjcf_and_names_its_cylinder_actuators():
    assert PARAM_FILE == ARM_XML.with_suffix(".toml") == hydraulics_file(ARM_XML) and PARAM_FILE.is_file()
    assert cylinder_actuators(ARM_XML) == ACTUATORS


def test_every_armparams_field_has_a_table_and_a_unit():
    # a motor's displacement is its A1 and A2; the actuators' kinds come from the MJCF, not the file
    assert set(FIELDS) - {"displacement"} == set(field_names()) - {"kinds"}
    assert all(f.unit or f.kind is str for f in FIELDS.values())
    assert set(required_field_names()) <= set(FIELDS)


def test_section_defaults_and_per_actuator_values(tmp_path):
    """kq1 from [valves] for every actuator but the boom's own; the boom's friction from its table."""
    text = TEXT.replace("[cylinders.boom_cyl]\n", "[cylinders.boom_cyl]\nkq1 = 4.0e-8\ncoulomb_friction = 80.0\n")
    values = read_hydraulics(write(tmp_path, text), ACTUATORS)
    assert values["kq1"] == [3.5904e-8, 4.0e-8, 3.5904e-8]
    assert values["coulomb_friction"] == [50.0, 80.0, 50.0]
    assert values["Vh1"] == [4.9953e-4, 5.2125e-4, 4.8505e-4] and values["u_max"] == 10.0
    p = ArmParams.from_file(write(tmp_path, text))
    np.testing.assert_array_equal(p.kq1, [3.5904e-8, 4.0e-8, 3.5904e-8])


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("Vh1 = 5.2125e-4", "Vh1 = -5.2125e-4"),
     r"machine.toml: cylinders.boom_cyl.Vh1: must be > 0 m\^3; got -0.00052125"),
    (lambda t: t.replace("[cylinders.stick_cyl]\n", "[cylinders.stick_cyl]\nu_max = 5.0\n"),
     r"cylinders.stick_cyl.u_max: is one value for the whole machine: set it in \[valves\]"),
    (lambda t: t.replace("[cylinders.stick_cyl]\n", "[cylinders.stick_cyl]\nbore = 0.05\n"),
     r"cylinders.stick_cyl.bore: unknown field; a cylinder may set \['A1', 'A2'"),
    (lambda t: t + "\n[cylinders.bucket_cyl]\nA1 = 1e-3\n",
     r"cylinders.bucket_cyl: no cylinder actuator of that name in the MJCF; its cylinder actuators are "
     r"\['swing_cyl', 'boom_cyl', 'stick_cyl'\]"),
    (lambda t: t[:t.index("[cylinders.stick_cyl]")],
     r"cylinders.stick_cyl: missing: every cylinder actuator of the MJCF needs its table"),
    (lambda t: t.replace("Vh2 = 9.2667e-4", ""), r"cylinders.stick_cyl.Vh2: missing \[m\^3\]"),
    (lambda t: t.replace("beta_e = 2.7148e8", "beta_e = 0.0"), r"machine.toml: fluid.beta_e: must be > 0 Pa; got 0"),
    (lambda t: t.replace("beta_e = 2.7148e8", 'beta_e = "stiff"'), r"fluid.beta_e: must be a number \[Pa\]"),
    (lambda t: t.replace("[supply]\n", "[supply]\nu_max = 3.0\n"),
     r"supply.u_max: unknown field \(it belongs in \[valves\]\); the fields of \[supply\] are \['Ps', 'Pr'\]"),
    (lambda t: t.replace("air_fraction = 0.0 ", "air_fraction = 1.0 "),
     r"plant_effects.air_fraction: must be >= 0 and < 1"),
    (lambda t: t.replace("Pr = 0.0 ", "Pr = 7.0e6 "), r"machine.toml: supply.Ps: must be > Pr \(supply above tank\)"),
    (lambda t: t + "\n[cylinders\n", r"machine.toml: not valid TOML"),
])
def test_a_bad_file_names_the_actuator_and_the_field(tmp_path, edit, match):
    path = write(tmp_path, edit(TEXT))
    with pytest.raises(HydraulicsFileError, match=match):
        ArmParams.from_file(path)


def test_a_missing_file_says_where_it_was_looked_for(tmp_path):
    with pytest.raises(HydraulicsFileError, match=r"no such file \(a machine's hydraulics file is the TOML with its "
                                                  r"MJCF's stem beside it\)"):
        ArmParams.from_file(tmp_path / "nowhere.toml")


def test_the_documented_field_table_is_the_codes():
    from pathlib import Path

    from hydroarc_mj.arm.hydraulics_file import fields_table
    from hydroarc_mj.reports.docs_tables import read_block

    doc = (Path(__file__).resolve().parents[2] / "docs" / "machines.md").read_text()
    assert read_block(doc, "hydraulics-fields") == fields_table(), (
        "docs/machines.md: paste fields_table() between the hydraulics-fields markers")
