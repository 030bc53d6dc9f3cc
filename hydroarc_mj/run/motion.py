"""The study's reference motion (docs/reference-arm.md section 5): point-to-point, out and back, jerk-continuous.

All joints move together on one normalised time law sigma(t) in [0, 1]:
q_d(t) = q_start + (q_goal - q_start) sigma(t). sigma has a cruise at speed V and acceleration
ramps whose velocity is a quintic smoothstep, so q_d, qd_d, qdd_d and the jerk are continuous (the
backstepping laws differentiate q_d three times). V and the ramp time are the largest that keep
|qd_d| <= v_max and |qdd_d| <= a_max on every joint: the joint with the largest move reaches both.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from hydroarc_mj.arm.assets import HOME_POSE
from hydroarc_mj.arm.params import JOINT_NAMES

Q_START = HOME_POSE  # the arm's rest pose, the MJCF's <key name="home">
Q_GOAL = (0.6, 0.55, -1.0)
# quintic smoothstep S(x) = 6x^5 - 15x^4 + 10x^3 has max S' = 15/8
_SMOOTHSTEP_PEAK_SLOPE = 1.875


@njit(cache=True)
def _ramp(x, V, Ta):
    """sigma and its first three derivatives during an acceleration ramp, x = tau / Ta in [0, 1]."""
    x2 = x * x
    s0 = V * Ta * (x2 * x2 * x2 - 3.0 * x2 * x2 * x + 2.5 * x2 * x2)
    s1 = V * (6.0 * x2 * x2 * x - 15.0 * x2 * x2 + 10.0 * x2 * x)
    s2 = V / Ta * 30.0 * x2 * (1.0 - x) * (1.0 - x)
    s3 = V / (Ta * Ta) * 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return s0, s1, s2, s3


@njit(cache=True)
def move_profile(tau, V, Ta, T):
    """Normalised rest-to-rest move of duration T: (sigma, sigma', sigma'', sigma''')."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if tau >= T:
        return 1.0, 0.0, 0.0, 0.0
    if tau < Ta:
        return _ramp(tau / Ta, V, Ta)
    if tau > T - Ta:
        s0, s1, s2, s3 = _ramp((T - tau) / Ta, V, Ta)
        return 1.0 - s0, s1, -s2, s3
    return V * (0.5 * Ta + (tau - Ta)), V, 0.0, 0.0


