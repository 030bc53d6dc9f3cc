"""The valve step (controllers/valve_step.py): the spool as one more design step of the backstepping and ARC laws.

Checked against hand-computed values and the spool's continuous model: the first-order law's ramp offset is x_d'/w
exactly, the second-order law's command is the spool's inverse x_d + 2 zeta x_d'/w + x_d''/w^2 of a sinusoid to
the accuracy its backward differences allow, and the plant's own spool driven by the command follows x_d far better
than driven by x_d itself. With an ideal nominal valve each law is today's, bit for bit (the law returns its own
command array; tests/verify/test_regression.py holds the numbers)."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_controllers.valve_step import (
    DEADBAND_SMOOTHING,
    FAST_SPOOL_DT,
    VALVE_STEP_DEFAULTS,
    valve_step,
    valve_step_constants,
    valve_step_state,
)
from hydroarc_mj.arm.hydraulics import spool_coefficients, spool_step, valve_opening
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import nominal_model

DT = 1e-3
VALVE_AWARE = ("backstepping", "independent", "observer", "overparam", "pid")


SUB = 8   # the plant's spool on the plant's own step, DT / 8


def plant_spool(vs):
    """The plant's spool of ``vs``'s model on the plant's step: a function advancing a (2,) state over one
    controller period under a held command."""
    co = spool_coefficients(vs.order, vs.omega, vs.zeta, DT / SUB)

    def advance(state, u):
        for _ in range(SUB):
            state[:] = spool_step(vs.order, state[0], state[1], u, *co, vs.u_max)

    return advance


def told(bandwidth=80.0, model="second_order", damping=0.7):
    return nominal_model(valve=dict(valve_bandwidth_hz=bandwidth, valve_damping=damping, valve_model=model))


def test_an_ideal_nominal_valve_leaves_the_command_untouched():
    vs = valve_step_constants(nominal_model(), DT)
    assert vs.order == 0
    xd = np.array([0.1, -0.2, 0.3])
    assert valve_step(vs, valve_step_state(vs), xd, np.ones(3)) is xd
    for name in VALVE_AWARE:
        ctrl = registry.make_controller(name, nominal_model(), DT)
        assert ctrl.valve.order == 0 and ctrl.valve_aware
    assert set(VALVE_AWARE) == set(registry.builtin_names())


def test_the_step_takes_the_spool_it_is_told_of():
    assert valve_step_constants(told(), DT).order == 2
    assert valve_step_constants(told(model="first_order"), DT).order == 1
    # a spool faster than FAST_SPOOL_DT / dt (318 Hz at 1 kHz) settles within a period: taken as ideal
    assert valve_step_constants(told(0.99 * FAST_SPOOL_DT / (2 * np.pi * DT)), DT).order == 2
    assert valve_step_constants(told(1.01 * FAST_SPOOL_DT / (2 * np.pi * DT)), DT).order == 0
    for name in VALVE_AWARE:
        assert registry.make_controller(name, told(), DT).valve.order == 2


def test_the_first_order_law_leads_a_ramp_by_its_rate_over_w():
    """x_v' = w (u - x_v) and x_d = a t: u - x_d = a / w once the backward difference is the ramp's rate (hand
    computation; exact to round-off, since the filtered difference of a ramp is its slope)."""
    vs = valve_step_constants(told(model="first_order"), DT, valve_bandwidth_error=0.0)
    st = valve_step_state(vs)
    a = 2.0   # [V/s]
    for k in range(400):
        xd = np.full(3, a * k * DT)
        u = valve_step(vs, st, xd, np.zeros(3))
    np.testing.assert_allclose(u - xd, a / vs.omega, rtol=1e-9)


def test_the_second_order_law_leads_a_ramp_by_two_zeta_its_rate_over_w():
    """Second order: u - x_d -> 2 zeta a / w in continuous time; sampled at w dt = 0.5 measured 1.144 times that
    (the backward differences and the sampled spool loop); bounds 1.0-1.3."""
    vs = valve_step_constants(told(), DT, valve_bandwidth_error=0.0)
    st = valve_step_state(vs)
    a = 2.0
    for k in range(400):
        xd = np.full(3, a * k * DT)
        u = valve_step(vs, st, xd, np.zeros(3))
    ratio = (u - xd) / (2 * vs.zeta * a / vs.omega)
    assert np.all((ratio > 1.0) & (ratio < 1.3)), ratio


@pytest.mark.parametrize("model, inverse_err, with_step, without", [
    # measured: |u - inverse| 0.0127 (2nd) and 0.0021 (1st) of a 1 V, 5 Hz x_d; the true spool's error a period
    # later 0.0039 with the step against 0.103 without (2nd), 0.0174 against 0.079 (1st); bounds 1.5x, 0.5x
    ("second_order", 0.019, 0.006, 0.05),
    ("first_order", 0.0032, 0.026, 0.04),
])
def test_the_command_is_the_spools_inverse_and_the_spool_follows(model, inverse_err, with_step, without):
    vs = valve_step_constants(told(model=model), DT, valve_bandwidth_error=0.0)
    st = valve_step_state(vs)
    w, zeta, f = vs.omega, vs.zeta, 5.0
    advance = plant_spool(vs)
    driven, plain = np.zeros(2), np.zeros(2)
    inv_err, err_step, err_plain = [], [], []
    for k in range(1000):
        t = k * DT
        s, c = np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)
        xd = np.full(3, s)
        u = valve_step(vs, st, xd, np.zeros(3))
        d1, d2 = 2 * np.pi * f * c, -(2 * np.pi * f) ** 2 * s
        inverse = s + (2 * zeta * d1 / w + d2 / w**2 if vs.order == 2 else d1 / w)
        advance(driven, u[0])
        advance(plain, xd[0])
        if k > 200:
            target = np.sin(2 * np.pi * f * (t + DT))
            inv_err.append(abs(u[0] - inverse))
            err_step.append(abs(driven[0] - target))
            err_plain.append(abs(plain[0] - target))
    assert max(inv_err) < inverse_err
    assert max(err_step) < with_step and max(err_plain) > without


def test_the_command_and_the_spool_model_stop_at_the_valve_limit():
    vs = valve_step_constants(told(), DT)
    st = valve_step_state(vs)
    for _ in range(50):
        before = st.spool.copy()
        u = valve_step(vs, st, np.array([9.9, -9.9, 0.0]), np.zeros(3))
        assert np.all(np.abs(u) <= vs.u_max)
        assert np.all(np.abs(st.spool[0]) <= vs.u_max)
    # the spool model is driven by the command sent
    assert_driven_by(vs, before, st.spool, u)


def assert_driven_by(vs, before, after, u):
    """The spool model went from ``before`` to ``after`` under the command ``u`` (the plant's transition)."""
    for i in range(u.shape[0]):
        step = spool_step(vs.order, before[0, i], before[1, i], u[i], vs.a11, vs.a12, vs.a21, vs.a22, vs.b1, vs.b2,
                          vs.u_max)
        np.testing.assert_array_equal(after[:, i], step)


def test_the_robust_term_opposes_step_2s_error():
    """Once the spool model lags the command, a large z3 > 0 (too much load force) lowers the command by
    bandwidth_error |u - x^_v| (u the command without the term), a large z3 < 0 raises it by as much; the spool
    model is driven by the command sent."""
    vs = valve_step_constants(told(), DT, valve_bandwidth_error=0.2)
    commands, spools = {}, {}
    for sign in (1.0, 0.0, -1.0):
        st = valve_step_state(vs)
        valve_step(vs, st, np.full(3, 0.5), np.zeros(3))   # the model now lags a 0.5 V command
        spools[sign] = st.spool.copy()
        commands[sign] = valve_step(vs, st, np.full(3, 0.5), np.full(3, sign * 1e9))
        assert_driven_by(vs, spools[sign], st.spool, commands[sign])
    drive = np.abs(commands[0.0] - spools[0.0][0])
    assert np.all(drive > 0.1) and np.all(np.abs(commands[0.0]) + drive * 0.2 < vs.u_max)
    np.testing.assert_allclose(commands[1.0], commands[0.0] - 0.2 * drive, rtol=1e-12)
    np.testing.assert_allclose(commands[-1.0], commands[0.0] + 0.2 * drive, rtol=1e-12)


def test_the_robust_term_leaves_a_10_hz_spool_loop_calm():
    """The term on the command after the derivatives: z3 switching sign every sample on a 10 Hz spool (the
    excavator's) moves the command by the term's amplitude, 0.2 |u - x^_v|, and no more; in the spool target the
    lead multiplied each switch by about (1 - pole) / (w dt) = 10, and the command's swing grew to the valve limits.
    Measured over 200 samples of a 0.3 V target: the command at most 0.24 V from the term-free one (bound 0.3 V;
    the term in the target: 11.0 V, the command swinging across the +-10 V range)."""
    vs = valve_step_constants(told(10.0, damping=1.0), DT, valve_bandwidth_error=0.2)
    calm = vs._replace(delta=0.0)
    st, st0 = valve_step_state(vs), valve_step_state(calm)
    worst = 0.0
    for k in range(200):
        z3 = np.full(3, (1.0 if k % 2 else -1.0) * 1e9)
        u = valve_step(vs, st, np.full(3, 0.3), z3)
        u0 = valve_step(calm, st0, np.full(3, 0.3), z3)
        worst = max(worst, float(np.max(np.abs(u - u0))))
    assert worst < 0.3, worst


@pytest.mark.parametrize("option, value, text", [
    ("valve_k4", 0.0, "valve_k4 must be a finite number > 0"),
    ("valve_k5", np.nan, "valve_k5 must be a finite number > 0"),
    ("valve_filter", -1e-3, "valve_filter must be >= 0 s"),
    ("valve_bandwidth_error", 1.0, "valve_bandwidth_error must be in [0, 1)"),
    ("valve_eps", -1.0, "valve_eps must be a finite number > 0"),
])
def test_a_bad_valve_option_is_named(option, value, text):
    assert option in VALVE_STEP_DEFAULTS
    with pytest.raises(ValueError, match=text.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        registry.make_controller("observer", told(), DT, **{option: value})


def test_a_scenario_tells_the_controller_its_valve_only_through_controller_nominal():
    from hydroarc_mj.run.build import scenario_controller
    from hydroarc_mj.run.cases import get_case

    base = get_case("no_load").override({"controller.name": "observer",
                                         "plant.params": {"valve_bandwidth_hz": 80.0, "valve_damping": 0.7}})
    assert base.nominal_valve() == {}
    assert scenario_controller(base)[0].valve.order == 0      # the plant's valve alone: not told
    aware = base.override({"controller.nominal": {"valve_bandwidth_hz": 64.0}})
    assert aware.nominal_valve() == {"valve_bandwidth_hz": 64.0}
    vs = scenario_controller(aware)[0].valve
    assert vs.order == 2 and vs.omega == pytest.approx(2 * np.pi * 64.0)
    with pytest.raises(ValueError, match="unknown field"):
        nominal_model(valve={"beta_e": 1e9})


def test_the_lead_costs_sensor_noise():
    """The step's lead passes white noise on x_d on amplified (docs/controllers.md, "The valve step"): measured std
    ratio 29.0 with the defaults, 1.26 with k4 = 0.3 w, k5 = 1.5 w and a 5 ms filter (which has no lead to speak
    of); bounds 15 and 2."""
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.01, (5000, 3))
    ratios = []
    for options in ({}, dict(valve_k4=0.3, valve_k5=1.5, valve_filter=5e-3)):
        vs = valve_step_constants(told(), DT, valve_bandwidth_error=0.0, **options)
        st = valve_step_state(vs)
        u = np.array([valve_step(vs, st, noise[k].copy(), np.zeros(3)) for k in range(len(noise))])
        ratios.append(u[1000:].std() / 0.01)
    assert ratios[0] > 15 and ratios[1] < 2, ratios


def test_told_of_a_deadband_the_step_opens_the_valve_by_x_d():
    """An ideal spool with a 0.5 V deadband: the valve's opening (the plant's valve_opening) of the command is x_d
    within db (1 - tanh(2 / DEADBAND_SMOOTHING)) = 1.1e-7 V for |x_d| >= 2 db (hand computation), and stays closed
    below the residual 0.246 db; no deadband told: the law's own array."""
    db = 0.5
    vs = valve_step_constants(nominal_model(valve={"valve_deadband": db}), DT)
    assert vs.order == 0 and vs.deadband == db
    st = valve_step_state(vs)
    for x in (1.0, 2.0, 5.0, -1.0, -3.0):
        u = valve_step(vs, st, np.full(3, x), np.zeros(3))
        opening = np.array([valve_opening(ui, db) for ui in u])
        np.testing.assert_allclose(opening, x, atol=db * (1 - np.tanh(2 / DEADBAND_SMOOTHING)) + 1e-15)
    closed = valve_step(vs, st, np.full(3, 0.24 * db), np.zeros(3))
    opened = valve_step(vs, st, np.full(3, 0.25 * db), np.zeros(3))
    assert valve_opening(closed[0], db) == 0.0 < valve_opening(opened[0], db)


def test_told_of_a_delay_the_step_aims_a_delay_ahead():
    """An ideal spool, a 2 ms delay, no filter: the command for a ramp x_d = a t is x_d(t + d) exactly (hand
    computation: the backward difference of a ramp is its slope)."""
    vs = valve_step_constants(nominal_model(valve={"valve_delay": 2e-3}), DT, valve_filter=0.0)
    st = valve_step_state(vs)
    a = 2.0
    for k in range(20):
        u = valve_step(vs, st, np.full(3, a * k * DT), np.zeros(3))
        if k > 0:
            np.testing.assert_allclose(u, a * (k * DT + 2e-3), rtol=1e-12)


@pytest.mark.parametrize("told_delay, told_deadband, bound", [
    # measured: the opening's largest error against x_d a period later 0.116 V told of neither, 0.094 of the
    # deadband, 0.053 of the delay, 0.031 of both; bounds 1.3x the measured, the untold case from below
    (False, False, -0.10), (True, False, 0.07), (True, True, 0.041)])
def test_a_spool_with_deadband_and_delay_follows_when_told(told_delay, told_deadband, bound):
    """The plant's 80 Hz spool behind a 2 ms transport delay and a 0.05 V deadband, driven by the step's command
    for a 1 V, 5 Hz x_d."""
    from collections import deque

    delay, db = 2e-3, 0.05
    valve = dict(valve_bandwidth_hz=80.0, valve_damping=0.7)
    valve.update({"valve_delay": delay} if told_delay else {})
    valve.update({"valve_deadband": db} if told_deadband else {})
    vs = valve_step_constants(nominal_model(valve=valve), DT, valve_bandwidth_error=0.0)
    st = valve_step_state(vs)
    advance = plant_spool(vs)
    spool, line = np.zeros(2), deque([0.0] * round(delay / DT))
    err = []
    for k in range(1000):
        t = k * DT
        u = valve_step(vs, st, np.full(3, np.sin(2 * np.pi * 5.0 * t)), np.zeros(3))
        line.append(u[0])
        advance(spool, line.popleft())
        if k > 200:
            err.append(abs(valve_opening(spool[0], db) - np.sin(2 * np.pi * 5.0 * (t + DT))))
    assert (max(err) < bound) if bound > 0 else (max(err) > -bound)
