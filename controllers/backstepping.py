"""Known-model backstepping: the coordinated ARCs' step 1 and step 2 on the nominal model, nothing adapted.

The baseline that says what adaptation and the robust terms buy. It has the same structure as the
coordinated ARCs (paper eqs. 11-13 and 19-23) with the model parameters theta = [m_L, T_n1..3] fixed
(default: the nominal arm, no payload, no disturbance torque), no parameter adaptation, no robust term
and no observer:

Step 1.  z1 = q - q_d, z2 = qd - qd_r, qd_r = qd_d - k1 z1,
    P_Ld = (dx/dq)^-1 [M qdd_r + C qd_r + G - T_n - K2 z2]          (eq. 11 with theta^ = theta, K_s2 = 0)
    so that with the exact model  M z2-dot + C z2 = dx/dq z3 - K2 z2,  z3 = P_L - P_Ld.
Step 2.  dP_L/dt = beta_e (Q_L - Q_0),  Q_0 = (A1^2/V1 + A2^2/V2) dx/dq qd  (eq. 19 with beta_e known),
    Q_Ld = Q_0 + (dP_Ld/dt^ - dx/dq z2 - K3 z3) / beta_e,  u from eq. (23), with
    dP_Ld/dt^ = dP_Ld/dq qd + W a + dP_Ld/dt|_ref,  W = dP_Ld/dqd  (exact partials, complex step as in
    :mod:`controllers.arc_core`), a standing in for the joint acceleration, which is not measured:

    * ``acceleration="reference"`` (default): a = qdd_r, step 1's reference acceleration. Then
      z3-dot = -dx/dq z2 - K3 z3 - W z2-dot: the term W z2-dot is left in. With the exact model
      M z2-dot = dx/dq z3 - (K2 + C) z2 and W ~ -(M k1 + K2)/(dx/dq), per joint (coupling and C left
      out) the closed loop in (z2, z3) is linear with characteristic polynomial
      s^2 + (K3 - k1) s + (K2 K3 + (dx/dq)^2)/M: the parts K2/M of the two diagonal terms cancel, so it
      is stable for K3 > k1 (defaults: roots at about -120 +- 340i 1/s on the swing). No measured
      pressure enters dP_Ld/dt^.
    * ``acceleration="model"``: a = M^-1 (dx/dq P_L - C qd - G + T_n), the model's acceleration at the
      measured pressures. With the exact model z3-dot = -dx/dq z2 - K3 z3 and V = 1/2 z2' M z2 +
      1/2 z3' z3 has V-dot = -z2' K2 z2 - z3' K3 z3 (skew symmetry of dM/dt - 2C): exact cancellation in
      continuous time. But W a feeds the measured P_L straight back at the rate W M^-1 dx/dq ~
      -(k1 + K2/M_ii) (about 490, 440, 1010 1/s at the start pose with the defaults), an algebraic loop
      that the 1 kHz zero-order hold must keep well below 1/dt: with the default gains the boom and
      stick valves chatter (measured case 1: total variation 4700 and 5500 V/s, max|e| after 0.5 s
      0.064, 0.12, 0.56 mrad, against 0.027, 0.047, 0.070 mrad and 3-5 V/s with the reference form).
      The overparametrizing ARC's W (I qdd)^ / I^ is the same loop.

Nothing here is robust to what the model leaves out: the seal friction, the payload and noise act on
the errors directly through the linear gains. The defaults are backstepping-size gains (k1 = 60 1/s,
K2 = 12000, 12000, 4000 N m s/rad, K3 = 300 1/s: the "paper" gain set of this baseline, whose numbers
with ``acceleration="reference"`` are in docs/controllers.md); its "tuned" set comes from ``hydroarc tune``.

On a machine of n joints theta = [m_L, T_n1..n] and K2, K3 have n entries; the per-joint defaults there are
n copies of the median of the paper arm's three (:class:`~controllers.common.JointOptions`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.linalg import solve
from hydroarc_mj.control.controller import Controller, Gain, Kernel, Measurement, NominalModel, no_theta

from .arc_core import configuration_pass, real_terms, step1_errors, step1_theta_names, virtual_control_from_pass
from .common import JointOptions, choice, compressibility_flow, gain, joint_space, valve_command
from .gain_sets import CommittedGains
from .valve_step import (
    VALVE_STEP_DEFAULTS,
    ValveStep,
    ValveStepState,
    valve_step,
    valve_step_constants,
    valve_step_state,
)

DEFAULT_GAINS = dict(k1=60.0, K2=(12000.0, 12000.0, 4000.0), K3=(300.0, 300.0, 300.0))
ACCELERATIONS = ("reference", "model")
THETA = (0.0, 0.0, 0.0, 0.0)


class BacksteppingGains(NamedTuple):
    """The backstepping law's constants."""

    k1: float           # [1/s]
    K2: np.ndarray      # (n,) z2 feedback [N m s/rad]
    K3: np.ndarray      # (n,) z3 feedback [1/s]
    theta: np.ndarray   # (1 + n,) fixed model parameters [m_L (kg), T_n1..n (N m)]
    model_accel: float  # 1: dP_Ld/dt along the model's acceleration at the measured P_L; 0: along qdd_r
    dt: float           # controller period [s] (unused by the law: it integrates nothing)
    valve: ValveStep    # the spool step (order 0 where the nominal valve is ideal)


