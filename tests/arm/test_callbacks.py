"""The native hydraulic callbacks (hydroarc_mj.arm.callbacks, hydroarc_mj.arm.native).

The pure-Python callbacks they replaced live on here only, as the oracle: same equations
(hydraulics.pressure_rates / cylinder_force / seal_friction; with the optional plant effects
spool_step / cylinder_rates, the delayed command from mujoco.mj_readCtrl), fields read through the
bindings. The discarded cavitation flow is written out anew here.
"""

from __future__ import annotations

import ctypes

import mujoco
import numpy as np
import pytest

from hydroarc_mj.arm import callbacks, native
from hydroarc_mj.arm.hydraulics import (
    N_CYLINDER_PARAMS,
    TAG,
    CylinderAct,
    CylinderParam,
    cylinder_force,
    cylinder_rates,
    pressure_rates,
    saturate,
    seal_friction,
    spool_step,
    valve_opening,
)
from hydroarc_mj.arm.model import ModelIds, build_model
from hydroarc_mj.arm.plant import HydraulicArm

# ----------------------------------------------------------------------------- the oracle
P = CylinderParam
A = CylinderAct
# every optional plant effect on (second-order spool, delay of 3 steps at the default 0.125 ms)
ALL_EFFECTS = dict(valve_bandwidth_hz=40.0, valve_damping=0.6, valve_deadband=0.2, valve_delay=3.75e-4,
                   leakage_internal=1e-12, leakage_external=4e-14, relief_pressure=6.0e6, relief_gain=2e-9,
                   air_fraction=0.015)


def _row(m, i):
    """Actuator i's parameter row if it is a hydroarc cylinder, else None."""
    if m.nuser_actuator < N_CYLINDER_PARAMS or m.actuator_user[i, P.TAG] != TAG:
        return None
    return m.actuator_user[i]


def oracle_discarded(P_, raw, V, beta, P_vap, h):
    """The flow the cavitation floor discards, written out anew: the net outflow at the floor, and
    what the activation clamp cuts from the Euler step P + h rate."""
    rate = 0.0 if (P_ <= P_vap and raw < 0) else raw
    q = V / beta * (rate - raw)
    if P_ + h * rate < P_vap:
        q += V / beta * (P_vap - (P_ + h * rate)) / h
    return q


def oracle_act_dyn(m, d, i):
    p = _row(m, i)
    if p is None:
        return 0.0
    adr, out = m.actuator_actadr[i], m.actuator_outadr[i]
    h = m.opt.timestep
    x, xd = d.actuator_length[out] - p[P.L0], d.actuator_velocity[out]
    P1, P2 = d.act[adr + A.P1], d.act[adr + A.P2]
    if p[P.extended] == 0:
        args = (p[P.A1], p[P.A2], p[P.Vh1], p[P.Vh2], p[P.kq1], p[P.kq2], p[P.beta_e], p[P.Ps], p[P.Pr])
        tail = (p[P.dP_laminar], p[P.u_max])
        dP1, dP2 = pressure_rates(d.ctrl[i], P1, P2, x, xd, *args, p[P.P_vapour], *tail)
        raw1, raw2 = pressure_rates(d.ctrl[i], P1, P2, x, xd, *args, -np.inf, *tail)  # without the floor
        V1, V2 = p[P.Vh1] + p[P.A1] * x, p[P.Vh2] - p[P.A2] * x
        q = (oracle_discarded(P1, raw1, V1, p[P.beta_e], p[P.P_vapour], h)
             + oracle_discarded(P2, raw2, V2, p[P.beta_e], p[P.P_vapour], h))
    else:
        if p[P.valve_delay] > 0:
            u = mujoco.mj_readCtrl(m, d, i, d.time, np.zeros(1), 0)[0]
        else:
            u = d.ctrl[i]
        u = saturate(u, p[P.u_max])
        order = int(p[P.spool_order])
        if order:
            xv = d.act[adr + A.spool]
            zv = d.act[adr + A.spool_rate] if order == 2 else 0.0
            xn, zn = spool_step(order, xv, zv, u, p[P.spool_a11], p[P.spool_a12], p[P.spool_a21], p[P.spool_a22],
                                p[P.spool_b1], p[P.spool_b2], p[P.u_max])
            d.act_dot[adr + A.spool] = (xn - xv) / h
            if order == 2:
                d.act_dot[adr + A.spool_rate] = (zn - zv) / h
            u = xn
        dP1, dP2, q = cylinder_rates(np.ascontiguousarray(p[:N_CYLINDER_PARAMS]), valve_opening(u, p[P.valve_deadband]),
                                     P1, P2, x, xd, h)
    d.act_dot[adr + A.P1] = dP1
    d.act_dot[adr + A.P2] = dP2
    d.act_dot[adr + A.V_cav] = q
    return 0.0


