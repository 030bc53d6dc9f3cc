"""The PID baseline: closed-loop error bounds, command range, anti-windup, option checks."""

import numpy as np
import pytest

from hydroarc_controllers.pid import PID, PIDState, pid_step
from hydroarc_controllers.valve_step import valve_step_state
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
    state = PIDState(np.zeros(3), valve_step_state(ctrl.gains.valve))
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


def test_told_of_an_80_hz_spool_the_pid_keeps_its_ideal_valve_error():
    """Case 1, tuned gains (not retuned), an 80 Hz, 0.7-damped spool: measured max|e| after 0.5 s (2.13, 5.31, 0.458)
    mrad with the ideal valve, (2.29, 14.6, 44.8) not told of the spool, (2.11, 5.25, 0.431) told of it (the valve
    step, no robust term). Bounds: told within 1.1x of the ideal valve's error on every joint, the boom 2x and the
    stick 20x better than not told (measured 2.8x, 104x); the robust term the PID does not take is refused."""
    from hydroarc_mj.experiments import valves

    fields = valves.valve_fields(80.0)
    ideal = valves.run_one(valves.scenario("pid", "tuned", {}))
    untold = valves.run_one(valves.scenario("pid", "tuned", fields))
    aware = valves.run_one(valves.scenario("pid", "tuned", fields, told=fields))
    e0, e1, e2 = (np.array(r["error"]) for r in (ideal, untold, aware))
    assert np.all(e2 < 1.1 * e0) and e2[1] < e1[1] / 2 and e2[2] < e1[2] / 20, (e0, e1, e2)
    with pytest.raises(ValueError, match="unknown option.*valve_bandwidth_error"):
        make_controller("pid", nominal_model(), 1e-3, valve_bandwidth_error=0.1)
