"""The coordinated ARC laws against independent computations of the quantities they rely on."""

import numpy as np
import pytest

from hydroarc_controllers.arc_core import (
    step1_regressor,
    virtual_control,
    virtual_control_jacobians,
    virtual_control_rate,
)
from hydroarc_controllers.common import integrate_projected, valve_command
from hydroarc_controllers.observer import observer_accel
from hydroarc_controllers.overparam import BETA_MAX, BETA_MIN, adjugate_model, step2_overparam
from hydroarc_mj.control.controller import Measurement, nominal_model
from hydroarc_mj.control.registry import make_controller
from hydroarc_mj.run.motion import ReferenceMotion

K1, K2, KS2 = 200.0, np.array([310.0, 250.0, 240.0]), np.array([1500.0, 1500.0, 800.0])


@pytest.fixture(scope="module")
def nominal():
    return nominal_model()


def _states(rng, n):
    lo, hi = np.array([-0.7, -0.3, -2.2]), np.array([0.7, 0.65, -0.9])
    for _ in range(n):
        theta = np.r_[rng.uniform(0, 60), rng.uniform(-200, 200, 3)]
        yield rng.uniform(lo, hi), rng.normal(0, 0.5, 3), theta, rng.uniform(0.1, 4.5)


def test_virtual_control_partials_match_central_differences(nominal):
    """dP_Ld/dq, /dqd, /dtheta, /dt (complex step) against central differences of P_Ld itself."""
    chain, ref = nominal.dynamics.chain, ReferenceMotion()
    f = lambda q, qd, th, t: virtual_control(chain, q, qd, th, *ref.evaluate(t)[:3], K1, K2, KS2)
    rng = np.random.default_rng(3)
    for q, qd, th, t in _states(rng, 10):
        Jq, Jqd, Jth, Jt = virtual_control_jacobians(chain, q, qd, th, ref.evaluate(t), K1, K2, KS2)
        h = 1e-6
        num_q = np.column_stack([(f(q + h * e, qd, th, t) - f(q - h * e, qd, th, t)) / (2 * h) for e in np.eye(3)])
        num_qd = np.column_stack([(f(q, qd + h * e, th, t) - f(q, qd - h * e, th, t)) / (2 * h) for e in np.eye(3)])
        num_th = np.column_stack([(f(q, qd, th + h * e, t) - f(q, qd, th - h * e, t)) / (2 * h) for e in np.eye(4)])
        ht = 1e-7  # the reference's jerk has kinks: keep the time step small
        num_t = (f(q, qd, th, t + ht) - f(q, qd, th, t - ht)) / (2 * ht)
        for exact, num in ((Jq, num_q), (Jqd, num_qd), (Jth, num_th)):
            np.testing.assert_allclose(exact, num, rtol=1e-6, atol=1e-6 * np.abs(exact).max())
        np.testing.assert_allclose(Jt, num_t, rtol=1e-5, atol=1e-5 * np.abs(Jt).max() + 1e-6)


def test_virtual_control_rate_is_the_sum_of_its_partials(nominal):
    chain, ref = nominal.dynamics.chain, ReferenceMotion()
    rng = np.random.default_rng(4)
    for q, qd, th, t in _states(rng, 5):
        R = ref.evaluate(t)
        dq, dqd, dth = rng.normal(size=3), rng.normal(size=3), rng.normal(size=4)
        Jq, Jqd, Jth, Jt = virtual_control_jacobians(chain, q, qd, th, R, K1, K2, KS2)
        P, rate = virtual_control_rate(chain, q, qd, th, R[0], R[1], R[2], dq, dqd, dth, R[1], R[2], R[3], K1, K2, KS2)
        np.testing.assert_allclose(P, virtual_control(chain, q, qd, th, R[0], R[1], R[2], K1, K2, KS2), rtol=1e-14)
        np.testing.assert_allclose(rate, Jq @ dq + Jqd @ dqd + Jth @ dth + Jt, rtol=1e-10,
                                   atol=1e-9 * np.abs(rate).max())