def oracle_act_bias(m, d, i):
    p = _row(m, i)
    if p is None:
        return 0.0
    adr, h = m.actuator_actadr[i], m.opt.timestep
    P1 = d.act[adr + A.P1] + h * d.act_dot[adr + A.P1]
    P2 = d.act[adr + A.P2] + h * d.act_dot[adr + A.P2]
    return (cylinder_force(P1, P2, p[P.A1], p[P.A2])
            - seal_friction(d.actuator_velocity[m.actuator_outadr[i]], p[P.coulomb], p[P.coulomb_velocity]))


@pytest.fixture(autouse=True)
def _restore_callbacks():
    yield
    callbacks.install()


def random_state(m, ids, rng, d):
    """Anywhere in the joint range, pressures from below vapour to above supply, commands past u_max;
    with a spool, spool states anywhere in +-u_max; with a delay, a random delay line."""
    mujoco.mj_resetData(m, d)
    lo, hi = m.jnt_range[ids.joints].T
    d.qpos[ids.qpos] = rng.uniform(lo, hi)
    d.qvel[ids.dof] = rng.normal(0.0, 0.5, 3)
    P = rng.uniform(-0.2e6, 8e6, 6)
    P[rng.random(6) < 0.2] = m.actuator_user[0, CylinderParam.P_vapour]  # some chambers at the cavitation floor
    d.act[np.r_[ids.actadr + A.P1, ids.actadr + A.P2]] = P
    d.act[ids.actadr + A.V_cav] = rng.uniform(0, 1e-6, 3)
    u_max = m.actuator_user[0, CylinderParam.u_max]
    for k in range(A.spool, m.actuator_actnum[ids.actuators[0]]):
        d.act[ids.actadr + k] = rng.uniform(-u_max, u_max, 3)
    d.ctrl[ids.actuators] = rng.uniform(-12.0, 12.0, 3)
    for i in ids.actuators:
        n = m.actuator_history[i, 0]
        if n:
            mujoco.mj_initCtrlHistory(m, d, i, None, rng.uniform(-12.0, 12.0, (n, 1)))


@pytest.fixture(scope="module", params=["paper", "all_effects"])
def arm_model(request, params):
    p = params if request.param == "paper" else params.replace(**ALL_EFFECTS)
    m = build_model(p, payload=12.0)
    return m, ModelIds(m)


def test_native_matches_python_oracle_at_random_states(arm_model):
    """act_dot and force, called directly and through mj_forward: bit-identical to the oracle (the
    discarded cavitation flow, written out anew, to 1e-12)."""
    m, ids = arm_model
    dyn, bias = callbacks.compiled()
    d, e = mujoco.MjData(m), mujoco.MjData(m)
    rng = np.random.default_rng(3)
    callbacks.install()
    for _ in range(50):
        random_state(m, ids, rng, d)
        mujoco.mj_forward(m, d)  # native callbacks, inside MuJoCo
        e.qpos[:], e.qvel[:], e.act[:], e.ctrl[:] = d.qpos, d.qvel, d.act, d.ctrl
        e.history[:], e.time = d.history, d.time
        with callbacks.suspended():
            mujoco.mj_forward(m, e)  # lengths and velocities, no callbacks
        expect_force = []
        for i in ids.actuators:
            oracle_act_dyn(m, e, i)
            expect_force.append(oracle_act_bias(m, e, i))
        cav = ids.actadr + A.V_cav
        np.testing.assert_allclose(d.act_dot[cav], e.act_dot[cav], rtol=1e-12, atol=1e-18)
        e.act_dot[cav] = d.act_dot[cav]
        np.testing.assert_array_equal(d.act_dot, e.act_dot)
        # actuator_force = bias (gain 0) for the hydroarc actuators
        np.testing.assert_array_equal(d.actuator_force[ids.actuators], expect_force)
        # and the cfuncs called directly on the same state
        e.act_dot[:] = 0.0
        for k, i in enumerate(ids.actuators):
            assert native.call(dyn, m, e, i) == 0.0
            assert native.call(bias, m, e, i) == expect_force[k]
        np.testing.assert_array_equal(e.act_dot, d.act_dot)
        rates = d.act_dot[np.r_[ids.actadr + A.P1, ids.actadr + A.P2]]
        assert np.all(rates != 0.0) or np.any(d.act <= m.actuator_user[0, P.P_vapour])


