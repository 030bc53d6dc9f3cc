"""The optional plant effects (docs/reference-arm.md, "Optional plant effects"), each against an
independent computation: analytic spool responses, hand-computed leakage time constants and relief
equilibria, the air law and the chamber mass balance written out anew in numpy, time shifts for the
delay and the deadband, and the ideal-valve plant for a very fast spool.
"""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_mj import HydraulicArm
from hydroarc_mj.arm.hydraulics import valve_opening
from hydroarc_mj.arm.model import build_model, largest_stable_step

P_ATM = 101325.0  # [Pa], the atmospheric pressure the air law states


def held_arm(params, q=(0.0, 0.2, -1.4), payload=0.0, timestep=None):
    """An arm whose joints cannot move (armature 1e12 kg m^2: a 10 kN m torque accelerates it by
    1e-8 rad/s^2): the chambers are closed volumes."""
    arm = HydraulicArm(payload=payload, params=params, timestep=timestep)
    arm.model.dof_armature[arm.ids.dof] = 1e12
    arm.reset(q=q)
    return arm


def signed_root(dp, lam):
    return dp / (dp ** 2 + lam ** 2) ** 0.25


# ----------------------------------------------------------------------------- spool: step response
def second_order_step(t, wn, zeta):
    """Unit-step response of wn^2 / (s^2 + 2 zeta wn s + wn^2) from rest, and its derivative."""
    if zeta < 1:
        wd = wn * np.sqrt(1 - zeta ** 2)
        e = np.exp(-zeta * wn * t)
        x = 1 - e * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta ** 2) * np.sin(wd * t))
        v = e * wn ** 2 / wd * np.sin(wd * t)
    else:
        l1, l2 = wn * (-zeta + np.sqrt(zeta ** 2 - 1)), wn * (-zeta - np.sqrt(zeta ** 2 - 1))
        x = 1 - (l2 * np.exp(l1 * t) - l1 * np.exp(l2 * t)) / (l2 - l1)
        v = -l1 * l2 * (np.exp(l1 * t) - np.exp(l2 * t)) / (l2 - l1)
    return x, v


@pytest.mark.parametrize("model, zeta", [("second_order", 0.7), ("second_order", 0.25), ("second_order", 1.8),
                                         ("first_order", 0.7)])
def test_spool_step_response_is_the_analytic_one(params, model, zeta):
    """A 3 V step from rest, 60 Hz: the spool activation at every plant step equals the analytic
    continuous response (the one-step transition is exact for a held command). Measured max error
    2e-15 of the step (spec: 1e-3)."""
    f, U = 60.0, 3.0
    arm = held_arm(params.replace(valve_bandwidth_hz=f, valve_model=model, valve_damping=zeta))
    wn = 2 * np.pi * f
    n = int(round(0.1 / arm.timestep))
    xs, vs = np.empty(n), np.empty(n)
    for k in range(n):
        arm.step((U, U, U))
        xs[k] = arm.spool[1]
        vs[k] = arm.spool_velocity[1] if model == "second_order" else np.nan
    t = np.arange(1, n + 1) * arm.timestep
    if model == "second_order":
        x, v = second_order_step(t, wn, zeta)
        np.testing.assert_allclose(vs, U * v, rtol=0, atol=1e-9 * U * wn)
    else:
        x = 1 - np.exp(-wn * t)  # time constant 1 / (2 pi f)
    err = np.max(np.abs(xs - U * x)) / U
    assert err < 1e-9, err
    assert np.ptp(xs) > 0.9 * U  # not vacuous: the spool travels the step