def test_step1_cancels_the_exact_model(nominal):
    """With theta^ = theta and no disturbance, M z2-dot + C z2 = dx/dq z3 - (K2 + Ks2) z2 (eqs. 11-13)."""
    dyn, chain, ref = nominal.dynamics, nominal.dynamics.chain, ReferenceMotion()
    rng = np.random.default_rng(5)
    for q, qd, th, t in _states(rng, 5):
        R = ref.evaluate(t)
        PLd = virtual_control(chain, q, qd, th, R[0], R[1], R[2], K1, K2, KS2)
        z3 = rng.normal(0, 50, 3)
        J = dyn.dxdq(q)
        qdd = np.linalg.solve(dyn.mass_matrix(q, th[0]), J * (PLd + z3) - dyn.bias(q, qd, th[0]) + th[1:])
        z2 = qd - (R[1] - K1 * (q - R[0]))
        z2dot = qdd - (R[2] - K1 * (qd - R[1]))
        lhs = dyn.mass_matrix(q, th[0]) @ z2dot + dyn.coriolis(q, qd, th[0]) @ z2
        np.testing.assert_allclose(lhs, J * z3 - (K2 + KS2) * z2, rtol=1e-9, atol=1e-9 * np.abs(lhs).max())
        phi, z2b = step1_regressor(chain, q, qd, R[0], R[1], R[2], K1)
        np.testing.assert_allclose(z2b, z2, rtol=1e-14)
        # phi2 theta~ is the model error of P_Lda evaluated at theta^ = theta + theta~
        dth = np.r_[3.0, 10.0, -5.0, 2.0]
        dP = J * (virtual_control(chain, q, qd, th + dth, R[0], R[1], R[2], K1, K2, KS2) - PLd)
        np.testing.assert_allclose(dP, -phi @ dth, rtol=1e-9, atol=1e-9 * np.abs(dP).max())


def test_overparam_step2_residual_is_linear_in_beta_error(nominal):
    """The Lyapunov bracket of step 2 equals -I_c K3 z3 - phi3 (beta^ - beta) for any beta^ (eqs. 31-35).

    The bracket J z2 + 1/2 dI/dt z3 + I (a - D) - W (I qdd) is evaluated with the TRUE I, dI/dt, I qdd
    of a payload m_L and disturbance T computed independently from numpy (det, inv, finite differences).
    """
    dyn, chain = nominal.dynamics, nominal.dynamics.chain
    rng = np.random.default_rng(6)
    K3 = np.array([160.0, 200.0, 220.0])
    for q, qd, _, _ in _states(rng, 6):
        m, T = rng.uniform(0, 60), rng.uniform(-200, 200, 3)
        beta_true = np.r_[m, m ** 2, m ** 3, T, m * T, m * m * T]
        beta_hat = rng.uniform(BETA_MIN, BETA_MAX)
        beta_hat[:3] = rng.uniform(0, 60) ** np.arange(1, 4)
        W, D = rng.normal(0, 1e4, (3, 3)), rng.normal(0, 1e4, 3)
        J = dyn.dxdq(q)
        JPL, Jz2, z3 = J * rng.normal(0, 3000, 3), J * rng.normal(0, 0.01, 3), rng.normal(0, 100, 3)
        I, Idot, CG, Mbar = adjugate_model(chain, q, qd)
        a, phi3 = step2_overparam(I, Idot, CG, Mbar, beta_hat, W, D, JPL, Jz2, z3, K3, np.zeros(3))
        M = dyn.mass_matrix(q, m)
        Itrue = np.linalg.det(M)
        h = 1e-6
        det = lambda qq, m=m: np.linalg.det(dyn.mass_matrix(qq, m))
        Idot_true = (det(q + h * qd) - det(q - h * qd)) / (2 * h)
        adjM = Itrue * np.linalg.inv(M)
        Iqdd = adjM @ (JPL - dyn.bias(q, qd, m) + T)
        bracket = Jz2 + 0.5 * Idot_true * z3 + Itrue * (a - D) - W @ Iqdd
        expect = -I[0] * K3 * z3 - phi3 @ (beta_hat - beta_true)
        np.testing.assert_allclose(bracket, expect, rtol=1e-6, atol=1e-7 * np.abs(bracket).max())


