"""Observer-based coordinated ARC (Bu & Yao 2000; paper eqs. 11-24).

Step 1 (eqs. 11-13) makes z2 small with the virtual control P_Ld; the observer (eqs. 14-18) gives
velocity and acceleration estimates ydot_r, yddot_r so that the derivative of the estimated virtual
control P^_Ld = P_Ld(q, ydot_r, theta^, t) is fully calculable without joint acceleration; step 2
(eqs. 19-23) makes z3^ = P_L - P^_Ld small and backs out the valve command.

Choices and departures from the printed equations (each derived from the Lyapunov argument):
* theta = [m_L, T_n1, T_n2, T_n3] (the 4 printed gains of Gamma; [m_L, T_n1..n] on n joints). The bulk
  modulus (theta_3 of eqs. 19-22) is not adapted: it is taken as known at its nominal value, and its uncertainty is left
  to the robust gain of step 2 (docs/reference-arm.md section 7; the default k_s3 is 0, so in the
  study, whose plant has the nominal bulk modulus, no robust term acts on it).
* eq. (15) is written with the observer's own estimate theta-bar_2 (not theta-hat_2): that is what
  the observer error Lyapunov function V_o = 1/2 e_o2' M e_o2 + 1/2 theta~_o' Gamma_o^-1 theta~_o needs.
  With theta~_o = theta-bar - theta its derivative holds e_o2' (theta~_o1 w - theta~_o2), w = C_L ydot_r +
  G_L + M_L yddot_r, so the observer adaptation is d/dt theta-bar = Proj(Gamma_o [-w' e_o2, e_o2]): the
  printed phi_o = [w, -I] with the opposite sign convention for theta~.
* K_o2s = 0 and T_os = k_os e_o2 (a smooth robust term acting like K_o2, condition ii holds trivially).
* step 2, eq. (21): beta_e Q_Lda = beta_e (A1^2/V1 + A2^2/V2) dx/dq qd + dP^_Ld/dt - dx/dq z2,
  Q_Lds = -(K3 + k_s3) z3^ / beta_e; with theta_3 known the regressor phi^_3 of eq. (22) vanishes and
  the adaptation (24) reduces to Proj(Gamma tau_2).
* smooth robust term of step 1: P_Lds = -(dx/dq)^-1 K_s2 z2 with constant K_s2 (conditions i and ii of
  eq. 13 hold with eps_2 = h_2^2 / (4 K_s2) where h_2 >= |phi_2| (theta_max - theta_min) + delta_T over the
  motion; constant bounds keep the exact partial derivatives of P_Ld simple).
* the payload (default ``payload_estimator="ls"``): m_L of the law and of the observer comes from the
  least-squares estimator of :mod:`controllers.payload_estimator` once its sqrt(P_mm) is below ``ls_gate``,
  moving at most ``ls_rate`` kg/s; until then (at rest m_L and T_n cannot be told apart) eqs. (24) and
  (17) act on it, and they always act on T_n. In ARC terms the estimate is any bounded, rate-limited
  estimate inside the projection set: the design's guaranteed transient (conditions i, ii) does not
  depend on how it is obtained, and its rate enters dP^_Ld/dt through dP_Ld/dtheta^ as the gradient law's
  does. What changes is the asymptotic argument: V2 no longer cancels the m_L error term, which is left
  to the estimator's convergence (measured: within 0.35 kg on every scenario tried, docs/controllers.md). Why: the
  gradient law's regressor and z2 share the velocity noise (E[phi2' z2] holds k1 sum M_L,ii sigma_qd^2) and
  it drifts along the direction in which m_L and T_n trade; the paper's law is ``"gradient"``.
* ``velocity="measured"``: P_Ld at the measured qd instead of ydot_r (the observer kept for yddot_r), a
  departure from the paper's design; its derivative is still taken along yddot_r, so the uncalculable
  part dP_Ld/dqd (qdd - yddot_r) is left to the feedback. Not the default (docs/controllers.md: it doubles the valve's
  activity under noise).

On a machine of n joints every per-joint gain has n entries, Gamma and Gamma_o 1 + n ([m_L, T_n1..n]);
the defaults there are the paper arm's by the rule of :class:`~controllers.common.JointOptions` (each
per-joint default n copies of the median of its three numbers; the m_L entries kept).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.dynamics import rigid_body_terms_dm
from hydroarc_mj.arm.linalg import solve
from hydroarc_mj.control.controller import Gain, Kernel, Measurement

from .arc_core import (
    Step1ARC,
    configuration_pass,
    real_terms,
    step1_regressor_terms,
    step1_theta_names,
    virtual_control_from_pass,
)
from .common import (
    choice,
    compressibility_flow,
    copy_into,
    gain,
    integrate_projected,
    joint_space,
    per_joint_default,
    project_rate,
    valve_command,
)
from .gain_sets import CommittedGains
from .payload_estimator import (
    DEFAULT_LAMBDA,
    DEFAULT_LS_GATE,
    DEFAULT_LS_RATE,
    EstimatorGains,
    EstimatorState,
    estimator_state,
    estimator_update,
    excitation,
    follow_rate,
    ls_options,
)
from .payload_estimator import THETA_NAMES as LS_THETA_NAMES
from .payload_estimator import theta_names as ls_theta_names
from .valve_step import (
    VALVE_STEP_DEFAULTS,
    ValveStep,
    ValveStepState,
    valve_step,
    valve_step_constants,
    valve_step_state,
)

THETA_NAMES = ("m_L", "T_swing", "T_boom", "T_stick")
M_L_MAX, T_N_MAX = 60.0, 200.0   # [kg], [N m]: docs/reference-arm.md section 6
THETA_MIN = np.array([0.0, -200.0, -200.0, -200.0])
THETA_MAX = np.array([60.0, 200.0, 200.0, 200.0])


def step1_bounds(n: int, payload_max: float = M_L_MAX, disturbance_max: float = T_N_MAX
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of [m_L, T_n1..n]: m_L in [0, payload_max] kg, T_n in +-disturbance_max N m (the machine's
    bounds, :class:`~hydroarc_mj.control.controller.ControlBounds`; THETA_MIN, THETA_MAX on the paper arm)."""
    return (np.r_[0.0, np.full(n, -float(disturbance_max))],
            np.r_[float(payload_max), np.full(n, float(disturbance_max))])


