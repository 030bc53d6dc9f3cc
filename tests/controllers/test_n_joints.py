"""The controllers on machines of n != 3 joints, and their n = 3 forms against the paper arm's.

hydroarc's model builder cannot make a machine of other than 3 joints yet, so the machines here are built
by hand as the analytic model's own arrays (a :class:`~hydroarc_mj.arm.dynamics.Chain`, see
``chain_from_model`` for what each holds) with hand-made hydraulics: a planar 2-joint boom and stick
(the boom cylinder on the world), and a 4-joint swing, boom, stick and bucket, whose bucket is a rotary
hydraulic motor (fixed chamber volumes, x = the shaft angle) where the Chain has motors, else a cylinder.
The link, mass and pin numbers are the paper arm's (docs/reference-arm.md).

On them every controller is built by name, through its constructor, and its compiled law is checked as
tests/controllers/test_control_laws.py and test_coordinated_arc.py check it on the paper arm: the partial
derivatives of P_Ld against central differences, step 1 cancelling the exact model, each step 2 giving
its designed z3 dynamics through the plant's pressure equations (eq. 5 written out here, with the
chamber volumes of a cylinder or a motor), the adaptation laws cancelling their parameter errors, the
PID's load flow, the least-squares estimator on exact data, the projection; then the option checks (the
lengths, the joint names in the messages, the documented defaults on n != 3 joints) and the n = 3 forms
(search spaces, names, bounds) against the paper arm's constants.
"""

from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit

from hydroarc_controllers import independent, observer, overparam, payload_estimator
from hydroarc_controllers.arc_core import (
    step1_regressor,
    virtual_control,
    virtual_control_jacobians,
    virtual_control_rate,
)
from hydroarc_controllers.common import per_joint_default
from hydroarc_controllers.gain_sets import committed_gain_sets, tuned_file, tuned_records
from hydroarc_controllers.independent import cylinder_kinematics, desired_load_force
from hydroarc_controllers.observer import observer_accel
from hydroarc_controllers.overparam import adjugate_model, beta_of, step2_overparam
from hydroarc_mj.arm.dynamics import (
    ArmDynamics,
    Chain,
    cylinder_geometry,
    det_adj_terms,
    loop_fields,
    mass_matrix_terms,
    rigid_body_terms,
    solve3,
)
from hydroarc_mj.arm.hydraulics import chamber_flows
from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Measurement, NominalHydraulics, NominalModel, nominal_model

DT = 1e-3
H = 1e-6
MOTORS = "motor_joint" in Chain._fields
CONTROLLERS = ("pid", "backstepping", "independent", "observer", "overparam")

# link: parent, origin in the parent frame, joint axis, mass, COM, range, pins (base body, base pin, rod body,
# rod pin; None: a rotary motor on the joint)
BOOM = dict(pos=(0.0, 0.0, 0.3683), axis=(0, -1, 0), mass=24.94, com=(0.45, 0.0, 0.02), rng=(-0.35, 0.7),
            base=(0.0906, 0.0, 0.0303), rod=(0.55, 0.0, 0.0))
STICK = dict(pos=(0.9906, 0.0, 0.0), axis=(0, -1, 0), mass=19.68, com=(0.35, 0.0, 0.0), rng=(-2.27, -0.87),
             base=(0.4594, 0.0, 0.1424), rod=(-0.1932, 0.0, 0.0518))
SWING = dict(pos=(0.0, 0.0, 0.0), axis=(0, 0, 1), mass=22.98, com=(0.05, 0.0, 0.2), rng=(-0.785, 0.785),
             base=(0.0, -0.5, 0.1), rod=(0.22, 0.0, 0.1))
BUCKET = dict(pos=(0.8001, 0.0, 0.0), axis=(0, -1, 0), mass=25.0, com=(0.2, 0.0, 0.03), rng=(-1.0, 1.0),
              base=None if MOTORS else (0.4, 0.0, 0.18), rod=(0.02, 0.0, 0.15))
TIP = {2: (0.8001, 0.0, 0.0), 4: (0.3, 0.0, 0.0)}   # the payload on the last link


def _machine(n):
    """(NominalModel, x range) of the 2- or 4-joint machine (module docstring)."""
    links, names = ([BOOM, STICK], ("boom", "stick")) if n == 2 else \
        ([SWING, BOOM, STICK, BUCKET], ("swing", "boom", "stick", "bucket"))
    nb = n + 1
    motor = np.array([link["base"] is None for link in links])
    pin_body = np.full((n, 2), -1, dtype=np.int64)
    pin_pos = np.zeros((n, 2, 3))
    for i, link in enumerate(links):
        if not motor[i]:
            pin_body[i] = (i - 1, i)      # base on the parent (-1: the world), rod on the link
            pin_pos[i] = (link["base"], link["rod"])
    fields = dict(parent=np.arange(-1, n, dtype=np.int64), pos=np.array([lk["pos"] for lk in links] + [TIP[n]], float),
                  rot=np.tile(np.eye(3), (nb, 1, 1)), mass=np.array([lk["mass"] for lk in links] + [0.0]),
                  com=np.array([lk["com"] for lk in links] + [(0.0, 0.0, 0.0)], float),
                  inertia=np.array([np.diag([0.1, 0.2 + 0.1 * k, 0.15]) * lk["mass"] / 10 for k, lk in enumerate(links)]
                                   + [np.zeros((3, 3))]),
                  jbody=np.arange(n, dtype=np.int64), jaxis=np.array([lk["axis"] for lk in links], float),
                  jpos=np.zeros((n, 3)), affects=np.array([[float(b >= j) for b in range(nb)] for j in range(n)]),
                  pin_body=pin_body, pin_pos=pin_pos, L0=np.zeros(n), gravity=np.array([0.0, 0.0, -9.81]), payload=n)
    if MOTORS:
        fields.update(motor_joint=np.where(motor, np.arange(n), -1).astype(np.int64), gear=np.where(motor, 1.0, 0.0))
    chain = Chain(**fields, **loop_fields(n))
    rng = np.array([lk["rng"] for lk in links])
    qs = np.linspace(rng[:, 0], rng[:, 1], 41)
    L = np.array([cylinder_geometry(chain, q)[0] for q in qs])
    chain = chain._replace(L0=np.where(motor, 0.0, L.min(axis=0) - 0.02))   # x >= 2 cm over the range
    dyn = ArmDynamics.__new__(ArmDynamics)      # the analytic model without a MuJoCo model behind it
    dyn.chain, dyn.params = chain, None
    xs = np.array([dyn.cylinder_x(q) for q in qs])
    A = np.where(motor, 5e-5, 2.0268e-3), np.where(motor, 5e-5, 1.0688e-3)   # motor: displacement [m^3/rad]
    hyd = NominalHydraulics(A1=A[0], A2=A[1], Vh1=np.where(motor, 1e-4, 5e-4),
                            Vh2=np.where(motor, 1e-4, 5e-4 + A[1] * xs.max(axis=0)),
                            kq1=np.where(motor, 4e-8, 3.5904e-8), kq2=np.where(motor, 4e-8, 3.7206e-8),
                            beta_e=2.7148e8, Ps=6.9e6, Pr=0.0, dP_laminar=1e4, u_max=10.0,
                            swept=np.where(motor, 0.0, 1.0))
    params = SimpleNamespace(coulomb_velocity=1e-3, valve_bandwidth_hz=0.0, valve_deadband=0.0,
                             valve_delay=0.0)   # an ideal valve
    return NominalModel(dyn, params, hyd, rng, joint_names=names)


