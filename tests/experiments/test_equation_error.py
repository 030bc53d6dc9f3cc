"""The equation-error stage of identify: the valve's offline spool against the plant's own, the pressure and
motion equations regressed on noise-free logs of both machines with numbers the fit is not told (tight
bounds: the stage is then exact up to the filter), and its use in identify (the noisy fit starts from it; the
equation-only method refuses what it cannot determine)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.experiments import equation_error
from hydroarc_mj.experiments.identify import Problem, identify, nominal_viscous
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.machine_log import read_log, write_log

EVERYTHING = ["beta_e", "flow_gain_scale", "leakage_internal", "payload", "coulomb_friction", "viscous_friction"]


def test_the_offline_spool_is_the_plants(machine_name="arm"):
    """A 40 Hz second-order spool, a 0.5 ms delay, the plant's own spool read at every sample against
    spool_positions from the commands alone: equal to round-off (the same transition, step by step)."""
    m = load_machine(machine_name)
    params = m.params(valve_bandwidth_hz=40.0, valve_damping=0.6, valve_delay=4 * m.timestep, valve_deadband=0.05)
    arm = HydraulicArm(params=params, machine=m)
    n_sub, n = 8, 200
    t = np.arange(n) * n_sub * arm.timestep
    u = np.c_[3 * np.sin(2 * np.pi * 7 * t), 2 * np.sign(np.sin(2 * np.pi * 5 * t)), 1.5 * np.cos(2 * np.pi * 3 * t)]
    logged = np.empty((n, 3))
    for k in range(n):
        arm.step(u[k], n_sub)
        logged[k] = arm.spool
    pos = equation_error.spool_positions(u, params, n_sub, arm.timestep)
    assert np.ptp(logged, axis=0).min() > 1.0                    # not vacuous: the spool moves volts
    assert np.max(np.abs(pos[n_sub - 1::n_sub] - logged)) < 1e-12
    # the opening about a sample: the mean of the plant steps either side, less the deadband (by hand at k = 50)
    o = equation_error.valve_openings(u, params, n_sub, arm.timestep)
    k = 50
    shut = lambda x: np.sign(x) * np.maximum(np.abs(x) - 0.05, 0.0)
    assert np.allclose(o[k], 0.5 * (shut(pos[k * n_sub - 1]) + shut(pos[k * n_sub])), rtol=0, atol=1e-15)


ARM_TRUTH = {"plant.params.beta_e": 2.0e8, "plant.payload": 12.0, "plant.params.coulomb_friction": [80.0, 60.0, 40.0],
             "plant.params.viscous_friction": [500.0, 250.0, 400.0], "plant.params.leakage_internal": 2e-12,
             "duration": 2.0}
EXCAVATOR_TRUTH = {"plant.params.beta_e": 1.4e9, "plant.payload": 900.0,
                   "plant.params.coulomb_friction": [9.28, 12800.0, 7360.0, 3200.0],
                   "plant.params.leakage_internal": 5e-12, "duration": 3.0}


def estimates(machine, case, truth, tmp_path):
    m = load_machine(machine)
    p = m.params()
    # the valves' flow gains 10 % above the file's: the flow-gain scale's truth is 1.1
    sc = get_case(case, machine).override({**truth, "plant.params.kq1": (1.1 * p.kq1).tolist(),
                                           "plant.params.kq2": (1.1 * p.kq2).tolist()})
    log = read_log(write_log(run_case(sc, "pid"), tmp_path / f"{machine}.parquet"), m.joints)
    prob = Problem(log, machine, EVERYTHING, window=0.5)
    return equation_error.estimate(log, prob.machine, prob.params, prob.payload, prob.viscous, prob.plist,
                                   prob.n_sub, prob.machine.timestep)


def test_the_equations_on_a_noise_free_arm_log(tmp_path):
    """The paper arm's case 2 (payload, no noise), 2 s, six fields at once. Measured: beta_e +0.13 %, flow-gain
    scale (truth 1.1) +5e-5, leakage -0.08 .. +0.23 %, payload +0.025 kg, Coulomb -1.2 .. -0.5 %, viscous
    -0.8 .. +1.0 %; the bounds are 4x those. A 5 % error in the chamber volumes (the pressure equation) or in the
    cylinder forces (the motion equation) fails them (checked)."""
    st = estimates("arm", "load", ARM_TRUTH, tmp_path)
    e = {k: v.value for k, v in st.estimates.items()}
    assert st.unexplained["pressure"] < 5e-4 and st.unexplained["motion"] < 3e-4, st.unexplained
    assert abs(e["beta_e"] / 2e8 - 1) < 0.005
    assert abs(e["flow_gain_scale"] / 1.1 - 1) < 2e-4
    assert abs(e["payload"] - 12.0) < 0.1
    for i, name in enumerate(("swing_cyl", "boom_cyl", "stick_cyl")):
        assert abs(e[f"leakage_internal[{name}]"] / 2e-12 - 1) < 0.01, name
        assert abs(e[f"coulomb_friction[{name}]"] / ARM_TRUTH["plant.params.coulomb_friction"][i] - 1) < 0.05, name
        assert abs(e[f"viscous_friction[{name}]"] / ARM_TRUTH["plant.params.viscous_friction"][i] - 1) < 0.04, name


def test_the_equations_on_a_noise_free_excavator_log(tmp_path):
    """The excavator's load case (900 kg), 3 s, a motor among the cylinders. Measured: beta_e +0.03 %, payload
    +0.34 kg, Coulomb -0.5 .. +0.3 %, viscous -1.0 .. +2.5 %, leakage -0.06 .. +1.0 %; bounds 4x."""
    st = estimates("excavator", "load", EXCAVATOR_TRUTH, tmp_path)
    e = {k: v.value for k, v in st.estimates.items()}
    m = load_machine("excavator")
    b = nominal_viscous(m, m.params())                 # the file's, which the plant had
    assert abs(e["beta_e"] / 1.4e9 - 1) < 0.0015
    assert abs(e["flow_gain_scale"] / 1.1 - 1) < 2e-4
    assert abs(e["payload"] - 900.0) < 1.5
    for i, name in enumerate(("swing_motor", "boom_cyl", "arm_cyl", "bucket_cyl")):
        assert abs(e[f"coulomb_friction[{name}]"] / EXCAVATOR_TRUTH["plant.params.coulomb_friction"][i] - 1) < 0.02
        assert abs(e[f"viscous_friction[{name}]"] / b[i] - 1) < 0.1, name
        assert abs(e[f"leakage_internal[{name}]"] / 5e-12 - 1) < 0.04, name


def test_the_equation_only_method_refuses_what_it_cannot_determine(tmp_path):
    sc = get_case("no_load").override({"duration": 1.0})
    log = read_log(write_log(run_case(sc, "pid"), tmp_path / "a.parquet"), ("swing", "boom", "stick"))
    with pytest.raises(ValueError, match="valve_deadband: the equation error does not determine them"):
        identify(log, "arm", ["beta_e", "valve_deadband"], window=0.25, method="equation")
    bare = dataclasses.replace(log, qd=None, P1=None, P2=None)
    with pytest.raises(ValueError, match="beta_e: the log has no pressures"):
        identify(bare, "arm", ["beta_e"], window=0.25, method="equation")
    with pytest.raises(ValueError, match="--method must be one of both, equation, output"):
        identify(log, "arm", ["beta_e"], method="guess")
