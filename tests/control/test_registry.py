"""The registry and the contract: controllers by name, their options and gain sets, the nominal model."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller, nominal_model


def test_builtins_are_entry_points_of_hydroarc():
    assert registry.builtin_names() == ["backstepping", "independent", "observer", "overparam", "pid"]
    for name in registry.builtin_names():
        assert registry.factory(name).__module__ == f"hydroarc_controllers.{name}"
        assert registry.label(name) != name   # each declares a display label


def test_unknown_controller_names_the_registered_ones():
    with pytest.raises(ValueError, match=r"unknown controller 'nope'; registered controllers: \['backstepping'"):
        registry.factory("nope")


def test_gain_sets_resolve_to_tuned_where_a_controller_has_it_and_name_what_it_has():
    assert registry.GAIN_SETS == ("paper", "tuned", "tuned_valve")
    name, options = registry.resolve_gain_set("observer", None)
    assert name == "tuned" and options == registry.gain_sets("observer")["tuned"] and options
    assert registry.resolve_gain_set("observer", "paper") == ("paper", {})
    with pytest.raises(ValueError, match=r"controller 'observer' has no gain set 'fast'; it has \['paper', 'tuned', "
                                         r"'tuned_valve'\]"):
        registry.resolve_gain_set("observer", "fast")


class Zero(Controller):
    name, label, theta_names = "zero_test", "zero", ()

    def __init__(self, nominal, dt, level: float = 0.0):
        self.level = level

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        return np.full(3, self.level)


def test_a_runtime_controller_is_built_by_name_and_an_unknown_option_is_named():
    registry.register("zero_test", Zero)
    nominal = nominal_model()
    ctrl = registry.make_controller("zero_test", nominal, 1e-3, level=0.5)
    assert isinstance(ctrl, Zero) and ctrl.level == 0.5 and "zero_test" in registry.names()
    with pytest.raises(ValueError, match=r"controller 'zero_test': unknown option\(s\) \['gain'\]; its options are "
                                         r"\['level'\]"):
        registry.make_controller("zero_test", nominal, 1e-3, gain=1.0)
    registry.register("not_a_controller", lambda nominal, dt: object())
    with pytest.raises(ValueError, match="returned a object, not a Controller"):
        registry.make_controller("not_a_controller", nominal, 1e-3)


def test_the_nominal_model_leaves_the_plant_effects_out(params):
    """The controllers are never told the optional plant effects; the rest of the arm they are."""
    plant = params.replace(leakage_internal=(1e-12, 1e-12, 1e-12), beta_e=2.0e8)
    believed = nominal_model(plant).params
    assert np.all(np.asarray(believed.leakage_internal) == 0.0) and believed.beta_e == 2.0e8
    assert np.array_equal(nominal_model(plant).hydraulics.A1, np.asarray(plant.A1, float))
