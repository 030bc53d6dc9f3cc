"""ArmParams: the parameter file's numbers and the validation of every field."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hydroarc_mj import ArmParams, default_params
from hydroarc_mj.arm.params import PARAM_FILE


def test_file_holds_the_paper_values(params):
    """Bu & Yao, Section 4 (docs/reference-arm.md section 3)."""
    np.testing.assert_array_equal(params.A1, [2.0268e-3] * 3)
    np.testing.assert_array_equal(params.A2, [1.0688e-3] * 3)
    np.testing.assert_array_equal(params.Vh1, [4.9953e-4, 5.2125e-4, 4.8505e-4])
    np.testing.assert_array_equal(params.Vh2, [9.0676e-4, 8.7237e-4, 9.2667e-4])
    np.testing.assert_array_equal(params.kq1, [3.5904e-8] * 3)
    np.testing.assert_array_equal(params.kq2, [3.7206e-8] * 3)
    assert (params.Ps, params.Pr, params.beta_e, params.u_max) == (6.9e6, 0.0, 2.7148e8, 10.0)
    np.testing.assert_array_equal(params.coulomb_friction, [50.0] * 3)  # chosen here, [N]
    assert params.viscous_friction is None  # "as in the MJCF" (tendon damping)


def test_params_are_immutable(params):
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.Ps = 1.0
    with pytest.raises(ValueError):
        params.A1[0] = 1.0


def test_round_trip_through_dict(params):
    again = ArmParams(**params.as_dict())
    for k, v in params.as_dict().items():
        assert getattr(again, k) is None if v is None else np.array_equal(getattr(again, k), v)


@pytest.mark.parametrize("field", ["A1", "A2", "Vh1", "Vh2", "kq1", "kq2"])
@pytest.mark.parametrize("bad", [0.0, -1e-3])
def test_non_positive_per_cylinder_field(params, field, bad):
    value = np.array(getattr(params, field))
    value[1] = bad
    with pytest.raises(ValueError, match=rf"ArmParams\.{field} must be > 0 for every cylinder"):
        params.replace(**{field: value})


@pytest.mark.parametrize("field", ["beta_e", "u_max", "dP_laminar", "stroke_margin"])
def test_non_positive_scalar(params, field):
    with pytest.raises(ValueError, match=rf"ArmParams\.{field} must be > 0"):
        params.replace(**{field: 0.0})


def test_supply_must_exceed_tank(params):
    with pytest.raises(ValueError, match=r"ArmParams\.Ps must be > Pr"):
        params.replace(Ps=1e5, Pr=1e5)
    with pytest.raises(ValueError, match=r"ArmParams\.Ps must be > Pr"):
        params.replace(Ps=-1.0)


def test_vapour_pressure_below_tank(params):
    with pytest.raises(ValueError, match=r"ArmParams\.P_vapour must be < Pr"):
        params.replace(P_vapour=0.0)


@pytest.mark.parametrize("value, match", [([1e-3, 1e-3], "must have 3 values"), ([1e-3, np.nan, 1e-3], "finite"),
                                          ("big", r"ArmParams\.A1 must be 3 numbers")])
def test_malformed_per_cylinder_field(params, value, match):
    with pytest.raises(ValueError, match=match):
        params.replace(A1=value)


@pytest.mark.parametrize("field", ["Ps", "beta_e"])
def test_non_finite_scalar(params, field):
    with pytest.raises(ValueError, match=rf"ArmParams\.{field} must be finite"):
        params.replace(**{field: float("inf")})
    with pytest.raises(ValueError, match=rf"ArmParams\.{field} must be a number"):
        params.replace(**{field: "x"})


def test_friction_overrides(params):
    p = params.replace(coulomb_friction=0.0, viscous_friction=(1.0, 2.0, 3.0))
    np.testing.assert_array_equal(p.coulomb_friction, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"ArmParams\.viscous_friction must be >= 0"):
        params.replace(viscous_friction=(1.0, -2.0, 3.0))


def test_unknown_key_in_file(tmp_path):
    text = PARAM_FILE.read_text() + "\n[extra]\nbogus = 1.0\n"
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=r"p.toml: extra: unknown table; the tables are \['cylinders', 'motors', "):
        ArmParams.from_file(f)


def test_file_overrides():
    p = ArmParams.from_file(Ps=7e6)
    assert p.Ps == 7e6 and default_params().Ps == 6.9e6


def test_unknown_override_names_the_field(params):
    with pytest.raises(ValueError, match=r"ArmParams.from_file: unknown parameter\(s\) \['bogus'\]; the fields are"):
        ArmParams.from_file(bogus=1)
    with pytest.raises(ValueError, match=r"ArmParams.replace: unknown parameter\(s\) \['beta'\]"):
        params.replace(beta=1.0)


def test_missing_key_in_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("\n".join(line for line in PARAM_FILE.read_text().splitlines() if not line.startswith("Ps ")))
    with pytest.raises(ValueError, match=r"p.toml: missing field\(s\) \['supply.Ps'\]"):
        ArmParams.from_file(f)


# ----------------------------------------------------------------------------- optional plant effects
def test_plant_effects_default_off(params):
    """The parameter file leaves every optional effect off: the paper's model."""
    assert params.valve_bandwidth_hz == 0.0 and params.valve_delay == 0.0 and params.valve_deadband == 0.0
    assert params.relief_pressure == 0.0 and params.air_fraction == 0.0
    np.testing.assert_array_equal(params.leakage_internal, 0.0)
    np.testing.assert_array_equal(params.leakage_external, 0.0)
    assert (params.valve_model, params.valve_damping) == ("second_order", 0.7)
    from hydroarc_mj.arm.hydraulics import uses_plant_effects

    assert not uses_plant_effects(params)
    on = params.replace(air_fraction=0.01, valve_bandwidth_hz=50.0)
    assert uses_plant_effects(on) and not uses_plant_effects(on.without_plant_effects())


