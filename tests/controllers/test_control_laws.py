"""Each controller's own laws at the sample level, against independent computations.

One call of a controller's compiled kernel at a chosen state, then the quantities its design promises,
computed here from other code: the load-force rate dP_L/dt that the returned valve command produces
through the plant's own hydraulics (:func:`hydroarc_mj.arm.hydraulics.pressure_rates`), the true joint
acceleration of a chosen arm from numpy, the time derivative of the virtual control P_Ld by central
differences along the true motion, determinants by numpy. Nothing here reads a saved reference run or a
tracking-error bound, so a sign error in a law fails here whatever it does to a closed-loop run:

* step 2 (each controller's z3 dynamics, which hold the V2 cross term dx/dq z2 of the backstepping). That
  term is tiny in these units (z2 of 1e-2 rad/s times dx/dq of 0.3 m/rad: 3e-3 N/s in a z3-dot of 1e5 N/s),
  so each step-2 law is checked twice: against central differences of P_Ld (independent of the complex
  step, to 1e-6), and against the complex-step rate of the shared ``virtual_control_rate`` (itself checked
  against central differences in test_coordinated_arc.py) to 1e-10 of z3-dot plus 1e-3 of dx/dq z2, tight
  enough that the cross term's sign shows;
* the adaptation laws (the parameter-error terms of the Lyapunov derivative cancel);
* the projection (estimates pushed against a bound stay inside it);
* the PID's load-flow command.
"""

import numpy as np
import pytest

from hydroarc_controllers.arc_core import virtual_control, virtual_control_jacobians, virtual_control_rate
from hydroarc_controllers.independent import cylinder_kinematics, desired_load_force
from hydroarc_controllers.overparam import BETA_MAX, BETA_MIN, adjugate_model, step2_overparam
from hydroarc_mj.arm.hydraulics import pressure_rates
from hydroarc_mj.control.controller import Measurement, nominal_model
from hydroarc_mj.control.registry import make_controller
from hydroarc_mj.run.motion import ReferenceMotion

DT = 1e-3
H = 1e-6            # central-difference step along the motion [s]
REF = ReferenceMotion()
TIMES = (0.55, 0.62, 1.0, 1.6, 2.75, 3.3)   # ramps, cruise, dwell, return


@pytest.fixture(scope="module")
def nominal():
    return nominal_model()


def _true_arm(nominal, m, T):
    """The true arm as numpy functions: M(q), C(q, qd), G(q) with payload m, and its acceleration."""
    dyn = nominal.dynamics

    def qdd(q, qd, P_L):
        return np.linalg.solve(dyn.mass_matrix(q, m), dyn.dxdq(q) * P_L - dyn.bias(q, qd, m) + T)

    return qdd


def _load_force_rate(nominal, u, q, qd, P1, P2):
    """dP_L/dt [N/s] that the valve command u produces, from the plant's pressure equations (eq. 5)."""
    p, dyn = nominal.params, nominal.dynamics
    x, J = dyn.cylinder_x(q), dyn.dxdq(q)
    out = np.empty(3)
    for i in range(3):
        dP1, dP2 = pressure_rates(u[i], P1[i], P2[i], x[i], J[i] * qd[i], p.A1[i], p.A2[i], p.Vh1[i], p.Vh2[i],
                                  p.kq1[i], p.kq2[i], p.beta_e, p.Ps, p.Pr, p.P_vapour, p.dP_laminar, p.u_max)
        out[i] = p.A1[i] * dP1 - p.A2[i] * dP2
    return out


def _pld_rate(chain, q, v, th, R, dq, dv, dth, k1, K2, Ks2):
    """d/ds P_Ld(q + s dq, v + s dv, th + s dth, reference at t + s) at s = 0, by central differences."""
    def f(s):
        return virtual_control(chain, q + s * dq, v + s * dv, th + s * dth, R[0] + s * R[1], R[1] + s * R[2],
                               R[2] + s * R[3], k1, K2, Ks2)
    return (f(H) - f(-H)) / (2 * H)


def _pld_rate_exact(chain, q, v, th, R, dq, dv, dth, k1, K2, Ks2):
    """The same rate by the complex step of the shared virtual_control_rate (exact to round-off)."""
    return virtual_control_rate(chain, q, v, th, R[0], R[1], R[2], dq, dv, dth, R[1], R[2], R[3], k1, K2, Ks2)[1]