@pytest.mark.parametrize("model", ["second_order", "first_order"])
@pytest.mark.parametrize("f_in", [10.0, 50.0, 120.0, 300.0])
def test_spool_frequency_response_is_the_analytic_one(params, model, f_in):
    """Sine commands of 0.5 V held over each plant step (what the plant sees), spool at 50 Hz: the
    measured gain and phase (least-squares fit over whole periods after the transient) equal

    * the zero-order-hold discretization of the analytic transfer function (scipy.signal.cont2discrete,
      evaluated at e^(j w h)) to 1e-9 at every frequency (measured: 3e-13), and
    * up to 120 Hz, the continuous G(j w) times the hold's sinc(w h / 2) e^(-j w h / 2) to 1e-3 of |G|
      (measured: second order 3e-7, first order 8e-4 at 120 Hz; at 300 Hz, 6x the first-order bandwidth,
      aliasing makes it 5e-3).
    """
    from scipy.signal import cont2discrete

    f, zeta, A = 50.0, 0.7, 0.5
    arm = held_arm(params.replace(valve_bandwidth_hz=f, valve_model=model, valve_damping=zeta))
    h = arm.timestep
    w, wn = 2 * np.pi * f_in, 2 * np.pi * f
    settle = int(round(0.12 / h))  # > 12 time constants of the slowest case
    periods = max(2, int(np.ceil(0.1 * f_in)))
    n_fit = int(round(periods / f_in / h))
    k = np.arange(settle + n_fit)
    xs = np.empty(k.size)
    for j in k:
        arm.step(np.full(3, A * np.sin(w * j * h)))
        xs[j] = arm.spool[0]
    tk = (k[settle:] + 1) * h  # the spool after step j is at time (j + 1) h
    basis = np.c_[np.sin(w * tk), np.cos(w * tk)]
    s, c = np.linalg.lstsq(basis, xs[settle:], rcond=None)[0]
    measured = (s + 1j * c) / A
    if model == "second_order":
        G = wn ** 2 / (wn ** 2 - w ** 2 + 2j * zeta * wn * w)
        Ac, Bc = np.array([[0.0, 1.0], [-wn ** 2, -2 * zeta * wn]]), np.array([[0.0], [wn ** 2]])
    else:
        G = 1 / (1 + 1j * w / wn)
        Ac, Bc = np.array([[-wn]]), np.array([[wn]])
    Ad, Bd, Cd, _, _ = cont2discrete((Ac, Bc, np.eye(1, Ac.shape[0]), np.zeros((1, 1))), h, method="zoh")
    z = np.exp(1j * w * h)
    # x_(j+1) = Ad x_j + Bd u_j, both sequences at their own times j h: X(z) = (z - Ad)^-1 Bd U(z)
    Gd = (Cd @ np.linalg.solve(z * np.eye(Ad.shape[0]) - Ad, Bd))[0, 0]
    assert abs(measured - Gd) / abs(G) < 1e-9, abs(measured - Gd) / abs(G)
    zoh = np.sinc(w * h / 2 / np.pi) * np.exp(-0.5j * w * h)
    err = abs(measured - G * zoh) / abs(G)
    if f_in <= 120.0:
        assert err < 1e-3, (err, measured, G * zoh)
        # not vacuous: without the hold's delay the phase is off by w h / 2 (4e-3..0.05 rad here)
        assert abs(measured - G) / abs(G) > 2 * err


def test_spool_at_a_megahertz_is_the_ideal_valve(params):
    """valve_bandwidth_hz = 1e6 (second and first order) against the ideal valve: the observer-based
    closed loop on case 1 over the whole run agrees to 1e-6 rad (measured: 0, bit for bit: the
    spool reaches the held command within one step and the flow uses the spool at the end of it)."""
    from hydroarc_mj.run.build import run_case

    ideal = run_case("no_load", "observer", gains="paper", params=params)
    for model in ("second_order", "first_order"):
        fast = run_case("no_load", "observer", gains="paper",
                        params=params.replace(valve_bandwidth_hz=1e6, valve_model=model))
        assert fast.diverged is None and fast.q.shape == ideal.q.shape
        assert np.max(np.abs(fast.q - ideal.q)) < 1e-6, (model, np.max(np.abs(fast.q - ideal.q)))
    # a 200 Hz spool is not the ideal valve (so the comparison can tell): over the run it departs by
    # 1.8e-4 rad (measured; 4e-6 rad over the first second only)
    slow = run_case("no_load", "observer", gains="paper", params=params.replace(valve_bandwidth_hz=200.0))
    assert np.max(np.abs(slow.q - ideal.q)) > 1e-5


