"""The least-squares payload estimator: its regression on exact data, its excitation measure, and the
estimates it ends at on the paper's cases and on held-out-like scenarios (observer-based ARC, default
options: the law's m_L follows it)."""

import numpy as np
import pytest

from hydroarc_controllers.observer import THETA_MAX, THETA_MIN
from hydroarc_controllers.payload_estimator import (
    N_THETA,
    estimator_gains,
    estimator_state,
    estimator_update,
    excitation,
)
from hydroarc_mj.arm.dynamics import rigid_body_terms
from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.control.controller import nominal_model
from hydroarc_mj.control.registry import make_controller
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import CASES
from hydroarc_mj.run.motion import Hold, ReferenceMotion
from hydroarc_mj.run.simulate import simulate

DT = 1e-3


@pytest.fixture(scope="module")
def nominal():
    return nominal_model()


def _synthetic(nominal, theta, T_end=4.0, moving=True, theta_after=None, t_switch=np.inf):
    """Samples (q, qd, P_L) of a smooth motion whose pressures make the rigid model with
    theta = [m_L, T_n (3), F_c (3), b (3)] hold exactly: dx/dq P_L = M qdd + C qd + G - T_n + friction
    (``theta_after`` from ``t_switch`` on: a payload picked up)."""
    dyn, v_c = nominal.dynamics, nominal.params.coulomb_velocity
    t = np.arange(0.0, T_end, DT)
    w = np.array([2.1, 1.3, 1.7])
    amp = np.array([0.5, 0.3, 0.3]) if moving else np.zeros(3)
    q0 = np.array([0.0, 0.2, -1.5])
    x = np.minimum(t / 0.5, 1.0)[:, None]
    env = (6 * x ** 5 - 15 * x ** 4 + 10 * x ** 3) * (moving * 1.0)   # from rest, acceleration continuous
    q = q0 + amp * env * np.sin(w * t[:, None])
    qd = np.gradient(q, DT, axis=0)
    qdd = np.gradient(qd, DT, axis=0)
    out = []
    for k in range(t.size):
        th = theta if t[k] < t_switch else theta_after
        m, T, Fc, b = th[0], th[1:4], th[4:7], th[7:10]
        J = dyn.dxdq(q[k])
        xd = J * qd[k]
        tau = (dyn.mass_matrix(q[k], m) @ qdd[k] + dyn.bias(q[k], qd[k], m) - T
               + J * (Fc * np.tanh(xd / v_c) + b * xd))
        out.append((q[k], qd[k], tau / J))
    return out


def _estimate(nominal, samples, prior_theta=(0.0, 0.0, 0.0, 0.0), forget=0.0):
    g = estimator_gains(DT, THETA_MIN, THETA_MAX, nominal.params.coulomb_velocity, forget=forget)
    s = estimator_state(np.asarray(prior_theta, float), g)
    chain = nominal.dynamics.chain
    for q, qd, P_L in samples:
        Mc, ML, Cc, CL, Gc, GL, x, dx = rigid_body_terms(chain, q, qd)
        estimator_update(g, s, Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L)
    return s


def test_exact_data_give_the_parameters(nominal):
    """On exact data of the rigid model (central-difference velocities and accelerations of a smooth motion,
    so only the filters' discretisation separates the regression from the truth) every parameter is found:
    measured errors 3e-4 kg (m_L), 4e-3 N m (T_n), 0.01 N (F_c), 0.06 N s/m (b); bounds 10x those."""
    theta = np.array([23.0, 12.0, -45.0, 8.0, 60.0, 40.0, 55.0, 250.0, 400.0, 320.0])
    s = _estimate(nominal, _synthetic(nominal, theta))
    np.testing.assert_allclose(s.theta[0], theta[0], atol=3e-3)
    np.testing.assert_allclose(s.theta[1:4], theta[1:4], atol=0.05)
    np.testing.assert_allclose(s.theta[4:7], theta[4:7], atol=0.1)
    np.testing.assert_allclose(s.theta[7:10], theta[7:10], atol=0.6)
    np.testing.assert_array_equal(s.theta, s.theta_u)   # inside the bounds: given out unclamped
    assert s.count[0] == 4000


