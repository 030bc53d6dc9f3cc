"""The MuJoCo plant (hydroarc_mj.arm.plant.HydraulicArm): holding, isolation, replay, bad input, callbacks."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hydroarc_mj import HydraulicArm, SimulationDiverged
from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.model import build_model

T = np.arange(1500) * 2.5e-4
COMMANDS = np.c_[3.0 * np.sin(2 * np.pi * 1.1 * T), 2.0 * np.cos(2 * np.pi * 1.7 * T), -1.5 + 0 * T]


def _run(arm, commands):
    out = np.empty((len(commands), 3 * 2 + arm.model.na))
    for k, u in enumerate(commands):
        arm.step(u)
        d = arm.data
        out[k] = np.r_[d.qpos, d.qvel, d.act]
    return out


@pytest.mark.parametrize("payload, q0", [(0.0, (0.0, 0.0, -1.57)), (30.0, (0.4, 0.5, -1.1))])
def test_closed_valve_holds_the_arm(make_arm, payload, q0):
    """Reset at rest, u = 0, default friction, 10 s: measured drift exactly 0 (the reset pressures are an
    exact equilibrium and a closed valve passes no flow). Bound 1e-4 rad."""
    arm = make_arm(payload=payload)
    arm.reset(q=q0)
    arm.step((0.0, 0.0, 0.0), n=int(round(10.0 / arm.timestep)))
    assert arm.t == pytest.approx(10.0)
    assert np.max(np.abs(arm.data.qpos[arm.ids.qpos] - q0)) < 1e-4


def test_two_arms_in_one_process_do_not_interact(make_arm):
    """Different payloads, stepped interleaved, give bit-identical results to each stepped alone
    (the global callbacks read everything from the model they are called with)."""
    alone = [_run(make_arm(payload=m_L), COMMANDS) for m_L in (0.0, 40.0)]
    a, b = make_arm(payload=0.0), make_arm(payload=40.0)
    inter = [np.empty_like(alone[0]), np.empty_like(alone[1])]
    for k, u in enumerate(COMMANDS):
        for arm, log in ((a, inter[0]), (b, inter[1])):
            arm.step(u)
            log[k] = np.r_[arm.data.qpos, arm.data.qvel, arm.data.act]
    assert np.array_equal(alone[0], inter[0]) and np.array_equal(alone[1], inter[1])
    assert not np.array_equal(alone[0], alone[1])  # the payload does matter


@pytest.mark.parametrize("effects", [{}, dict(valve_bandwidth_hz=40.0, valve_delay=2.5e-4, leakage_internal=1e-12,
                                              air_fraction=0.01)], ids=["paper", "spool_delay_leak_air"])
def test_get_set_state_replays_exactly(make_arm, effects):
    """Saved state restored into the same and into a fresh arm replays bit for bit; with the spool
    states, the cavitation volume and the valve delay line (MuJoCo's history) in it."""
    arm = make_arm(payload=10.0, **effects)  # default friction: the constraint solver's warm start matters
    arm.data.qfrc_applied[arm.ids.dof] = (5.0, -20.0, 3.0)
    _run(arm, COMMANDS[:500])
    saved = arm.get_state()
    first = _run(arm, COMMANDS[500:])
    arm.data.qfrc_applied[:] = 0.0
    arm.set_state(saved)
    assert np.array_equal(_run(arm, COMMANDS[500:]), first)
    other = make_arm(payload=10.0, **effects)
    other.set_state(saved)
    assert np.array_equal(_run(other, COMMANDS[500:]), first)
    if effects:  # the delay line is part of the state: without it the replay differs
        lost = make_arm(payload=10.0, **effects)
        lost.set_state(saved)
        lost.data.history[:] = 0.0
        assert not np.array_equal(_run(lost, COMMANDS[500:]), first)


def test_reset_puts_the_spool_at_rest_and_clears_the_delay_line(make_arm):
    """After a run, reset: spool at 0 V and at rest, cavitation volume 0, the delay line holding 0 V (the
    arm then holds still under u = 0 as without the effects)."""
    arm = make_arm(valve_bandwidth_hz=30.0, valve_delay=5e-4)
    arm.step((3.0, -2.0, 1.0), 400)
    assert np.all(arm.spool != 0) and np.any(arm.data.history[2:] != 0)
    arm.reset()
    np.testing.assert_array_equal(arm.spool, 0.0)
    np.testing.assert_array_equal(arm.spool_velocity, 0.0)
    np.testing.assert_array_equal(arm.cavitation_volume, 0.0)
    q0 = arm.q
    arm.step((0.0, 0.0, 0.0), 400)
    np.testing.assert_allclose(arm.q, q0, atol=1e-12)
    np.testing.assert_array_equal(arm.spool, 0.0)


def test_actuator_activation_count_follows_the_valve_model(make_arm):
    """3 activations per cylinder (P1, P2, V_cav), plus 1 (first-order spool) or 2 (second order)."""
    assert list(make_arm().model.actuator_actnum) == [3, 3, 3]
    assert list(make_arm(valve_bandwidth_hz=30.0, valve_model="first_order").model.actuator_actnum) == [4, 4, 4]
    assert list(make_arm(valve_bandwidth_hz=30.0).model.actuator_actnum) == [5, 5, 5]
    assert make_arm().spool is None
    assert make_arm(valve_bandwidth_hz=30.0, valve_model="first_order").spool_velocity is None


def test_reported_state_is_at_the_same_time_as_the_pressures(make_arm):
    """The sensors (what the controllers read) are at the same time as t, P1 and P2 after a step."""
    arm = make_arm()
    arm.step((3.0, 3.0, -3.0), n=400)
    d, ids = arm.data, arm.ids
    np.testing.assert_array_equal(arm.q, d.qpos[ids.qpos])
    np.testing.assert_array_equal(arm.qd, d.qvel[ids.dof])
    np.testing.assert_allclose(arm.x + arm.dynamics.chain.L0, arm.dynamics.cylinder_x(arm.q) + arm.dynamics.chain.L0,
                               rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- bad input
def test_negative_payload_is_refused():
    with pytest.raises(ValueError, match=r"payload must be in \[0, 1000"):
        HydraulicArm(payload=-1.0)
    with pytest.raises(ValueError, match="payload"):
        HydraulicArm(payload=float("nan"))


def test_reset_pose_outside_the_joint_range_is_refused(make_arm):
    arm = make_arm()
    with pytest.raises(ValueError, match=r"q\[1\] \(boom\) = 0.9 rad is outside the joint range \[-0.35, 0.7\]"):
        arm.reset(q=(0.0, 0.9, -1.57))
    with pytest.raises(ValueError, match="3 finite angles"):
        arm.reset(q=(0.0, np.nan, -1.57))
    with pytest.raises(ValueError, match="3 finite angles"):
        arm.reset(q=(0.0, 0.0))


@pytest.mark.parametrize("u, match", [((1.0, 2.0), r"shape \(3,\)"), (np.zeros((3, 1)), r"shape \(3,\)"),
                                      ((1.0, np.inf, 0.0), "finite"), ((np.nan, 0, 0), "finite"),
                                      ("abc", "3 numbers")])
def test_bad_valve_command_is_refused(make_arm, u, match):
    arm = make_arm()
    with pytest.raises(ValueError, match=match):
        arm.step(u)


def test_bad_step_count_and_timestep_are_refused(make_arm):
    arm = make_arm()
    with pytest.raises(ValueError, match="positive integer"):
        arm.step((0, 0, 0), n=0)
    with pytest.raises(ValueError, match=r"timestep must be in \(0, 0.01\]"):
        make_arm(timestep=0.0)


def test_divergence_raises_with_time_and_state(make_arm, params):
    """An absurd bulk modulus makes the explicit pressure step unstable within a few steps."""
    arm = make_arm(params_=params.replace(beta_e=1e16))
    with pytest.raises(SimulationDiverged) as info:
        for _ in range(400):  # one step per call: step(u, n) checks only after its n steps
            arm.step((1.0, 1.0, 1.0))
    exc = info.value
    assert 0.0 < exc.t < 0.005  # MuJoCo flags the bad acceleration at 0.3 ms
    assert exc.qpos.shape == (3,) and exc.act.shape == (9,)  # P1, P2, V_cav per cylinder
    assert "diverged at t =" in str(exc) and "q =" in str(exc)


# ----------------------------------------------------------------------------- callbacks
def test_compiling_with_callbacks_installed(params):
    callbacks.install()
    assert mujoco.get_mjcb_act_dyn() is callbacks.act_dyn
    from hydroarc_mj.arm.model import SCENE_XML

    # the native callbacks survive a compile even unsuspended (a Python one would raise ValueError,
    # one reason build_model suspends them; tests/arm/test_callbacks.py checks that case)
    mujoco.MjModel.from_xml_path(str(SCENE_XML))
    m = build_model(params, payload=5.0)
    assert m.nu == 3
    assert mujoco.get_mjcb_act_dyn() is callbacks.act_dyn
    assert mujoco.get_mjcb_act_bias() is callbacks.act_bias


def test_suspended_restores_whatever_was_installed():
    mine_dyn = lambda m, d, i: 0.0
    mine_bias = lambda m, d, i: 0.0
    mujoco.set_mjcb_act_dyn(mine_dyn)
    mujoco.set_mjcb_act_bias(mine_bias)
    try:
        with pytest.raises(RuntimeError):
            with callbacks.suspended():
                assert mujoco.get_mjcb_act_dyn() is None and mujoco.get_mjcb_act_bias() is None
                raise RuntimeError("compile failed")
        assert mujoco.get_mjcb_act_dyn() is mine_dyn and mujoco.get_mjcb_act_bias() is mine_bias
    finally:
        callbacks.install()