def test_spool_stops_at_u_max(params):
    """A 9 V step into a lightly damped spool (zeta 0.2, 53 % overshoot): it follows 9 s(t) (s the analytic
    unit-step response) until the step that would pass 10 V, stops there at rest, and from there follows
    the analytic response from rest at 10 V to the 9 V command, 10 - s(t - t_stop), to 1e-9 V."""
    f, zeta, U = 40.0, 0.2, 9.0
    arm = held_arm(params.replace(valve_bandwidth_hz=f, valve_damping=zeta))
    wn, h = 2 * np.pi * f, arm.timestep
    n = int(round(0.05 / h))
    xs = np.empty(n)
    for k in range(n):
        arm.step((U, U, U))
        xs[k] = arm.spool[2]
    t = np.arange(1, n + 1) * h
    free, _ = second_order_step(t, wn, zeta)
    k1 = int(np.argmax(U * free > params.u_max))  # the first step whose exact end point passes the stop
    np.testing.assert_allclose(xs[:k1], U * free[:k1], rtol=0, atol=1e-9)
    assert xs[k1] == params.u_max
    back, _ = second_order_step(t[k1 + 1:] - t[k1], wn, zeta)
    np.testing.assert_allclose(xs[k1 + 1:], params.u_max - (params.u_max - U) * back, rtol=0, atol=1e-9)
    assert np.all(xs <= params.u_max) and xs[-1] < params.u_max - 0.5


# ----------------------------------------------------------------------------- deadband and delay
def _trajectory(arm, commands):
    out = np.empty((len(commands), 12))
    for k, u in enumerate(commands):
        arm.step(u)
        out[k] = np.r_[arm.q, arm.qd, arm.P1, arm.P2]
    return out


COMMANDS = np.c_[2.0 * np.sin(2 * np.pi * 3.0 * np.arange(1600) * 1.25e-4),
                 -1.5 * np.cos(2 * np.pi * 2.0 * np.arange(1600) * 1.25e-4),
                 np.where(np.arange(1600) % 400 < 200, 1.0, -0.2)]


def test_deadband_shifts_the_command_by_its_width(params):
    """Ideal valve, deadband 0.3 V: the plant equals the plant without deadband under the command
    moved towards 0 by 0.3 V (0 inside the band) - state trajectories equal to 1e-12 (measured: bit for
    bit); the deadband really changes the motion (by far more)."""
    db = 0.3
    a = _trajectory(HydraulicArm(params=params.replace(valve_deadband=db)), COMMANDS)
    shifted = np.sign(COMMANDS) * np.maximum(np.abs(COMMANDS) - db, 0.0)
    assert np.sum(np.abs(COMMANDS) < db) > 100 and np.sum(np.abs(COMMANDS) > db) > 1000
    b = _trajectory(HydraulicArm(params=params), shifted)
    scale = np.ptp(b, axis=0) + 1e-30
    assert np.max(np.abs(a - b) / scale) < 1e-12
    c = _trajectory(HydraulicArm(params=params), COMMANDS)
    assert np.max(np.abs(a - c) / scale) > 1e-3
    # the opening law itself
    assert [valve_opening(x, db) for x in (-1.0, -0.3, -0.1, 0.0, 0.2, 0.3, 2.0)] == pytest.approx(
        [-0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 1.7], abs=1e-15)