@pytest.fixture(scope="module", params=[2, 4], ids=["2 joints", "4 joints"])
def machine(request):
    return _machine(request.param)


def _true_qdd(nom, m, T):
    dyn = nom.dynamics
    return lambda q, qd, P_L: np.linalg.solve(dyn.mass_matrix(q, m), dyn.dxdq(q) * P_L - dyn.bias(q, qd, m) + T)


def _load_force_rate(nom, u, q, qd, P1, P2):
    """dP_L/dt [N/s] of the valve command u by eq. (5) written out: dP1/dt = beta_e/V1 (Q1 - A1 xd), dP2/dt =
    beta_e/V2 (A2 xd - Q2), V1 = Vh1 + swept A1 x, V2 = Vh2 - swept A2 x (a motor's volumes fixed)."""
    h, dyn = nom.hydraulics, nom.dynamics
    x, xd = dyn.cylinder_x(q), dyn.dxdq(q) * qd
    out = np.empty(len(q))
    for i in range(len(q)):
        Q1, Q2 = chamber_flows(float(np.clip(u[i], -h.u_max, h.u_max)), P1[i], P2[i], h.kq1[i], h.kq2[i], h.Ps,
                               h.Pr, h.dP_laminar)
        V1, V2 = h.Vh1[i] + h.swept[i] * h.A1[i] * x[i], h.Vh2[i] - h.swept[i] * h.A2[i] * x[i]
        out[i] = h.A1[i] * h.beta_e / V1 * (Q1 - h.A1[i] * xd[i]) - h.A2[i] * h.beta_e / V2 * (h.A2[i] * xd[i] - Q2)
    return out


def _pressures(nom, P_L, rng):
    """P1, P2 in [0.3, 6.5] MPa with A1 P1 - A2 P2 = P_L."""
    h = nom.hydraulics
    lo = np.maximum(0.3e6, (h.A1 * 0.3e6 - P_L) / h.A2)
    hi = np.minimum(6.5e6, (h.A1 * 6.5e6 - P_L) / h.A2)
    assert np.all(lo < hi), P_L
    P2 = lo + rng.uniform(0.3, 0.7, len(P_L)) * (hi - lo)
    return (P_L + h.A2 * P2) / h.A1, P2


def _force_noise(nom, rng):
    """A z3-sized load-force error: 50 N on a cylinder, the same pressure difference on a motor (the light
    bucket's valve saturates with the paper arm tests' 200 N)."""
    return rng.normal(0, 2.5e4, nom.n_joints) * nom.hydraulics.A1


def _states(nom, rng, count=4):
    """(R, q, qd): a reference sample (4, n) and a state near it, |z2| >= 2e-3 rad/s on every joint."""
    n = nom.n_joints
    lo, hi = nom.joint_range.T
    for _ in range(count):
        R = np.array([lo + rng.uniform(0.2, 0.8, n) * (hi - lo), rng.normal(0, 0.3, n), rng.normal(0, 1.0, n),
                      rng.normal(0, 5.0, n)])
        sign = rng.choice([-1.0, 1.0], n)
        yield R, R[0] + sign * rng.uniform(0.0, 2e-5, n), R[1] + sign * rng.uniform(2e-3, 6e-3, n)


def _start(ctrl, q, qd, P1, P2, R):
    meas = Measurement(q, qd, P1, P2, R)
    ctrl.reset(0.0, meas)
    return meas


def _pld_rate(chain, q, v, th, R, dq, dv, dth, k1, K2, Ks2):
    def f(s):
        return virtual_control(chain, q + s * dq, v + s * dv, th + s * dth, R[0] + s * R[1], R[1] + s * R[2],
                               R[2] + s * R[3], k1, K2, Ks2)
    return (f(H) - f(-H)) / (2 * H)


def _pld_along(chain, R, k1, K2, Ks2):
    """P_Ld(q, qd, th, reference at t + s) as a function of (q, qd, th, s)."""
    def f(q, qd, th, s=0.0):
        return virtual_control(chain, q, qd, th, R[0] + s * R[1], R[1] + s * R[2], R[2] + s * R[3], k1, K2, Ks2)
    return f


def _det(dyn, q, m):
    return np.linalg.det(dyn.mass_matrix(q, m))


def _independent_P(ctrl, q, qd, R, th, i, dq=0.0, dqd=0.0, ds=0.0, dJ=0.0, dd=0.0):
    """The independent ARC's P_Ld of joint i with q_i, qd_i, t, J_i, d_i moved by the given amounts."""
    g, n = ctrl._gains, len(q)
    qq = q.copy()
    qq[i] += dq
    _, xp, xpp = cylinder_kinematics(qq, ctrl.fit)
    r = [R[0, i] + ds * R[1, i], R[1, i] + ds * R[2, i], R[2, i] + ds * R[3, i], R[3, i]]
    return desired_load_force(qq[i], qd[i] + dqd, *r, th[i] + dJ, th[n + i] + dd, xp[i], xpp[i], g["k1"],
                              g["k2"][i])[0]