# Paper, Section 4 (observer-based ARC)
PAPER_GAINS = dict(k1=200.0, K2=(310.0, 250.0, 240.0), K3=(310.0, 250.0, 240.0), ko1=500.0,
                   Ko2=(500.0, 1000.0, 1000.0), Gamma=(1.0, 100.0, 120.0, 140.0),
                   Gamma_o=(100.0, 200.0, 300.0, 400.0))
# Robust gains added here (the paper prints none). Step 1: K_s2 z2 with K_s2 = h_2^2 / (4 eps_2); for
# h_2 = 400 N m (the T_n bound range, which also covers the cylinder friction torque, < 60 N m) this
# K_s2 = (1500, 1500, 800) N m s gives eps_2 = (27, 27, 50) N m rad/s. Observer: T_os = k_os e_o2 with
# k_os = (5000, 5000, 2500) N m s: e_o2 = (friction torque)/(K_o2 + k_os) ~ 2e-3 rad/s instead of 2e-2
# with the paper's K_o2 alone (the observer's ydot_r enters P^_Ld through dP_Ld/dqd ~ 3e4 N s/rad).
# Adaptation rates. The paper's Gamma for T_n (100-140) is far too slow for the cylinder friction of
# this plant, so the T_n estimates use the rates of the independent ARC's lumped-disturbance adaptation,
# (5e4, 5e4, 1e4), and the three ARCs compare on equal terms. The payload gain keeps the paper's ratio
# to the T_n gains (1 : 100), i.e. 500: at rest the payload's weight is seen by both m_L and T_n and the
# gain ratio decides which estimate takes it. Measured (max |e| after 0.5 s, rad): paper Gamma, case 1
# (2.0, 2.4, 2.1)e-4; these gains, case 1 (0.86, 1.2, 1.25)e-4 and case 2 (0.9, 8.1, 4.2)e-4 (with
# Gamma_mL = 1 the case-2 m_L estimate stays at 7.3 kg and case 2 is 2.6-6x worse).
GAMMA_MASS = 500.0
GAMMA_T = (5e4, 5e4, 1e4)
ROBUST_GAINS = dict(Ks2=(1500.0, 1500.0, 800.0), ks3=(0.0, 0.0, 0.0), kos=(5000.0, 5000.0, 2500.0))
VELOCITIES = ("observer", "measured")
THETA0 = (0.0, 0.0, 0.0, 0.0)
GAMMA = (GAMMA_MASS,) + GAMMA_T


