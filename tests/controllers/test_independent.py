"""The independent (per-joint) ARC: closed-loop error bounds, estimates, ablations, exact partials."""

import numpy as np
import pytest
from measured_bounds import late_bound  # tests/ is on sys.path (pytest rootdir)

from hydroarc_controllers.independent import THETA_NAMES, cylinder_kinematics, desired_load_force, fit_cylinders
from hydroarc_mj.control.controller import nominal_model
from hydroarc_mj.control.registry import make_controller
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.motion import ReferenceMotion
from hydroarc_mj.run.result import ERROR_KEY

CASES = ("no_load", "load", "noise")
# tracking-error bounds: tests/measured_bounds.py (checked in test_tracking.py for every controller)


@pytest.fixture(scope="module")
def runs(study_runs):
    return {c: study_runs[c, "independent"] for c in CASES}


@pytest.fixture(scope="module")
def nominal():
    return nominal_model()


@pytest.mark.parametrize("case", CASES)
def test_commands_finite_and_in_range(runs, case):
    u = runs[case].u
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= 10.0
    # the valve is far from saturation without noise (measured peak 5.9 V): the law is not bang-bang
    if case != "noise":
        assert np.max(np.abs(u)) < 7.0


@pytest.mark.parametrize("case", CASES)
def test_estimates_stay_inside_bounds(runs, case, nominal):
    r = runs[case]
    b = r.theta_bounds
    assert r.theta_names == THETA_NAMES
    assert np.all(r.theta_hat >= b[:, 0] - 1e-9) and np.all(r.theta_hat <= b[:, 1] + 1e-9)


def test_adaptation_sees_the_payload(runs):
    """With 30 kg at the tip the boom's lumped load and the stick's inertia must be estimated higher
    (measured finals: d_boom 296 -> 566 N m, J_stick 7.0 -> 44 kg m^2)."""
    nl, ld = runs["no_load"].theta_hat[-1], runs["load"].theta_hat[-1]
    i_d, i_J = THETA_NAMES.index("d_boom"), THETA_NAMES.index("J_stick")
    assert ld[i_d] > nl[i_d] + 150.0
    assert ld[i_J] > 3.0 * nl[i_J]


def test_without_adaptation_bound_fails():
    # measured with adapt=False: max|e| after 0.5 s = 9.4e-4 2.4e-3 3.3e-3 (4-6x the bound)
    m = run_case("no_load", "independent", gains="paper", controller_options={"adapt": False}).metrics()
    late = np.array(m[ERROR_KEY])
    assert np.all(late > np.array(late_bound("no_load", "independent")))
    # the same as zero rates
    same = run_case("no_load", "independent", gains="paper", duration=0.6, controller_options={"gamma": [0.0] * 6})
    frozen = run_case("no_load", "independent", gains="paper", duration=0.6, controller_options={"adapt": False})
    np.testing.assert_array_equal(same.u, frozen.u)


def test_without_model_compensation_bound_fails():
    # measured with model_compensation=False: max|e| after 0.5 s = 5.1e-3 3.4e-2 7.0e-3
    m = run_case("no_load", "independent", gains="paper", controller_options={"model_compensation": False}).metrics()
    late = np.array(m[ERROR_KEY])
    assert np.all(late > np.array(late_bound("no_load", "independent")))


def test_cylinder_geometry_matches_nominal_model(nominal):
    dyn = nominal.dynamics
    geo = fit_cylinders(dyn, nominal.joint_range)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(*nominal.joint_range.T)
        x, xp, xpp = cylinder_kinematics(q, geo)
        np.testing.assert_allclose(x, dyn.cylinder_x(q), atol=1e-12)
        np.testing.assert_allclose(xp, dyn.dxdq(q), atol=1e-12)
        h = 1e-6
        fd = (dyn.dxdq(q + h) - dyn.dxdq(q - h)) / (2 * h)
        np.testing.assert_allclose(xpp, fd, rtol=1e-6, atol=1e-8)


