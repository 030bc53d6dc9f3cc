"""Closed-loop tracking of the coordinated ARCs and the paper's findings, from the study's real runs.

Every bound is 1.4x a value measured with the paper gains, or with the tuned gains for the tuned runs (plant
step 0.125 ms, controller 1 kHz), from the one table in ``tests/measured_bounds.py``. Where a finding of the
paper does not reproduce, the test asserts what was measured (docs/results.md, "The paper's findings"), so that a
change either way is noticed.
"""

import numpy as np
import pytest
from measured_bounds import LATE, MARGIN, MEASURED, MEASURED_TUNED, RMS  # tests/ is on sys.path (pytest rootdir)

from hydroarc_mj.control.controller import nominal_model
from hydroarc_mj.control.registry import make_controller
from hydroarc_mj.reports.findings import paper_findings
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import CASES
from hydroarc_mj.run.motion import ReferenceMotion
from hydroarc_mj.run.result import TV_KEY


def _metrics(study_runs):
    out = {}
    for (case, ctrl), r in study_runs.items():
        out.setdefault(case, {})[ctrl] = r.metrics()
    return out


@pytest.fixture(scope="module")
def findings(study_runs):
    return {f["id"]: f for f in paper_findings(_metrics(study_runs))}


@pytest.mark.parametrize("case, controller", sorted(MEASURED))
def test_tracking_within_measured_bounds(study_runs, case, controller):
    m = study_runs[case, controller].metrics()
    assert m["diverged"] is None
    late, rms = MEASURED[case, controller]
    assert np.all(np.array(m[LATE]) <= MARGIN * np.array(late)), m[LATE]
    assert np.all(np.array(m[RMS]) <= MARGIN * np.array(rms)), m[RMS]


@pytest.mark.parametrize("case, controller", sorted(MEASURED_TUNED))
def test_tuned_tracking_within_measured_bounds(tuned_study_runs, case, controller):
    """The tuned gains' runs, against bounds measured from those runs (not the paper gains')."""
    m = tuned_study_runs[case, controller].metrics()
    assert m["diverged"] is None and m["gain_set"] == "tuned"
    late, rms = MEASURED_TUNED[case, controller]
    assert np.all(np.array(m[LATE]) <= MARGIN * np.array(late)), m[LATE]
    assert np.all(np.array(m[RMS]) <= MARGIN * np.array(rms)), m[RMS]


def test_tuned_runs_keep_the_tuning_constraints(tuned_study_runs):
    """What tuning promised: the noise case's valve at most 1000 V/s per joint, at most 1 % of samples at
    the valve limit in any training case."""
    from hydroarc_mj.experiments.tuning import SATURATION_LIMIT, TV_LIMIT
    from hydroarc_mj.run.result import SATURATION_KEY

    for (case, ctrl), r in tuned_study_runs.items():
        m = r.metrics()
        if case == "noise":
            assert max(m[TV_KEY]) <= TV_LIMIT, (ctrl, m[TV_KEY])
        assert max(m[SATURATION_KEY]) <= SATURATION_LIMIT, (case, ctrl, m[SATURATION_KEY])


def test_every_run_commands_in_range_and_estimates_in_bounds(study_runs):
    ref = ReferenceMotion()
    for (case, ctrl), r in study_runs.items():
        assert r.diverged is None, (case, ctrl, r.diverged)
        assert r.t[-1] == pytest.approx(ref.duration, abs=1e-9)
        assert np.all(np.isfinite(r.u)) and np.max(np.abs(r.u)) <= 10.0, (case, ctrl)
        bounds = r.theta_bounds
        assert bounds.shape == (len(r.theta_names), 2)
        if bounds.size:
            assert np.all(r.theta_hat >= bounds[:, 0] - 1e-9) and np.all(r.theta_hat <= bounds[:, 1] + 1e-9)


def test_case1_coordinated_vs_independent(findings):
    """Paper: about 10x smaller error than the independent ARC. Measured factors (independent / coordinated,
    swing, boom, stick): observer (2.6, 3.4, 5.1), overparam (1.8, 4.5, 4.6): smaller on the coupled boom and
    stick joints, not 5x on every joint (not reproduced; docs/results.md explains)."""
    for ctrl, lo in (("observer", (1.9, 2.4, 3.6)), ("overparam", (1.3, 3.2, 3.3))):
        f = findings[f"no_load:{ctrl}_vs_independent"]
        factors = np.array(list(f["measured"][f"factor_independent_over_{ctrl}"].values()))
        assert np.all(factors >= lo), (ctrl, factors)
        assert not f["reproduced"], factors


def test_case1_overparam_better_than_observer(findings):
    """Paper: the overparametrizing ARC slightly better. Measured geometric-mean ratio overparam / observer
    1.06 (swing 1.41, boom 0.76, stick 1.10): not reproduced with the observer-based ARC's payload from the
    least-squares estimator (0.85, reproduced, with the paper's tracking-error law for it)."""
    f = findings["no_load:overparam_tracks_better_than_observer"]
    assert not f["reproduced"], f["measured"]
    assert f["measured"]["geometric_mean_ratio"] < 1.4 * 1.06


def test_case2_load_robustness(findings, study_runs):
    """Paper: same error level with the unknown 30 kg load. Measured load / no-load: observer (1.75, 5.9, 3.5),
    overparam (6.8, 4.5, 9.3): the start-up of the motion, before the payload estimates have converged, is
    where both lose (not reproduced)."""
    for ctrl, hi in (("observer", (2.5, 8.3, 4.9)), ("overparam", (9.5, 6.3, 13.0))):
        f = findings[f"load:{ctrl}_performance_robustness"]
        ratios = np.array(list(f["measured"]["ratio_load_over_no_load"].values()))
        assert np.all(ratios <= hi), (ctrl, ratios)
        assert not f["reproduced"]