def test_oracle_states_exercise_every_branch(arm_model):
    """The random states above hit saturation, both valve directions, the cavitation floor with a
    discarded flow, and (all effects on) the deadband, the relief valve and a delayed command that
    differs from the current one."""
    m, ids = arm_model
    rng = np.random.default_rng(3)
    d = mujoco.MjData(m)
    row = m.actuator_user[ids.actuators[0]]
    seen = dict(sat=False, neg=False, pos=False, floor=False, discarded=False)
    if row[P.extended]:
        seen.update(deadband=False, relief=False, delayed=False)
    callbacks.install()
    for _ in range(50):
        random_state(m, ids, rng, d)
        mujoco.mj_forward(m, d)
        u = d.ctrl[ids.actuators]
        seen["sat"] |= bool(np.any(np.abs(u) > row[P.u_max]))
        seen["neg"] |= bool(np.any(u < 0))
        seen["pos"] |= bool(np.any(u > 0))
        seen["floor"] |= bool(np.any(d.act <= row[P.P_vapour]))
        seen["discarded"] |= bool(np.any(d.act_dot[ids.actadr + A.V_cav] > 0))
        if row[P.extended]:
            xv = d.act[ids.actadr + A.spool]
            seen["deadband"] |= bool(np.any(np.abs(xv) < row[P.valve_deadband]))
            seen["relief"] |= bool(np.any(d.act[np.r_[ids.actadr, ids.actadr + 1]] > row[P.relief_pressure]))
            delayed = [mujoco.mj_readCtrl(m, d, i, d.time, np.zeros(1), 0)[0] for i in ids.actuators]
            seen["delayed"] |= bool(np.all(np.array(delayed) != u))
    assert all(seen.values()), seen


def run_alone(arm, commands):
    out = []
    for u in commands:
        arm.step(u, 3)
        out.append(np.r_[arm.data.qpos, arm.data.qvel, arm.data.act, arm.data.actuator_force])
    return np.array(out)


@pytest.mark.parametrize("b_effects", [{}, ALL_EFFECTS], ids=["paper", "spool_delay_and_all"])
def test_two_arms_interleaved_equal_each_alone(params, b_effects):
    """Different payload, bulk modulus, friction and plant step (and, second case, every plant effect:
    spool, delay line, leakage, relief, air on one arm only): no state or parameter leaks."""
    pa = params
    pb = params.replace(beta_e=0.6 * params.beta_e, coulomb_friction=(300.0, 500.0, 200.0), **b_effects)
    rng = np.random.default_rng(7)
    commands = rng.uniform(-3, 3, (60, 3))
    make = [lambda: HydraulicArm(payload=0.0, params=pa),
            lambda: HydraulicArm(payload=40.0, params=pb, timestep=1.25e-4 if b_effects else 1e-4)]
    alone = [run_alone(f(), commands) for f in make]
    a, b = make[0](), make[1]()
    rows_a, rows_b = [], []
    for u in commands:
        a.step(u, 3)
        b.step(u, 3)
        rows_a.append(np.r_[a.data.qpos, a.data.qvel, a.data.act, a.data.actuator_force])
        rows_b.append(np.r_[b.data.qpos, b.data.qvel, b.data.act, b.data.actuator_force])
    np.testing.assert_array_equal(np.array(rows_a), alone[0])
    np.testing.assert_array_equal(np.array(rows_b), alone[1])
    n = min(alone[0].shape[1], alone[1].shape[1])
    assert np.max(np.abs(alone[0][:, :n] - alone[1][:, :n])) > 1.0  # the two arms really differ


def test_spool_coefficients_follow_a_changed_step(params):
    """The spool's one-step transition is stored for the step the model was built with; a model whose
    opt.timestep is changed afterwards recomputes it (same result as a model built at that step)."""
    p = params.replace(valve_bandwidth_hz=80.0)
    changed = HydraulicArm(params=p)
    changed.model.opt.timestep = 1e-4
    built = HydraulicArm(params=p, timestep=1e-4)
    for arm in (changed, built):
        arm.reset()
        arm.step((2.0, -1.0, 0.5), 50)
    np.testing.assert_array_equal(changed.spool, built.spool)
    assert changed.model.actuator_user[0, P.spool_h] == 1.25e-4  # the row still says the old step


def test_timestep_is_read_from_the_model(params):
    """act_bias uses act + h act_dot with this model's h: changing opt.timestep changes the force."""
    m = build_model(params, payload=5.0)
    ids = ModelIds(m)
    d = mujoco.MjData(m)
    random_state(m, ids, np.random.default_rng(1), d)
    callbacks.install()
    mujoco.mj_forward(m, d)
    f1 = d.actuator_force[ids.actuators].copy()
    m.opt.timestep *= 2
    mujoco.mj_forward(m, d)
    adr = ids.actadr
    b = m.actuator_user[ids.actuators]
    dP = b[:, P.A1] * d.act_dot[adr] - b[:, P.A2] * d.act_dot[adr + 1]
    np.testing.assert_allclose(d.actuator_force[ids.actuators] - f1, 0.5 * m.opt.timestep * dP, rtol=1e-6)