def test_desired_load_force_partials_match_central_differences(nominal):
    geo = fit_cylinders(nominal.dynamics, nominal.joint_range)
    ref = ReferenceMotion()
    k1, k2 = 200.0, 250.0
    rng = np.random.default_rng(2)
    for t in (0.62, 1.0, 2.9):       # in an acceleration ramp, the cruise, the return ramp
        for i in range(3):
            r = ref.evaluate(t)
            q = r[0] + rng.normal(0, 0.01, 3)
            qd = r[1] + rng.normal(0, 0.05, 3)
            J, d = rng.uniform(2.0, 40.0), rng.uniform(-300.0, 300.0)

            def P(qi=q[i], qdi=qd[i], tt=t, JJ=J, dd=d, q=q, i=i):
                rr = ref.evaluate(tt)
                qq = q.copy()
                qq[i] = qi
                _, xp, xpp = cylinder_kinematics(qq, geo)
                return desired_load_force(qi, qdi, rr[0, i], rr[1, i], rr[2, i], rr[3, i], JJ, dd,
                                          xp[i], xpp[i], k1, k2)[0]

            _, xp, xpp = cylinder_kinematics(q, geo)
            out = desired_load_force(q[i], qd[i], r[0, i], r[1, i], r[2, i], r[3, i], J, d, xp[i], xpp[i],
                                     k1, k2)
            h = {"q": 1e-6, "qd": 1e-5, "t": 1e-6, "J": 1e-4, "d": 1e-3}
            fd = [(P(qi=q[i] + h["q"]) - P(qi=q[i] - h["q"])) / (2 * h["q"]),
                  (P(qdi=qd[i] + h["qd"]) - P(qdi=qd[i] - h["qd"])) / (2 * h["qd"]),
                  (P(tt=t + h["t"]) - P(tt=t - h["t"])) / (2 * h["t"]),
                  (P(JJ=J + h["J"]) - P(JJ=J - h["J"])) / (2 * h["J"]),
                  (P(dd=d + h["d"]) - P(dd=d - h["d"])) / (2 * h["d"])]
            assert out[0] == pytest.approx(P())
            for name, analytic, numeric in zip(("q", "qd", "t", "J", "d"), out[1:], fd):
                assert analytic == pytest.approx(numeric, rel=1e-5, abs=1e-3), (t, i, name)


def test_bad_options_raise(nominal):
    with pytest.raises(ValueError, match="k1"):
        make_controller("independent", nominal, 1e-3, k1=-1.0)
    with pytest.raises(ValueError, match="gamma"):
        make_controller("independent", nominal, 1e-3, gamma=[1.0] * 5)
    with pytest.raises(ValueError, match="k3"):
        make_controller("independent", nominal, 1e-3, k3=[1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="j_regressor"):
        make_controller("independent", nominal, 1e-3, j_regressor="filtered")
    for bad in (0.0, -1.0, float("nan"), True, "1"):
        with pytest.raises(ValueError, match="j_settle"):
            make_controller("independent", nominal, 1e-3, j_settle=bad)


def test_the_reference_acceleration_lets_the_valve_step_work_at_80_hz():
    """acceleration="reference" (qdd^ = qdd_r, no measured P_L in dP_Ld/dt): case 1, tuned gains, an 80 Hz valve.
    Measured: told of the valve 0.236, 0.161, 0.036 mrad, its ideal-valve error 0.235, 0.163, 0.036, not told
    0.353, 21.7, 69.3 (the default "model" acceleration told of the valve: 0.38, 29.2, 63.4, docs/valves.md).
    Bounds: told within 1.5x of the ideal valve on every joint, 20x better than not told on the boom and stick."""
    from hydroarc_mj.experiments import valves

    fields = valves.valve_fields(80.0)
    ref = {"acceleration": "reference"}   # the default where told of a valve; set for the runs not told

    def run(plant, told):
        sc = valves.scenario("independent", "tuned", plant, told=told)
        return np.array(valves.run_one(sc.override({"controller.gains": {**sc.controller.gains, **ref}}))["error"])

    ideal, untold, aware = run({}, None), run(fields, None), run(fields, fields)
    assert np.all(aware < 1.5 * ideal) and np.all(aware[1:] < untold[1:] / 20), (ideal, untold, aware)
    # told of a valve, the default is the reference acceleration
    default = valves.run_one(valves.scenario("independent", "tuned", fields, told=fields))["error"]
    np.testing.assert_array_equal(default, aware)
    with pytest.raises(ValueError, match="acceleration must be one of"):
        make_controller("independent", nominal_model(), 1e-3, acceleration="measured")


def test_told_of_a_valve_each_joint_takes_the_reference_form_where_it_is_stable():
    """acceleration=None: the reference form (0) on a joint where k3 + ks3 > k1, the model form (1) elsewhere, and
    the model form everywhere without a valve. The excavator's tuned swing (k3 + ks3 = 32.4 < k1 = 46.4 1/s) keeps
    the model form; its boom, arm and bucket take the reference form."""
    from hydroarc_mj.control.registry import resolve_gain_set

    valve = {"valve_bandwidth_hz": 10.0, "valve_damping": 1.0}
    options = resolve_gain_set("independent", "tuned", "excavator")[1]
    told = make_controller("independent", nominal_model(machine="excavator", valve=valve), 1e-3, **options)
    untold = make_controller("independent", nominal_model(machine="excavator"), 1e-3, **options)
    k3_total = np.add(options["k3"], options["ks3"])
    k = lambda c: c.model_acceleration(None, options["k1"], k3_total).tolist()
    assert k(told) == [1.0, 0.0, 0.0, 0.0] and k(untold) == [1.0] * 4
    assert told.model_acceleration("reference", 1.0, np.ones(4)).tolist() == [0.0] * 4