def _check_z3_dynamics(PL_rate, fd_rate, exact_rate, cross, rest):
    """z3-dot = PL_rate - PLd_rate against cross + rest (cross: the V2 term -dx/dq z2; rest: the others):
    to 1e-6 with the central-difference rate, and to 1e-10 of z3-dot plus 1e-3 of the cross term with the
    exact rate (so that the cross term's sign is checked)."""
    want = cross + rest
    np.testing.assert_allclose(PL_rate - fd_rate, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())
    assert np.all(np.abs(cross) > 1e-4), cross   # the cross term is there to be checked
    err = np.abs(PL_rate - exact_rate - want)
    assert np.all(err <= 1e-10 * np.abs(PL_rate) + 1e-3 * np.abs(cross)), (err, cross)


def _pressures(nominal, P_L, rng):
    """Chamber pressures with A1 P1 - A2 P2 = P_L, both in [0.3, 6.5] MPa (away from Ps and Pr, where the
    valve inversion is exact and the valve has authority)."""
    hyd = nominal.hydraulics
    lo = np.maximum(0.3e6, (hyd.A1 * 0.3e6 - P_L) / hyd.A2)
    hi = np.minimum(6.5e6, (hyd.A1 * 6.5e6 - P_L) / hyd.A2)
    assert np.all(lo < hi), P_L
    P2 = lo + rng.uniform(0.3, 0.7, 3) * (hi - lo)
    return (P_L + hyd.A2 * P2) / hyd.A1, P2


def _states(rng):
    """Points near the reference motion: (t, R, q, qd, a) with tracking errors of the closed loop's size,
    z1 and the velocity error of one sign per joint so that |z2| >= 5e-3 rad/s whatever k1."""
    for t in TIMES:
        R = REF.evaluate(t)
        sign = rng.choice([-1.0, 1.0], 3)
        q = R[0] + sign * rng.uniform(0.0, 2e-5, 3)
        qd = R[1] + sign * rng.uniform(5e-3, 1.5e-2, 3)
        yield t, R, q, qd, rng.normal(0, 0.5, 3)


def _start(ctrl, q, qd, P1, P2, R):
    meas = Measurement(q, qd, P1, P2, R)
    ctrl.reset(0.0, meas)
    return meas


# ----------------------------------------------------------------------------------------- step 2
def test_backstepping_model_acceleration_form_has_the_designed_z3_dynamics(nominal):
    """acceleration="model", exact model (the controller told the true payload and torques): the command
    makes z3-dot = -dx/dq z2 - K3 z3 with z3 = P_L - P_Ld, P_Ld differentiated along the true motion."""
    dyn, chain = nominal.dynamics, nominal.dynamics.chain
    rng = np.random.default_rng(11)
    for t, R, q, qd, _ in _states(rng):
        m, T = rng.uniform(0, 40), rng.uniform(-40, 40, 3)
        th = np.r_[m, T]
        ctrl = make_controller("backstepping", nominal, DT, theta=th, acceleration="model")
        g = ctrl.gains
        P_L = virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, np.zeros(3)) + rng.normal(0, 200, 3)
        P1, P2 = _pressures(nominal, P_L, rng)
        u = ctrl.update(t, _start(ctrl, q, qd, P1, P2, R))
        assert np.all(np.abs(u) < 10.0), u
        qdd = _true_arm(nominal, m, T)(q, qd, P_L)
        args = (chain, q, qd, th, R, qd, qdd, np.zeros(4), g.k1, g.K2, np.zeros(3))
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, np.zeros(3))
        _check_z3_dynamics(_load_force_rate(nominal, u, q, qd, P1, P2), _pld_rate(*args), _pld_rate_exact(*args),
                           -dyn.dxdq(q) * z2, -g.K3 * z3)
        np.testing.assert_allclose(ctrl.state.z, [z2, z3], rtol=1e-9, atol=1e-12)