def _check_z3(PL_rate, fd_rate, want):
    np.testing.assert_allclose(PL_rate - fd_rate, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def _theta(rng, n, m=(5.0, 25.0)):
    return np.r_[rng.uniform(*m), rng.uniform(-40, 40, n)]


# ----------------------------------------------------------------------------------- the machines
def test_the_machines_are_what_the_laws_take(machine):
    """M symmetric positive definite, dx/dq diagonal and away from 0, x in its stroke, the independent ARC's
    closed-form geometry (a motor's linear) equal to the analytic model's."""
    dyn, n = machine.dynamics, machine.n_joints
    fit = independent.fit_cylinders(dyn, machine.joint_range, machine.hydraulics.swept, machine.joint_names)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(*machine.joint_range.T)
        M = dyn.mass_matrix(q, 30.0)
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        dx = dyn.dxdq_full(q)
        np.testing.assert_allclose(dx - np.diag(np.diag(dx)), 0.0, atol=1e-14)   # round-off: both pins move
        assert np.all(np.abs(np.diag(dx)) > 0.05)
        x, xp, xpp = cylinder_kinematics(q, fit)
        np.testing.assert_allclose(x, dyn.cylinder_x(q), atol=1e-12)
        np.testing.assert_allclose(xp, dyn.dxdq(q), atol=1e-12)
        fd = (dyn.dxdq(q + H) - dyn.dxdq(q - H)) / (2 * H)
        np.testing.assert_allclose(xpp, fd, rtol=1e-6, atol=1e-8)
    assert np.count_nonzero(machine.hydraulics.swept == 0.0) == (1 if MOTORS and n == 4 else 0)


# ----------------------------------------------------------------------------------- step 1
def test_virtual_control_partials_match_central_differences(machine):
    chain, n = machine.dynamics.chain, machine.n_joints
    K1, K2, KS2 = 200.0, np.full(n, 250.0), np.full(n, 1500.0)
    rng = np.random.default_rng(1)
    for R, q, qd in _states(machine, rng, 3):
        th = _theta(rng, n)
        f = _pld_along(chain, R, K1, K2, KS2)
        Jq, Jqd, Jth, Jt = virtual_control_jacobians(chain, q, qd, th, R, K1, K2, KS2)
        assert Jq.shape == (n, n) and Jth.shape == (n, n + 1) and Jt.shape == (n,)
        h = 1e-6
        num_q = np.column_stack([(f(q + h * e, qd, th) - f(q - h * e, qd, th)) / (2 * h) for e in np.eye(n)])
        num_qd = np.column_stack([(f(q, qd + h * e, th) - f(q, qd - h * e, th)) / (2 * h) for e in np.eye(n)])
        num_th = np.column_stack([(f(q, qd, th + h * e) - f(q, qd, th - h * e)) / (2 * h) for e in np.eye(n + 1)])
        num_t = (f(q, qd, th, h) - f(q, qd, th, -h)) / (2 * h)
        for exact, num in ((Jq, num_q), (Jqd, num_qd), (Jth, num_th), (Jt, num_t)):
            np.testing.assert_allclose(exact, num, rtol=1e-6, atol=1e-6 * np.abs(exact).max())
        dq, dqd, dth = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n + 1)
        P, rate = virtual_control_rate(chain, q, qd, th, R[0], R[1], R[2], dq, dqd, dth, R[1], R[2], R[3], K1, K2, KS2)
        np.testing.assert_allclose(rate, Jq @ dq + Jqd @ dqd + Jth @ dth + Jt, rtol=1e-10,
                                   atol=1e-9 * np.abs(rate).max())


def test_step1_cancels_the_exact_model(machine):
    """theta^ = theta: M z2-dot + C z2 = dx/dq z3 - (K2 + Ks2) z2; phi2 theta~ is P_Lda's model error."""
    dyn, chain, n = machine.dynamics, machine.dynamics.chain, machine.n_joints
    K1, K2, KS2 = 200.0, np.linspace(200.0, 300.0, n), np.full(n, 1000.0)
    rng = np.random.default_rng(2)
    for R, q, qd in _states(machine, rng, 3):
        th = _theta(rng, n)
        PLd = virtual_control(chain, q, qd, th, R[0], R[1], R[2], K1, K2, KS2)
        z3, J = rng.normal(0, 50, n), dyn.dxdq(q)
        qdd = np.linalg.solve(dyn.mass_matrix(q, th[0]), J * (PLd + z3) - dyn.bias(q, qd, th[0]) + th[1:])
        z2 = qd - (R[1] - K1 * (q - R[0]))
        lhs = dyn.mass_matrix(q, th[0]) @ (qdd - (R[2] - K1 * (qd - R[1]))) + dyn.coriolis(q, qd, th[0]) @ z2
        np.testing.assert_allclose(lhs, J * z3 - (K2 + KS2) * z2, rtol=1e-9, atol=1e-9 * np.abs(lhs).max())
        phi, z2b = step1_regressor(chain, q, qd, R[0], R[1], R[2], K1)
        assert phi.shape == (n, n + 1)
        np.testing.assert_allclose(z2b, z2, rtol=1e-14)
        dth = rng.normal(0, 3, n + 1)
        dP = J * (virtual_control(chain, q, qd, th + dth, R[0], R[1], R[2], K1, K2, KS2) - PLd)
        np.testing.assert_allclose(dP, -phi @ dth, rtol=1e-9, atol=1e-9 * np.abs(dP).max())


# ----------------------------------------------------------------------------------- step 2
def test_backstepping_model_form_has_the_designed_z3_dynamics(machine):
    dyn, chain, n = machine.dynamics, machine.dynamics.chain, machine.n_joints
    rng = np.random.default_rng(3)
    for R, q, qd in _states(machine, rng):
        th = _theta(rng, n)
        # the paper arm's stick K2 on every joint, a tenth on the light bucket (the defaults, 12000, saturate
        # the valves at these random states)
        K2 = np.where(np.array(machine.joint_names) == "bucket", 400.0, 4000.0)
        ctrl = registry.make_controller("backstepping", machine, DT, theta=th, acceleration="model", K2=K2)
        g = ctrl.gains
        P_L = virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, np.zeros(n)) + _force_noise(machine, rng)
        P1, P2 = _pressures(machine, P_L, rng)
        u = ctrl.update(0.0, _start(ctrl, q, qd, P1, P2, R))
        assert u.shape == (n,) and np.all(np.abs(u) < 10.0), u
        qdd = _true_qdd(machine, th[0], th[1:])(q, qd, P_L)
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, np.zeros(n))
        fd = _pld_rate(chain, q, qd, th, R, qd, qdd, np.zeros(n + 1), g.k1, g.K2, np.zeros(n))
        _check_z3(_load_force_rate(machine, u, q, qd, P1, P2), fd, -dyn.dxdq(q) * z2 - g.K3 * z3)
        np.testing.assert_allclose(ctrl.state.z, [z2, z3], rtol=1e-9, atol=1e-12)


def test_observer_step2_and_acceleration(machine):
    """z3^-dot = -dx/dq z2 - (K3 + k_s3) z3^ (eqs. 19-23); with theta-bar = theta, ydot_r = qd and no gain
    term, eq. (18) is the forward dynamics."""
    dyn, chain, n = machine.dynamics, machine.dynamics.chain, machine.n_joints
    rng = np.random.default_rng(4)
    for R, q, qd in _states(machine, rng):
        ctrl = registry.make_controller("observer", machine, DT)
        g = ctrl.gains
        ydr, th = qd + rng.normal(0, 2e-3, n), _theta(rng, n)
        P_L = virtual_control(chain, q, ydr, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2) + _force_noise(machine, rng)
        P1, P2 = _pressures(machine, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        s = ctrl.state
        s.theta[:], s.theta_bar[:], s.ydr[:] = th, th + rng.normal(0, 1, n + 1), ydr
        s.y[:] = q + rng.normal(0, 1e-5, n)
        u = ctrl.update(0.0, meas)
        assert u.shape == (n,) and np.all(np.abs(u) < 10.0), u
        yddr, th_rate = (s.ydr - ydr) / DT, (s.theta - th) / DT
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, ydr, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2)
        fd = _pld_rate(chain, q, ydr, th, R, qd, yddr, th_rate, g.k1, g.K2, g.Ks2)
        _check_z3(_load_force_rate(machine, u, q, qd, P1, P2), fd, -dyn.dxdq(q) * z2 - (g.K3 + g.ks3) * z3)
        yddr, w, eo2 = observer_accel(chain, q, qd, qd.copy(), P_L, th, np.zeros(n), DT)
        qdd = _true_qdd(machine, th[0], th[1:])(q, qd, P_L)
        np.testing.assert_allclose(yddr, qdd, rtol=1e-10, atol=1e-10 * np.abs(qdd).max())
        np.testing.assert_allclose(w, dyn.coriolis_terms(q, qd)[1] @ qd + dyn.gravity_terms(q)[1]
                                   + dyn.mass_matrix_terms(q)[1] @ qdd, rtol=1e-10, atol=1e-12)


