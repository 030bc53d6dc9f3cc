"""The reference motion (docs/reference-arm.md section 5): limits, continuity, and consistent derivatives."""

import numpy as np
import pytest

from hydroarc_mj.run.motion import Q_GOAL, Q_START, ReferenceMotion

DT = 1e-5


@pytest.fixture(scope="module")
def sampled():
    ref = ReferenceMotion()
    t = np.arange(0.0, ref.duration + DT / 2, DT)
    return ref, t, ref.evaluate(t)


def test_timing_and_end_points(sampled):
    ref, t, Y = sampled
    # 0.5 s rest, move, 1 s dwell, move back, 1 s rest; the move at v_max with 0.1875 s ramps
    assert ref.move_time == pytest.approx(0.6 / 0.6 + 1.875 * 0.6 / 6.0)
    assert ref.duration == pytest.approx(0.5 + 2 * ref.move_time + 1.0 + 1.0)
    np.testing.assert_array_equal(Y[0][0], Q_START)
    np.testing.assert_allclose(Y[0][np.searchsorted(t, 0.5 + ref.move_time + 0.5)], Q_GOAL, atol=1e-12)
    np.testing.assert_allclose(Y[0][-1], Q_START, atol=1e-12)
    rest = t < 0.5
    assert np.all(Y[1][rest] == 0) and np.all(Y[2][rest] == 0)


def test_velocity_and_acceleration_limits(sampled):
    ref, t, Y = sampled
    vmax, amax = np.abs(Y[1]).max(axis=0), np.abs(Y[2]).max(axis=0)
    assert np.all(vmax <= 0.6 + 1e-12) and np.all(amax <= 6.0 + 1e-9)
    # the joint with the largest move reaches both limits: the motion is as fast as allowed
    assert vmax.max() == pytest.approx(0.6, rel=1e-9)
    assert amax.max() == pytest.approx(6.0, rel=1e-5)


def test_derivatives_are_consistent_by_finite_differences(sampled):
    """Central differences of q_d, qd_d, qdd_d equal the next derivative; the jerk has kinks (the snap
    jumps at the ends of each ramp), so its difference quotient is compared with a looser bound."""
    _, t, Y = sampled
    for k, tol in ((0, 1e-8), (1, 1e-7), (2, 3e-3)):
        num = (Y[k][2:] - Y[k][:-2]) / (2 * DT)
        scale = np.abs(Y[k + 1]).max()
        assert np.max(np.abs(num - Y[k + 1][1:-1])) <= tol * scale, k


def test_derivatives_up_to_jerk_are_continuous(sampled):
    """No jumps in q_d, qd_d, qdd_d or the jerk: per-sample changes are O(DT) everywhere."""
    _, t, Y = sampled
    for k in range(4):
        jump = np.max(np.abs(np.diff(Y[k], axis=0)))
        bound = DT * (np.abs(Y[k + 1]).max() if k < 3 else 1.2e4)  # snap of the ramps ~ 60 V / Ta^3
        assert jump <= 1.01 * bound + 1e-15, (k, jump, bound)


def test_cycles_repeat_the_motion():
    one, three = ReferenceMotion(), ReferenceMotion(cycles=3)
    period = one.t_rest + 2 * one.move_time + one.t_dwell
    assert three.duration == pytest.approx(3 * period + one.t_end_rest)
    t = np.linspace(0.0, period, 101)
    np.testing.assert_allclose(three.evaluate(t + 2 * period), one.evaluate(t), atol=1e-12)


@pytest.mark.parametrize("field, value, match", [("v_max", 0.0, "v_max must be > 0"), ("a_max", -1.0, "a_max"),
                                                 ("t_dwell", -0.1, "t_dwell must be >= 0"), ("cycles", 0, "cycles"),
                                                 ("q_goal", Q_START, "q_goal equals q_start")])
def test_bad_parameters_are_refused(field, value, match):
    with pytest.raises(ValueError, match=match):
        ReferenceMotion(**{field: value})