def test_a_held_pose_carries_no_excitation(nominal):
    """Held at one pose, G_L(q) m_L - T_n is all the data say: the excitation is 0 and the split is the
    prior's (measured 27.8 kg and -25.7 N m on the boom for a true 30 kg, sqrt(P_mm) 8.1 kg/(N m)); a
    motion gives the payload regressor a variation (measured 5.0 N m/kg, sqrt(P_mm) 4.5e-3)."""
    theta = np.array([30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    held = _estimate(nominal, _synthetic(nominal, theta, T_end=2.0, moving=False))
    assert excitation(held.info, held.count) < 1e-3
    assert np.sqrt(held.P[0, 0]) > 1.0          # m_L unresolved (prior 30 kg)
    moved = _estimate(nominal, _synthetic(nominal, theta, T_end=2.0))
    assert excitation(moved.info, moved.count) > 1.0
    assert np.sqrt(moved.P[0, 0]) < 0.01


def test_clamping_does_not_feed_back(nominal):
    """The recursion runs on the unconstrained estimate: data of a payload of -3 kg (3 kg of weight and
    inertia taken off the arm) are given out as m_L = 0 while the unconstrained estimate finds -3 kg."""
    theta = np.array([-3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    s = _estimate(nominal, _synthetic(nominal, theta, T_end=2.0))
    assert s.theta[0] == 0.0
    assert s.theta_u[0] == pytest.approx(-3.0, abs=0.05)


def test_forgetting_follows_a_payload_picked_up(nominal):
    """10 kg, then 30 kg from 4 s on (exact data): without forgetting the estimate stays near the first
    payload (measured 12.5 kg at 8 s, the boom's T_n taking the rest); forgetting at 1 1/s (ls_forgetting)
    follows the new payload (30.2 kg; 30.00 at 3 1/s)."""
    base = np.r_[10.0, 5.0, -20.0, 3.0, 50.0, 50.0, 50.0, 300.0, 300.0, 300.0]
    after = base.copy()
    after[0] = 30.0
    samples = _synthetic(nominal, base, T_end=8.0, theta_after=after, t_switch=4.0)
    plain = _estimate(nominal, samples)
    forgetting = _estimate(nominal, samples, forget=1.0)
    assert plain.theta[0] < 20.0, plain.theta[0]
    assert forgetting.theta[0] == pytest.approx(30.0, abs=0.6), forgetting.theta[0]


# ------------------------------------------------------------------------------- closed loop
NOISE = CASES["noise"].sensors.noise
NOISE_2X = {"sensors.noise.q": 2 * NOISE.q, "sensors.noise.qd": 2 * NOISE.qd, "sensors.noise.P": 2 * NOISE.P}
MOTION_A = ReferenceMotion(q_start=(-0.4, 0.2, -1.2), q_goal=(0.5, -0.2, -1.9), v_max=0.5, a_max=4.0, cycles=2)
MOTION_B = ReferenceMotion(q_start=(0.3, -0.2, -1.8), q_goal=(-0.3, 0.6, -1.1), v_max=0.7, a_max=7.0, cycles=2)


def _scenario(name, payload, base="no_load", **changes):
    return CASES[base].override({"name": name, "plant.payload": payload, **changes})


# held-out-like scenarios (not the tuning cases): name -> (scenario, reference)
SCENARIOS = {
    "payload_15": (_scenario("payload_15", 15.0), None),
    "payload_45": (_scenario("payload_45", 45.0), None),
    "motion_a_15": (_scenario("motion_a_15", 15.0), MOTION_A),
    "motion_b_0": (_scenario("motion_b_0", 0.0), MOTION_B),
    "motion_b_45_noise": (_scenario("motion_b_45_noise", 45.0, base="noise"), MOTION_B),
    "torque": (_scenario("torque", 15.0, **{"disturbance.torque": [30.0, -80.0, 40.0]}), None),
    "noise_2x_30": (_scenario("noise_2x_30", 30.0, **NOISE_2X), None),
}
# the criterion (no payload: within 1.5 kg of 0; 10 kg or more: within 10 %) and the measured final
# estimates (observer-based ARC, default options), which the checks below hold to 3x their measured error
MEASURED_FINAL = {"no_load": 0.00, "load": 30.00, "noise": 0.00, "payload_15": 15.00, "payload_45": 45.00,
                  "motion_a_15": 15.00, "motion_b_0": 0.00, "motion_b_45_noise": 44.89, "torque": 15.13,
                  "noise_2x_30": 29.65}


def _tolerance(true):
    return 1.5 if true == 0 else 0.1 * true


def _final(run):
    return dict(zip(run.theta_names, run.theta_hat[-1]))


@pytest.mark.parametrize("case", ["no_load", "load", "noise"])
def test_paper_cases_end_at_the_payload(study_runs, case):
    r = study_runs[case, "observer"]
    final, true = _final(r), CASES[case].plant.payload
    assert abs(final["ls_m_L"] - true) <= _tolerance(true), final
    # the law's m_L is the estimator's; so is the observer's
    assert final["m_L"] == pytest.approx(final["ls_m_L"], abs=1e-6) and final["obs_m_L"] == final["m_L"]
    assert abs(final["ls_m_L"] - true) <= max(3 * abs(MEASURED_FINAL[case] - true), 0.1), final


def _scenario_run(name):
    case, ref = SCENARIOS[name]
    return name, run_case(case, "observer", gains="paper", motion=ref)


@pytest.fixture(scope="module")
def scenario_runs():
    import os
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        return dict(pool.map(_scenario_run, SCENARIOS))


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_held_out_like_scenarios_end_at_the_payload(scenario_runs, name):
    r = scenario_runs[name]
    assert r.diverged is None
    final, true = _final(r), SCENARIOS[name][0].plant.payload
    assert abs(final["ls_m_L"] - true) <= _tolerance(true), final
    assert abs(final["ls_m_L"] - true) <= max(3 * abs(MEASURED_FINAL[name] - true), 0.1), final


def test_a_held_arm_cannot_be_weighed(nominal, params):
    """The arm held at its start pose with 30 kg: the estimate stays where the prior splits the holding
    torque (not a measurement of the payload) and the excitation is near 0; the law's m_L never follows it
    (sqrt(P_mm) stays above ls_gate)."""
    arm = HydraulicArm(payload=30.0, params=params)
    ctrl = make_controller("observer", nominal, DT)
    r = simulate(arm, ctrl, Hold((0.0, 0.0, -1.57), 3.0))
    assert r.diverged is None
    assert ctrl.payload_excitation < 0.2
    assert np.sqrt(ctrl.state.est.P[0, 0]) > ctrl.gains.ls_gate


def test_the_estimate_depends_on_the_measurements_alone(nominal):
    """The estimator sees only (q, qd, P1, P2): replaying a run's measurements into a fresh estimator gives
    the controller's estimate back."""
    a = make_controller("observer", nominal, DT)
    b = make_controller("observer", nominal, DT)
    ra = simulate(HydraulicArm(payload=30.0), a, ReferenceMotion(), duration=1.5)
    # replay a's measurements into b's estimator alone
    s = estimator_state(np.zeros(4), b.gains.est)
    chain, hyd = nominal.dynamics.chain, nominal.hydraulics
    for k in range(ra.t.size):
        q, qd = ra.q[k], ra.qd[k]
        Mc, ML, Cc, CL, Gc, GL, x, dx = rigid_body_terms(chain, q, qd)
        estimator_update(b.gains.est, s, Mc, ML, Cc, CL, Gc, GL, dx, qd, hyd.A1 * ra.P1[k] - hyd.A2 * ra.P2[k])
    np.testing.assert_allclose(s.theta, a.state.est.theta, rtol=1e-12, atol=1e-9)
    assert s.theta.shape == (N_THETA,)


@pytest.mark.parametrize("controller", ["observer", "overparam"])
@pytest.mark.parametrize("option, value, match", [
    ("payload_estimator", "kalman", "payload_estimator must be one of"),
    ("ls_lambda", 2000.0, r"ls_lambda must be in \(0, 1/dt\)"),
    ("ls_gate", -1.0, "ls_gate must be finite and >= 0"),
    ("ls_rate", np.inf, "ls_rate must be finite"),
])
def test_bad_estimator_options_are_refused(nominal, controller, option, value, match):
    with pytest.raises(ValueError, match=match):
        make_controller(controller, nominal, DT, **{option: value})


def test_observer_velocity_option(nominal):
    with pytest.raises(ValueError, match="velocity must be one of"):
        make_controller("observer", nominal, DT, velocity="estimated")
    make_controller("observer", nominal, DT, velocity="measured")