def test_overparam_step2_has_the_designed_z3_dynamics(machine):
    """The whole kernel with beta^ the true beta of a payload m and torques T (n (n + 1) of them):
    |M| z3-dot = -dx/dq z2 - 1/2 d|M|/dt z3 - I_c K3 z3, |M|, d|M|/dt and I_c from numpy."""
    dyn, chain, n = machine.dynamics, machine.dynamics.chain, machine.n_joints
    rng = np.random.default_rng(5)
    for R, q, qd in _states(machine, rng):
        m, T = rng.uniform(5, 30), rng.uniform(-20, 20, n)
        ctrl = registry.make_controller("overparam", machine, DT)
        g = ctrl.gains
        th = _theta(rng, n)
        P_L = virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2) + _force_noise(machine, rng)
        P1, P2 = _pressures(machine, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        ctrl.state.theta[:] = th
        ctrl.state.beta[:] = beta_of(np.r_[m, T])
        assert ctrl.state.beta.shape == (n * (n + 1),)
        u = ctrl.update(0.0, meas)
        assert u.shape == (n,) and np.all(np.abs(u) < 10.0), u
        th_rate = (ctrl.state.theta - th) / DT
        qdd = _true_qdd(machine, m, T)(q, qd, P_L)
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2)
        z3dot = _load_force_rate(machine, u, q, qd, P1, P2) - _pld_rate(chain, q, qd, th, R, qd, qdd, th_rate,
                                                                          g.k1, g.K2, g.Ks2)
        Idot = (_det(dyn, q + H * qd, m) - _det(dyn, q - H * qd, m)) / (2 * H)
        want = -dyn.dxdq(q) * z2 - 0.5 * Idot * z3 - _det(dyn, q, 0.0) * g.K3 * z3
        np.testing.assert_allclose(_det(dyn, q, m) * z3dot, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def test_overparam_step2_residual_is_linear_in_beta_error(machine):
    """The step-2 Lyapunov bracket is -I_c K3 z3 - phi3 (beta^ - beta) for any beta^ (eqs. 31-35), the true
    |M|, d|M|/dt, |M| qdd from numpy; and the coefficients of |M|, adj M those of numpy's det and adjugate."""
    dyn, chain, n = machine.dynamics, machine.dynamics.chain, machine.n_joints
    rng = np.random.default_rng(6)
    K3 = np.full(n, 200.0)
    lo, hi = overparam.beta_bounds(n)
    for _ in range(4):
        q, qd = rng.uniform(*machine.joint_range.T), rng.normal(0, 0.5, n)
        m, T = rng.uniform(0, 60), rng.uniform(-200, 200, n)
        beta_hat = rng.uniform(lo, hi)
        beta_hat[:n] = rng.uniform(0, 60) ** np.arange(1, n + 1)
        W, D = rng.normal(0, 1e4, (n, n)), rng.normal(0, 1e4, n)
        J = dyn.dxdq(q)
        JPL, Jz2, z3 = J * rng.normal(0, 3000, n), J * rng.normal(0, 0.01, n), rng.normal(0, 100, n)
        I, Idot, CG, Mbar = adjugate_model(chain, q, qd)
        assert I.shape == (n + 1,) and CG.shape == (n + 1, n) and Mbar.shape == (n, n, n)
        a, phi3 = step2_overparam(I, Idot, CG, Mbar, beta_hat, W, D, JPL, Jz2, z3, K3, np.zeros(n))
        assert phi3.shape == (n, n * (n + 1))
        M = dyn.mass_matrix(q, m)
        Itrue = np.linalg.det(M)
        np.testing.assert_allclose(I @ m ** np.arange(n + 1), Itrue, rtol=1e-12)
        np.testing.assert_allclose(np.tensordot(m ** np.arange(n), Mbar, 1), Itrue * np.linalg.inv(M), rtol=1e-10,
                                   atol=1e-12 * Itrue * np.abs(np.linalg.inv(M)).max())
        Idot_true = (_det(dyn, q + H * qd, m) - _det(dyn, q - H * qd, m)) / (2 * H)
        Iqdd = Itrue * np.linalg.solve(M, JPL - dyn.bias(q, qd, m) + T)
        bracket = Jz2 + 0.5 * Idot_true * z3 + Itrue * (a - D) - W @ Iqdd
        expect = -I[0] * K3 * z3 - phi3 @ (beta_hat - beta_of(np.r_[m, T]))
        np.testing.assert_allclose(bracket, expect, rtol=1e-6, atol=1e-7 * np.abs(bracket).max())


def test_independent_step2_and_adaptation(machine):
    """dP_L/dt = dP_Ldc - x' z2 - k3 z3 per joint (module docstring; partials by central differences of
    P_Ld), and z2 (J z2-dot + k2 z2 - x' z3) + theta~' Gamma^-1 theta^-dot = 0 on the design model."""
    n = machine.n_joints
    rng = np.random.default_rng(7)
    for R, q, qd in _states(machine, rng, 3):
        ctrl = registry.make_controller("independent", machine, DT)
        g = ctrl._gains
        ctrl.reset(0.0, Measurement(q, qd, np.full(n, 3e6), np.full(n, 3e6), R))
        th = ctrl.state.theta
        assert th.shape == (2 * n,) and ctrl.theta_bounds.shape == (2 * n, 2)
        th[:] = np.r_[th[:n] * rng.uniform(0.7, 2.0, n), th[n:] + rng.uniform(-20, 20, n)]
        th0, true = th.copy(), np.r_[th[:n] * rng.uniform(0.7, 2.0, n), th[n:] + rng.uniform(-20, 20, n)]
        _, xp, xpp = cylinder_kinematics(q, ctrl.fit)
        P_Ld = np.array([_independent_P(ctrl, q, qd, R, th0, i) for i in range(n)])
        P_L = P_Ld + _force_noise(machine, rng)
        P1, P2 = _pressures(machine, P_L, rng)
        u = ctrl.update(0.0, Measurement(q, qd, P1, P2, R))
        assert u.shape == (n,) and np.all(np.abs(u) < 10.0), u
        rate = (th - th0) / DT
        got = _load_force_rate(machine, u, q, qd, P1, P2)
        for i in range(n):
            qdd_hat = (xp[i] * P_L[i] - th0[n + i]) / th0[i]
            steps = dict(dq=H * qd[i], dqd=H * qdd_hat, ds=H, dJ=H * rate[i], dd=H * rate[n + i])
            dPc = sum((_independent_P(ctrl, q, qd, R, th0, i, **{k: v})
                       - _independent_P(ctrl, q, qd, R, th0, i, **{k: -v})) / 2 for k, v in steps.items()) / H
            z2 = qd[i] - R[1, i] + g["k1"] * (q[i] - R[0, i])
            want = dPc - xp[i] * z2 - g["k3"][i] * (P_L[i] - P_Ld[i])
            assert got[i] == pytest.approx(want, rel=1e-6, abs=1e-6 * abs(dPc)), i
            qdd = (xp[i] * P_L[i] - true[n + i]) / true[i]
            z2dot = qdd - (R[2, i] - g["k1"] * (qd[i] - R[1, i]))
            model_error = z2 * (true[i] * z2dot + g["k2"][i] * z2 - xp[i] * (P_L[i] - P_Ld[i]))
            adaptation = sum((th0[j] - true[j]) * rate[j] / g["gamma"][j] for j in (i, n + i))
            assert model_error + adaptation == pytest.approx(0.0, abs=1e-7 * abs(model_error)), i


def test_pid_command_is_the_documented_load_flow(machine):
    dyn, h, n = machine.dynamics, machine.hydraulics, machine.n_joints
    rng = np.random.default_rng(8)
    for R, q, qd in _states(machine, rng):
        ctrl = registry.make_controller("pid", machine, DT)
        g = ctrl.gains
        P_L = _force_noise(machine, rng) * 20 + dyn.gravity(q) / dyn.dxdq(q)
        P1, P2 = _pressures(machine, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        integ = rng.normal(0, 1e-4, n)
        ctrl.state.integ[:] = integ
        u = ctrl.update(0.0, meas)
        assert u.shape == (n,) and np.all(np.abs(u) < 10.0), u
        e = R[0] - q
        v = R[1] + g.kp * e + g.ki * integ + g.kd * (R[1] - qd)
        x, J = dyn.cylinder_x(q), dyn.dxdq(q)
        Cv = h.A1 ** 2 / (h.Vh1 + h.swept * h.A1 * x) + h.A2 ** 2 / (h.Vh2 - h.swept * h.A2 * x)
        F_set = (dyn.gravity(q) + np.diag(dyn.mass_matrix(q)) * R[2]) / J
        want = h.beta_e * Cv * J * (v - qd) + g.kpress * (F_set - P_L)
        np.testing.assert_allclose(_load_force_rate(machine, u, q, qd, P1, P2), want, rtol=1e-8,
                                   atol=1e-8 * np.abs(want).max())
        np.testing.assert_allclose(ctrl.state.integ, integ + DT * e, rtol=1e-12)


# ----------------------------------------------------------------------------------- adaptation
@pytest.mark.parametrize("controller", ["observer", "overparam"])
def test_step1_adaptation_cancels_the_parameter_error(machine, controller):
    dyn, chain, n = machine.dynamics, machine.dynamics.chain, machine.n_joints
    rng = np.random.default_rng(9)
    for R, q, qd in _states(machine, rng, 3):
        m, T = rng.uniform(5, 40), rng.uniform(-40, 40, n)
        ctrl = registry.make_controller(controller, machine, DT, payload_estimator="gradient")
        g = ctrl.gains
        Gamma = g.Gamma if controller == "observer" else g.Gamma_theta
        th = _theta(rng, n)
        P_L = virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2) + _force_noise(machine, rng)
        P1, P2 = _pressures(machine, P_L, rng)
        meas = _start(ctrl, q, qd, P1, P2, R)
        ctrl.state.theta[:] = th
        if controller == "observer":
            ctrl.state.ydr[:] = qd
        ctrl.update(0.0, meas)
        th_rate = (ctrl.state.theta - th) / DT
        qdd = _true_qdd(machine, m, T)(q, qd, P_L)
        z2 = qd - (R[1] - g.k1 * (q - R[0]))
        z3 = P_L - virtual_control(chain, q, qd, th, R[0], R[1], R[2], g.k1, g.K2, g.Ks2)
        model_error = z2 @ (dyn.mass_matrix(q, m) @ (qdd - (R[2] - g.k1 * (qd - R[1]))) + dyn.coriolis(q, qd, m) @ z2
                            - dyn.dxdq(q) * z3 + (g.K2 + g.Ks2) * z2)
        adaptation = (th - np.r_[m, T]) @ (th_rate / Gamma)
        assert abs(model_error) > 1e-4
        assert model_error + adaptation == pytest.approx(0.0, abs=1e-7 * abs(model_error))


def test_estimator_finds_the_parameters_on_exact_data(machine):
    """The least-squares estimator (1 + 3 n parameters) on exact data of the rigid model with friction
    (test_payload_estimator.py's check on the paper arm, 2 s of a smooth motion)."""
    dyn, n, v_c = machine.dynamics, machine.n_joints, 1e-3
    lo, hi = observer.step1_bounds(n)
    g = payload_estimator.estimator_gains(DT, lo, hi, v_c)
    s = payload_estimator.estimator_state(np.zeros(n + 1), g)
    assert s.theta.shape == (1 + 3 * n,) and s.filt.shape == (payload_estimator.ROWS, n)
    theta = np.r_[23.0, np.linspace(12.0, -30.0, n), np.full(n, 40.0), np.full(n, 250.0)]
    m, T, Fc, b = theta[0], theta[1:n + 1], theta[n + 1:2 * n + 1], theta[2 * n + 1:]
    t = np.arange(0.0, 2.0, DT)
    mid, amp = machine.joint_range.mean(axis=1), 0.3 * np.ptp(machine.joint_range, axis=1)
    env = np.minimum(t / 0.5, 1.0)[:, None]
    q = mid + amp * (6 * env ** 5 - 15 * env ** 4 + 10 * env ** 3) * np.sin(np.linspace(1.3, 2.3, n) * t[:, None])
    qd, chain = np.gradient(q, DT, axis=0), dyn.chain
    qdd = np.gradient(qd, DT, axis=0)
    for k in range(t.size):
        J = dyn.dxdq(q[k])
        xd = J * qd[k]
        tau = (dyn.mass_matrix(q[k], m) @ qdd[k] + dyn.bias(q[k], qd[k], m) - T + J * (Fc * np.tanh(xd / v_c) + b * xd))
        Mc, ML, Cc, CL, Gc, GL, x, dx = rigid_body_terms(chain, q[k], qd[k])
        payload_estimator.estimator_update(g, s, Mc, ML, Cc, CL, Gc, GL, dx, qd[k], tau / J)
    np.testing.assert_allclose(s.theta[0], m, atol=0.02)
    np.testing.assert_allclose(s.theta[1:n + 1], T, atol=0.5)
    assert payload_estimator.excitation(s.info, s.count) > 0.1


@pytest.mark.parametrize("controller", ["observer", "overparam", "independent"])
def test_estimates_stay_in_bounds_and_theta_writer(machine, controller):
    """Estimates a hair inside a bound, large errors: after one sample every estimate is inside its bounds;
    the kernel's theta writer gives theta_hat, named by theta_names."""
    n = machine.n_joints
    rng = np.random.default_rng(10)
    for R, q, qd in _states(machine, rng, 2):
        ctrl = registry.make_controller(controller, machine, DT)
        P1, P2 = _pressures(machine, _force_noise(machine, rng), rng)
        meas = _start(ctrl, q + rng.normal(0, 5e-3, n), qd + rng.normal(0, 0.2, n), P1, P2, R)
        b = ctrl.theta_bounds
        assert len(ctrl.theta_names) == len(ctrl.theta_hat) == len(b)
        arrays = {"observer": ("theta", "theta_bar"), "overparam": ("theta", "beta"), "independent": ("theta",)}
        k = 0
        for name in arrays[controller]:
            arr = getattr(ctrl.state, name)
            lo, hi = b[k:k + arr.size].T
            arr[:] = np.where(rng.random(arr.size) < 0.5, hi - 1e-9 * (hi - lo), lo + 1e-9 * (hi - lo))
            k += arr.size
        ctrl.update(0.0, meas)
        th = ctrl.theta_hat
        assert np.all(th >= b[:, 0]) and np.all(th <= b[:, 1])
        kern = ctrl.kernel()
        out = np.full(th.size, np.nan)
        kern.theta(kern.state, out)
        np.testing.assert_array_equal(out, th)


# ----------------------------------------------------------------------------------- options
def test_theta_names_follow_the_joints(machine):
    n, names = machine.n_joints, machine.joint_names
    obs = registry.make_controller("observer", machine, DT)
    assert obs.theta_names[:n + 1] == ("m_L",) + tuple(f"T_{j}" for j in names)
    assert obs.theta_names[-3 * n:] == tuple(f"ls_{p}_{j}" for p in ("T", "Fc", "b") for j in names)
    ovp = registry.make_controller("overparam", machine, DT)
    assert ovp.theta_names[n + 1:n + 1 + n * (n + 1)] == overparam.beta_names(n)
    assert registry.make_controller("independent", machine, DT).theta_names == tuple(
        f"{p}_{j}" for p in ("J", "d") for j in names)


@pytest.mark.parametrize("controller, option, value", [
    ("pid", "kp", [1.0, 2.0, 3.0]), ("backstepping", "K2", (1.0, 2.0, 3.0)), ("independent", "k3", [1.0] * 3),
    ("observer", "Ko2", (1.0,) * 3), ("overparam", "K3", (1.0,) * 3), ("observer", "Gamma", (1.0,) * 4),
    ("overparam", "Gamma_beta", (1.0,) * 12), ("independent", "gamma", (1.0,) * 6),
    ("backstepping", "theta", (0.0,) * 4), ("observer", "theta0", (0.0,) * 4)])
def test_the_paper_arms_lengths_are_refused_naming_the_joints(machine, controller, option, value):
    """A 3-joint option on another machine: a ValueError naming the option, the length it must have and the
    machine's joints (or the entries they make)."""
    n = machine.n_joints
    with pytest.raises(ValueError, match=option) as err:
        registry.make_controller(controller, machine, DT, **{option: value})
    msg = str(err.value)
    assert any(s in msg for s in (f"({n},)", f"({n + 1},)", f"({n * (n + 1)},)", f"or {n} finite", f"{2 * n} finite"))
    assert machine.joint_names[-1] in msg or "beta_" in msg, msg


def test_defaults_on_other_machines_are_the_median_rule(machine):
    """Each per-joint default on n != 3 joints: n copies of the median of the paper arm's three (the payload
    entries of the 1 + n vectors kept); the overparametrizing ARC's Gamma_beta by its own rule."""
    n = machine.n_joints
    med = lambda v: np.full(n, np.median(v))
    obs = registry.make_controller("observer", machine, DT).gains
    np.testing.assert_array_equal(obs.K2, med(observer.PAPER_GAINS["K2"]))
    np.testing.assert_array_equal(obs.Ks2, med(observer.ROBUST_GAINS["Ks2"]))
    np.testing.assert_array_equal(obs.Gamma, np.r_[observer.GAMMA_MASS, med(observer.GAMMA_T)])
    np.testing.assert_array_equal(obs.Gamma_o, np.r_[100.0, med((200.0, 300.0, 400.0))])
    ovp = registry.make_controller("overparam", machine, DT).gains
    np.testing.assert_array_equal(ovp.K3, med(overparam.PAPER_GAINS["K3"]))
    gb = overparam.default_gamma_beta(n)
    np.testing.assert_array_equal(ovp.Gamma_beta, gb)
    np.testing.assert_allclose(gb[:n], overparam.GAMMA_BETA[:min(n, 3)] + (2e2,) * (n == 4), rtol=1e-12)
    np.testing.assert_array_equal(gb[n:2 * n], 1e-7)
    pid = registry.make_controller("pid", machine, DT).gains
    np.testing.assert_array_equal(pid.kp, med((15.0, 20.0, 20.0)))
    ind = registry.make_controller("independent", machine, DT)
    np.testing.assert_array_equal(ind._gains["gamma"], np.r_[med((500.0, 500.0, 50.0)), med((5e4, 5e4, 1e4))])
    bs = registry.make_controller("backstepping", machine, DT).gains
    np.testing.assert_array_equal(bs.theta, np.zeros(n + 1))
    # one number for every joint, where an option takes it; a right-length vector as it is
    np.testing.assert_array_equal(registry.make_controller("pid", machine, DT, kp=7.0).gains.kp, np.full(n, 7.0))
    K2 = np.arange(1.0, n + 1)
    np.testing.assert_array_equal(registry.make_controller("backstepping", machine, DT, K2=K2).gains.K2, K2)
    # what a tuner on the machine starts from: the same numbers, by option
    assert registry.factory("observer").paper_default("Gamma_o", n) == (100.0,) + (300.0,) * n
    assert registry.factory("overparam").paper_default("Gamma_beta", n) == gb
    assert registry.factory("independent").paper_default("gamma", n) == tuple(ind._gains["gamma"])
    assert registry.factory("pid").paper_default("kp", n) == (20.0,) * n
    assert registry.factory("pid").paper_default("kp", 3) is registry.factory("pid").defaults["kp"]
    assert registry.factory("observer").paper_default("k1", n) is None


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_search_spaces(machine, controller):
    """n = 3: search_space_for is the class's search_space (the tuner's space on the paper arm unchanged);
    n joints: every per-joint range n entries, Gamma 1 + n, gamma 2 n, in the same order of options."""
    cls = registry.factory(controller)
    assert cls.search_space_for(nominal_model()) == cls.search_space
    space, n = cls.search_space_for(machine), machine.n_joints
    assert list(space) == list(cls.search_space)
    for option, g in space.items():
        size3 = cls.search_space[option].size
        want = {1: 1, 3: n, 4: n + 1, 6: 2 * n}[size3]
        assert g.size == want, option
        for bound in (g.low, g.high):
            assert not isinstance(bound, tuple) or len(bound) == want, option


def test_closed_chains_and_cross_coupled_actuators_are_refused(machine):
    import dataclasses

    closed = dataclasses.replace(machine, closed_chain=True)
    for name in CONTROLLERS:
        with pytest.raises(ValueError, match=f"controller '{name}'.*closed chain"):
            registry.make_controller(name, closed, DT)
    if machine.n_joints == 4:
        # the stick cylinder's base on the turret instead of the boom: its length moves with the boom too
        chain = machine.dynamics.chain
        dyn = ArmDynamics.__new__(ArmDynamics)
        dyn.chain, dyn.params = chain._replace(pin_body=np.array([[-1, 0], [0, 1], [0, 2], chain.pin_body[3]])), None
        coupled = dataclasses.replace(machine, dynamics=dyn)
        with pytest.raises(ValueError, match="actuator 3 to move with joint 'stick' alone"):
            registry.make_controller("observer", coupled, DT)


# ----------------------------------------------------------------------------------- the paper arm
def test_n3_forms_are_the_paper_arms():
    """The n-joint constructors of names, bounds and defaults give the paper arm's constants for n = 3."""
    assert observer.step1_bounds(3)[0].tolist() == observer.THETA_MIN.tolist()
    assert observer.step1_bounds(3)[1].tolist() == observer.THETA_MAX.tolist()
    lo, hi = overparam.beta_bounds(3)
    np.testing.assert_array_equal(lo, overparam.BETA_MIN)
    np.testing.assert_array_equal(hi, overparam.BETA_MAX)
    assert overparam.beta_names(3) == overparam.BETA_NAMES
    assert overparam.default_gamma_beta(3) is overparam.GAMMA_BETA
    assert payload_estimator.theta_names(JOINT_NAMES) == payload_estimator.THETA_NAMES
    assert payload_estimator.default_prior(3) == payload_estimator.DEFAULT_PRIOR
    f_lo, f_hi = payload_estimator.friction_bounds(3)
    np.testing.assert_array_equal(f_lo, payload_estimator.FRICTION_MIN)
    np.testing.assert_array_equal(f_hi, payload_estimator.FRICTION_MAX)
    assert independent.theta_names(JOINT_NAMES) == independent.THETA_NAMES
    assert independent.default_gamma(3) is independent.DEFAULT_GAMMA
    assert independent.grid_points(3) == 9
    assert per_joint_default((1.0, 2.0, 7.0), 3) == (1.0, 2.0, 7.0)
    m, T = 17.3, np.array([1.5, -2.25, 3.0])
    beta = beta_of(np.r_[m, T])
    np.testing.assert_array_equal(beta, np.concatenate([[m, m * m, m ** 3], T, m * T, m * m * T]))
    nom = nominal_model()
    for name in CONTROLLERS:
        ctrl = registry.make_controller(name, nom, DT)
        assert ctrl.theta_names == registry.factory(name).theta_names


def test_gain_sets_per_machine():
    """tuned_gains.toml is the paper arm's ("arm", the default); another machine's file is
    tuned_gains.<machine>.toml, and without one a controller has its paper set only."""
    assert tuned_file() == tuned_file("arm") == "tuned_gains.toml"
    assert tuned_file("excavator") == "tuned_gains.excavator.toml"
    assert tuned_records() is tuned_records("arm")
    for name in CONTROLLERS:
        cls = registry.factory(name)
        assert cls.gain_sets() == cls.gain_sets("arm") == committed_gain_sets(name)
        assert "tuned" in cls.gain_sets()
        assert cls.gain_sets("no_such_machine") == {"paper": {}}
    with pytest.raises(ValueError, match="machine name"):
        tuned_file("../arm")


# ----------------------------------------------------------------------------------- n = 3, bit for bit
# The pieces whose arithmetic the generalisation to n joints wrote as loops (sums over the joints and the
# powers of m_L taken from their first term), as the paper arm's code had them before, written out for 3
# joints: the generalised code must give their very bits (compiled here the same way, on this machine's BLAS).
@njit(cache=True)
def _step2_overparam_3(I, Idot, CG, Mbar, beta, W, D, JPL, Jz2, z3, K3, ks3):
    Ihat = I[0] + beta[0] * I[1] + beta[1] * I[2] + beta[2] * I[3]
    Idot_hat = Idot[0] + beta[0] * Idot[1] + beta[1] * Idot[2] + beta[2] * Idot[3]
    mb = Mbar[0] + beta[0] * Mbar[1] + beta[1] * Mbar[2]
    Iqdd = -(CG[0] + beta[0] * CG[1] + beta[1] * CG[2] + beta[2] * CG[3]) + mb @ JPL
    Iqdd += Mbar[0] @ beta[3:6] + Mbar[1] @ beta[6:9] + Mbar[2] @ beta[9:12]
    a_a = D + (W @ Iqdd - Jz2 - 0.5 * Idot_hat * z3 - I[0] * K3 * z3) / Ihat
    phi = np.zeros((3, 12))
    r = a_a - D
    for i in range(3):
        v = CG[i + 1].copy()
        if i < 2:
            v -= Mbar[i + 1] @ JPL
        col = I[i + 1] * r + 0.5 * Idot[i + 1] * z3 + W @ v
        phi[:, i] = col
    for blk in range(3):
        WM = W @ Mbar[blk]
        for j in range(3):
            phi[:, 3 + 3 * blk + j] = -WM[:, j]
    return a_a - ks3 * z3, phi


@njit(cache=True)
def _adjugate_terms_3(qd, Mc, ML, Mcc, MLc, Cc, CL, Gc, GL):
    I, Mbar = det_adj_terms(Mc, ML)
    Ic, _ = det_adj_terms(Mcc, MLc)
    Idot = Ic.imag / 1e-30
    cc = np.empty(3)
    cl = np.empty(3)
    for i in range(3):
        cc[i] = (Cc[i, 0] * qd[0] + Cc[i, 1] * qd[1] + Cc[i, 2] * qd[2]) + Gc[i]
        cl[i] = (CL[i, 0] * qd[0] + CL[i, 1] * qd[1] + CL[i, 2] * qd[2]) + GL[i]
    CG = np.zeros((4, 3))
    for d in range(3):
        for i in range(3):
            for j in range(3):
                CG[d, i] += Mbar[d, i, j] * cc[j]
                CG[d + 1, i] += Mbar[d, i, j] * cl[j]
    return I, Idot, CG, Mbar


@njit(cache=True)
def _rls_3(P, phi, theta_u, y):
    """The least-squares update of payload_estimator.estimator_update (no forgetting) for 3 equations."""
    n = theta_u.shape[0]
    PPhiT = np.zeros((n, 3))
    for i in range(n):
        for r in range(3):
            acc = 0.0
            for j in range(n):
                acc += P[i, j] * phi[r, j]
            PPhiT[i, r] = acc
    S = np.empty((3, 3))
    resid = np.empty(3)
    for r in range(3):
        acc = 0.0
        for j in range(n):
            acc += phi[r, j] * theta_u[j]
        resid[r] = y[r] - acc
        for c in range(3):
            acc = 0.0
            for j in range(n):
                acc += phi[r, j] * PPhiT[j, c]
            S[r, c] = acc + (1.0 if r == c else 0.0)
    Sinv = np.empty((3, 3))
    e = np.zeros(3)
    for j in range(3):
        e[:] = 0.0
        e[j] = 1.0
        Sinv[:, j] = solve3(S, e)
    K = np.empty((n, 3))
    for i in range(n):
        for c in range(3):
            K[i, c] = PPhiT[i, 0] * Sinv[0, c] + PPhiT[i, 1] * Sinv[1, c] + PPhiT[i, 2] * Sinv[2, c]
    for i in range(n):
        theta_u[i] += K[i, 0] * resid[0] + K[i, 1] * resid[1] + K[i, 2] * resid[2]
    for i in range(n):
        for j in range(i, n):
            v = P[i, j] - (K[i, 0] * PPhiT[j, 0] + K[i, 1] * PPhiT[j, 1] + K[i, 2] * PPhiT[j, 2])
            P[i, j] = v
            P[j, i] = v
    info = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            info[i, j] += phi[0, i] * phi[0, j] + phi[1, i] * phi[1, j] + phi[2, i] * phi[2, j]
    return info


def test_paper_arm_laws_are_bit_for_bit_the_3_joint_forms():
    """On the paper arm, at random states: the overparametrizing ARC's adjugate model and step 2 and the
    least-squares update give the bits of their 3-joint forms above."""
    nom = nominal_model()
    chain = nom.dynamics.chain
    rng = np.random.default_rng(40)
    lo, hi = overparam.beta_bounds(3)
    for _ in range(20):
        q, qd = rng.uniform(*nom.joint_range.T), rng.normal(0, 0.5, 3)
        Mc, ML, Cc, CL, Gc, GL, x, dx = rigid_body_terms(chain, q, qd)
        Mcc, MLc = mass_matrix_terms(chain, q + 1j * 1e-30 * qd)
        got = overparam._adjugate_terms(qd, Mc, ML, Mcc, MLc, Cc, CL, Gc, GL)
        want = _adjugate_terms_3(qd, Mc, ML, Mcc, MLc, Cc, CL, Gc, GL)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
        beta = rng.uniform(lo, hi)
        args = (rng.normal(0, 1e4, (3, 3)), rng.normal(0, 1e4, 3), dx.diagonal() * rng.normal(0, 3000, 3),
                rng.normal(0, 1e-2, 3), rng.normal(0, 100, 3), np.full(3, 200.0), np.full(3, 3.0))
        for a, b in zip(step2_overparam(*got, beta, *args), _step2_overparam_3(*want, beta, *args)):
            np.testing.assert_array_equal(a, b)
    g = payload_estimator.estimator_gains(DT, observer.THETA_MIN, observer.THETA_MAX, 1e-3)
    for _ in range(20):
        s = payload_estimator.estimator_state(rng.normal(0, 10, 4), g)
        s.count[0] = 1.0
        s.filt[:, :] = rng.normal(0, 100, s.filt.shape)
        s.prev[:, :] = rng.normal(0, 100, s.prev.shape)
        q, qd = rng.uniform(*nom.joint_range.T), rng.normal(0, 0.5, 3)
        Mc, ML, Cc, CL, Gc, GL, x, dx = rigid_body_terms(chain, q, qd)
        P_L = rng.normal(0, 3000, 3)
        ref = s._replace(theta=s.theta.copy(), theta_u=s.theta_u.copy(), P=s.P.copy(), filt=s.filt.copy(),
                         prev=s.prev.copy(), info=s.info.copy(), count=s.count.copy())
        xin = payload_estimator.regression_inputs(Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L, g.v_c)
        y, phi = payload_estimator.filtered_regression(g, ref, xin)
        info = _rls_3(ref.P, phi, ref.theta_u, y)
        payload_estimator.estimator_update(g, s, Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L)
        np.testing.assert_array_equal(s.theta_u, ref.theta_u)
        np.testing.assert_array_equal(s.P, ref.P)
        np.testing.assert_array_equal(s.info, info)


def test_overparam_betas_from_theta(machine):
    """betas="from_theta": each sample's betas are beta(theta^) of step 1's estimates at that sample (eq. 29, as
    beta_of gives them), not adapted (Gamma_beta has no effect), and the law is the adapted one's with those betas
    (bit for bit); a value it does not take is named."""
    n = machine.n_joints
    rng = np.random.default_rng(12)
    lo, hi = overparam.step1_bounds(n, machine.bounds.payload_max, machine.bounds.disturbance_max)
    for R, q, qd in _states(machine, rng, 3):
        P1, P2 = _pressures(machine, _force_noise(machine, rng), rng)
        theta = lo + rng.uniform(0.1, 0.9, n + 1) * (hi - lo)
        u, betas = {}, {}
        for variant, rate in [("from_theta", 1.0), ("from_theta", 1e6), ("adapted", 1.0)]:
            ctrl = registry.make_controller("overparam", machine, DT, betas=variant,
                                            Gamma_beta=np.array(overparam.default_gamma_beta(n)) * rate)
            meas = _start(ctrl, q, qd, P1, P2, R)
            ctrl.state.theta[:] = theta
            ctrl.state.beta[:] = (rng.uniform(*overparam.beta_bounds(n)) if variant == "from_theta"
                                  else betas["from_theta", 1.0])
            u[variant, rate] = ctrl.update(0.0, meas).copy()
            betas[variant, rate] = ctrl.state.beta.copy()
        np.testing.assert_allclose(betas["from_theta", 1.0], overparam.beta_of(theta), rtol=1e-14, atol=0.0)
        np.testing.assert_array_equal(betas["from_theta", 1e6], betas["from_theta", 1.0])
        assert not np.array_equal(betas["adapted", 1.0], betas["from_theta", 1.0]), "the adapted betas move"
        np.testing.assert_array_equal(u["from_theta", 1e6], u["from_theta", 1.0])
        np.testing.assert_array_equal(u["adapted", 1.0], u["from_theta", 1.0])
    with pytest.raises(ValueError, match=r"controller option betas must be one of \('adapted', 'from_theta'\)"):
        registry.make_controller("overparam", machine, DT, betas="theta")