@pytest.mark.parametrize("spool", [0.0, 40.0])
def test_delay_shifts_the_response_by_whole_steps(params, spool):
    """valve_delay = 8 plant steps (1 ms): the arm's trajectory is exactly that of the undelayed arm
    under the command shifted by 8 steps (0 V before), for the ideal valve and a 40 Hz spool
    (measured: bit for bit); one step more or less is far off."""
    N = 8
    p = params.replace(valve_bandwidth_hz=spool)
    ta = _trajectory(HydraulicArm(params=p.replace(valve_delay=N * 1.25e-4)), COMMANDS)
    shifted = np.r_[np.zeros((N, 3)), COMMANDS[:-N]]
    tb = _trajectory(HydraulicArm(params=p), shifted)
    scale = np.ptp(tb, axis=0) + 1e-30
    assert np.max(np.abs(ta - tb) / scale) < 1e-12
    for off in (N - 1, N + 1):
        other = _trajectory(HydraulicArm(params=p), np.r_[np.zeros((off, 3)), COMMANDS[:-off]])
        assert np.max(np.abs(ta - other) / scale) > 1e-4


def test_delay_stays_whole_steps_late_in_a_long_run(params):
    """6 s at a 0.1 ms step, delay 7 steps, a command that changes every step: at every step the valve
    sees exactly the command of 7 steps ago (mj_readCtrl, as the callback reads it), and the delayed arm
    equals the undelayed one under the shifted command. (MuJoCo's delay line keys samples by the
    accumulated d->time; with the delay set to exactly 7 h instead of 6.5 h the read is one step late
    from t = 4.0005 s on.)"""
    import mujoco

    N, h, n = 7, 1e-4, 60000
    rng = np.random.default_rng(0)
    cmd = np.zeros((n, 3))
    cmd[:, 0] = 0.02 * rng.standard_normal(n)  # small: the swing barely moves
    a = HydraulicArm(params=params.replace(valve_delay=N * h), timestep=h)
    b = HydraulicArm(params=params, timestep=h)
    res = np.zeros(1)
    late = 0
    for k in range(n):
        a.data.ctrl[a.ids.actuators] = cmd[k]
        seen = mujoco.mj_readCtrl(a.model, a.data, int(a.ids.actuators[0]), a.data.time, res, 0)[0]
        late += seen != (cmd[k - N, 0] if k >= N else 0.0)
        a.step(cmd[k])
        b.step(cmd[k - N] if k >= N else np.zeros(3))
    assert a.t > 5.99 and late == 0
    np.testing.assert_array_equal(np.r_[a.q, a.qd, a.P1, a.P2], np.r_[b.q, b.qd, b.P1, b.P2])


# ----------------------------------------------------------------------------- leakage
def _volumes(params, arm):
    x = arm.x
    return params.Vh1 + params.A1 * x, params.Vh2 - params.A2 * x


def test_internal_leakage_time_constant(params):
    """Valve closed, arm held, P1 - P2 moved 2 MPa off its holding value, leakage_internal 1.25e-12
    (5x typical): P1 - P2 decays exponentially to 0 with tau = 1 / (beta_e C (1/V1 + 1/V2)), computed
    by hand, to 1e-3 (measured: 6e-5, the Euler step's own h / (2 tau)); V1 P1 + V2 P2 (the oil
    volume, to first order) is conserved: the leak only moves oil across the piston."""
    C = 1.25e-12
    p = params.replace(leakage_internal=C)
    arm = held_arm(p)
    arm.reset(q=(0.0, 0.2, -1.4), P1=arm.P1 + 1e6, P2=arm.P2 - 1e6)
    V1, V2 = _volumes(p, arm)
    tau = 1.0 / (p.beta_e * C * (1 / V1 + 1 / V2))
    d0, m0 = arm.P1 - arm.P2, V1 * arm.P1 + V2 * arm.P2
    T = 1.0
    arm.step((0.0, 0.0, 0.0), int(round(T / arm.timestep)))
    d1 = arm.P1 - arm.P2
    tau_sim = -T / np.log(d1 / d0)
    np.testing.assert_allclose(tau_sim, tau, rtol=1e-3)
    assert np.all((tau > 0.5) & (tau < 5.0)), tau  # about 1 s: the run shows most of the decay
    # held to 6e-11 m of rod motion, which moves V P by 3e-9 of it
    np.testing.assert_allclose(V1 * arm.P1 + V2 * arm.P2, m0, rtol=1e-7)