def test_backstepping_reference_form_leaves_out_exactly_W_z2dot(nominal):
    """acceleration="reference" (default): dP_Ld/dt is taken along qdd_r, so z3-dot = -dx/dq z2 - K3 z3 -
    W z2-dot with W = dP_Ld/dqd and z2-dot = qdd - qdd_r of the true arm (module docstring)."""
    dyn, chain = nominal.dynamics, nominal.dynamics.chain
    rng = np.random.default_rng(12)
    for t, R, q, qd, _ in _states(rng):
        ctrl = make_controller("backstepping", nominal, DT)
        g, th = ctrl.gains, np.zeros(4)
        P_L = virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, np.zeros(3)) + rng.normal(0, 200, 3)
        P1, P2 = _pressures(nominal, P_L, rng)
        u = ctrl.update(t, _start(ctrl, q, qd, P1, P2, R))
        assert np.all(np.abs(u) < 10.0), u
        qdd = _true_arm(nominal, 0.0, np.zeros(3))(q, qd, P_L)
        qdd_r = R[2] - g.k1 * (qd - R[1])
        W = virtual_control_jacobians(chain, q, qd, th, R, g.k1, g.K2, np.zeros(3))[1]
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, np.zeros(3))
        args = (chain, q, qd, th, R, qd, qdd, np.zeros(4), g.k1, g.K2, np.zeros(3))
        _check_z3_dynamics(_load_force_rate(nominal, u, q, qd, P1, P2), _pld_rate(*args), _pld_rate_exact(*args),
                           -dyn.dxdq(q) * z2, -g.K3 * z3 - W @ (qdd - qdd_r))


def test_observer_step2_has_the_designed_z3_dynamics(nominal):
    """Observer-based ARC, eqs. (19)-(23): with z3^ = P_L - P_Ld(q, ydot_r, theta^, t) differentiated along
    (qd, the observer's own yddot_r, theta^-dot, reference), the command makes
    z3^-dot = -dx/dq z2 - (K3 + k_s3) z3^, z2 at the measured velocity."""
    dyn, chain = nominal.dynamics, nominal.dynamics.chain
    rng = np.random.default_rng(13)
    for t, R, q, qd, _ in _states(rng):
        ctrl = make_controller("observer", nominal, DT)
        g = ctrl.gains
        ydr = qd + rng.normal(0, 2e-3, 3)
        th = np.r_[rng.uniform(5, 25), rng.uniform(-60, 60, 3)]
        P_L = virtual_control(chain, q, ydr, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2) + rng.normal(0, 200, 3)
        P1, P2 = _pressures(nominal, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        s = ctrl.state
        s.theta[:], s.theta_bar[:], s.ydr[:], s.y[:] = th, th + rng.normal(0, 1, 4), ydr, q + rng.normal(0, 1e-5, 3)
        u = ctrl.update(t, meas)
        assert np.all(np.abs(u) < 10.0), u
        yddr, th_rate = (s.ydr - ydr) / DT, (s.theta - th) / DT
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, ydr, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2)
        args = (chain, q, ydr, th, R, qd, yddr, th_rate, g.k1, g.K2, g.Ks2)
        _check_z3_dynamics(_load_force_rate(nominal, u, q, qd, P1, P2), _pld_rate(*args), _pld_rate_exact(*args),
                           -dyn.dxdq(q) * z2, -(g.K3 + g.ks3) * z3)