class BacksteppingState(NamedTuple):
    """The last sample's errors, written in place (the law integrates nothing; kept for diagnostics)."""

    z: np.ndarray       # (2, n): z2 [rad/s] and z3 [N]
    valve: ValveStepState  # the spool model of the valve step


@njit(cache=True)
def model_acceleration(Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L, theta):
    """qdd^ = M^-1 (dx/dq P_L - C qd - G + T_n) of the model with parameters theta at the measured state."""
    m = theta[0]
    n = qd.shape[0]
    A = np.empty((n, n))
    rhs = np.empty(n)
    for i in range(n):
        Cq = 0.0
        for j in range(n):
            A[i, j] = Mc[i, j] + ML[i, j] * m
            Cq += (Cc[i, j] + CL[i, j] * m) * qd[j]
        rhs[i] = dx[i, i] * P_L[i] - Cq - Gc[i] - GL[i] * m + theta[1 + i]
    return solve(A, rhs)


@njit(cache=True)
def backstepping_step(chain, hyd, g, state, q, qd, P1, P2, ref):
    """One sample of the backstepping law: returns u [V] and writes z2, z3 into ``state.z``.

    ``ref`` (4, n) is q_d and its first three derivatives at this sample.
    """
    P_L = hyd.A1 * P1 - hyd.A2 * P2
    r0, r1, r2, r3 = ref[0], ref[1], ref[2], ref[3]
    # one pass through the kinematics: its real parts are the float terms at (q, qd)
    cterms = configuration_pass(chain, q, qd)
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = real_terms(cterms, qd)
    z1, z2, qr1, qr2 = step1_errors(q, qd, r0, r1, r2, g.k1)
    if g.model_accel > 0.0:
        qdd = model_acceleration(Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L, g.theta)
    else:
        qdd = qr2
    n = q.shape[0]
    # P_Ld and its derivative along (qd, the acceleration chosen above, reference), theta fixed (K_s2 = 0)
    PLd, PLd_rate = virtual_control_from_pass(cterms, qd, qdd, g.theta, np.zeros(n + 1), r0, r1, r2, r1, r2, r3, g.k1,
                                              g.K2, np.zeros(n))
    J = np.empty(n)
    for i in range(n):
        J[i] = dx[i, i]
    z3 = P_L - PLd
    QLd = compressibility_flow(x, J * qd, hyd) + (PLd_rate - J * z2 - g.K3 * z3) / hyd.beta_e
    state.z[0, :] = z2
    state.z[1, :] = z3
    return valve_step(g.valve, state.valve, valve_command(QLd, P1, P2, x, hyd, hyd.u_max), z3)