def test_observer_acceleration_is_the_model_acceleration(nominal):
    """With theta-bar = theta, ydot_r = qd and no gain term, eq. (18) is the arm's forward dynamics."""
    dyn, chain = nominal.dynamics, nominal.dynamics.chain
    rng = np.random.default_rng(7)
    for q, qd, th, _ in _states(rng, 5):
        P_L = rng.normal(0, 3000, 3)
        yddr, w, eo2 = observer_accel(chain, q, qd, qd.copy(), P_L, th, np.zeros(3), 1e-3)
        qdd = np.linalg.solve(dyn.mass_matrix(q, th[0]), dyn.dxdq(q) * P_L - dyn.bias(q, qd, th[0]) + th[1:])
        np.testing.assert_allclose(yddr, qdd, rtol=1e-10, atol=1e-10 * np.abs(qdd).max())
        np.testing.assert_array_equal(eo2, 0.0)
        Mc, ML = dyn.mass_matrix_terms(q)
        Cc, CL = dyn.coriolis_terms(q, qd)
        np.testing.assert_allclose(w, CL @ qd + dyn.gravity_terms(q)[1] + ML @ qdd, rtol=1e-10)


def test_observer_velocity_error_vanishes_at_constant_acceleration(nominal):
    """Exact model, exact estimates, the arm at a constant joint acceleration a: the observer's velocity
    estimate ydot_r must converge to qd. The pressures are those that give exactly a through the model
    (M a + C qd + G = dx/dq P_L). A one-sample lag of the observer leaves qd - ydot_r = dt a instead
    (6e-3 rad/s at 6 rad/s^2); the semi-implicit correction must not pull ydot_r towards the old qd."""
    dyn, hyd, dt = nominal.dynamics, nominal.hydraulics, 1e-3
    ctrl = make_controller("observer", nominal, dt, adapt=False)
    a, q0, v0 = np.array([6.0, -4.0, 5.0]), np.array([-0.3, 0.0, -1.6]), np.array([0.1, 0.2, -0.3])
    P2 = np.full(3, 3e6)
    for k in range(150):
        t = k * dt
        q, qd = q0 + v0 * t + 0.5 * a * t * t, v0 + a * t
        P_L = (dyn.mass_matrix(q) @ a + dyn.bias(q, qd)) / dyn.dxdq(q)
        meas = Measurement(q, qd, (P_L + hyd.A2 * P2) / hyd.A1, P2, np.array([q, qd, a, np.zeros(3)]))
        if k == 0:
            ctrl.reset(t, meas)
        ctrl.update(t, meas)
    err = (v0 + a * 150 * dt) - ctrl.state.ydr   # qd at the next sample against the observer's estimate of it
    assert np.all(np.abs(err) < 1e-6 * dt * np.abs(a)), err


def test_projection_keeps_estimates_in_bounds():
    lo, hi = np.array([0.0, -1.0]), np.array([1.0, 1.0])
    th = np.array([1.0, -1.0])
    np.testing.assert_array_equal(integrate_projected(th, np.array([5.0, -5.0]), lo, hi, 0.1), th)
    np.testing.assert_allclose(integrate_projected(th, np.array([-5.0, 5.0]), lo, hi, 0.1), [0.5, -0.5])
    np.testing.assert_allclose(integrate_projected(np.array([0.9, 0.0]), np.array([5.0, 0.0]), lo, hi, 0.1), [1.0, 0.0])


def test_valve_inversion_reproduces_the_load_flow(nominal):
    """u from eq. (23) gives back Q_Ld through the load-flow map of eq. (20) inside the valve range."""
    from hydroarc_mj.arm.hydraulics import chamber_flows
    p = nominal.params
    rng = np.random.default_rng(8)
    for _ in range(20):
        P1, P2, x = rng.uniform(5e5, 6e6, 3), rng.uniform(5e5, 6e6, 3), rng.uniform(0.02, 0.25, 3)
        QLd = rng.normal(0, 0.05, 3)
        u = valve_command(QLd, P1, P2, x, nominal.hydraulics, p.u_max)
        for i in range(3):
            if abs(u[i]) < p.u_max:
                Q1, Q2 = chamber_flows(u[i], P1[i], P2[i], p.kq1[i], p.kq2[i], p.Ps, p.Pr, p.dP_laminar)
                QL = p.A1[i] * Q1 / (p.Vh1[i] + p.A1[i] * x[i]) + p.A2[i] * Q2 / (p.Vh2[i] - p.A2[i] * x[i])
                assert QL == pytest.approx(QLd[i], rel=1e-9)
            else:
                assert np.sign(u[i]) == np.sign(QLd[i])