def test_overparam_step2_has_the_designed_z3_dynamics(nominal):
    """Overparametrizing ARC, eqs. (31)-(35), the whole kernel: with beta^ equal to the true beta of the arm
    (payload m, torques T), |M| z3-dot = -dx/dq z2 - 1/2 d|M|/dt z3 - I_c K3 z3, z3 = P_L - P_Ld(q, qd,
    theta^, t) differentiated along the true motion; |M|, d|M|/dt and I_c = |Mc| from numpy."""
    dyn, chain = nominal.dynamics, nominal.dynamics.chain
    rng = np.random.default_rng(14)
    for t, R, q, qd, _ in _states(rng):
        m, T = rng.uniform(5, 40), rng.uniform(-40, 40, 3)
        ctrl = make_controller("overparam", nominal, DT)
        g = ctrl.gains
        th = np.r_[rng.uniform(5, 40), rng.uniform(-60, 60, 3)]
        P_L = virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2) + rng.normal(0, 200, 3)
        P1, P2 = _pressures(nominal, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        ctrl.state.theta[:] = th
        ctrl.state.beta[:] = np.r_[m, m * m, m ** 3, T, m * T, m * m * T]
        u = ctrl.update(t, meas)
        assert np.all(np.abs(u) < 10.0), u
        th_rate = (ctrl.state.theta - th) / DT
        qdd = _true_arm(nominal, m, T)(q, qd, P_L)
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2)
        z3dot = _load_force_rate(nominal, u, q, qd, P1, P2) - _pld_rate(chain, q, qd, th, R, qd, qdd, th_rate,
                                                                          g.k1, g.K2, g.Ks2)
        I = np.linalg.det(dyn.mass_matrix(q, m))
        dets = [np.linalg.det(dyn.mass_matrix(q + s * 1e-6 * qd, m)) for s in (1.0, -1.0)]
        Idot = (dets[0] - dets[1]) / 2e-6
        Ic = np.linalg.det(dyn.mass_matrix(q, 0.0))
        want = -dyn.dxdq(q) * z2 - 0.5 * Idot * z3 - Ic * g.K3 * z3
        np.testing.assert_allclose(I * z3dot, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def test_overparam_step2_cross_term_alone():
    """The V2 cross term of the overparametrizing step 2, alone: with W = 0, D = 0 and z3 = 0 eq. (33) leaves
    a = -dx/dq z2 / I^ (I^ = I_c + sum I_si beta^_i): in the kernel test above it is 1e-11 of |M| z3-dot."""
    nominal = nominal_model()
    chain, dyn = nominal.dynamics.chain, nominal.dynamics
    rng = np.random.default_rng(21)
    for _ in range(5):
        q, qd = rng.uniform([-0.7, -0.3, -2.2], [0.7, 0.65, -0.9]), rng.normal(0, 0.5, 3)
        m = rng.uniform(0, 50)
        beta = np.r_[m, m * m, m ** 3, rng.uniform(-50, 50, 9)]
        I, Idot, CG, Mbar = adjugate_model(chain, q, qd)
        Jz2 = dyn.dxdq(q) * rng.normal(0, 0.02, 3)
        a, _ = step2_overparam(I, Idot, CG, Mbar, beta, np.zeros((3, 3)), np.zeros(3), rng.normal(0, 3000, 3), Jz2,
                               np.zeros(3), np.full(3, 200.0), np.zeros(3))
        Ihat = I @ np.r_[1.0, beta[:3]]
        np.testing.assert_allclose(a, -Jz2 / Ihat, rtol=1e-12)


def _independent_P(ctrl, q, qd, R, th, i, dq=0.0, dqd=0.0, ds=0.0, dJ=0.0, dd=0.0):
    """The independent ARC's P_Ld of joint i with q_i, qd_i, t, J_i, d_i moved by the given amounts."""
    g = ctrl._gains
    qq = q.copy()
    qq[i] += dq
    _, xp, xpp = cylinder_kinematics(qq, ctrl.fit)
    r = [R[0, i] + ds * R[1, i], R[1, i] + ds * R[2, i], R[2, i] + ds * R[3, i], R[3, i]]
    return desired_load_force(qq[i], qd[i] + dqd, *r, th[i] + dJ, th[3 + i] + dd, xp[i], xpp[i], g["k1"],
                              g["k2"][i])[0]


def _independent_estimates(ctrl, rng):
    """[J (3), d (3)] about the start estimate (M_ii and G_i at the start pose): J x [0.7, 2], d +- 100 N m."""
    th0 = ctrl.state.theta
    return np.r_[th0[:3] * rng.uniform(0.7, 2.0, 3), th0[3:] + rng.uniform(-100, 100, 3)]


def _independent_dP(ctrl, q, qd, R, th, i, **step):
    """P_Ld(+step) - P_Ld(-step) over 2 for joint i (a central difference, not yet divided by the step)."""
    return (_independent_P(ctrl, q, qd, R, th, i, **step)
            - _independent_P(ctrl, q, qd, R, th, i, **{k: -v for k, v in step.items()})) / 2


def test_independent_step2_has_the_designed_z3_dynamics(nominal):
    """Independent ARC (module docstring, step 2): the command makes dP_L/dt = dP_Ldc - x' z2 - k3 z3, with
    the calculable dP_Ldc = dP_Ld/dq qd + dP_Ld/dqd qdd^ + dP_Ld/dt + dP_Ld/dtheta theta^-dot,
    qdd^ = (x' P_L - d^)/J^; every partial by central differences of P_Ld here."""
    rng = np.random.default_rng(15)
    for t, R, q, qd, _ in _states(rng):
        ctrl = make_controller("independent", nominal, DT)
        g = ctrl._gains
        meas0 = Measurement(q, qd, np.full(3, 3e6), np.full(3, 3e6), R)
        ctrl.reset(0.0, meas0)
        th = ctrl.state.theta
        th[:] = _independent_estimates(ctrl, rng)
        th0 = th.copy()
        P_Ld = np.array([_independent_P(ctrl, q, qd, R, th0, i) for i in range(3)])
        P_L = P_Ld + rng.normal(0, 200, 3)
        P1, P2 = _pressures(nominal, P_L, rng)
        u = ctrl.update(t, Measurement(q, qd, P1, P2, R))
        assert np.all(np.abs(u) < 10.0), u
        th_rate = (th - th0) / DT
        _, xp, _ = cylinder_kinematics(q, ctrl.fit)
        for i in range(3):
            qdd_hat = (xp[i] * P_L[i] - th0[3 + i]) / th0[i]
            args = (ctrl, q, qd, R, th0, i)
            dPc = (_independent_dP(*args, dq=H * qd[i]) + _independent_dP(*args, dqd=H * qdd_hat)
                   + _independent_dP(*args, ds=H) + _independent_dP(*args, dJ=H * th_rate[i])
                   + _independent_dP(*args, dd=H * th_rate[3 + i])) / H
            z2 = qd[i] - R[1, i] + g["k1"] * (q[i] - R[0, i])
            want = dPc - xp[i] * z2 - g["k3"][i] * (P_L[i] - P_Ld[i])
            got = _load_force_rate(nominal, u, q, qd, P1, P2)[i]
            assert got == pytest.approx(want, rel=1e-6, abs=1e-6 * abs(dPc)), (t, i)
            # tight, with the closed-form partials (checked against central differences in test_independent.py),
            # so that the cross term x' z2 (1e-8 of dP_Ldc) is seen with its sign
            _, xp_, xpp = cylinder_kinematics(q, ctrl.fit)
            _, dq_, dqd_, dt_, dJ, dd = desired_load_force(q[i], qd[i], R[0, i], R[1, i], R[2, i], R[3, i], th0[i],
                                                         th0[3 + i], xp_[i], xpp[i], g["k1"], g["k2"][i])
            exact = dq_ * qd[i] + dqd_ * qdd_hat + dt_ + dJ * th_rate[i] + dd * th_rate[3 + i]
            cross = -xp[i] * z2
            assert abs(cross) > 1e-4
            err = abs(got - (exact + cross - g["k3"][i] * (P_L[i] - P_Ld[i])))
            assert err <= 1e-10 * abs(got) + 1e-3 * abs(cross), (t, i, err, cross)


def test_pid_command_is_the_documented_load_flow(nominal):
    """PID: dP_L/dt = beta_e C_v x' (v - qd) + kP (F_set - P_L), v = qd_d + kp e + ki int(e) + kd (qd_d - qd),
    F_set = (G_nom + diag(M_nom) qdd_d) / x' (module docstring), from numpy's nominal model."""
    dyn, p = nominal.dynamics, nominal.params
    rng = np.random.default_rng(16)
    for t, R, q, qd, _ in _states(rng):
        ctrl = make_controller("pid", nominal, DT)
        g = ctrl.gains
        P_L = rng.normal(0, 1500, 3) + dyn.gravity(q) / dyn.dxdq(q)
        P1, P2 = _pressures(nominal, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        integ = rng.normal(0, 1e-4, 3)
        ctrl.state.integ[:] = integ
        u = ctrl.update(t, meas)
        assert np.all(np.abs(u) < 10.0), u
        e = R[0] - q
        v = R[1] + g.kp * e + g.ki * integ + g.kd * (R[1] - qd)
        x, J = dyn.cylinder_x(q), dyn.dxdq(q)
        Cv = p.A1 ** 2 / (p.Vh1 + p.A1 * x) + p.A2 ** 2 / (p.Vh2 - p.A2 * x)
        F_set = (dyn.gravity(q) + np.diag(dyn.mass_matrix(q)) * R[2]) / J
        want = p.beta_e * Cv * J * (v - qd) + g.kpress * (F_set - P_L)
        np.testing.assert_allclose(_load_force_rate(nominal, u, q, qd, P1, P2), want, rtol=1e-8,
                                   atol=1e-8 * np.abs(want).max())
        np.testing.assert_allclose(ctrl.state.integ, integ + DT * e, rtol=1e-12)


# ------------------------------------------------------------------------------------- adaptation
@pytest.mark.parametrize("controller", ["observer", "overparam"])
def test_step1_adaptation_cancels_the_parameter_error(nominal, controller):
    """Eq. (24) / (36) for theta^ = [m_L, T_n] (m_L by the paper's law, ``payload_estimator="gradient"``):
    with V2 = 1/2 z2' M z2 + 1/2 theta~' Gamma^-1 theta~ the
    parameter-error terms of V2-dot cancel: z2' (M z2-dot + C z2 - dx/dq z3 + (K2 + K_s2) z2) (from the
    true arm, = -z2' phi2 theta~) plus theta~' Gamma^-1 theta^-dot (from the kernel's update) is zero."""
    dyn, chain = nominal.dynamics, nominal.dynamics.chain
    rng = np.random.default_rng(17)
    for t, R, q, qd, _ in _states(rng):
        m, T = rng.uniform(5, 40), rng.uniform(-40, 40, 3)
        ctrl = make_controller(controller, nominal, DT, payload_estimator="gradient")   # the paper's law for m_L
        g = ctrl.gains
        Gamma = g.Gamma if controller == "observer" else g.Gamma_theta
        th = np.r_[rng.uniform(5, 40), rng.uniform(-60, 60, 3)]
        P_L = virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2) + rng.normal(0, 200, 3)
        P1, P2 = _pressures(nominal, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        ctrl.state.theta[:] = th
        if controller == "observer":
            ctrl.state.ydr[:] = qd
        ctrl.update(t, meas)
        th_rate = (ctrl.state.theta - th) / DT
        qdd = _true_arm(nominal, m, T)(q, qd, P_L)
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z2dot = qdd - (R[2] - g.k1 * (qd - R[1]))
        z3 = P_L - virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2)
        model_error = z2 @ (dyn.mass_matrix(q, m) @ z2dot + dyn.coriolis(q, qd, m) @ z2 - dyn.dxdq(q) * z3
                            + (g.K2 + g.Ks2) * z2)
        adaptation = (th - np.r_[m, T]) @ (th_rate / Gamma)
        assert abs(model_error) > 1e-3   # the check has something to cancel
        assert model_error + adaptation == pytest.approx(0.0, abs=1e-7 * abs(model_error)), (model_error, adaptation)


def test_observer_adaptation_cancels_the_parameter_error(nominal):
    """Eq. (17) as read here: with V_o = 1/2 e_o2' M e_o2 + 1/2 theta~_o' Gamma_o^-1 theta~_o (theta~_o =
    theta-bar - theta) and no gain term (K_o2 = k_os = 0), e_o2' (M e_o2-dot + C e_o2) (from the true arm and
    the observer's yddot_r) plus theta~_o' Gamma_o^-1 theta-bar-dot (the kernel's update) is zero."""
    dyn = nominal.dynamics
    rng = np.random.default_rng(18)
    for t, R, q, qd, _ in _states(rng):
        m, T = rng.uniform(5, 40), rng.uniform(-40, 40, 3)
        ctrl = make_controller("observer", nominal, DT, Ko2=(0.0, 0.0, 0.0), kos=(0.0, 0.0, 0.0),
                               payload_estimator="gradient")
        P_L = rng.normal(0, 1500, 3) + dyn.gravity(q, m) / dyn.dxdq(q)
        P1, P2 = _pressures(nominal, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        s = ctrl.state
        ydr, tb = qd + rng.normal(0, 0.02, 3), np.r_[rng.uniform(5, 40), rng.uniform(-60, 60, 3)]
        s.ydr[:], s.theta_bar[:] = ydr, tb
        ctrl.update(t, meas)
        yddr, tb_rate = (s.ydr - ydr) / DT, (s.theta_bar - tb) / DT
        e = qd - ydr
        qdd = _true_arm(nominal, m, T)(q, qd, P_L)
        model_error = e @ (dyn.mass_matrix(q, m) @ (qdd - yddr) + dyn.coriolis(q, qd, m) @ e)
        adaptation = (tb - np.r_[m, T]) @ (tb_rate / ctrl.gains.Gamma_o)
        assert abs(model_error) > 1e-3
        assert model_error + adaptation == pytest.approx(0.0, abs=1e-7 * abs(model_error)), (model_error, adaptation)


def test_independent_adaptation_cancels_the_parameter_error(nominal):
    """Independent ARC on its own design model J_i qdd_i = x'_i P_Li - d_i (module docstring): per joint
    z2 (J z2-dot + k2 z2 - x' z3) (= -z2 phi2' theta~) plus theta~' Gamma^-1 theta^-dot is zero."""
    rng = np.random.default_rng(19)
    for t, R, q, qd, _ in _states(rng):
        ctrl = make_controller("independent", nominal, DT)
        g = ctrl._gains
        ctrl.reset(0.0, Measurement(q, qd, np.full(3, 3e6), np.full(3, 3e6), R))
        th = ctrl.state.theta
        th[:] = _independent_estimates(ctrl, rng)
        th0 = th.copy()
        true = _independent_estimates(ctrl, rng)
        P_Ld = np.array([_independent_P(ctrl, q, qd, R, th0, i) for i in range(3)])
        P_L = P_Ld + rng.normal(0, 200, 3)
        P1, P2 = _pressures(nominal, P_L, rng)
        ctrl.update(t, Measurement(q, qd, P1, P2, R))
        rate = (th - th0) / DT
        _, xp, _ = cylinder_kinematics(q, ctrl.fit)
        for i in range(3):
            qdd = (xp[i] * P_L[i] - true[3 + i]) / true[i]
            z2 = qd[i] - R[1, i] + g["k1"] * (q[i] - R[0, i])
            z2dot = qdd - (R[2, i] - g["k1"] * (qd[i] - R[1, i]))
            model_error = z2 * (true[i] * z2dot + g["k2"][i] * z2 - xp[i] * (P_L[i] - P_Ld[i]))
            adaptation = sum((th0[j] - true[j]) * rate[j] / g["gamma"][j] for j in (i, 3 + i))
            assert model_error + adaptation == pytest.approx(0.0, abs=1e-7 * abs(model_error)), (t, i)


def test_independent_inertia_rates_decrease_and_use_the_previous_velocity(nominal):
    """The J law (module docstring): rate_J = -gamma_J / (1 + t/T) qdd_r(qd_k-1) z2(qd_k) with t = samples dt,
    the d law -gamma_d z2 unchanged; by hand at a state where no projection is active."""
    rng = np.random.default_rng(23)
    t, R, q, qd, _ = next(_states(rng))
    T = 0.7
    ctrl = make_controller("independent", nominal, DT, j_settle=T)
    g = ctrl._gains
    P1, P2 = _pressures(nominal, rng.normal(0, 1500, 3), rng)
    _start(ctrl, q, qd, P1, P2, R)
    qd_prev = qd + rng.normal(0, 2e-2, 3)
    ctrl.state.qd_prev[:] = qd_prev
    ctrl.state.samples[0] = 1234.0
    th0 = ctrl.state.theta.copy()
    ctrl.update(t, Measurement(q, qd, P1, P2, R))
    rate = (ctrl.state.theta - th0) / DT
    z2 = qd - R[1] + g["k1"] * (q - R[0])
    qdd_r_prev = R[2] - g["k1"] * (qd_prev - R[1])
    want_J = -g["gamma"][:3] / (1.0 + 1234 * DT / T) * qdd_r_prev * z2
    np.testing.assert_allclose(rate[:3], want_J, rtol=1e-6)
    np.testing.assert_allclose(rate[3:], -g["gamma"][3:] * z2, rtol=1e-9)
    np.testing.assert_array_equal(ctrl.state.qd_prev, qd)
    assert ctrl.state.samples[0] == 1235.0


@pytest.mark.parametrize("j_regressor, bias", [("measured", 1.0), ("delayed", 0.0)])
def test_independent_inertia_law_noise_bias(nominal, j_regressor, bias):
    """White velocity noise n (sigma) on a perfectly tracked rest: with this sample's qd in the J regressor
    E[rate_J] = gamma_J k1 sigma^2 (qdd_r holds -k1 n, z2 holds n: J^ climbs); with the previous sample's
    it is 0. Mean over N samples against its standard error, k1 sigma^2 sqrt(2 / N) (constant rates)."""
    rng = np.random.default_rng(24)
    R = REF.evaluate(0.0)                   # at rest: qd_d = qdd_d = 0
    sigma, N = 5e-3, 4000
    ctrl = make_controller("independent", nominal, DT, j_regressor=j_regressor, j_settle=float("inf"))
    k1, gamma = ctrl._gains["k1"], ctrl._gains["gamma"]
    P1, P2 = _pressures(nominal, np.zeros(3), rng)
    _start(ctrl, R[0].copy(), R[1].copy(), P1, P2, R)
    th0 = ctrl.state.theta.copy()
    rates = np.empty((N, 3))
    for k in range(N):
        ctrl.state.theta[:] = th0           # no drift of the estimates, no projection
        ctrl.update(0.0, Measurement(R[0].copy(), R[1] + sigma * rng.standard_normal(3), P1, P2, R))
        rates[k] = (ctrl.state.theta[:3] - th0[:3]) / DT
    scaled = rates.mean(axis=0) / (gamma[:3] * k1 * sigma ** 2)
    np.testing.assert_allclose(scaled, bias, atol=5 * np.sqrt(2.0 / N))


@pytest.mark.parametrize("controller", ["observer", "overparam"])
def test_ls_payload_estimate_is_followed_once_trusted(nominal, controller):
    """payload_estimator="ls": while the estimator's sqrt(P_mm) is above ls_gate the law's m_L keeps the
    paper's law; once below, m_L moves to the estimate, at most ls_rate kg/s, and (observer) the observer's
    own m_L is the law's."""
    rng = np.random.default_rng(22)
    t, R, q, qd, _ = next(_states(rng))
    ctrl = make_controller(controller, nominal, DT, payload_estimator="ls", ls_rate=500.0)
    P1, P2 = _pressures(nominal, rng.normal(0, 1500, 3), rng)
    meas = _start(ctrl, q, qd, P1, P2, R)
    est = ctrl.state.est
    ref = make_controller(controller, nominal, DT, payload_estimator="gradient")
    _start(ref, q, qd, P1, P2, R)
    ctrl.update(t, meas)
    ref.update(t, meas)
    assert est.P[0, 0] > ctrl.gains.ls_gate ** 2               # one sample: not trusted yet
    np.testing.assert_array_equal(ctrl.state.theta, ref.state.theta)
    for target, start in ((20.0, 10.0), (10.2, 10.0)):        # trusted: far (rate-limited) and near (one step)
        est.P[:, :] = np.eye(10) * 1e-6
        est.theta[0] = target
        est.theta_u[0] = target
        ctrl.state.theta[0] = start
        ctrl.update(t, meas)
        moved = ctrl.state.theta[0] - start
        # the estimator moves a little with the new sample; the law follows it to within its rate limit
        assert moved == pytest.approx(min(est.theta[0] - start, 500.0 * DT), abs=1e-9), (target, moved)
        if controller == "observer":
            assert ctrl.state.theta_bar[0] == ctrl.state.theta[0]


# ------------------------------------------------------------------------------------- projection
def _estimates(ctrl):
    """(estimate arrays of the kernel state, their bounds) of an adaptive controller."""
    if ctrl.name == "observer":
        lo, hi = ctrl.theta_bounds[:4].T
        return [(ctrl.state.theta, lo, hi), (ctrl.state.theta_bar, lo, hi)]
    if ctrl.name == "overparam":
        lo, hi = ctrl.theta_bounds[:4].T
        return [(ctrl.state.theta, lo, hi), (ctrl.state.beta, BETA_MIN, BETA_MAX)]
    return [(ctrl.state.theta, *ctrl.theta_bounds.T)]


@pytest.mark.parametrize("controller", ["observer", "overparam", "independent"])
def test_estimates_pushed_against_their_bounds_stay_inside(nominal, controller):
    """Every estimate a hair (1e-9 of its range) inside one of its bounds, picked at random, and large
    tracking and observer errors so that the rates are large: after one sample every estimate is inside its
    bounds (Yao & Tomizuka's projection; a rate that pushes past a bound moves the estimate to it at most)."""
    rng = np.random.default_rng(20)
    moved = 0
    for t, R, q, qd, _ in _states(rng):
        for _ in range(4):
            ctrl = make_controller(controller, nominal, DT)
            qq, vv = q + rng.normal(0, 5e-3, 3), qd + rng.normal(0, 0.2, 3)
            P1, P2 = _pressures(nominal, rng.normal(0, 1500, 3), rng)
            meas = _start(ctrl, qq, vv, P1, P2, R)
            before = []
            for arr, lo, hi in _estimates(ctrl):
                arr[:] = np.where(rng.random(arr.shape) < 0.5, hi - 1e-9 * (hi - lo), lo + 1e-9 * (hi - lo))
                before.append(arr.copy())
            if controller == "observer":
                ctrl.state.ydr[:] = vv + rng.normal(0, 0.05, 3)
            ctrl.update(t, meas)
            for (arr, lo, hi), old in zip(_estimates(ctrl), before):
                assert np.all(arr >= lo) and np.all(arr <= hi), (arr - lo, hi - arr)
                moved += np.count_nonzero(arr != old)
    assert moved > 0