@njit(cache=True)
def observer_accel(chain, q, qd, ydr, P_L, theta_bar, Ko, dt):
    """yddot_r of eq. (18), the observer regressor w = C_L ydot_r + G_L + M_L yddot_r, and e_o2.

    Only the gain term (K_o2 + K_o2s) e_o2 is taken at the end of the controller period (semi-implicit
    Euler), so that the high observer gains that the friction needs stay stable at 1 kHz:

        yddot_r = M_bar^-1 [dx/dq P_L + theta_bar_2 - C_bar ydot_r - G_bar] + (M_bar + dt K)^-1 K e_o2.

    The model part is explicit: with ydot_r,k+1 = ydot_r,k + dt yddot_r and the exact model at constant
    acceleration a, the velocity error obeys e_k+1 = (M_bar + dt K)^-1 M_bar e_k and goes to zero. Taking
    the whole bracket implicitly, (M_bar + dt K)^-1 [... + K e_o2], is the same as
    M_bar (ydot_r,k+1 - ydot_r,k)/dt = M_bar a + K (qd_k - ydot_r,k+1): it pulls ydot_r,k+1 towards the old
    qd_k, and the error settles at dt a for any K (6e-3 rad/s at 6 rad/s^2), a lag of one sample that
    dP_Ld/dqd turns into a torque of tens of N m.
    """
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = rigid_body_terms_dm(chain, q, qd)
    return _observer_accel_terms(Mc, ML, Cc, CL, Gc, GL, dx, qd, ydr, P_L, theta_bar, Ko, dt)


@njit(cache=True, inline='always')
def _observer_accel_terms(Mc, ML, Cc, CL, Gc, GL, dx, qd, ydr, P_L, theta_bar, Ko, dt):
    """observer_accel from the rigid-body terms at (q, qd) (computed once per sample by the caller)."""
    m = theta_bar[0]
    eo2 = qd - ydr
    n = qd.shape[0]
    rhs = np.empty(n)
    corr = np.empty(n)
    A = np.empty((n, n))
    B = np.empty((n, n))
    for i in range(n):
        Cy = 0.0
        for j in range(n):
            Cy += (Cc[i, j] + CL[i, j] * m) * ydr[j]
            A[i, j] = Mc[i, j] + ML[i, j] * m
            B[i, j] = A[i, j]
        B[i, i] += dt * Ko[i]
        rhs[i] = dx[i, i] * P_L[i] + theta_bar[1 + i] - (Cy + Gc[i] + GL[i] * m)
        corr[i] = Ko[i] * eo2[i]
    yddr = solve(A, rhs) + solve(B, corr)
    w = np.empty(n)
    for i in range(n):
        Cy = 0.0
        My = 0.0
        for j in range(n):
            Cy += CL[i, j] * ydr[j]
            My += ML[i, j] * yddr[j]
        w[i] = Cy + GL[i] + My
    return yddr, w, eo2


class ObserverGains(NamedTuple):
    """The observer-based ARC's constants (see :class:`ObserverARC` for each)."""

    k1: float
    K2: np.ndarray
    K3: np.ndarray
    Ks2: np.ndarray
    ks3: np.ndarray
    ko1: float
    Ko2: np.ndarray
    kos: np.ndarray
    Gamma: np.ndarray
    Gamma_o: np.ndarray
    rate_gain: float   # 1: the calculable dP^_Ld/dt of eq. (21) is used; 0: dropped (ablation)
    dt: float          # controller period [s]
    use_ls: float      # 1: m_L of the law and of the observer from the least-squares estimator; 0: eqs. 24, 17
    ls_rate: float     # [kg/s] rate limit of the law's m_L following the least-squares estimate
    ls_gate: float     # [kg/(N m)] the law follows the estimate once sqrt(P_mm) is below this
    measured_velocity: float   # 1: P_Ld at the measured qd; 0: P^_Ld at ydot_r (the paper)
    est: EstimatorGains
    lo: np.ndarray     # (1 + n,) bounds of theta^ and theta-bar (theta_bounds)
    hi: np.ndarray
    valve: ValveStep   # the spool step (order 0 where the nominal valve is ideal)