def test_build_model_while_installed(params):
    callbacks.install()
    m = build_model(params, payload=5.0)
    assert m.nu == 3 and callbacks.installed()
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, 10)
    assert np.all(np.isfinite(d.act))


def test_suspended_is_why_a_python_callback_does_not_break_compiles(params):
    """A Python act_dyn installed by someone else breaks a bare compile; build_model suspends it."""
    from hydroarc_mj.arm.model import SCENE_XML

    mujoco.set_mjcb_act_dyn(oracle_act_dyn)
    mujoco.set_mjcb_act_bias(oracle_act_bias)
    with pytest.raises(ValueError):
        mujoco.MjModel.from_xml_path(str(SCENE_XML))
    build_model(params)
    assert mujoco.get_mjcb_act_dyn() is oracle_act_dyn and mujoco.get_mjcb_act_bias() is oracle_act_bias
    assert not callbacks.installed()
    callbacks.install()
    assert callbacks.installed() and mujoco.get_mjcb_act_dyn() is callbacks.act_dyn
    with callbacks.suspended():
        assert mujoco.get_mjcb_act_dyn() is None and not callbacks.installed()
    assert callbacks.installed()


# "two" carries the tag in a user row too short to be a cylinder's: it must be left alone as well
OTHER_XML = f"""
<mujoco><size nuser_actuator="1"/><option timestep="0.001"/><worldbody><body>
<joint name="j" type="slide" damping="1"/><geom size=".1" mass="1"/></body></worldbody>
<actuator>
  <general name="one" joint="j" dyntype="user" actdim="1" gainprm="2" biastype="user" biasprm="0 0 0 0 0 0 0 0 0 0"/>
  <general name="two" joint="j" dyntype="user" actdim="2" gainprm="3" biastype="user" user="{TAG}"/>
</actuator></mujoco>
"""


def test_other_user_actuators_are_left_alone(params):
    """Untagged user-dyntype actuators of another model: zero rates, zero bias, nothing written."""
    callbacks.install()
    m = mujoco.MjModel.from_xml_string(OTHER_XML)
    d = mujoco.MjData(m)
    d.act[:] = (0.5, 1.5, -2.5)
    d.ctrl[:] = (1.0, 2.0)
    arm = HydraulicArm(payload=0.0, params=params)
    for _ in range(20):
        mujoco.mj_step(m, d)
        arm.step((1.0, -1.0, 0.5))
    np.testing.assert_array_equal(d.act, (0.5, 1.5, -2.5))
    np.testing.assert_array_equal(d.act_dot, 0.0)
    # MuJoCo's force is gain * (last) activation for a dynamic actuator; the bias (ours) adds nothing
    np.testing.assert_array_equal(d.actuator_force, (2 * 0.5, 3 * -2.5))
    # a hydroarc model with its tag cleared is left alone as well
    m2 = build_model(params)
    m2.actuator_user[:, CylinderParam.TAG] = 0.0
    d2 = mujoco.MjData(m2)
    d2.act[:] = 1e6
    d2.ctrl[:] = 5.0
    mujoco.mj_step(m2, d2, 5)
    np.testing.assert_array_equal(d2.act, 1e6)
    np.testing.assert_array_equal(d2.actuator_force, 0.0)


def test_layout_offsets_hold_for_the_arm_model(arm_model):
    """The offsets measured on the probes point at the arm's own arrays (a third, larger model)."""
    m, _ = arm_model
    d = mujoco.MjData(m)
    lay = native.find_layout()
    word = lambda base, off: ctypes.c_uint64.from_address(base + off).value
    for key, field in native.MODEL_FIELDS.items():
        assert word(m._address, getattr(lay, key)) == getattr(m, field).ctypes.data, field
    for key, field in native.DATA_FIELDS.items():
        assert word(d._address, getattr(lay, key)) == getattr(d, field).ctypes.data, field
    assert ctypes.c_double.from_address(m._address + lay.m_timestep).value == m.opt.timestep
    assert ctypes.c_int64.from_address(m._address + lay.m_nuser).value == m.nuser_actuator == N_CYLINDER_PARAMS


def test_layout_scan_rules():
    """Matches must be one run of adjacent words (zero-size arrays share the next array's address);
    anything else is refused rather than guessed."""
    assert native._last_of_run("f", np.array([16, 24, 32])) == 32
    with pytest.raises(native.LayoutError, match="non-adjacent"):
        native._last_of_run("f", np.array([16, 40]))
    with pytest.raises(native.LayoutError, match="does not appear"):
        native._last_of_run("f", np.array([], dtype=int))