class Backstepping(CommittedGains, JointOptions, Controller):
    """Known-model backstepping (module docstring): no adaptation, no robust term, no observer.

    Options: k1 [1/s]; K2 [N m s/rad] and K3 [1/s] (one per joint: swing/boom/stick on the paper arm); valve_*:
    the valve step's options (:mod:`controllers.valve_step`), used where the nominal model has a valve; theta,
    the model's fixed [m_L (kg), T_n1..n (N m)] (default zeros: the nominal arm; the true payload makes it
    the known-model controller of a loaded arm); acceleration, "reference" or "model" (what dP_Ld/dt is
    taken along). On n != 3 joints the default K2, K3 are n copies of the median of the paper arm's.
    """

    name = "backstepping"
    label = "backstepping (known model)"
    valve_aware = True   # the spool step of controllers.valve_step
    theta_names = ()
    # what hydroarc tune searches: the two steps' feedback gains, per joint
    search_space = dict(k1=Gain(30.0, 1000.0), K2=Gain(50.0, 30000.0, size=3), K3=Gain(20.0, 1500.0, size=3))
    defaults = dict(K2=DEFAULT_GAINS["K2"], K3=DEFAULT_GAINS["K3"], theta=THETA)
    inertia_scaled = ('K2',)   # torque units: scaled by the machine's inertia
    theta_options = ("theta",)

    @classmethod
    def search_space_for(cls, nominal: NominalModel) -> dict[str, Gain]:
        """:attr:`search_space` with K2, K3 of n entries."""
        n = nominal.n_joints
        return cls.machine_space(dict(cls.search_space) if n == 3 else joint_space(cls.search_space, n), nominal)

    def __init__(self, nominal: NominalModel, dt: float, k1=DEFAULT_GAINS["k1"], K2=DEFAULT_GAINS["K2"],
                 K3=DEFAULT_GAINS["K3"], theta=THETA,
                 acceleration: str = "reference", valve_k4=VALVE_STEP_DEFAULTS["valve_k4"],
                 valve_k5=VALVE_STEP_DEFAULTS["valve_k5"], valve_filter=VALVE_STEP_DEFAULTS["valve_filter"],
                 valve_bandwidth_error=VALVE_STEP_DEFAULTS["valve_bandwidth_error"],
                 valve_eps=VALVE_STEP_DEFAULTS["valve_eps"]):
        super().__init__(nominal, dt)
        self.init_joints(nominal)
        th = self.theta_gain("theta", theta, step1_theta_names(self.joints), allow_negative=True)
        if th[0] < 0:
            raise ValueError(f"controller option theta: the payload theta[0] must be >= 0 kg; got {th[0]}")
        k1 = gain("k1", k1, ())
        if k1 <= 0:
            raise ValueError(f"controller option k1 must be > 0 [1/s]; got {k1}")
        K2, K3 = self.joint_gain("K2", K2), self.joint_gain("K3", K3)
        choice("acceleration", acceleration, ACCELERATIONS)
        self.valve = valve_step_constants(nominal, self.dt, valve_k4, valve_k5, valve_filter, valve_bandwidth_error,
                                          valve_eps)
        self.gains = BacksteppingGains(k1, K2, K3, th, 1.0 if acceleration == "model" else 0.0, self.dt, self.valve)
        self.chain = nominal.dynamics.chain
        self.hyd = nominal.hydraulics

    def reset(self, t: float, meas: Measurement) -> None:
        self.state = BacksteppingState(np.zeros((2, self.n)), valve_step_state(self.gains.valve))

    def kernel(self) -> Kernel:
        return Kernel(backstepping_step, no_theta, (self.chain, self.hyd, self.gains), self.state)

    def update(self, t: float, meas: Measurement) -> np.ndarray:
        return backstepping_step(self.chain, self.hyd, self.gains, self.state, np.asarray(meas.q, float),
                                 np.asarray(meas.qd, float), np.asarray(meas.P1, float), np.asarray(meas.P2, float),
                                 meas.reference)
