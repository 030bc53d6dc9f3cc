"""The known-model backstepping baseline: commands, what the known payload does, options.

Its step-2 law is checked at the sample level in tests/controllers/test_control_laws.py; its tracking-error bounds
are in tests/measured_bounds.py (checked in test_tracking.py for every controller).
"""

import numpy as np
import pytest
from measured_bounds import MEASURED  # tests/ is on sys.path (pytest rootdir)

from hydroarc_mj.control.controller import nominal_model
from hydroarc_mj.control.registry import make_controller, option_names
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.result import ERROR_KEY

CASES = ("no_load", "load", "noise")


@pytest.fixture(scope="module")
def runs(study_runs):
    return {c: study_runs[c, "backstepping"] for c in CASES}


@pytest.mark.parametrize("case", CASES)
def test_commands_finite_and_in_range(runs, case):
    u = runs[case].u
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= 10.0
    # without noise the valve stays well inside its range (measured peaks 5.3 V, 5.0 V)
    if case != "noise":
        assert np.max(np.abs(u)) < 7.0


def test_nothing_is_adapted(runs):
    assert runs["no_load"].theta_names == () and runs["no_load"].theta_hat.shape[1] == 0


def test_told_the_payload_it_tracks_the_loaded_arm_as_the_unloaded_one():
    """The payload is what the nominal model lacks in case 2: given the true 30 kg (theta option) the
    loaded errors are the unloaded ones (measured 0.028, 0.048, 0.071 mrad against 0.027, 0.047, 0.070),
    instead of 0.61, 0.97, 0.94 mrad with the nominal model."""
    m = run_case("load", "backstepping", gains="paper", controller_options={"theta": (30.0, 0.0, 0.0, 0.0)}).metrics()
    late = np.array(m[ERROR_KEY])
    no_load = np.array(MEASURED["no_load", "backstepping"][0])
    assert np.all(late < 1.1 * no_load), late
    assert np.all(late < 0.1 * np.array(MEASURED["load", "backstepping"][0])), late


def test_model_acceleration_form_chatters_at_these_gains():
    """acceleration="model" closes the algebraic loop dP_Ld/dqd M^-1 dx/dq P_L (rate k1 + K2/M, about
    1000 1/s on the stick) through the 1 kHz hold: measured case-1 total variation of the boom and stick
    valves 4700 and 5500 V/s and a stick error 8x the reference form's (module docstring)."""
    r = run_case("no_load", "backstepping", gains="paper", duration=2.0, controller_options={"acceleration": "model"})
    tv = np.sum(np.abs(np.diff(r.u, axis=0)), axis=0) / r.t[-1]
    assert np.all(tv[1:] > 1000.0), tv


def test_options():
    assert option_names("backstepping") == ("k1", "K2", "K3", "theta", "acceleration", "valve_k4", "valve_k5",
                                            "valve_filter", "valve_bandwidth_error", "valve_eps")
    nominal = nominal_model()
    with pytest.raises(ValueError, match=r"K2 must have shape \(3,\)"):
        make_controller("backstepping", nominal, 1e-3, K2=(1.0, 2.0))
    with pytest.raises(ValueError, match="k1 must be > 0"):
        make_controller("backstepping", nominal, 1e-3, k1=0.0)
    with pytest.raises(ValueError, match="payload theta"):
        make_controller("backstepping", nominal, 1e-3, theta=(-1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="acceleration must be one of"):
        make_controller("backstepping", nominal, 1e-3, acceleration="measured")
