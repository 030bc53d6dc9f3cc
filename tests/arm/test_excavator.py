"""The excavator (mjcf/excavator.xml, a swing motor and three cylinders, the bucket's through a four-bar)
checked as the paper arm is: the bucket linkage's loop closed, the analytic model against MuJoCo's own
algorithms (projected through the linkage), the pressure equations on logged plant data (the motor's
fixed volumes included), holding with closed valves, the energy of the closed-valve hydraulic spring, and
the convergence of an open-loop run with the plant step."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from pressure_equations import pressure_rates  # tests/ is on sys.path

from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.dynamics import ArmDynamics
from hydroarc_mj.arm.loops import mujoco_projection
from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.arm.model import ModelIds, set_payload, set_pose
from hydroarc_mj.arm.plant import HydraulicArm

RTOL = 1e-9
RTOL_FD = 1e-8   # against MuJoCo's dS/dt qd by central differences (measured 1.5e-12)
PAYLOAD = 1500.0   # [kg] the excavator scenarios' bucket of soil


@pytest.fixture(scope="module")
def machine():
    return load_machine("excavator")


@pytest.fixture(scope="module")
def params(machine):
    return machine.params()


@pytest.fixture(scope="module")
def frictionless(params):
    n = params.n
    return params.replace(coulomb_friction=[0.0] * n, viscous_friction=[0.0] * n)


def _forward(m, ids, q, qd=None, tree=None):
    """MuJoCo at the machine's q, qd: the bucket's four-bar closed by MuJoCo's own kinematics (set_pose), the
    tree's velocities S qd with S from MuJoCo's Jacobians of the loop (mujoco_projection); returns (d, S)."""
    d = mujoco.MjData(m)
    set_pose(m, d, ids, q)
    S = mujoco_projection(m, d, ids.loops, tree)
    if qd is not None:
        d.qvel[m.jnt_dofadr[tree]] = S @ qd
    with callbacks.suspended():   # the rigid body alone
        mujoco.mj_forward(m, d)
    return d, S


def test_the_excavator_is_a_swing_motor_and_three_cylinders(machine, params):
    assert machine.joints == ("swing", "boom", "arm", "bucket")
    assert machine.kinds == ("motor", "cylinder", "cylinder", "cylinder")
    assert params.swept.tolist() == [0.0, 1.0, 1.0, 1.0]
    # a motor's displacement is both its areas
    assert params.A1[0] == params.A2[0] > 0


def test_the_bucket_linkage_closes_over_the_range(machine):
    """The analytic model's loop solution (dynamics.tree_angles, in numba) against MuJoCo's kinematics closed by
    the same closed form in numpy (model.set_pose): the same dyad angles, and the link's end on the bucket's pin
    (measured: 1e-15 m, 1e-15 rad) over the bucket's whole range, the other joints random."""
    m = machine.build(machine.params())
    ids = ModelIds(m)
    dyn = ArmDynamics(m)
    tree = dyn.tree_joints
    assert dyn.closed and [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in tree[4:]] == ["rocker", "link"]
    rng = np.random.default_rng(3)
    lo, hi = m.jnt_range[ids.joints].T
    end, pin = m.site("link_end").id, m.site("bucket_link_pin").id
    d = mujoco.MjData(m)
    for qb in np.linspace(lo[3], hi[3], 41):
        q = np.r_[rng.uniform(lo[:3], hi[:3]), qb]
        set_pose(m, d, ids, q)
        assert np.max(np.abs(d.qpos[m.jnt_qposadr[tree]] - dyn.tree_state(q)[0])) < 1e-12
        assert np.linalg.norm(d.site_xpos[end] - d.site_xpos[pin]) < 1e-12
    # the linkage turns: the rocker by 1.4 rad over the bucket's range
    ends = [dyn.tree_state(np.r_[machine.home[:3], v])[0][4] for v in (lo[3], hi[3])]
    assert abs(ends[1] - ends[0]) > 1.0