class ObserverState(NamedTuple):
    """What the law integrates, advanced in place each sample."""

    theta: np.ndarray      # theta^ = [m_L, T_n1..n] of the controller
    theta_bar: np.ndarray  # the observer's own estimate
    y: np.ndarray          # observer position estimate [rad]
    ydr: np.ndarray        # ydot_r [rad/s]
    est: EstimatorState    # the least-squares payload estimator (always run; it feeds the law with use_ls)
    valve: ValveStepState  # the spool model of the valve step


class ObserverARC(CommittedGains, Step1ARC):
    name = "observer"
    label = "observer-based ARC"
    valve_aware = True   # the spool step of controllers.valve_step
    theta_names = (THETA_NAMES + tuple("obs_" + n for n in THETA_NAMES)
                   + tuple("ls_" + n for n in LS_THETA_NAMES))
    # what hydroarc tune searches: step 1 and 2 feedback, the robust z2 gain, the T_n adaptation rates
    # (m_L comes from the least-squares estimator by default, so its rate stays) and the observer's gains
    search_space = dict(k1=Gain(30.0, 1000.0), K2=Gain(50.0, 30000.0, size=3), K3=Gain(20.0, 1500.0, size=3),
                        Ks2=Gain(20.0, 10000.0, size=3),
                        Gamma=Gain((GAMMA_MASS, 1e2, 1e2, 1e2), (GAMMA_MASS, 1e6, 1e6, 1e6), size=4),
                        ko1=Gain(50.0, 5000.0), Ko2=Gain(50.0, 20000.0, size=3))
    defaults = dict(K2=PAPER_GAINS["K2"], K3=PAPER_GAINS["K3"], Ks2=ROBUST_GAINS["Ks2"], ks3=ROBUST_GAINS["ks3"],
                    Ko2=PAPER_GAINS["Ko2"], kos=ROBUST_GAINS["kos"], Gamma=GAMMA, Gamma_o=PAPER_GAINS["Gamma_o"],
                    theta0=THETA0)
    inertia_scaled = ('K2', 'Ks2', 'Ko2', 'kos', 'Gamma', 'Gamma_o')   # torque units: scaled by the machine's inertia
    theta_options = ("theta0", "Gamma", "Gamma_o")

    @classmethod
    def search_space_for(cls, nominal) -> dict[str, Gain]:
        """:attr:`search_space` on n joints: every per-joint gain n entries, Gamma 1 + n (m_L's held)."""
        n = nominal.n_joints
        if n == 3:
            return cls.machine_space(dict(cls.search_space), nominal)
        space = joint_space(cls.search_space, n)
        space["Gamma"] = Gain((GAMMA_MASS,) + per_joint_default((1e2,) * 3, n),
                              (GAMMA_MASS,) + per_joint_default((1e6,) * 3, n), size=1 + n)
        return cls.machine_space(space, nominal)

    def __init__(self, nominal, dt, k1=PAPER_GAINS["k1"], K2=PAPER_GAINS["K2"], K3=PAPER_GAINS["K3"],
                 Ks2=ROBUST_GAINS["Ks2"], ks3=ROBUST_GAINS["ks3"], ko1=PAPER_GAINS["ko1"], Ko2=PAPER_GAINS["Ko2"],
                 kos=ROBUST_GAINS["kos"], Gamma=GAMMA, Gamma_o=PAPER_GAINS["Gamma_o"],
                 theta0=THETA0, adapt=True, model_compensation=True, payload_estimator="ls",
                 ls_lambda=DEFAULT_LAMBDA, ls_forgetting=0.0, ls_rate=DEFAULT_LS_RATE, ls_gate=DEFAULT_LS_GATE,
                 velocity="observer", valve_k4=VALVE_STEP_DEFAULTS["valve_k4"],
                 valve_k5=VALVE_STEP_DEFAULTS["valve_k5"], valve_filter=VALVE_STEP_DEFAULTS["valve_filter"],
                 valve_bandwidth_error=VALVE_STEP_DEFAULTS["valve_bandwidth_error"],
                 valve_eps=VALVE_STEP_DEFAULTS["valve_eps"]):
        """Gains default to the paper's with the documented changes (on n != 3 joints sized by the rule of the
        module docstring). ``adapt=False`` freezes every estimate
        of the law and ``model_compensation=False`` drops the calculable dP^_Ld/dt of eq. (21): ablations.

        ``valve_*``: the valve step's options (:mod:`controllers.valve_step`), used where the nominal model has a valve.

        ``payload_estimator``: "gradient" (the paper: the law's m_L by eq. 24, the observer's by eq. 17) or
        "ls" (both take m_L from the least-squares estimator of :mod:`controllers.payload_estimator`,
        the law's following it at most ``ls_rate`` kg/s; the T_n estimates keep their laws). The estimator
        runs in either case and reports its estimates as ``ls_*``; ``ls_lambda`` [1/s] is its filter
        bandwidth, ``ls_forgetting`` [1/s] its forgetting rate. ``velocity``: "observer" (the paper: P^_Ld
        at ydot_r) or "measured" (P_Ld at the measured qd, the observer kept for yddot_r only).
        """
        n = nominal.n_joints
        b = nominal.bounds
        self.lo, self.hi = step1_bounds(n, b.payload_max, b.disturbance_max)
        super().__init__(nominal, dt, k1, K2, K3, Ks2, ks3, theta0, self.lo, self.hi)
        choice("velocity", velocity, VELOCITIES)
        ls, est, rate, gate = ls_options(self.dt, self.lo, self.hi, nominal.params.coulomb_velocity,
                                         payload_estimator, ls_lambda, ls_forgetting, ls_rate, ls_gate, b)
        on = 1.0 if adapt else 0.0
        use_ls = 1.0 if (ls and adapt) else 0.0
        names = step1_theta_names(self.joints)
        self.theta_names = (names + tuple("obs_" + v for v in names)
                            + tuple("ls_" + v for v in ls_theta_names(self.joints)))
        self.valve = valve_step_constants(nominal, self.dt, valve_k4, valve_k5, valve_filter, valve_bandwidth_error,
                                          valve_eps)
        Gamma = self.theta_gain("Gamma", Gamma, names) * on
        Gamma_o = self.theta_gain("Gamma_o", Gamma_o, names) * on
        self.gains = ObserverGains(self.k1, self.K2, self.K3, self.Ks2, self.ks3, gain("ko1", ko1, ()),
                                   self.joint_gain("Ko2", Ko2), self.joint_gain("kos", kos), Gamma, Gamma_o,
                                   1.0 if model_compensation else 0.0, self.dt, use_ls, rate, gate,
                                   1.0 if velocity == "measured" else 0.0, est, self.lo, self.hi, self.valve)

    def reset(self, t, meas: Measurement):
        # ydot_r = ydot - k_o1 (q - y), with y = q at start
        self.state = ObserverState(self.theta0.copy(), self.theta0.copy(), np.array(meas.q, float),
                                   np.array(meas.qd, float), estimator_state(self.theta0, self.gains.est),
                                   valve_step_state(self.gains.valve))

    @property
    def theta_hat(self):
        return np.concatenate([self.state.theta, self.state.theta_bar, self.state.est.theta])

    @property
    def theta_bounds(self):
        est = self.gains.est
        lo, hi = np.r_[np.tile(self.lo, 2), est.lo], np.r_[np.tile(self.hi, 2), est.hi]
        return np.column_stack([lo, hi])

    def kernel(self):
        return Kernel(observer_step, observer_theta, (self.chain, self.hyd, self.gains), self.state)

    @property
    def payload_excitation(self) -> float:
        """The estimator's excitation so far [N m/kg] (:func:`controllers.payload_estimator.excitation`)."""
        return excitation(self.state.est.info, self.state.est.count)

    def update(self, t, meas: Measurement):
        # The whole law is one compiled call: each call from Python into numba unboxes its arguments,
        # which costs more than several of the law's pieces.
        return observer_step(self.chain, self.hyd, self.gains, self.state, np.asarray(meas.q, float),
                             np.asarray(meas.qd, float), np.asarray(meas.P1, float), np.asarray(meas.P2, float),
                             meas.reference)