def test_external_leakage_time_constant(params):
    """Valve closed, arm held, leakage_external 5e-14 (documented maximum): each chamber decays to
    tank pressure with tau = V / (beta_e C), computed by hand, to 1e-3."""
    C = 5e-14
    p = params.replace(leakage_external=C)
    arm = held_arm(p)
    V1, V2 = _volumes(p, arm)
    P10, P20 = arm.P1 - p.Pr, arm.P2 - p.Pr
    T = 2.0
    arm.step((0.0, 0.0, 0.0), int(round(T / arm.timestep)))
    for P0, Pend, V in ((P10, arm.P1 - p.Pr, V1), (P20, arm.P2 - p.Pr, V2)):
        tau_sim = -T / np.log(Pend / P0)
        np.testing.assert_allclose(tau_sim, V / (p.beta_e * C), rtol=1e-3)
        assert np.all(Pend < 0.99 * P0)


def _log_driven(arm, commands):
    """Per plant step: the state the rates are computed at (P, x, xd, V_cav) and what follows it (P, spool,
    V_cav one step later)."""
    n = len(commands)
    log = {k: np.empty((n, 3)) for k in ("P1", "P2", "x", "xd", "Vc", "P1n", "P2n", "Vcn", "spn")}
    for k, u in enumerate(commands):
        log["P1"][k], log["P2"][k], log["x"][k], log["xd"][k], log["Vc"][k] = arm.P1, arm.P2, arm.x, arm.xd, \
            arm.cavitation_volume
        arm.step(u)
        log["P1n"][k], log["P2n"][k], log["Vcn"][k] = arm.P1, arm.P2, arm.cavitation_volume
        log["spn"][k] = arm.spool if arm.spool is not None else np.clip(u, -arm.params.u_max, arm.params.u_max)
    return log


def air_modulus(P, beta, a):
    """Oil with entrained air written out from Boyle's law: the air's volume fraction at absolute
    pressure p is x = a (p0/p) / (1 - a + a p0/p); compliances add by volume: 1/beta = (1-x)/beta_oil + x/p."""
    if a == 0:
        return np.full_like(P, beta)
    p = P + P_ATM
    x = a * (P_ATM / p) / (1 - a + a * P_ATM / p)
    return 1.0 / ((1 - x) / beta + x / p)


def net_flows(p, log):
    """Net flows into each chamber [m^3/s] of every effect, written out anew (not the plant's code)."""
    P1, P2, xd = log["P1"], log["P2"], log["xd"]
    op = np.sign(log["spn"]) * np.maximum(np.abs(log["spn"]) - p.valve_deadband, 0.0)
    g = lambda dp: signed_root(dp, p.dP_laminar)
    fwd = op >= 0
    Q1 = p.kq1 * op * np.where(fwd, g(p.Ps - P1), g(P1 - p.Pr))
    Q2 = p.kq2 * op * np.where(fwd, g(P2 - p.Pr), g(p.Ps - P2))
    leak = p.leakage_internal * (P1 - P2)
    q1 = -p.A1 * xd + Q1 - leak - p.leakage_external * (P1 - p.Pr)
    q2 = p.A2 * xd - Q2 + leak - p.leakage_external * (P2 - p.Pr)
    if p.relief_pressure > 0:
        q1 = q1 - p.relief_gain * np.maximum(P1 - p.relief_pressure, 0.0)
        q2 = q2 - p.relief_gain * np.maximum(P2 - p.relief_pressure, 0.0)
    return q1, q2


EFFECTS = dict(valve_bandwidth_hz=60.0, valve_deadband=0.1, leakage_internal=1.25e-12, leakage_external=5e-14,
               relief_pressure=5.5e6, relief_gain=1e-9, air_fraction=0.01)


@pytest.mark.parametrize("effects", [EFFECTS, dict(EFFECTS, air_fraction=0.0),
                                     dict(EFFECTS, valve_bandwidth_hz=0.0, air_fraction=0.0)],
                         ids=["all", "all_but_air", "no_spool_no_air"])
