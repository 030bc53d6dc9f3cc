"""The compiled closed loop (hydroarc_mj.run.loop) against the Python loop it replaces: bit for bit.

The Python loop of ``simulate`` is the reference (it is also the fallback for controllers without a
compiled law). Every built-in controller on every case, full runs: every logged array equal, not close.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from numba import njit

from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller, Kernel, nominal_model
from hydroarc_mj.run import loop
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import CASES
from hydroarc_mj.run.motion import ReferenceMotion
from hydroarc_mj.run.simulate import CONTROL_DT, simulate

STUDY_CASES = tuple(CASES)
STUDY_CONTROLLERS = tuple(registry.builtin_names())

ARRAYS = ("t", "q", "q_des", "qd", "qd_des", "u", "P1", "P2", "F", "q_meas", "theta_hat", "V_cav", "spool")


def assert_same_run(a, b):
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, (name, x.shape, y.shape)
        assert np.array_equal(x, y, equal_nan=True), (name, float(np.nanmax(np.abs(x - y))))
    assert a.diverged == b.diverged
    assert a.cavitation_samples == b.cavitation_samples
    assert np.array_equal(a.theta_bounds, b.theta_bounds, equal_nan=True)


@pytest.mark.slow
@pytest.mark.parametrize("case", STUDY_CASES)
@pytest.mark.parametrize("controller", STUDY_CONTROLLERS)
def test_compiled_loop_is_bit_identical_to_the_python_loop(study_runs, case, controller):
    """The study's full runs (compiled loop) equal the Python loop's, every sample, every array."""
    compiled = study_runs[case, controller]
    python = run_case(case, controller, gains="paper", compiled=False)
    assert python.diverged is None
    assert_same_run(compiled, python)


def test_run_case_takes_the_compiled_loop_for_builtins():
    for name in STUDY_CONTROLLERS:
        ctrl = registry.make_controller(name, nominal_model(), CONTROL_DT)
        assert type(ctrl).kernel is not Controller.kernel, name
    r = run_case("no_load", "pid", gains="paper", duration=0.01, compiled=True)
    assert r.t.size == 11


def test_noise_drawn_at_once_equals_one_draw_per_sample():
    """What the compiled path relies on: numpy's stream does not depend on how the draws are split."""
    a = np.random.default_rng(7)
    b = np.random.default_rng(7)
    first = a.standard_normal(12)
    rest = a.standard_normal((500, 12))
    seq = np.array([b.standard_normal(12) for _ in range(501)])
    assert np.array_equal(np.vstack([first, rest]), seq)


# ----------------------------------------------------------------------------- fallback
class PythonP(Controller):
    """A controller in plain Python (no kernel): the loop calls it each sample."""

    name = "python_p"

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        return -40.0 * (meas.q - meas.reference[0])


def test_a_python_controller_runs_in_the_python_loop():
    arm = HydraulicArm()
    ctrl = PythonP(nominal_model(), CONTROL_DT)
    r = simulate(arm, ctrl, ReferenceMotion(), duration=0.2)
    assert r.diverged is None and r.t.size == 201
    with pytest.raises(ValueError, match="offers no kernel"):
        simulate(arm, PythonP(nominal_model(), CONTROL_DT), ReferenceMotion(), duration=0.01, compiled=True)


def test_the_scipy_plant_runs_in_the_python_loop(params):
    from hydroarc_mj.verify.scipy_peer import ScipyPlant

    plant = ScipyPlant(params, 0.0)
    ctrl = registry.make_controller("pid", nominal_model(), CONTROL_DT)
    r = simulate(plant, ctrl, ReferenceMotion(), duration=0.01)
    assert r.t.size == 11
    with pytest.raises(ValueError, match="no native"):
        simulate(plant, registry.make_controller("pid", nominal_model(), CONTROL_DT), ReferenceMotion(),
                 duration=0.01, compiled=True)


# ----------------------------------------------------------------------------- a compiled test law
class ToyState(NamedTuple):
    count: np.ndarray   # samples seen
    gain: np.ndarray


@njit(cache=True)
def toy_step(nan_after, state, q, qd, P1, P2, ref):
    """A proportional valve on the angle error that returns NaN from sample nan_after on."""
    state.count[0] += 1.0
    u = np.empty(3)
    for i in range(3):
        u[i] = -state.gain[0] * (q[i] - ref[0, i])
    if state.count[0] > nan_after:
        u[1] = np.nan
    return u