def test_case2_payload_estimates(study_runs, findings):
    """The observer-based ARC's m_L (from the least-squares estimator) ends at 30.00 kg: reproduced (the
    paper's tracking-error law ends at 39.5 kg, not; tests/controllers/test_payload_estimator.py has the estimator's own
    checks). The overparametrizing ARC's ends at 31.0 kg, within 10%: the paper's "does not converge" is not
    reproduced."""
    obs = study_runs["load", "observer"]
    final = dict(zip(obs.theta_names, obs.theta_hat[-1]))
    assert abs(final["m_L"] - 30.0) <= 0.3, final
    assert findings["load:observer_payload_estimate_converges"]["reproduced"]
    assert not findings["load:overparam_payload_estimate_does_not_converge"]["reproduced"]


def test_case3_observer_more_noise_sensitive(study_runs, findings):
    """Swing valve total variation per second with sensor noise: observer 1357, overparam 812 V/s (1.67x):
    reproduced. The observer-based ARC tracks better, not worse (geometric mean ratio overparam / observer
    1.46): not reproduced (0.79, reproduced, with the paper's tracking-error law for m_L, whose estimate the
    noise drives to 15 kg with no payload)."""
    tv_obs = study_runs["noise", "observer"].metrics()[TV_KEY][0]
    tv_op = study_runs["noise", "overparam"].metrics()[TV_KEY][0]
    assert tv_obs > 1.3 * tv_op, (tv_obs, tv_op)
    assert findings["noise:observer_valve_noisier_than_overparam"]["reproduced"]
    assert not findings["noise:overparam_tracks_better_than_observer"]["reproduced"]
    # and the noise is what makes the valve busy: without it the same controller is 300x quieter
    assert study_runs["no_load", "observer"].metrics()[TV_KEY][0] < tv_obs / 100


# ----------------------------------------------------------------------------- adaptation works
PARAMETRIC = CASES["load"].override({"name": "parametric", "plant.params.coulomb_friction": [0.0, 0.0, 0.0],
                                     "plant.params.viscous_friction": [0.0, 0.0, 0.0],
                                     "disturbance.torque": [20.0, -40.0, 15.0]})


def _cycle_errors(controller, **options):
    ref = ReferenceMotion(cycles=3)
    r = run_case(PARAMETRIC, controller, gains="paper", motion=ref, controller_options=options)
    assert r.diverged is None
    period = ref.t_rest + 2 * ref.move_time + ref.t_dwell
    e = np.abs(r.e)
    cyc = [np.max(e[(r.t >= k * period + ref.t_rest) & (r.t < (k + 1) * period)], axis=0) for k in range(3)]
    return np.array(cyc)


@pytest.mark.parametrize("controller", ["observer", "overparam"])
def test_adaptation_reduces_error_over_repeated_motion(controller):
    """Parametric uncertainty only (unknown 30 kg payload and constant joint disturbance, no friction, no
    noise), the motion three times: the last cycle's error is smaller than the first's on every joint,
    and with the adaptation switched off it is not. Measured last / first cycle: observer (0.40, 0.07, 0.09),
    overparam (0.58, 0.82, 0.86); frozen estimates: 1.00 on every joint, with 8-94x larger errors."""
    cyc = _cycle_errors(controller)
    assert np.all(cyc[2] < 0.95 * cyc[0]), cyc
    frozen = _cycle_errors(controller, adapt=False)
    assert np.all(frozen[2] >= 0.99 * frozen[0]), frozen
    assert np.all(frozen[2] > 3 * cyc[2]), (frozen, cyc)


def _late_error(controller, **options):
    m = run_case("no_load", controller, gains="paper", controller_options=options).metrics()
    return m["diverged"], np.array(m[LATE])


@pytest.mark.parametrize("controller", ["observer", "overparam"])
def test_controller_without_adaptation_fails_the_bounds(controller):
    """Frozen estimates (the cylinder friction is then left to the robust terms) break the case-1 bound.
    Measured max |e| after 0.5 s: observer (1.3, 2.6, 1.9)e-4, overparam (1.6, 2.4, 3.1)e-4 rad."""
    diverged, late = _late_error(controller, adapt=False)
    assert diverged is not None or np.any(late > MARGIN * np.array(MEASURED["no_load", controller][0])), late


def test_observer_model_compensation_of_step_2_is_small():
    """Dropping the calculable dP^_Ld/dt of eq. (21) (``model_compensation=False``) changes case 1 little:
    measured max |e| after 0.5 s (0.053, 0.141, 0.108) mrad against (0.045, 0.137, 0.110) with it. Along a
    well-tracked motion the qd-dependent parts of dP_Ld/dt cancel against its reference part, and what is
    left (M qddd_d / dx/dq, about 1.4e4 N/s at the peak jerk) lags by 1/K3 only."""
    diverged, late = _late_error("observer", model_compensation=False)
    assert diverged is None
    full = np.array(MEASURED["no_load", "observer"][0])
    assert np.all(late <= MARGIN * full), late


@pytest.mark.parametrize("controller", ["observer", "overparam"])
@pytest.mark.parametrize("option, value, match", [("K2", (1.0, 2.0), r"K2 must have shape \(3,\)"),
                                                  ("k1", -1.0, "k1 must be finite and >= 0"),
                                                  ("theta0", (0, 0, np.nan, 0), "theta0 must be finite")])
def test_bad_gains_are_refused(controller, option, value, match):
    with pytest.raises(ValueError, match=match):
        make_controller(controller, nominal_model(), 1e-3, **{option: value})