def test_chamber_mass_balance_on_logged_steps(make_arm, params, effects):
    """A hard-driven arm (saturating commands, the vapour floor, the relief valve): on every plant
    step, V/beta(P) (P_next - P) = h (q_net + q_floor) for each chamber, with q_net of every effect
    written out in numpy and q_floor the flow the cavitation floor discards; and the cavitation volume
    grows by exactly h sum(q_floor). Holds to 1e-6 of the flows (measured 1e-13). With air the
    chambers never reach the floor: the air's stiffness vanishes with the absolute pressure."""
    p = params.replace(**effects)
    arm = make_arm(payload=25.0, params_=p)
    h = arm.timestep
    n = int(round(0.7 / h))
    t = np.arange(n) * h
    u = np.c_[12.0 * np.sin(2 * np.pi * 1.3 * t), 3.0 * np.sin(2 * np.pi * 2.1 * t + 1.0),
              -2.0 + 4.0 * (np.sin(2 * np.pi * 0.9 * t) > 0)]
    log = _log_driven(arm, u)
    q1, q2 = net_flows(p, log)
    scale = max(np.max(np.abs(q1)), np.max(np.abs(q2)))
    floor_flow = np.zeros((n, 3))
    for P, Pn, q, V in ((log["P1"], log["P1n"], q1, p.Vh1 + p.A1 * log["x"]),
                        (log["P2"], log["P2n"], q2, p.Vh2 - p.A2 * log["x"])):
        b = air_modulus(P, p.beta_e, p.air_fraction)
        stored = V / b * (Pn - P) / h  # the flow the pressure change stores
        at_floor = Pn <= p.P_vapour
        assert np.max(np.abs(stored - q)[~at_floor]) < 1e-6 * scale
        floor_flow += np.where(at_floor, stored - q, 0.0)
        assert np.all(stored[at_floor] - q[at_floor] > -1e-6 * scale)  # the floor only ever adds volume
    np.testing.assert_allclose((log["Vcn"] - log["Vc"]) / h, floor_flow, rtol=0, atol=1e-6 * scale)
    # not vacuous: the run meets the floor (and discards volume) and the relief setting
    if p.air_fraction == 0:
        assert arm.cavitation_volume.max() > 1e-6
    else:
        assert arm.cavitation_volume.max() == 0 and min(log["P1"].min(), log["P2"].min()) < 0.0
    assert max(log["P1"].max(), log["P2"].max()) > p.relief_pressure


# ----------------------------------------------------------------------------- relief valve
def _drive_into_stop(p, T=1.5):
    """Boom driven up at +10 V from near its upper joint limit, which stops it: the bore side fills."""
    arm = HydraulicArm(params=p)
    arm.reset(q=(0.0, 0.62, -1.57))
    n = int(round(T / arm.timestep))
    P1 = np.empty(n)
    for k in range(n):
        arm.step((0.0, 10.0, 0.0))
        P1[k] = arm.P1[1]
    return arm, P1


def test_ideal_relief_valve_caps_the_chamber_pressure(params):
    """relief_gain = inf: the chamber reaches the 5 MPa setting and never exceeds it (without the
    relief valve the same run reaches 6.9 MPa, the supply)."""
    setting = 5.0e6
    arm, P1 = _drive_into_stop(params.replace(relief_pressure=setting, relief_gain=np.inf))
    assert np.max(np.r_[P1, arm.P2]) <= setting
    assert P1[-1] == setting
    assert abs(arm.qd[1]) < 1e-3  # the boom is at its stop
    _, free = _drive_into_stop(params)
    assert free[-1] > 6.8e6