@njit(cache=True)
def toy_theta(state, out):
    out[0] = state.count[0]


class Toy(Controller):
    name = "toy_compiled"
    theta_names = ("count",)

    def __init__(self, nominal, dt, nan_after=1e9, theta=toy_theta):
        super().__init__(nominal, dt)
        self.nan_after = float(nan_after)
        self.theta_fn = theta

    def reset(self, t, meas):
        self.state = ToyState(np.zeros(1), np.array([40.0]))

    def update(self, t, meas):
        return toy_step(self.nan_after, self.state, meas.q, meas.qd, meas.P1, meas.P2, meas.reference)

    @property
    def theta_hat(self):
        return self.state.count.copy()

    def kernel(self):
        return Kernel(toy_step, self.theta_fn, (self.nan_after,), self.state)


def test_a_plugin_law_runs_compiled_and_equal():
    python, compiled = (simulate(HydraulicArm(), Toy(nominal_model(), CONTROL_DT), ReferenceMotion(), duration=0.3,
                                 compiled=c) for c in (False, True))
    assert compiled.diverged is None and compiled.t.size == 301
    assert_same_run(python, compiled)


def test_a_kernel_returning_nan_stops_the_run_and_keeps_its_log():
    python, compiled = (simulate(HydraulicArm(), Toy(nominal_model(), CONTROL_DT, nan_after=100), ReferenceMotion(),
                                 duration=0.3, compiled=c) for c in (False, True))
    assert "returned an invalid command" in compiled.diverged and "t = 0.1000 s" in compiled.diverged
    assert compiled.t.size == 100
    assert_same_run(python, compiled)


def test_a_diverging_plant_stops_the_compiled_run_with_time_and_state(params):
    """An absurd bulk modulus: the plant diverges within a few steps, the run keeps what it logged."""
    bad = params.replace(beta_e=1e16)
    runs = []
    for compiled in (False, True):
        arm = HydraulicArm(params=bad)
        runs.append(simulate(arm, registry.make_controller("pid", nominal_model(), CONTROL_DT), ReferenceMotion(),
                             duration=0.2, compiled=compiled))
        runs[-1].final_qpos = arm.data.qpos.copy()
        runs[-1].final_time = arm.t
    python, compiled = runs
    assert compiled.diverged is not None and "diverged at t =" in compiled.diverged and "q =" in compiled.diverged
    assert 0 < compiled.t.size < 201
    assert_same_run(python, compiled)
    assert compiled.final_time == python.final_time
    assert np.array_equal(compiled.final_qpos, python.final_qpos, equal_nan=True)


@njit(cache=True)
def wrong_theta(state, out):
    out[0] = -1.0


@njit(cache=True)
def raising_step(limit, state, q, qd, P1, P2, ref):
    state.count[0] += 1.0
    if state.count[0] > limit:
        raise ZeroDivisionError("law failed on purpose")
    return np.zeros(3)


class Raising(Toy):
    def kernel(self):
        return Kernel(raising_step, toy_theta, (self.nan_after,), self.state)

    def update(self, t, meas):
        return raising_step(self.nan_after, self.state, meas.q, meas.qd, meas.P1, meas.P2, meas.reference)


def test_an_error_raised_in_a_compiled_law_reaches_the_caller():
    for compiled in (False, True):
        with pytest.raises(ZeroDivisionError, match="on purpose"):
            simulate(HydraulicArm(), Raising(nominal_model(), CONTROL_DT, nan_after=20), ReferenceMotion(),
                     duration=0.1, compiled=compiled)


def test_a_theta_writer_that_disagrees_with_theta_hat_is_refused():
    ctrl = Toy(nominal_model(), CONTROL_DT, theta=wrong_theta)
    with pytest.raises(ValueError, match="theta writer"):
        simulate(HydraulicArm(), ctrl, ReferenceMotion(), duration=0.01)


def test_status_codes_are_distinct():
    assert len({loop.OK, loop.INVALID_COMMAND, loop.DIVERGED}) == 3


def test_the_exudyn_peer_follows_the_mujoco_run():
    """The benchmark's EXUDYN arm (same numbers, EXUDYN's actuator) tracks like the MuJoCo plant."""
    peer = pytest.importorskip("hydroarc_mj.verify.exudyn_peer", reason="exudyn not installed (optional extra 'bench')")
    r = peer.closed_loop("observer", duration=0.3)
    assert r["q_diff"] < 1e-3, r
