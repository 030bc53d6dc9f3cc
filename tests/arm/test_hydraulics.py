"""Chamber-pressure dynamics (hydroarc_mj.arm.hydraulics, paper eqs. 5-8) and how the plant integrates them."""

from __future__ import annotations

import numpy as np
import pytest
from closed_valve import energy_run  # tests/ is on sys.path
from pressure_equations import pressure_rates as pressure_rates_written_out  # tests/ is on sys.path

from hydroarc_mj.arm.hydraulics import chamber_flows, pressure_rates, signed_root


def _args(params, i=1):
    """pressure_rates' trailing arguments for cylinder i."""
    p = params
    return (p.A1[i], p.A2[i], p.Vh1[i], p.Vh2[i], p.kq1[i], p.kq2[i], p.beta_e, p.Ps, p.Pr, p.P_vapour,
            p.dP_laminar, p.u_max)


# ----------------------------------------------------------------------------- orifice law
def test_signed_root_is_the_square_root_away_from_zero(params):
    lam = params.dP_laminar
    for dp in np.r_[np.geomspace(100 * lam, 1e8, 25), -np.geomspace(100 * lam, 1e8, 25)]:
        exact = np.sign(dp) * np.sqrt(abs(dp))
        assert signed_root(dp, lam) == pytest.approx(exact, rel=2.6e-5)
    # odd and monotonic everywhere, including the laminar band
    grid = np.linspace(-5 * lam, 5 * lam, 2001)
    g = np.array([signed_root(x, lam) for x in grid])
    np.testing.assert_allclose(g, -g[::-1], rtol=0, atol=1e-15)
    assert np.all(np.diff(g) > 0)


def test_signed_root_is_linear_near_zero(params):
    lam = params.dP_laminar
    slope = lam ** -0.5
    for dp in (1e-3 * lam, -1e-3 * lam, 1e-6 * lam, 1.0):
        assert signed_root(dp, lam) == pytest.approx(slope * dp, rel=1e-6)
    assert signed_root(0.0, lam) == 0.0


def test_flow_direction_follows_the_command_sign(params):
    p = params
    P1, P2 = 2e6, 3e6
    Q1, Q2 = chamber_flows(2.0, P1, P2, p.kq1[0], p.kq2[0], p.Ps, p.Pr, p.dP_laminar)
    assert Q1 > 0 and Q2 > 0  # into the bore side from supply, out of the rod side to tank
    assert Q1 == pytest.approx(p.kq1[0] * 2.0 * np.sqrt(p.Ps - P1), rel=1e-5)
    assert Q2 == pytest.approx(p.kq2[0] * 2.0 * np.sqrt(P2 - p.Pr), rel=1e-5)
    Q1, Q2 = chamber_flows(-2.0, P1, P2, p.kq1[0], p.kq2[0], p.Ps, p.Pr, p.dP_laminar)
    assert Q1 < 0 and Q2 < 0  # bore side to tank, supply into the rod side
    assert Q1 == pytest.approx(-p.kq1[0] * 2.0 * np.sqrt(P1 - p.Pr), rel=1e-5)
    assert Q2 == pytest.approx(-p.kq2[0] * 2.0 * np.sqrt(p.Ps - P2), rel=1e-5)
    assert chamber_flows(0.0, P1, P2, p.kq1[0], p.kq2[0], p.Ps, p.Pr, p.dP_laminar) == (0.0, 0.0)
    # past supply pressure the flow reverses (back into the supply line) instead of failing
    Q1, _ = chamber_flows(2.0, p.Ps + 1e6, P2, p.kq1[0], p.kq2[0], p.Ps, p.Pr, p.dP_laminar)
    assert Q1 < 0


def test_command_saturates_at_u_max(params):
    a = _args(params)
    state = (2e6, 3e6, 0.1, 0.05)
    at_max = pressure_rates(params.u_max, *state, *a)
    assert pressure_rates(15.0, *state, *a) == at_max
    assert pressure_rates(1e9, *state, *a) == at_max
    assert pressure_rates(-15.0, *state, *a) == pressure_rates(-params.u_max, *state, *a)
    assert pressure_rates(9.0, *state, *a) != at_max