def test_proportional_relief_settles_at_the_hand_equilibrium(params):
    """relief_gain 1e-9: at the stop, the valve's inflow kq1 u_max g(Ps - P1) equals the relief flow
    relief_gain (P1 - setting); solved by hand (bisection), the plant settles there to 1e-4 of the
    setting, above the setting by that override (0.43 MPa here)."""
    setting, gain = 5.0e6, 1e-9
    arm, P1 = _drive_into_stop(params.replace(relief_pressure=setting, relief_gain=gain), T=2.0)
    k1 = params.kq1[1] * params.u_max
    f = lambda P: k1 * signed_root(params.Ps - P, params.dP_laminar) - gain * (P - setting)
    lo, hi = setting, params.Ps
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    np.testing.assert_allclose(P1[-1], lo, rtol=1e-4)
    assert lo - setting > 1e5
    assert np.max(P1[-4000:]) <= lo * (1 + 1e-4)


# ----------------------------------------------------------------------------- entrained air
def test_air_law(params):
    """The law (hydraulics.effective_bulk_modulus) against Boyle's law written out here, and its limits:
    beta_e without air, p / a near atmospheric pressure with air, beta_e at high pressure."""
    from hydroarc_mj.arm.hydraulics import effective_bulk_modulus

    P = np.r_[-9e4, -5e4, 0.0, 1e5, 1e6, 6.9e6]
    for a in (0.0, 0.001, 0.01, 0.02):
        mine = np.array([effective_bulk_modulus(x, params.beta_e, a, P_ATM) for x in P])
        np.testing.assert_allclose(mine, air_modulus(P, params.beta_e, a), rtol=1e-12)
    b0 = effective_bulk_modulus(0.0, params.beta_e, 0.01, P_ATM)
    np.testing.assert_allclose(b0, P_ATM / 0.01, rtol=0.05)  # ~ p / a at atmospheric pressure
    assert effective_bulk_modulus(6.9e6, params.beta_e, 0.01, P_ATM) > 0.99 * params.beta_e * 0.99


def test_pressure_build_up_follows_the_air_stiffness(params):
    """Arm held, both chambers opened to supply/tank at 1 V from 0.2 MPa: each logged step's pressure rise
    is beta(P) Q / V with beta the law written out here, to 1e-9; with 2 % air the bore side takes
    2.7x longer to climb to 1 MPa than without (measured 0.080 s against 0.030 s)."""
    times = {}
    for a in (0.0, 0.02):
        p = params.replace(air_fraction=a)
        arm = held_arm(p)
        arm.reset(q=(0.0, 0.2, -1.4), P1=2e5, P2=2e5)
        V1, V2 = _volumes(p, arm)
        h = arm.timestep
        P1 = [arm.P1[1]]
        while P1[-1] < 1e6 and len(P1) < 40000:
            arm.step((1.0, 1.0, 1.0))
            P1.append(arm.P1[1])
        P1 = np.array(P1)
        Q = p.kq1[1] * 1.0 * signed_root(p.Ps - P1[:-1], p.dP_laminar)
        pred = P1[:-1] + h * air_modulus(P1[:-1], p.beta_e, a) * Q / V1[1]
        np.testing.assert_allclose(P1[1:], pred, rtol=1e-9)
        times[a] = len(P1) * h
    assert times[0.02] > 2 * times[0.0], times