def test_analytic_model_against_mujoco_at_random_states(machine, frictionless):
    """M vs mj_fullM, C qd + G vs qfrc_bias, dx/dq vs the actuator moments (the motor's: its gear) at 40 random
    states and payloads up to 3 t, MuJoCo's tree projected onto the machine's joints through the bucket's
    four-bar by S from MuJoCo's own Jacobians of the loop (dS/dt qd by central differences of it)."""
    m = machine.build(frictionless)
    ids = ModelIds(m)
    dyn = ArmDynamics(m, frictionless)
    tree = dyn.tree_joints
    dof = m.jnt_dofadr[tree]
    rng = np.random.default_rng(7)
    lo, hi = m.jnt_range[ids.joints].T
    M = np.zeros((m.nv, m.nv))
    for _ in range(40):
        q, qd, mL = rng.uniform(lo, hi), 0.3 * rng.standard_normal(4), rng.uniform(0.0, 3000.0)
        set_payload(m, mL)
        d, S = _forward(m, ids, q, qd, tree)
        h = 1e-6
        dS = (_forward(m, ids, q + h * qd, None, tree)[1] - _forward(m, ids, q - h * qd, None, tree)[1]) / (2 * h)
        mujoco.mj_fullM(m, d, M)
        Mt = M[np.ix_(dof, dof)]
        Mj = S.T @ Mt @ S
        assert np.max(np.abs(dyn.mass_matrix(q, mL) - Mj)) <= RTOL * np.max(np.abs(Mj))
        bias = S.T @ (d.qfrc_bias[dof] + Mt @ (dS @ qd))
        assert np.max(np.abs(dyn.bias(q, qd, mL) - bias)) <= RTOL_FD * (np.max(np.abs(bias)) + 1.0)
        dense = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(dense, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
        moment = dense[np.ix_(ids.actuators, dof)] @ S
        assert np.max(np.abs(dyn.dxdq_full(q) - moment)) <= RTOL * np.max(np.abs(moment))
    set_payload(m, 0.0)
    assert dyn.dxdq_full(np.zeros(4))[0].tolist() == [m.actuator_gear[ids.actuators[0], 0], 0.0, 0.0, 0.0]


def test_the_mass_matrix_derivatives_through_the_linkage(machine):
    """dM/dq_k through the four-bar (the derivative of S' M S, dS from the loop's constraint) against central
    differences of M (measured 2e-9 of |dM|, the differences' error), and the complex step the laws take
    through the same model (Im M(q + i h qd) / h = sum_k dM/dq_k qd_k; measured 1e-15)."""
    m = machine.build(machine.params())
    dyn = ArmDynamics(m)
    rng = np.random.default_rng(11)
    lo, hi = m.jnt_range[ModelIds(m).joints].T
    for _ in range(10):
        q, qd = rng.uniform(lo, hi), rng.standard_normal(4)
        dM = dyn.mass_matrix_derivatives(q, 1500.0)
        e = 1e-6
        fd = np.array([(dyn.mass_matrix(q + e * k, 1500.0) - dyn.mass_matrix(q - e * k, 1500.0)) / (2 * e)
                       for k in np.eye(4)])
        assert np.max(np.abs(dM - fd)) <= 1e-6 * np.max(np.abs(fd))
        h = 1e-30
        Mc = dyn.mass_matrix(q + 1j * h * qd, 1500.0)
        along = np.tensordot(qd, dM, axes=1)
        assert np.max(np.abs(Mc.imag / h - along)) <= 1e-12 * np.max(np.abs(along))


def test_plant_pressures_follow_the_pressure_equations_step_by_step(params):
    """Euler: P_{k+1} - P_k = h rhs(u_k, P_k, x_k, xd_k) on 0.2 s of logged plant data, every actuator moving
    (measured max 4e-9 Pa against pressures of 10-28 MPa)."""
    arm = HydraulicArm(payload=PAYLOAD, machine="excavator")
    n = int(round(0.2 / arm.timestep))
    t = np.arange(n) * arm.timestep
    u = np.c_[8.0 * np.sin(2 * np.pi * 3.0 * t), 12.0 * np.sin(2 * np.pi * 2.0 * t + 1.0),
              -6.0 * np.sin(2 * np.pi * 4.0 * t), 5.0 - 10.0 * (np.sin(2 * np.pi * 5.0 * t) > 0)]
    log = {k: np.empty((n, 4)) for k in ("P1", "P2", "x", "xd", "P1n", "P2n")}
    for k in range(n):
        log["P1"][k], log["P2"][k], log["x"][k], log["xd"][k] = arm.P1, arm.P2, arm.x, arm.xd
        arm.step(u[k])
        log["P1n"][k], log["P2n"][k] = arm.P1, arm.P2
    assert np.ptp(log["xd"], axis=0).min() > 1e-3, "every actuator must move"
    dP1, dP2 = pressure_rates(u, log["P1"], log["P2"], log["x"], log["xd"], params)
    h = arm.timestep
    err = max(np.max(np.abs(np.maximum(log["P1"] + h * dP1, params.P_vapour) - log["P1n"])),
              np.max(np.abs(np.maximum(log["P2"] + h * dP2, params.P_vapour) - log["P2n"])))
    assert err < 1e-7, err
    # not vacuous: the motor's chamber pressures change by kPa per step
    assert np.max(np.abs(log["P1n"][:, 0] - log["P1"][:, 0])) > 1e3


@pytest.mark.parametrize("payload", [0.0, PAYLOAD])
def test_closed_valves_hold_the_excavator_at_home(machine, payload):
    """u = 0 for 2 s at home: nothing moves but what the bucket linkage's soft constraint gives under the
    load (measured |q - home| 4e-10 rad empty, 2.0e-8 rad with 1.5 t; a serial chain holds below 1e-15)."""
    arm = HydraulicArm(payload=payload, machine="excavator")
    arm.step(np.zeros(4), n=int(round(2.0 / arm.timestep)))
    assert np.max(np.abs(arm.q - np.array(machine.home))) < 1e-7
    assert np.max(np.abs(arm.qd)) < 1e-7


def _energy(arm, p, P0, x0):
    """Kinetic + gravity (MuJoCo) + the chambers' stored energy [J]. A cylinder's chamber of volume V (from V0,
    constant bulk modulus): -P0 (V - V0) + beta (V ln(V/V0) - V + V0); a motor's chambers have fixed volumes V
    and take the flow D xd: 1 stores -P0 D dx + beta D^2 dx^2 / (2 V1), 2 stores P0 D dx + beta D^2 dx^2 / (2 V2)."""
    m, d = arm.model, arm.data
    mujoco.mj_forward(m, d)
    x = arm.x
    dx = x - x0
    b = p.beta_e
    E = d.energy[0] + d.energy[1]
    for i in range(p.n):
        if p.swept[i]:
            for V0, V, P in ((p.Vh1[i] + p.A1[i] * x0[i], p.Vh1[i] + p.A1[i] * x[i], P0[0][i]),
                             (p.Vh2[i] - p.A2[i] * x0[i], p.Vh2[i] - p.A2[i] * x[i], P0[1][i])):
                E += -P * (V - V0) + b * (V * np.log(V / V0) - V + V0)
        else:
            D = p.A1[i]
            E += -P0[0][i] * D * dx[i] + b * D * D * dx[i] ** 2 / (2 * p.Vh1[i])
            E += P0[1][i] * D * dx[i] + b * D * D * dx[i] ** 2 / (2 * p.Vh2[i])
    return E


def test_closed_valve_energy_does_not_grow(machine, frictionless):
    """Frictionless, u = 0, 3 s from chamber pressures 1-2 MPa off those that hold the excavator: the total
    energy stays within ENERGY_SHARE of the largest kinetic energy of the oscillation."""
    arm = HydraulicArm(payload=PAYLOAD, params=frictionless, machine="excavator")
    arm.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    arm.reset()
    arm.reset(P1=arm.P1 + np.array([1e6, -2e6, 1e6, 1e6]), P2=arm.P2 + np.array([-1e6, 1e6, 1e6, -1e6]))
    P0, x0 = (arm.P1, arm.P2), arm.x
    E, kinetic = [_energy(arm, frictionless, P0, x0)], [0.0]
    sub = int(round(0.01 / arm.timestep))
    for _ in range(300):
        arm.step(np.zeros(4), sub)
        E.append(_energy(arm, frictionless, P0, x0))
        kinetic.append(arm.data.energy[1])
    drift = np.max(np.abs(np.array(E) - E[0]))
    assert max(kinetic) > 10.0, "the excavator must oscillate"
    assert drift < ENERGY_SHARE * max(kinetic), (drift, max(kinetic))


# measured: drift 0.12 J against a largest kinetic energy of 28 J (0.43 %); bound 1 %
ENERGY_SHARE = 0.01


def test_open_loop_converges_with_the_plant_step(machine):
    """A 1 s open-loop run at h = 0.25, 0.125 and 0.0625 ms against h_ref = 0.03125 ms: a first-order scheme's
    error against the reference is c (h - h_ref), so successive ratios are (h - h_ref) / (h/2 - h_ref) = 7/3 and
    3 (measured 2.33 and 3.00: errors 6.0e-5, 2.6e-5, 8.6e-6 rad); bounds 15 % around them, and below 1e-4
    rad at the shipped 0.125 ms."""
    t_end = 1.0
    def run(h):
        arm = HydraulicArm(payload=PAYLOAD, machine="excavator", timestep=h)
        n = int(round(1e-3 / h))
        for k in range(int(round(t_end / 1e-3))):
            t = k * 1e-3
            arm.step(np.array([6.0 * np.sin(3 * t), 4.0 * np.sin(2 * t), -5.0 * np.sin(4 * t), 3.0]), n)
        return arm.q
    h_ref, steps = 3.125e-5, (2.5e-4, 1.25e-4, 6.25e-5)
    ref = run(h_ref)
    errs = [np.max(np.abs(run(h) - ref)) for h in steps]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    first_order = [(steps[0] - h_ref) / (steps[1] - h_ref), (steps[1] - h_ref) / (steps[2] - h_ref)]
    assert all(abs(r / f - 1) < 0.15 for r, f in zip(ratios, first_order)), (errs, ratios)
    assert errs[1] < 1e-4, errs
