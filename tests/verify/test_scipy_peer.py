"""The MuJoCo plant against the scipy ODE of the same arm (hydroarc_mj.verify.scipy_peer).

Both run open loop under the same valve commands without Coulomb friction (a MuJoCo constraint
force the smooth ODE cannot reproduce); tendon damping is kept. MuJoCo's Euler step is first order
(tendon damping included: in MuJoCo 4.0.1 the implicit Euler damping, mjDSBL_EULERDAMP, covers
dof damping only, measured in test_tendon_damping_is_explicit_in_euler), so the difference to the
ODE must shrink in proportion to the plant step.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from plant_effects import EFFECTS  # tests/ is on sys.path

from hydroarc_mj.arm.model import ModelIds, build_model
from hydroarc_mj.run.simulate import PLANT_DT
from hydroarc_mj.verify.scipy_peer import (
    CROSSCHECK_Q0,
    PiecewiseLinearCommand,
    ReferenceArm,
    crosscheck,
    crosscheck_command,
)


@pytest.fixture(scope="module")
def errors():
    h = PLANT_DT
    ref, rows = crosscheck((h, h / 2, h / 4))
    return ref, rows


def test_crosscheck_motion_is_meaningful(errors, params):
    """The scenario moves every joint a tenth of a radian or more and stays clear of the clamps."""
    ref, _ = errors
    amp = np.ptp(ref.q, axis=0)
    assert np.all(amp > 0.1), amp
    m = build_model(params)
    ids = ModelIds(m)
    lo, hi = m.jnt_range[ids.joints].T
    assert np.all(ref.q.min(0) > lo + 0.05) and np.all(ref.q.max(0) < hi - 0.05)
    # far from the cavitation floor (-0.1 MPa) and from the laminar band around zero drop
    assert min(ref.P1.min(), ref.P2.min()) > 0.1e6
    assert max(ref.P1.max(), ref.P2.max()) < params.Ps


def test_plant_matches_ode_at_default_step(errors):
    """Measured at 2.5e-4 s: q within 0.11% of the amplitude, pressures within 0.045% of Ps."""
    _, rows = errors
    e = rows[0]
    assert np.all(e.q_rel < 5e-3), e.q_rel
    assert e.P_rel < 1e-2, e.P_rel


def test_difference_shrinks_in_proportion_to_step(errors):
    """First order: halving h halves the error. Measured ratios 2.000-2.006 for q, qd and P."""
    _, rows = errors
    for coarse, fine in zip(rows[:-1], rows[1:]):
        for name in ("q_rel", "qd_rel", "P_rel"):
            ratio = np.asarray(getattr(coarse, name)) / np.asarray(getattr(fine, name))
            assert np.all((ratio > 1.8) & (ratio < 2.2)), (name, coarse.timestep, ratio)


def test_ode_tolerance_is_far_below_plant_error(errors, params):
    """The ODE's own error (rtol 1e-10 vs 1e-12) is negligible next to the finest plant error."""
    ref, rows = errors
    short = np.arange(0.0, 0.6 + 1e-9, 1e-3)
    tight = ReferenceArm(params, 20.0).simulate(
        CROSSCHECK_Q0, crosscheck_command(), 0.6, short, rtol=1e-12)
    n = short.size
    amp = np.max(np.abs(ref.q - ref.q[0]), axis=0)
    assert np.all(np.max(np.abs(tight.q - ref.q[:n]), axis=0) / amp < 1e-3 * rows[-1].q_rel)
    assert np.max(np.abs(tight.P1 - ref.P1[:n])) / params.Ps < 1e-3 * rows[-1].P_rel


def test_tendon_damping_is_explicit_in_euler(params):
    """One Euler step with a large tendon damping equals qvel + h qacc (explicit), not the implicit update."""
    p = params.replace(coulomb_friction=(0, 0, 0), viscous_friction=(3e5, 3e5, 3e5))
    m = build_model(p, payload=10.0)
    ids = ModelIds(m)
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    d = mujoco.MjData(m)
    d.qpos[ids.qpos] = (0.1, 0.2, -1.5)
    d.qvel[ids.dof] = (0.3, -0.2, 0.4)
    d.act[:] = 3e6
    from hydroarc_mj.arm import callbacks

    with callbacks.suspended():  # the rigid-body step only: no pressure rates, zero actuator force
        mujoco.mj_forward(m, d)
        explicit = d.qvel + m.opt.timestep * d.qacc
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        J = d.ten_J[ids.tendons]
        D = J.T @ np.diag(m.tendon_damping[ids.tendons]) @ J
        implicit = d.qvel + m.opt.timestep * np.linalg.solve(M + m.opt.timestep * D, M @ d.qacc)
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qvel, explicit, rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(d.qvel - implicit)) > 1e-3