# ----------------------------------------------------------------------------- stability and step checks
def test_large_leakage_or_relief_gain_is_refused_at_build_time(params):
    """An explicit step too large for the leakage/relief flows is a ValueError at build time that names
    the field, its value and the largest stable step (not a NaN later); a step below it builds."""
    p = params.replace(leakage_internal=1e-7)
    with pytest.raises(ValueError, match=r"leakage_internal = \[1e-07, 1e-07, 1e-07\].*stable only for a plant "
                                         r"step <= [0-9.e-]+ s .*plant step is 0.000125 s"):
        build_model(p)
    m = build_model(p, timestep=1e-5)
    h_max = largest_stable_step(m, p)
    assert np.all(h_max > 1e-5) and np.all(h_max < 1.25e-4)
    with pytest.raises(ValueError, match=r"relief_gain = 1e-06 .*stable only for a plant step"):
        build_model(params.replace(relief_pressure=6e6, relief_gain=1e-6))
    # the criterion is the explicit step's own limit: at the held pose, with K written out here, the
    # pressures decay at 0.95 * 2 / lambda_max and oscillate with growing amplitude at 1.05 * 2 / lambda_max
    arm = held_arm(p, timestep=1e-5)
    V1, V2 = _volumes(p, arm)
    C = p.leakage_internal
    lam = [np.linalg.eigvals(p.beta_e * np.array([[C[i] / V1[i], -C[i] / V1[i]], [-C[i] / V2[i], C[i] / V2[i]]])).max()
           for i in range(3)]
    assert np.all(2 / np.array(lam) >= h_max)  # the build-time bound is on the safe side at this pose
    for factor, grows in ((0.95, False), (1.05, True)):
        arm.model.opt.timestep = factor * 2 / lam[1]
        arm.reset(q=(0.0, 0.2, -1.4), P1=np.full(3, 3e6), P2=np.full(3, 2e6))
        arm.step((0.0, 0.0, 0.0), 200)
        d = abs(arm.P1[1] - arm.P2[1])
        assert (d > 1e7) == grows, (factor, d)


def test_delay_must_be_whole_steps(params):
    with pytest.raises(ValueError, match=r"ArmParams.valve_delay must be a non-negative whole multiple of the plant "
                                         r"step 0.000125 s; got 0.0003 s \(2.4 steps\)"):
        build_model(params.replace(valve_delay=3e-4))
    m = build_model(params.replace(valve_delay=3e-4), timestep=1e-4)
    assert m.actuator_history[0, 0] == 4  # 3 steps, one spare sample


LARGEST = {
    "valve_bandwidth_10Hz": dict(valve_bandwidth_hz=10.0, valve_damping=0.3),
    "valve_first_order_10Hz": dict(valve_bandwidth_hz=10.0, valve_model="first_order"),
    "valve_deadband": dict(valve_deadband=0.5),
    "valve_delay": dict(valve_delay=5e-3),
    "leakage": dict(leakage_internal=1.25e-12, leakage_external=5e-14),
    "relief": dict(relief_pressure=5e6, relief_gain=1e-8),
    "relief_ideal": dict(relief_pressure=5e6, relief_gain=np.inf),
    "air": dict(air_fraction=0.02),
}


def _short_study_run(job):
    from hydroarc_mj.arm.params import default_params
    from hydroarc_mj.run.build import run_case

    name, controller = job
    r = run_case("load", controller, gains="paper", params=default_params().replace(**LARGEST[name]), duration=2.0)
    return name, controller, r.diverged, bool(np.all(np.isfinite(r.q))), r.t.size


def test_each_effect_at_its_largest_value_runs_without_divergence():
    """Each effect at its largest documented value, every controller on the load case (30 kg, the case
    that meets the vapour floor), the first 2 s (the first move out), default step: no divergence, every
    sample finite."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    from hydroarc_mj.control import registry

    jobs = [(n, c) for n in LARGEST for c in registry.builtin_names()]
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        results = list(pool.map(_short_study_run, jobs))
    bad = [r for r in results if r[2] is not None or not r[3] or r[4] != 2001]
    assert not bad, bad


def test_cavitation_volume_is_a_run_metric(study_runs):
    """RunResult.metrics()["cavitation_volume"] [m^3] per cylinder: > 0 in every run whose log shows a
    chamber at the vapour floor, exactly 0 in the runs that never come near it (cases 1 and 3)."""
    for (case, ctrl), r in study_runs.items():
        m = r.metrics()
        vol = np.asarray(m["cavitation_volume"])
        assert vol.shape == (3,) and np.all(vol >= 0)
        if m["cavitation_samples"] > 0:
            assert vol.sum() > 0, (case, ctrl)
        if case != "load":
            assert np.all(vol == 0), (case, ctrl, vol)
    assert sum(np.sum(r.metrics()["cavitation_volume"]) > 0 for r in study_runs.values()) >= 2