def test_file_without_the_effect_fields_still_loads(tmp_path):
    """A hydraulics file without a [plant_effects] table loads with every effect off."""
    text = PARAM_FILE.read_text()
    f = tmp_path / "p.toml"
    f.write_text(text[:text.index("[plant_effects]")] + text[text.index("[cylinders."):])
    p = ArmParams.from_file(f)
    assert p.valve_bandwidth_hz == 0.0 and p.relief_gain == 1e-9


@pytest.mark.parametrize("field, value, match", [
    ("valve_bandwidth_hz", -1.0, r"valve_bandwidth_hz must be >= 0 Hz"),
    ("valve_bandwidth_hz", float("nan"), r"valve_bandwidth_hz must be finite"),
    ("valve_damping", 0.0, r"valve_damping must be > 0"),
    ("valve_model", "third_order", r"valve_model must be one of \['second_order', 'first_order'\]"),
    ("valve_deadband", -0.1, r"valve_deadband must be in \[0, u_max = 10.0\) V"),
    ("valve_deadband", 10.0, r"valve_deadband must be in \[0, u_max = 10.0\) V"),
    ("valve_delay", -1e-3, r"valve_delay must be >= 0 s"),
    ("leakage_internal", (1e-13, -1e-13, 0.0), r"leakage_internal must be >= 0 \[m\^3/\(s Pa\)\] for every"),
    ("leakage_external", "lots", r"leakage_external must be 3 numbers"),
    ("relief_pressure", -5.0, r"relief_pressure must be 0 \(no relief valve\) or > Pr = 0.0 Pa"),
    ("relief_gain", 0.0, r"relief_gain must be > 0 m\^3/\(s Pa\) \(inf: ideal relief valve\)"),
    ("relief_gain", float("nan"), r"relief_gain must be > 0"),
    ("air_fraction", 1.0, r"air_fraction must be in \[0, 1\)"),
    ("air_fraction", -0.01, r"air_fraction must be in \[0, 1\)"),
])
def test_bad_plant_effect_values_are_refused(params, field, value, match):
    with pytest.raises(ValueError, match=rf"ArmParams\.{match}"):
        params.replace(**{field: value})


def test_effect_combinations_that_the_state_cannot_hold(params):
    """Air needs the vapour floor above absolute zero; the activations that share the pressures' range
    (cavitation volume >= 0, spool states in volts) need the floor below them."""
    with pytest.raises(ValueError, match=r"ArmParams\.P_vapour must be > -101325.0 Pa .*entrained air"):
        params.replace(air_fraction=0.01, P_vapour=-2e5)
    with pytest.raises(ValueError, match=r"ArmParams\.P_vapour must be <= 0 Pa gauge"):
        params.replace(Pr=1e5, P_vapour=5e4)
    with pytest.raises(ValueError, match=r"ArmParams\.P_vapour must be < -3 u_max = -30.0 with spool dynamics"):
        params.replace(valve_bandwidth_hz=50.0, P_vapour=-10.0)
    assert params.replace(relief_gain=float("inf"), relief_pressure=6e6).relief_gain == float("inf")
