"""Long runs: the paper's motion ten times over (39.75 s) with the noise case's sensor noise.

Adaptation that drifts under noise is a known failure of adaptive control. The claim checked here, with
the tuned gains: the last cycle's max|e| (each cycle's rest, out, dwell and back, the first rest left out)
stays within GROWTH x the first cycle's on every joint, and with a 30 kg payload it holds there too.
Measured last / first (docs/controllers.md, "Long runs"):

* observer-based ARC (its m_L from the least-squares estimator): 0.70, 1.03, 0.83; with 30 kg 0.64,
  0.93, 0.90. With the paper's gains and tracking-error law for m_L (``payload_estimator="gradient"``):
  1.49, 1.77, 1.55, the estimate drifting to 20 kg with no payload: the check is sharp.
* overparametrizing ARC: 1.07, 1.02, 0.80; with 30 kg 1.05, 0.20, 0.40.
* independent ARC (delayed J regressor, J rates decreasing with T = 1 s): 0.72, 1.04, 0.85; with 30 kg
  0.68, 0.43, 0.80. With the paper's gains the same law holds too (0.86, 0.69, 0.48), and the textbook J
  law (this sample's qd in the regressor, constant rates) does not (2.10, 4.38, 1.32, J_boom 32 -> 109
  kg m^2): the check is sharp, and it is the law that holds, not only the tuned gains.
"""

import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import CASES
from hydroarc_mj.run.motion import ReferenceMotion

GROWTH = 1.2
CYCLES = 10
MOTION = ReferenceMotion(cycles=CYCLES)
NOISE_LOAD = CASES["noise"].override({"name": "noise_load", "plant.payload": 30.0})   # the noise case with 30 kg
RUNS = {   # (name, case): (gain set, options over it)
    ("observer", "noise"): ("tuned", {}),
    ("observer", "noise_load"): ("tuned", {}),
    ("observer_gradient", "noise"): ("paper", {"payload_estimator": "gradient"}),
    ("overparam", "noise"): ("tuned", {}),
    ("overparam", "noise_load"): ("tuned", {}),
    ("independent", "noise"): ("tuned", {}),
    ("independent", "noise_load"): ("tuned", {}),
    ("independent_paper", "noise"): ("paper", {}),
    ("independent_textbook", "noise"): ("paper", {"j_regressor": "measured", "j_settle": float("inf")}),
}


def cycle_errors(run, motion=MOTION) -> np.ndarray:
    """(cycles, 3): max|e| over each cycle after its first rest."""
    period = motion.t_rest + 2 * motion.move_time + motion.t_dwell
    e = np.abs(run.e)
    return np.array([np.max(e[(run.t >= k * period + motion.t_rest) & (run.t < (k + 1) * period)], axis=0)
                     for k in range(motion.cycles)])


def _run(key):
    name, case = key
    controller = {"observer_gradient": "observer", "independent_paper": "independent",
                  "independent_textbook": "independent"}.get(name, name)
    gains, options = RUNS[key]
    r = run_case(NOISE_LOAD if case == "noise_load" else case, controller, gains=gains, motion=MOTION,
                 controller_options=options)
    assert r.diverged is None, r.diverged
    return key, (cycle_errors(r), dict(zip(r.theta_names, r.theta_hat.max(axis=0))))


@pytest.fixture(scope="module")
def long_runs():
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        return dict(pool.map(_run, RUNS))


# with 30 kg: the observer-based and the independent ARC improve or hold, the overparametrizing ARC holds
PAYLOAD_GROWTH = {"observer": 1.0, "overparam": GROWTH, "independent": 1.0}


@pytest.mark.slow
@pytest.mark.parametrize("controller", list(PAYLOAD_GROWTH))
def test_error_does_not_grow_under_noise(long_runs, controller):
    cyc, _ = long_runs[controller, "noise"]
    assert np.all(cyc[-1] <= GROWTH * cyc[0]), cyc[[0, -1]]


@pytest.mark.slow
@pytest.mark.parametrize("controller", list(PAYLOAD_GROWTH))
def test_error_with_payload_improves_or_holds(long_runs, controller):
    cyc, _ = long_runs[controller, "noise_load"]
    assert np.all(cyc[-1] <= PAYLOAD_GROWTH[controller] * cyc[0]), cyc[[0, -1]]


@pytest.mark.slow
def test_the_tracking_error_law_for_the_payload_drifts(long_runs):
    """Without the least-squares estimator the same run grows past GROWTH: the check above is sharp."""
    cyc, peak = long_runs["observer_gradient", "noise"]
    assert np.any(cyc[-1] > GROWTH * cyc[0]), cyc[[0, -1]]
    assert peak["m_L"] > 10.0   # the law's payload estimate wanders with no payload on the arm


@pytest.mark.slow
def test_the_inertia_law_holds_with_the_paper_gains_and_the_textbook_law_does_not(long_runs):
    """The paper's gains: the default J law holds; this sample's qd in the J regressor and constant J rates
    grow past GROWTH, J_boom climbing well above the arm's boom inertia (32 kg m^2 at the start pose)."""
    cyc, _ = long_runs["independent_paper", "noise"]
    assert np.all(cyc[-1] <= GROWTH * cyc[0]), cyc[[0, -1]]
    cyc, peak = long_runs["independent_textbook", "noise"]
    assert np.any(cyc[-1] > GROWTH * cyc[0]), cyc[[0, -1]]
    assert peak["J_boom"] > 80.0
