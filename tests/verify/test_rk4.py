"""The plant under MuJoCo's RK4 (``integrator = "rk4"``: the rod force from the current pressures, the spool by its
continuous rates): against the scipy ODE with the command held over 1 ms samples as a controller holds it (the
difference is then the integration alone), fourth order where the model is smooth, the closed-valve energy, the
closed loop at 1 ms against 0.25 ms, and the settings it refuses."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from closed_valve import energy_run  # tests/ is on sys.path
from plant_effects import EFFECTS

from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.scenario import ScenarioError
from hydroarc_mj.verify.scipy_peer import crosscheck

HOLD = 1e-3     # [s] the controller's sample: the command held over it in the plant and in the ODE


@pytest.fixture(scope="module")
def paper_rows():
    """(RK4 at 1 and 0.5 ms, Euler at 0.125 ms) against one ODE solution each."""
    _, rk4 = crosscheck((1e-3, 5e-4), integrator="rk4", hold=HOLD)
    _, euler = crosscheck((1.25e-4,), integrator="euler", hold=HOLD)
    return rk4, euler[0]


def test_rk4_at_one_millisecond_is_far_closer_to_the_ode_than_euler_at_an_eighth(paper_rows):
    """Measured at 1 ms: q within 4.6e-6 of the motion (Euler at 0.125 ms: 7.5e-4), P within 1.1e-5 of Ps (Euler
    1.6e-4); 1 ms -> 0.5 ms shrinks the q error 90x (fourth order: 16x or more). Bounds: 5x the measured error, a
    ratio of 8, and Euler 50x worse than RK4 at eight times the step."""
    (coarse, fine), euler = paper_rows
    assert np.max(coarse.q_rel) < 2.5e-5 and coarse.P_rel < 5.5e-5, coarse
    assert np.max(coarse.q_rel) / np.max(fine.q_rel) > 8.0
    assert np.max(euler.q_rel) > 50 * np.max(coarse.q_rel)


def test_rk4_with_the_plant_effects(params):
    """A 40 Hz spool, deadband, leakage, air and a relief valve (no delay: refused under RK4). Measured at 1 ms: q
    within 1.1e-5 of the motion, the spool within 5.1e-6 of u_max (Euler at 0.125 ms: 1.05e-3 and 1e-13, the
    spool's exact transition); bounds 5x."""
    fx = params.replace(**{**EFFECTS, "valve_delay": 0.0})
    ref, (row,) = crosscheck((1e-3,), params=fx, integrator="rk4", hold=HOLD)
    assert ref.P2.max() > EFFECTS["relief_pressure"]   # the relief valve opens
    assert np.max(row.q_rel) < 5.5e-5 and row.spool_rel < 2.5e-5, row


def test_closed_valve_energy_under_rk4(frictionless):
    """Frictionless, u = 0, 10 s at 1 ms: the energy error stays within 1.5e-5 J (measured; Euler at 0.125 ms:
    0.026 J) and drifts down by 1.4e-5 J (RK4 damps the oscillation slightly). Bounds 1e-4 J, never above
    +1e-5 J."""
    arm = HydraulicArm(payload=10.0, params=frictionless, timestep=1e-3, integrator="rk4")
    E = energy_run(arm, frictionless, 10.0)
    dE = E - E[0]
    assert np.max(np.abs(dE)) < 1e-4 and np.max(dE) < 1e-5, (np.max(np.abs(dE)), np.max(dE))


def test_the_closed_loop_at_one_millisecond():
    """The observer ARC on case 1: max|e| after 0.5 s at RK4 1 ms equals RK4 0.25 ms to 0.1 % (measured: to the
    fourth digit, 0.0646 / 0.0204 / 0.0141 mrad; Euler needs h -> 0 to get there: 0.0597 / 0.0190 / 0.0133 at
    0.125 ms, 0.0633 / 0.0201 / 0.0139 at 0.03 ms)."""
    got = {h: np.array(run_case(get_case("no_load").override({"plant.timestep": h, "plant.integrator": "rk4"}),
                                "observer").metrics()["max_abs_e_after_0.5s"]) for h in (1e-3, 2.5e-4)}
    assert np.max(np.abs(got[1e-3] / got[2.5e-4] - 1)) < 1e-3, got


def test_what_rk4_refuses(params):
    with pytest.raises(ValueError, match=r"valve_bandwidth_hz = 500 Hz: RK4 integrates the spool stably only for a "
                                         r"plant step <= 0.0007958 s"):
        HydraulicArm(params=params.replace(valve_bandwidth_hz=500.0), timestep=1e-3, integrator="rk4")
    HydraulicArm(params=params.replace(valve_bandwidth_hz=300.0), timestep=1e-3, integrator="rk4")
    with pytest.raises(ValueError, match="valve_delay = 0.001 s: a valve delay needs integrator \"euler\""):
        HydraulicArm(params=params.replace(valve_delay=1e-3), timestep=1e-3, integrator="rk4")
    with pytest.raises(ValueError, match="integrator must be one of euler, rk4; got 'rk2'"):
        HydraulicArm(integrator="rk2")
    with pytest.raises(ScenarioError, match="plant.integrator.*must be one of euler, rk4"):
        get_case("no_load").override({"plant.integrator": "implicit"})
    arm = HydraulicArm(timestep=1e-3, integrator="rk4")
    assert arm.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def test_the_integrators_command_names_a_missing_docs_block_before_running(tmp_path):
    import subprocess
    import sys

    (tmp_path / "docs").mkdir()
    proc = subprocess.run([sys.executable, "-m", "hydroarc_mj.cli", "integrators", "--machine", "excavator",
                           "--docs", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "excavator-integrator-table" in proc.stderr, proc.stderr