def test_cavitation_floor(params):
    a = _args(params)
    P_vap = params.P_vapour
    # valve closed, piston pulled out: the bore side would keep falling below vapour pressure
    dP1, dP2 = pressure_rates(0.0, P_vap, 3e6, 0.1, 0.2, *a)
    assert dP1 == 0.0 and dP2 > 0
    dP1, dP2 = pressure_rates(0.0, 3e6, P_vap - 1.0, 0.1, -0.2, *a)
    assert dP2 == 0.0 and dP1 > 0
    # a chamber at the floor can still gain pressure, and above the floor nothing is clamped
    dP1, _ = pressure_rates(0.0, P_vap, 3e6, 0.1, -0.2, *a)
    assert dP1 > 0
    dP1, _ = pressure_rates(0.0, P_vap + 1.0, 3e6, 0.1, 0.2, *a)
    assert dP1 < 0


# ----------------------------------------------------------------------------- eq. (5) on logged plant data


def test_plant_pressures_follow_eq5_step_by_step(make_arm, params):
    """Euler: P_{k+1} - P_k = h rhs(u_k, P_k, x_k, xd_k) to rounding (measured max 2.3e-10 Pa, one ulp of 6 MPa)."""
    arm = make_arm(payload=25.0)
    n = int(round(0.5 / arm.timestep))  # 0.5 s of plant steps
    t = np.arange(n) * arm.timestep
    # both signs, several amplitudes, and beyond saturation on the swing
    u = np.c_[12.0 * np.sin(2 * np.pi * 1.3 * t), 3.0 * np.sin(2 * np.pi * 2.1 * t + 1.0),
              -2.0 + 4.0 * (np.sin(2 * np.pi * 0.9 * t) > 0)]
    log = {k: np.empty((n, 3)) for k in ("P1", "P2", "x", "xd", "P1_next", "P2_next")}
    for k in range(n):
        # the state the pressure rates of this step are computed at (sensors are current after a step)
        log["P1"][k], log["P2"][k], log["x"][k], log["xd"][k] = arm.P1, arm.P2, arm.x, arm.xd
        arm.step(u[k])
        log["P1_next"][k], log["P2_next"][k] = arm.P1, arm.P2
    assert np.ptp(log["x"], axis=0).min() > 1e-3 and np.ptp(log["xd"], axis=0).min() > 1e-2
    dP1, dP2 = pressure_rates_written_out(u, log["P1"], log["P2"], log["x"], log["xd"], params)
    h = arm.timestep
    # actrange clamps the integrated pressure at the vapour floor
    pred1 = np.maximum(log["P1"] + h * dP1, params.P_vapour)
    pred2 = np.maximum(log["P2"] + h * dP2, params.P_vapour)
    assert np.max(np.abs(pred1 - log["P1_next"])) < 1e-8
    assert np.max(np.abs(pred2 - log["P2_next"])) < 1e-8
    # not vacuous: per-step changes are kPa, and the run reaches saturation and the vapour floor
    assert np.max(np.abs(log["P1_next"] - log["P1"])) > 1e3
    assert np.sum(np.abs(u) > params.u_max) > 100
    assert np.sum(np.minimum(log["P1"], log["P2"]) <= params.P_vapour) > 10


# ----------------------------------------------------------------------------- closed-valve hydraulic spring
def test_closed_valve_energy_does_not_grow(make_arm, frictionless):
    """Frictionless, u = 0, 10 s: the energy error stays within +-0.053 J (measured; 1.2% of the 4.3 J
    oscillation energy, halving with h) and its mean drifts by 0.002 J. Bounds: 0.1 J and 0.01 J."""
    arm = make_arm(payload=10.0, params_=frictionless)
    E = energy_run(arm, frictionless, 10.0)
    dE = E - E[0]
    assert np.max(np.abs(dE)) < 0.1, np.max(np.abs(dE))
    assert abs(np.mean(dE[-100:])) < 0.01, np.mean(dE[-100:])


def test_closed_valve_energy_decreases_with_friction(make_arm, params):
    """Default friction: the 4.3 J of oscillation energy is gone within 2 s; no sample rises more than
    0.5 mJ (measured) above the lowest before it. Bounds: 4 J and 5 mJ."""
    arm = make_arm(payload=10.0)
    E = energy_run(arm, params, 3.0)
    assert E[-1] < E[0] - 4.0
    assert np.max(E - np.minimum.accumulate(E)) < 5e-3
