"""The PID baseline: closed-loop error bounds, command range, anti-windup, option checks."""

import numpy as np
import pytest

from hydroarc_controllers.pid import PID, PIDState, pid_step
from hydroarc_mj.control.controller import nominal_model
from hydroarc_mj.control.registry import make_controller

CASES = ("no_load", "load", "noise")
# tracking-error bounds: tests/measured_bounds.py (checked in test_tracking.py for every controller)


@pytest.fixture(scope="module")
def runs(study_runs):
    return {c: study_runs[c, "pid"] for c in CASES}


@pytest.mark.parametrize("case", CASES)
def test_commands_finite_and_below_saturation(runs, case):
    u = runs[case].u
    # measured peaks 5.3, 5.0, 5.3 V: the tuned loop never needs the valve limit
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) < 7.0


def test_no_adaptation(runs):
    assert runs["no_load"].theta_names == ()
    assert runs["no_load"].theta_hat.shape[1] == 0


def test_settles_at_the_end(runs):
    """The integral removes the payload's offset: at the end of the final rest the loaded arm is
    within 2e-3 rad of the goal (measured 2e-4, 5e-4, 6e-4 rad)."""
    e_end = np.abs(runs["load"].e[-1])
    assert np.all(e_end < 2e-3)


def test_anti_windup_freezes_integral_at_saturation():
    nominal = nominal_model()
    ctrl = PID(nominal, 1e-3)
    q = np.array([0.0, 0.0, -1.57])
    ref = np.zeros((4, 3))
    ref[0] = q + np.array([0.5, 0.5, -0.5])   # a large error: the valve saturates
    P1 = np.full(3, 3e6)
    P2 = np.full(3, 3e6)
    args = (nominal.dynamics.chain, ctrl.fit, ctrl.hyd, ctrl.gains)
    state = PIDState(np.zeros(3))
    u = pid_step(*args, state, q, np.zeros(3), P1, P2, ref)
    assert np.all(np.abs(u) == 10.0)
    np.testing.assert_array_equal(state.integ, 0.0)
    # a small error leaves the valve unsaturated and the integral runs
    ref[0] = q + 1e-4
    u = pid_step(*args, state, q, np.zeros(3), P1, P2, ref)
    assert np.all(np.abs(u) < 10.0)
    np.testing.assert_allclose(state.integ, 1e-7)


def test_bad_options_raise():
    nominal = nominal_model()
    with pytest.raises(ValueError, match="kp"):
        make_controller("pid", nominal, 1e-3, kp=[1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="ki"):
        make_controller("pid", nominal, 1e-3, ki=[1.0, 1.0])
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['pressure_hpf'\]; its options are \['kp'"):
        make_controller("pid", nominal, 1e-3, pressure_hpf=-1.0)