@njit(cache=True)
def reference_eval(t, q0, dq, V, Ta, T, t_rest, t_dwell, t_end_rest, cycles, out):
    """q_d and its three derivatives at time t into out (4, n)."""
    period = t_rest + T + t_dwell + T
    k = 0
    tau = t
    # cycles of (rest, out, dwell, back); the final rest is open-ended
    if cycles > 1 and t > 0.0:
        k = int(t // period)
        if k > cycles - 1:
            k = cycles - 1
        tau = t - k * period
    tau -= t_rest
    if tau < T + t_dwell * 0.5:
        s0, s1, s2, s3 = move_profile(tau, V, Ta, T)
    else:
        r0, r1, r2, r3 = move_profile(tau - T - t_dwell, V, Ta, T)
        s0, s1, s2, s3 = 1.0 - r0, -r1, -r2, -r3
    for i in range(q0.shape[0]):
        out[0, i] = q0[i] + dq[i] * s0
        out[1, i] = dq[i] * s1
        out[2, i] = dq[i] * s2
        out[3, i] = dq[i] * s3


@dataclasses.dataclass(frozen=True)
class ReferenceMotion:
    """Out-and-back point-to-point motion; ``evaluate(t)`` gives (q_d, qd_d, qdd_d, qddd_d).

    >>> motion = ReferenceMotion()            # the study's: 0.5 s rest, out, 1 s dwell, back, 1 s rest
    >>> motion.duration
    4.875
    >>> motion.evaluate(motion.duration)[0]   # back at the start pose, the MJCF's home key
    array([ 0.  ,  0.  , -1.57])
    """

    q_start: tuple = Q_START
    q_goal: tuple = Q_GOAL
    v_max: float = 0.6
    a_max: float = 6.0
    t_rest: float = 0.5
    t_dwell: float = 1.0
    t_end_rest: float = 1.0
    cycles: int = 1

    def __post_init__(self):
        for name in ("q_start", "q_goal"):
            value = getattr(self, name)
            try:
                q = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                q = None
            if q is None or q.ndim != 1 or not q.size or not np.all(np.isfinite(q)):
                raise ValueError(f"ReferenceMotion.{name} must be finite angles [rad], one per joint; got {value!r}")
        if len(self.q_start) != len(self.q_goal):
            raise ValueError(f"ReferenceMotion.q_goal must have as many angles as q_start ({len(self.q_start)}); "
                             f"got {len(self.q_goal)}")
        for name in ("v_max", "a_max"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.number)) and np.isfinite(value) and value > 0):
                raise ValueError(f"ReferenceMotion.{name} must be > 0 and finite; got {value!r}")
        for name in ("t_rest", "t_dwell", "t_end_rest"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.number)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"ReferenceMotion.{name} must be >= 0 s and finite; got {value!r}")
        if not isinstance(self.cycles, (int, np.integer)) or isinstance(self.cycles, bool) or self.cycles < 1:
            raise ValueError(f"ReferenceMotion.cycles must be a positive integer; got {self.cycles!r}")
        if np.max(np.abs(self.displacement)) == 0:
            raise ValueError("ReferenceMotion.q_goal equals q_start: there is no motion")
        if self.move_time < 2 * self.ramp_time:
            raise ValueError(f"ReferenceMotion.a_max: the move is too short for its acceleration ramps (each "
                             f"takes 1.875 v_max / a_max = {self.ramp_time:g} s, the whole move "
                             f"{self.move_time:g} s); raise a_max or lower v_max")

    def check_within(self, joint_range, joints: tuple[str, ...] = JOINT_NAMES) -> None:
        """ValueError naming the joint unless the whole motion lies inside ``joint_range`` ((n, 2) [rad],
        e.g. ``HydraulicArm.joint_range``: the model it runs on, whose joints are ``joints``).

        Every q_d(t) lies between q_start and q_goal (sigma stays in [0, 1]), so checking both ends is
        enough.

        >>> ReferenceMotion(q_goal=(0.0, 0.0, 1.0)).check_within([(-0.785, 0.785), (-0.35, 0.7), (-2.27, -0.87)])
        Traceback (most recent call last):
        ...
        ValueError: ReferenceMotion.q_goal: stick 1 rad is outside its joint range [-2.27, -0.87] rad
        """
        rng = np.asarray(joint_range, dtype=float)
        n = len(joints)
        if rng.shape != (n, 2):
            raise ValueError(f"joint_range must be ({n}, 2) [rad]; got shape {rng.shape}")
        for name in ("q_start", "q_goal"):
            q = np.asarray(getattr(self, name), dtype=float)
            if q.shape != (n,):
                raise ValueError(f"ReferenceMotion.{name} must have {n} angles [rad] ({', '.join(joints)}); "
                                 f"got {len(q)}")
            for j, joint in enumerate(joints):
                lo, hi = rng[j]
                if not lo <= q[j] <= hi:
                    raise ValueError(f"ReferenceMotion.{name}: {joint} {q[j]:g} rad is outside its joint range "
                                     f"[{lo:g}, {hi:g}] rad")

    @property
    def displacement(self) -> np.ndarray:
        return np.asarray(self.q_goal, float) - np.asarray(self.q_start, float)

    @property
    def ramp_time(self) -> float:
        return _SMOOTHSTEP_PEAK_SLOPE * self.v_max / self.a_max

    @property
    def speed(self) -> float:
        """Cruise speed of sigma [1/s]."""
        return self.v_max / np.max(np.abs(self.displacement))

    @property
    def move_time(self) -> float:
        return 1.0 / self.speed + self.ramp_time

    @property
    def duration(self) -> float:
        one = self.t_rest + 2 * self.move_time + self.t_dwell
        return float(self.cycles * one + self.t_end_rest)

    def args(self):
        """Arguments of :func:`reference_eval` after t (for jitted controllers)."""
        if self.move_time < 2 * self.ramp_time:
            raise ValueError("ReferenceMotion: move too short for its acceleration ramps")
        return (np.asarray(self.q_start, float), self.displacement, self.speed, self.ramp_time,
                self.move_time, self.t_rest, self.t_dwell, self.t_end_rest, int(self.cycles))

    def evaluate(self, t):
        """(4, n) for scalar t, (4, N, n) for an array of N times."""
        return evaluate(self.args(), t)


def evaluate(args, t):
    """:func:`reference_eval` for the arguments ``args``: (4, n) for scalar t, (4, N, n) for N times."""
    t_arr = np.atleast_1d(np.asarray(t, dtype=float))
    n = len(args[0])
    out = np.empty((4, t_arr.size, n))
    tmp = np.empty((4, n))
    for k, tk in enumerate(t_arr):
        reference_eval(tk, *args, tmp)
        out[:, k] = tmp
    return out[:, 0] if np.ndim(t) == 0 else out


@dataclasses.dataclass(frozen=True)
class Hold:
    """A reference that stays at q for ``duration`` seconds (open-loop runs, holding tests).

    Evaluated by the same :func:`reference_eval` as a motion, with a zero displacement: q_d = q exactly
    and every derivative 0.
    """

    q: tuple
    duration: float

    def __post_init__(self):
        q = np.asarray(self.q, dtype=float)
        if q.ndim != 1 or not q.size or not np.all(np.isfinite(q)):
            raise ValueError(f"Hold.q must be finite angles [rad], one per joint; got {self.q!r}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"Hold.duration must be > 0 s; got {self.duration}")

    @property
    def q_start(self) -> tuple:
        return self.q

    def args(self):
        # any valid timing: with dq = 0 the profile multiplies zero
        return (np.asarray(self.q, float), np.zeros(len(self.q)), 1.0, 0.5, 2.0, 0.0, 0.0, 0.0, 1)

    def evaluate(self, t):
        """(4, n) for scalar t, (4, N, n) for an array of N times."""
        return evaluate(self.args(), t)