@njit(cache=True)
def observer_step(chain, hyd, g, state, q, qd, P1, P2, ref):
    """One sample of the observer-based ARC: returns u and advances ``state`` in place.

    ``ref`` (4, n) is q_d and its first three derivatives at this sample.
    """
    theta, theta_bar, y, ydr = state.theta, state.theta_bar, state.y, state.ydr
    P_L = hyd.A1 * P1 - hyd.A2 * P2
    r0, r1, r2, r3 = ref[0], ref[1], ref[2], ref[3]
    # observer, eqs. (14)-(18)
    eo1 = q - y
    # one pass through the kinematics at q + i h qd serves the observer, step 1, the geometry (its real
    # parts: the float terms at (q, qd)) and the rate of P^_Ld (its imaginary parts)
    cterms = configuration_pass(chain, q, qd)
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = real_terms(cterms, qd)
    yddr, w, eo2 = _observer_accel_terms(Mc, ML, Cc, CL, Gc, GL, dx, qd, ydr, P_L, theta_bar, g.Ko2 + g.kos, g.dt)
    # step 1 adaptation function tau_2 = phi_2' z2 (measured velocity)
    phi2, z2 = step1_regressor_terms(ML, CL, GL, q, qd, r0, r1, r2, g.k1)
    # the products by BLAS, as numpy evaluates them: results stay bit for bit those of the numpy form
    theta_rate = g.Gamma * (phi2.T @ z2)
    # the least-squares payload estimator sees the measured state; with use_ls the law's m_L follows it
    estimator_update(g.est, state.est, Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L)
    follow = False
    if g.use_ls > 0.0:
        follow, rate = follow_rate(state.est, theta[0], g.ls_gate, g.ls_rate, g.dt)
        if follow:
            theta_rate[0] = rate
    # eq. (24) with phi^_3 = 0 for m_L, T_n (beta_e known): the rate is known before P^_Ld is used
    theta_rate_proj = project_rate(theta, theta_rate, g.lo, g.hi)
    # P^_Ld and its exact time derivative along (qd, yddot_r, theta^-dot, reference); with
    # measured_velocity P_Ld is taken at the measured qd, its qd-derivative still along yddot_r
    v = qd if g.measured_velocity > 0.0 else ydr
    PLd, PLd_rate = virtual_control_from_pass(cterms, v, yddr, theta, theta_rate_proj, r0, r1, r2, r1, r2, r3, g.k1,
                                              g.K2, g.Ks2)
    n = q.shape[0]
    J = np.empty(n)
    for i in range(n):
        J[i] = dx[i, i]
    z3 = P_L - PLd
    Q0 = compressibility_flow(x, J * qd, hyd)
    beta_e = hyd.beta_e
    QLd = Q0 + (g.rate_gain * PLd_rate - J * z2) / beta_e - (g.K3 + g.ks3) * z3 / beta_e
    u = valve_command(QLd, P1, P2, x, hyd, hyd.u_max)
    # state updates (forward Euler at the controller rate)
    copy_into(theta, integrate_projected(theta, theta_rate, g.lo, g.hi, g.dt))
    obs_rate = np.empty(n + 1)
    obs_rate[0] = -g.Gamma_o[0] * (w @ eo2)
    for i in range(n):
        obs_rate[1 + i] = g.Gamma_o[1 + i] * eo2[i]
    copy_into(theta_bar, integrate_projected(theta_bar, obs_rate, g.lo, g.hi, g.dt))
    if follow:
        theta_bar[0] = theta[0]
    # The observer is integrated in the states (y, ydot_r): d/dt ydot_r = yddot_r exactly (eq. 14),
    # and ydot = ydot_r + k_o1 e_o1. Integrating (y, ydot) by Euler instead leaves a velocity bias of
    # about k_o1 dt qdd / (2 rate), 0.07 rad/s here; this form has none.
    copy_into(y, y + g.dt * (ydr + g.ko1 * eo1))
    copy_into(ydr, ydr + g.dt * yddr)
    return valve_step(g.valve, state.valve, u, z3)


@njit(cache=True)
def observer_theta(state, out):
    """theta_hat = [theta^, theta-bar, the least-squares estimates] into out."""
    k = state.theta.shape[0]
    for i in range(k):
        out[i] = state.theta[i]
        out[k + i] = state.theta_bar[i]
    est = state.est.theta
    for i in range(est.shape[0]):
        out[2 * k + i] = est[i]