def test_crosscheck_includes_seal_friction(errors, params):
    """The cross-check runs with the default Coulomb seal friction on (the same smooth law in both), and
    leaving it out of the ODE moves the motion by far more than the plant's integration error."""
    ref, rows = errors
    assert np.all(params.coulomb_friction is None or np.asarray(params.coulomb_friction) > 0)
    frictionless = ReferenceArm(params.replace(coulomb_friction=(0, 0, 0)), 20.0).simulate(
        CROSSCHECK_Q0, crosscheck_command(), ref.t[-1], ref.t)
    amp = np.max(np.abs(ref.q - ref.q[0]), axis=0)
    # measured: leaving the friction out moves q by 0.77% of the motion, 7.2x the plant error at h
    assert np.max(np.abs(frictionless.q - ref.q) / amp) > 5 * np.max(rows[0].q_rel)


def test_command_is_right_continuous_at_a_jump():
    u = PiecewiseLinearCommand([0.0, 0.5, 0.5, 1.0], [[0, 0, 0], [1, 0, 0], [3, 0, 0], [4, 2, 0]])
    np.testing.assert_allclose(u(0.25), [0.5, 0, 0])
    np.testing.assert_allclose(u(0.5), [3, 0, 0])
    np.testing.assert_allclose(u(0.5 - 1e-13), [3, 0, 0], atol=1e-12)  # k*h rounding lands on the knot
    np.testing.assert_allclose(u(0.75), [3.5, 1, 0])
    np.testing.assert_allclose(u(5.0), [4, 2, 0])
    with pytest.raises(ValueError, match="non-decreasing"):
        PiecewiseLinearCommand([0.0, 1.0, 0.5], np.zeros((3, 3)))


def test_joint_torque_and_callable_command(params, make_arm):
    """A constant joint torque (MuJoCo qfrc_applied) and a plain callable command, 0.3 s: the same
    first-order agreement. Measured q error 0.07-0.24% of the motion at h (1.4-4% if the plant
    leaves the torque out), ratio h : h/2 = 2.000-2.004."""
    from hydroarc_mj.verify.scipy_peer import plant_open_loop

    p = params.replace(coulomb_friction=(0, 0, 0))
    torque = (20.0, -60.0, 30.0)
    q0 = (0.1, 0.2, -1.4)

    def command(t):  # smooth: no breakpoints needed
        return np.array([1.0 * np.sin(8 * t), 0.5, -1.0 + 2 * t])

    t_eval = np.arange(0.0, 0.3 + 1e-9, 5e-3)
    ref = ReferenceArm(p, 15.0, joint_torque=torque).simulate(q0, command, 0.3, t_eval)
    amp = np.max(np.abs(ref.q - ref.q[0]), axis=0)
    assert np.all(amp > 5e-3)
    err = []
    for h in (2.5e-4, 1.25e-4):
        mj = plant_open_loop(make_arm(payload=15.0, params_=p, timestep=h), q0, command, t_eval, torque)
        err.append(np.max(np.abs(mj.q - ref.q), axis=0) / amp)
    assert np.all(err[0] < 5e-3), err[0]
    assert np.all((err[0] / err[1] > 1.8) & (err[0] / err[1] < 2.2)), err[0] / err[1]




@pytest.fixture(scope="module")
def errors_with_effects(params):
    h = PLANT_DT
    return crosscheck((h, h / 2, h / 4), params=params.replace(**EFFECTS))


def test_crosscheck_with_every_effect_converges_first_order(errors_with_effects, params):
    """The ODE includes every effect (its state grows by the spool and the cavitation volume); the
    plant still converges to it in proportion to the step. Measured at 0.125 ms: q within 0.076% of
    the motion, P within 0.042% of Ps, spool within 4.9e-5 of u_max; ratios h : h/2 : h/4 = 2.000-2.002."""
    ref, rows = errors_with_effects
    assert ref.spool is not None and ref.V_cav is not None
    assert ref.P2.max() > EFFECTS["relief_pressure"]  # the relief valve opens in this run
    e = rows[0]
    assert np.all(e.q_rel < 5e-3) and e.P_rel < 1e-2 and e.spool_rel < 1e-3, e
    for coarse, fine in zip(rows[:-1], rows[1:]):
        for name in ("q_rel", "qd_rel", "P_rel", "spool_rel"):
            ratio = np.asarray(getattr(coarse, name)) / np.asarray(getattr(fine, name))
            assert np.all((ratio > 1.8) & (ratio < 2.2)), (name, coarse.timestep, ratio)


def test_effects_change_the_motion_more_than_the_step_error(errors, errors_with_effects, params):
    """Not vacuous: the effects move the ODE's motion by far more than the plant's integration error."""
    ref, _ = errors
    ref_fx, rows_fx = errors_with_effects
    amp = np.max(np.abs(ref.q - ref.q[0]), axis=0)
    assert np.max(np.abs(ref_fx.q - ref.q) / amp) > 20 * np.max(rows_fx[0].q_rel)
