"""Overparametrizing coordinated ARC (Bu & Yao 2001; paper eqs. 25-36).

Multiplying the arm dynamics by adj M (eq. 25) gives I qdd = -C_t qd - G_t + adj(M) dx/dq P_L + d_n + d~
(eq. 27) with I = |M|: the joint acceleration enters linearly in beta (eq. 29, 12 parameters for
n = 3), so the derivative of P_Ld needs no acceleration measurement. Step 1 is the same as the
observer design (eqs. 11-13, shared in :mod:`controllers.arc_core`).

Step 2, derived from V3 = V2 + 1/2 I z3' z3 (I = |M| > 0 is a scalar weight), and where it departs
from the printed equations:
* I z3-dot = I (a - D) - W (I qdd), with a = beta_e (Q_L - Q_0), Q_0 = (A1^2/V1 + A2^2/V2) dx/dq qd,
  D = dP_Ld/dq qd + dP_Ld/dtheta theta-dot + dP_Ld/dt and W = dP_Ld/dqd. Because I multiplies the
  control, the model compensation divides by I^ = I_c + sum I_si beta^_i (> 0 since beta^_1..n >= 0
  and every I_si >= 0: M is positive definite, M_L semidefinite):
  a_a = D + (1/I^) [W (I qdd)^ - dx/dq z2 - 1/2 (dI/dt)^ z3 - I_c K3 z3]. Eq. (33) prints this without the
  1/I^ (dimensionally it needs it); with it, the regressor is exactly eq. (35).
* eq. (32): the calculable quantities I^, C_t^, G_t^, d_n^, Mbar^ are built from beta^ (printed: beta~).
* eqs. (33), (35): the "1/2 I^ z3" terms are 1/2 (dI/dt) z3, from differentiating the I-weighted
  Lyapunov term; dI/dt = sum_i beta_i dI_si/dt is linear in beta, so its coefficients enter phi3.
* eq. (35): phi_3(n+1..2n) = -dP_Ld/dqd Mbar_{0..n-1} (printed dP_Ld/dq): d_n enters through qdd.
  The theta-dot and dP/dtheta there are the estimates' (theta^-dot).
* adaptation (36): beta^-dot = Proj(Gamma_beta phi3' z3) and theta^-dot = Proj(Gamma_theta tau_2); with
  beta~ = beta^ - beta the z3 residual is -z3' phi3 beta~, which this law cancels in V3-dot.
* robust term: beta_e Q_Lds = -k_s3 z3 (condition ii: z3' I beta_e Q_Lds = -I k_s3 |z3|^2 <= 0; condition i
  holds with eps_3 = h_3^2 / (4 I_min k_s3) for h_3 >= |phi3| (beta_max - beta_min) + |W| delta).

``betas="from_theta"`` (not the paper's; default "adapted", eq. 36) takes the betas as beta(theta^) of step 1's
estimates (eq. 29: m^_L^k and m^_L^k T^_n) at every sample instead of adapting them on their own. The n (n + 1)
independent estimates are functions of 1 + n physical parameters; on four joints one motion does not hold them
near that manifold, and the T blocks run into their bounds (docs/excavator.md, section 10). On it, I^ is the
|M| of a payload in its range, so I^ > 0 as before, and step 2's residual -z3' phi3 beta~ is no longer cancelled
by an adaptation: it is bounded (theta^ and theta in their bounds) and left to the robust term, condition (i)
with the same h_3, so the robust-performance result stands and the asymptotic one needs theta^ -> theta (which
the least-squares estimator of step 1, ``payload_estimator="ls"``, gives for m_L under excitation).

On n joints (eq. 4 for an n x n M): |M| = I_c + sum_k I_sk m_L^k has degree n and adj M = sum_k Mbar_k
m_L^k degree n - 1 (:func:`hydroarc_mj.arm.linalg.det_adj_poly`), so beta (eq. 29) has n (n + 1) entries:
beta_1..n = m_L, m_L^2, .., m_L^n (I, C_t qd + G_t and adj M are polynomials in m_L of degree <= n), then
n blocks of n, m_L^k T_n for k = 0..n-1 (d_n = adj M T_n). The laws below read n from the arrays. The
default rates on n != 3 joints (Gamma_beta, :func:`default_gamma_beta`): per power of m_L the paper
arm's (a power beyond its third: the last one times the ratio of its last two, 0.1 * 2000 = 200 for
m_L^4), each T block n copies of the median of the paper arm's block (1e-7, 1e-8, 1e-9 for m_L^0..2 T,
a block beyond the third extrapolated in the same way: 1e-10 for m_L^3 T); the other per-joint defaults
as in the observer-based ARC.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.dynamics import mass_matrix_terms, rigid_body_terms_dm
from hydroarc_mj.arm.linalg import det_adj_poly
from hydroarc_mj.control.controller import Gain, Kernel, Measurement

from .arc_core import (
    CS_STEP,
    Step1ARC,
    configuration_pass,
    real_terms,
    step1_regressor_terms,
    step1_theta_names,
    virtual_control_from_pass,
    virtual_control_qd_jacobian,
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
from .observer import GAMMA_T, ROBUST_GAINS, THETA0, THETA_MAX, THETA_NAMES, step1_bounds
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

M_MAX = THETA_MAX[0]
T_MAX = THETA_MAX[1]
BETAS = ("adapted", "from_theta")   # the betas by eq. (36), or beta(theta^) of step 1 (module docstring)
BETA_NAMES = ("beta_mL", "beta_mL2", "beta_mL3", "beta_T1", "beta_T2", "beta_T3", "beta_mLT1", "beta_mLT2",
              "beta_mLT3", "beta_mL2T1", "beta_mL2T2", "beta_mL2T3")
# bounds implied by m_L in [0, 60] kg and |T_n| <= 200 N m (eq. 29)
BETA_MIN = np.array([0.0, 0.0, 0.0] + [-T_MAX] * 3 + [-M_MAX * T_MAX] * 3 + [-M_MAX ** 2 * T_MAX] * 3)
BETA_MAX = np.array([M_MAX, M_MAX ** 2, M_MAX ** 3] + [T_MAX] * 3 + [M_MAX * T_MAX] * 3 + [M_MAX ** 2 * T_MAX] * 3)

PAPER_GAINS = dict(k1=160.0, K2=(160.0, 200.0, 220.0), K3=(160.0, 200.0, 220.0),
                   Gamma_theta=(35.0, 1e-6, 1e-6, 1e-6),
                   Gamma_beta=(30.0, 2e-9, 2e-7, 1e-8, 1e-7, 1e-7, 1e-9, 1e-8, 1e-8, 1e-10, 1e-9, 1e-9))
# Gamma_beta for beta_1..3 (m_L, m_L^2, m_L^3) rescaled to this arm. Their regressors I_si (a - D) are
# about (7e7, 4e6, 6e4) here (I_s = 720, 39, 0.62 at q_start; a - D ~ 1e5 N/s): with the paper's 30 the
# estimate of m_L jumps between its bounds every sample, and with 2e-9, 2e-7 the estimates of m_L^2, m_L^3
# never move, so I^ = |M|^ stays at the payload-free value (24x too small with 30 kg) and the step-2 loop
# W M^-1 dx/dq P_L gains positive feedback k1 (M/M^ - 1) > K3: the valve chatters in case 2 (measured:
# total variation 4000-12000 V/s). Chosen: each beta_i can cross its range in about 0.5 s at |z3| = 10 N.
# The T_n blocks keep the paper's gains (their regressors -W Mbar_k are of the paper's scale).
GAMMA_BETA = (1e-7, 5e-5, 0.1, 1e-8, 1e-7, 1e-7, 1e-9, 1e-8, 1e-8, 1e-10, 1e-9, 1e-9)
GAMMA_THETA = (PAPER_GAINS["Gamma_theta"][0],) + GAMMA_T


def beta_names(n: int) -> tuple[str, ...]:
    """The names of the n (n + 1) betas (BETA_NAMES for n = 3): beta_mL, beta_mL2.. then beta_T1.., beta_mLT1..,
    beta_mL2T1.. (T numbered by joint)."""
    power = lambda k: "" if k == 0 else ("mL" if k == 1 else f"mL{k}")
    return (tuple(f"beta_{power(k)}" for k in range(1, n + 1))
            + tuple(f"beta_{power(k)}T{j + 1}" for k in range(n) for j in range(n)))


def beta_bounds(n: int, payload_max: float = M_MAX, disturbance_max: float = T_MAX) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the betas implied by m_L in [0, payload_max] kg and |T_n| <= disturbance_max N m (the
    machine's bounds; BETA_MIN, BETA_MAX on the paper arm: 60 kg, 200 N m)."""
    m_max, t_max = float(payload_max), float(disturbance_max)
    mp = [m_max ** k for k in range(n + 1)]
    lo = [0.0] * n + [-mp[k] * t_max for k in range(n) for _ in range(n)]
    hi = [mp[k] for k in range(1, n + 1)] + [mp[k] * t_max for k in range(n) for _ in range(n)]
    return np.array(lo), np.array(hi)


def beta_of(theta) -> np.ndarray:
    """The betas of theta = [m_L, T_n1..n] (eq. 29): m_L^1..n, then m_L^k T_n for k = 0..n-1."""
    theta = np.asarray(theta, float)
    m, T = theta[0], theta[1:]
    n = T.shape[0]
    # the paper arm's products as they were written ([m, m * m, m ** 3], T, m * T, m * m * T)
    power = [1.0, m, m * m] + [m ** k for k in range(3, n + 1)]
    blocks = [T, m * T, m * m * T] + [m ** k * T for k in range(3, n)]
    return np.concatenate([np.array(power[1:n + 1], float)] + blocks[:n])


def default_gamma_beta(n: int) -> tuple:
    """Gamma_beta's default on n joints (GAMMA_BETA for n = 3; module docstring)."""
    if n == 3:
        return GAMMA_BETA
    mass = list(GAMMA_BETA[:3])
    while len(mass) < n:
        mass.append(mass[-1] * mass[-1] / mass[-2])
    blocks = [float(np.median(GAMMA_BETA[3 + 3 * k: 6 + 3 * k])) for k in range(3)]
    while len(blocks) < n:
        blocks.append(blocks[-1] * blocks[-1] / blocks[-2])
    return tuple(mass[:n]) + tuple(b for b in blocks[:n] for _ in range(n))


@njit(cache=True)
def adjugate_model(chain, q, qd):
    """Coefficients in m_L of I = |M|, its rate dI/dt, C_t qd + G_t and adj M (eqs. 26-28).

    Returns I (n + 1,), Idot (n + 1,), CG (n + 1, n) with C_t qd + G_t = sum_i CG[i] m_L^i, Mbar (n, n, n).
    dI/dt coefficients by complex step along qd (exact).
    """
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = rigid_body_terms_dm(chain, q, qd)
    Mcc, MLc = mass_matrix_terms(chain, q + 1j * CS_STEP * qd)
    return _adjugate_terms(qd, Mc, ML, Mcc, MLc, Cc, CL, Gc, GL)


@njit(cache=True, inline='always')
def _adjugate_terms(qd, Mc, ML, Mcc, MLc, Cc, CL, Gc, GL):
    """adjugate_model from the rigid-body terms at (q, qd) and the mass-matrix terms (Mcc, MLc) at
    q + i h qd (computed once per sample by the caller)."""
    I, Mbar = det_adj_poly(Mc, ML)
    h = CS_STEP
    Ic, _ = det_adj_poly(Mcc, MLc)
    Idot = Ic.imag / h
    n = qd.shape[0]
    cc = np.empty(n)
    cl = np.empty(n)
    for i in range(n):
        # sums from the first term: (a0 + a1) + a2 on the paper arm, as written there
        sc = Cc[i, 0] * qd[0]
        sl = CL[i, 0] * qd[0]
        for j in range(1, n):
            sc += Cc[i, j] * qd[j]
            sl += CL[i, j] * qd[j]
        cc[i] = sc + Gc[i]
        cl[i] = sl + GL[i]
    # adj M (C_t qd + G_t) = (sum_d Mbar[d] m_L^d)(cc + cl m_L), collected by powers of m_L
    CG = np.zeros((n + 1, n))
    for d in range(n):
        for i in range(n):
            for j in range(n):
                CG[d, i] += Mbar[d, i, j] * cc[j]
                CG[d + 1, i] += Mbar[d, i, j] * cl[j]
    return I, Idot, CG, Mbar


@njit(cache=True)
def step2_overparam(I, Idot, CG, Mbar, beta, W, D, JPL, Jz2, z3, K3, ks3):
    """a = beta_e (Q_Ld - Q_0) and the regressor phi3 (n, n (n + 1)) of eq. (35) (3 x 12 on the paper arm).

    The sums over the powers of m_L are taken in order from the first term (on the paper arm the
    operations of the written-out sums I[0] + beta[0] I[1] + beta[1] I[2] + beta[2] I[3] and so on)."""
    n = JPL.shape[0]
    Ihat = I[0] + beta[0] * I[1]
    Idot_hat = Idot[0] + beta[0] * Idot[1]
    for k in range(2, n + 1):
        Ihat = Ihat + beta[k - 1] * I[k]
        Idot_hat = Idot_hat + beta[k - 1] * Idot[k]
    # (I qdd)^ = -(C_t qd + G_t)^ + Mbar^ dx/dq P_L + d_n^
    if n > 1:
        mb = Mbar[0] + beta[0] * Mbar[1]
        for k in range(2, n):
            mb = mb + beta[k - 1] * Mbar[k]
    else:
        mb = Mbar[0].copy()
    cg = CG[0] + beta[0] * CG[1]
    for k in range(2, n + 1):
        cg = cg + beta[k - 1] * CG[k]
    Iqdd = -cg + mb @ JPL
    dn = Mbar[0] @ beta[n:2 * n]
    for k in range(1, n):
        dn = dn + Mbar[k] @ beta[n + n * k:n + n * (k + 1)]
    Iqdd += dn
    a_a = D + (W @ Iqdd - Jz2 - 0.5 * Idot_hat * z3 - I[0] * K3 * z3) / Ihat
    phi = np.zeros((n, n * (n + 1)))
    r = a_a - D
    for i in range(n):
        v = CG[i + 1].copy()
        if i < n - 1:
            v -= Mbar[i + 1] @ JPL
        col = I[i + 1] * r + 0.5 * Idot[i + 1] * z3 + W @ v
        phi[:, i] = col
    for blk in range(n):
        WM = W @ Mbar[blk]
        for j in range(n):
            phi[:, n + n * blk + j] = -WM[:, j]
    return a_a - ks3 * z3, phi


class OverparamGains(NamedTuple):
    """The overparametrizing ARC's constants (see :class:`OverparamARC`)."""

    k1: float
    K2: np.ndarray
    K3: np.ndarray
    Ks2: np.ndarray
    ks3: np.ndarray
    Gamma_theta: np.ndarray
    Gamma_beta: np.ndarray
    dt: float   # controller period [s]
    use_ls: float       # 1: step 1's m_L from the least-squares estimator; 0: eq. (36)
    ls_rate: float      # [kg/s] rate limit of m_L following the estimate
    ls_gate: float      # [kg/(N m)] m_L follows the estimate once sqrt(P_mm) is below this
    est: EstimatorGains
    lo: np.ndarray      # (1 + n,) bounds of theta^ (observer.step1_bounds)
    hi: np.ndarray
    beta_lo: np.ndarray  # (n (n + 1),) bounds of beta^ (beta_bounds)
    beta_hi: np.ndarray
    valve: ValveStep     # the spool step (order 0 where the nominal valve is ideal)
    betas_from_theta: float  # 1: the betas are beta(theta^) of step 1 each sample; 0: eq. (36)


class OverparamState(NamedTuple):
    """What the law integrates, advanced in place each sample."""

    theta: np.ndarray   # theta^ = [m_L, T_n1..n] of step 1
    beta: np.ndarray    # the n (n + 1) beta^ of eq. (29) (12 on the paper arm)
    est: EstimatorState  # the least-squares payload estimator (always run; it feeds step 1 with use_ls)
    valve: ValveStepState  # the spool model of the valve step


class OverparamARC(CommittedGains, Step1ARC):
    name = "overparam"
    label = "overparametrizing ARC"
    valve_aware = True   # the spool step of controllers.valve_step
    theta_names = THETA_NAMES + BETA_NAMES + tuple("ls_" + n for n in LS_THETA_NAMES)
    # what hydroarc tune searches: step 1 and 2 feedback, the robust z2 gain and the T_n adaptation rates
    # (the payload rate and the betas' rates keep their scaling to this arm)
    search_space = dict(k1=Gain(30.0, 1000.0), K2=Gain(50.0, 30000.0, size=3), K3=Gain(20.0, 1500.0, size=3),
                        Ks2=Gain(20.0, 10000.0, size=3),
                        Gamma_theta=Gain((PAPER_GAINS["Gamma_theta"][0], 1e2, 1e2, 1e2),
                                         (PAPER_GAINS["Gamma_theta"][0], 1e6, 1e6, 1e6), size=4))
    defaults = dict(K2=PAPER_GAINS["K2"], K3=PAPER_GAINS["K3"], Ks2=ROBUST_GAINS["Ks2"], ks3=ROBUST_GAINS["ks3"],
                    Gamma_theta=GAMMA_THETA, Gamma_beta=GAMMA_BETA, theta0=THETA0)
    inertia_scaled = ('K2', 'Ks2', 'Gamma_theta')   # torque units: scaled by the machine's inertia
    theta_options = ("theta0", "Gamma_theta")

    @classmethod
    def paper_default(cls, option: str, n: int, scale=None):
        return default_gamma_beta(n) if option == "Gamma_beta" else super().paper_default(option, n, scale)

    @classmethod
    def search_space_for(cls, nominal) -> dict[str, Gain]:
        """:attr:`search_space` on n joints: every per-joint gain n entries, Gamma_theta 1 + n (m_L's held)."""
        n = nominal.n_joints
        if n == 3:
            return cls.machine_space(dict(cls.search_space), nominal)
        space = joint_space(cls.search_space, n)
        m_rate = PAPER_GAINS["Gamma_theta"][0]
        space["Gamma_theta"] = Gain((m_rate,) + per_joint_default((1e2,) * 3, n),
                                    (m_rate,) + per_joint_default((1e6,) * 3, n), size=1 + n)
        return cls.machine_space(space, nominal)

    def __init__(self, nominal, dt, k1=PAPER_GAINS["k1"], K2=PAPER_GAINS["K2"], K3=PAPER_GAINS["K3"],
                 Ks2=ROBUST_GAINS["Ks2"], ks3=ROBUST_GAINS["ks3"], Gamma_theta=GAMMA_THETA,
                 Gamma_beta=GAMMA_BETA, theta0=THETA0, adapt=True, payload_estimator="gradient",
                 ls_lambda=DEFAULT_LAMBDA, ls_forgetting=0.0, ls_rate=DEFAULT_LS_RATE, ls_gate=DEFAULT_LS_GATE,
                 valve_k4=VALVE_STEP_DEFAULTS["valve_k4"],
                 valve_k5=VALVE_STEP_DEFAULTS["valve_k5"], valve_filter=VALVE_STEP_DEFAULTS["valve_filter"],
                 valve_bandwidth_error=VALVE_STEP_DEFAULTS["valve_bandwidth_error"],
                 valve_eps=VALVE_STEP_DEFAULTS["valve_eps"], betas="adapted"):
        """``valve_*``: the valve step's options (:mod:`controllers.valve_step`), used where the nominal model has a
        valve.

        ``payload_estimator``: "gradient" (the paper: step 1's m_L by eq. 36) or "ls" (step 1's m_L from the
        least-squares estimator, as in the observer-based ARC; see there for the ``ls_*`` options). The
        estimator runs in either case and reports its estimates as ``ls_*``; the betas keep eq. (36).
        ``betas``: "adapted" (eq. 36, the paper) or "from_theta" (beta(theta^) of step 1 each sample, Gamma_beta
        unused; module docstring).
        On n joints Gamma_theta has 1 + n entries and Gamma_beta n (n + 1) (defaults on n != 3: module
        docstring)."""
        choice("betas", betas, BETAS)
        n = nominal.n_joints
        b = nominal.bounds
        self.lo, self.hi = step1_bounds(n, b.payload_max, b.disturbance_max)
        self.beta_lo, self.beta_hi = beta_bounds(n, b.payload_max, b.disturbance_max)
        super().__init__(nominal, dt, k1, K2, K3, Ks2, ks3, theta0, self.lo, self.hi)
        ls, est, rate, gate = ls_options(self.dt, self.lo, self.hi, nominal.params.coulomb_velocity,
                                         payload_estimator, ls_lambda, ls_forgetting, ls_rate, ls_gate, b)
        on = 1.0 if adapt else 0.0
        names = step1_theta_names(self.joints)
        labels = beta_names(n)
        self.theta_names = names + labels + tuple("ls_" + v for v in ls_theta_names(self.joints))
        Gamma_beta = self.sized("Gamma_beta", Gamma_beta)
        self.valve = valve_step_constants(nominal, self.dt, valve_k4, valve_k5, valve_filter, valve_bandwidth_error,
                                          valve_eps)
        self.gains = OverparamGains(self.k1, self.K2, self.K3, self.Ks2, self.ks3,
                                    self.theta_gain("Gamma_theta", Gamma_theta, names) * on,
                                    gain("Gamma_beta", Gamma_beta, (n * (n + 1),), labels=labels) * on, self.dt,
                                    1.0 if (ls and adapt) else 0.0, rate, gate, est, self.lo, self.hi,
                                    self.beta_lo, self.beta_hi, self.valve,
                                    1.0 if betas == "from_theta" else 0.0)

    def reset(self, t, meas: Measurement):
        beta = np.clip(beta_of(self.theta0), self.beta_lo, self.beta_hi)
        self.state = OverparamState(self.theta0.copy(), beta, estimator_state(self.theta0, self.gains.est),
                                    valve_step_state(self.gains.valve))

    @property
    def theta_hat(self):
        return np.concatenate([self.state.theta, self.state.beta, self.state.est.theta])

    @property
    def theta_bounds(self):
        est = self.gains.est
        return np.column_stack([np.concatenate([self.lo, self.beta_lo, est.lo]),
                                np.concatenate([self.hi, self.beta_hi, est.hi])])

    @property
    def payload_excitation(self) -> float:
        """The estimator's excitation so far [N m/kg] (:func:`controllers.payload_estimator.excitation`)."""
        return excitation(self.state.est.info, self.state.est.count)

    def kernel(self):
        return Kernel(overparam_step, overparam_theta, (self.chain, self.hyd, self.gains), self.state)

    def update(self, t, meas: Measurement):
        # The whole law is one compiled call: each call from Python into numba unboxes its arguments,
        # which costs more than several of the law's pieces.
        return overparam_step(self.chain, self.hyd, self.gains, self.state, np.asarray(meas.q, float),
                              np.asarray(meas.qd, float), np.asarray(meas.P1, float), np.asarray(meas.P2, float),
                              meas.reference)


@njit(cache=True)
def overparam_step(chain, hyd, g, state, q, qd, P1, P2, ref):
    """One sample of the overparametrizing ARC: returns u and advances ``state`` in place.

    ``ref`` (4, n) is q_d and its first three derivatives at this sample.
    """
    theta, beta, k1, K2, Ks2 = state.theta, state.beta, g.k1, g.K2, g.Ks2
    if g.betas_from_theta > 0.0:
        betas_of_theta(theta, beta)
    P_L = hyd.A1 * P1 - hyd.A2 * P2
    r0, r1, r2, r3 = ref[0], ref[1], ref[2], ref[3]
    # one pass through the kinematics at q + i h qd serves step 1, the adjugate model, the geometry (its
    # real parts: the float terms at (q, qd)), the rate of P_Ld and d|M|/dt (its imaginary parts)
    cterms = configuration_pass(chain, q, qd)
    Mc, ML, Cc, CL, Gc, GL, x, dx, dMc, dML = real_terms(cterms, qd)
    phi2, z2 = step1_regressor_terms(ML, CL, GL, q, qd, r0, r1, r2, k1)
    # the products by numpy's BLAS, as numpy evaluates them (the overparametrizing law amplifies
    # round-off, see tests/verify/test_regression.py)
    theta_rate = g.Gamma_theta * (phi2.T @ z2)
    estimator_update(g.est, state.est, Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L)
    if g.use_ls > 0.0:
        follow, rate = follow_rate(state.est, theta[0], g.ls_gate, g.ls_rate, g.dt)
        if follow:
            theta_rate[0] = rate
    theta_rate = project_rate(theta, theta_rate, g.lo, g.hi)
    n = q.shape[0]
    z0 = np.zeros(n)
    # D = dP/dq qd + dP/dtheta theta-dot + dP/dt (exact, complex step); W = dP/dqd (closed form)
    PLd, D = virtual_control_from_pass(cterms, qd, z0, theta, theta_rate, r0, r1, r2, r1, r2, r3, k1, K2, Ks2)
    Mcc, MLc = cterms[1], cterms[2]    # the complex mass-matrix terms at q + i h qd
    W = virtual_control_qd_jacobian(Mc, ML, dMc, dML, dx, q, qd, theta, r0, r1, r2, k1, K2, Ks2)
    J = np.empty(n)
    for i in range(n):
        J[i] = dx[i, i]
    z3 = P_L - PLd
    I, Idot, CG, Mbar = _adjugate_terms(qd, Mc, ML, Mcc, MLc, Cc, CL, Gc, GL)
    a, phi3 = step2_overparam(I, Idot, CG, Mbar, beta, W, D, J * P_L, J * z2, z3, g.K3, g.ks3)
    Q0 = compressibility_flow(x, J * qd, hyd)
    u = valve_command(Q0 + a / hyd.beta_e, P1, P2, x, hyd, hyd.u_max)
    copy_into(theta, integrate_projected(theta, theta_rate, g.lo, g.hi, g.dt))
    if g.betas_from_theta == 0.0:
        copy_into(beta, integrate_projected(beta, g.Gamma_beta * (phi3.T @ z3), g.beta_lo, g.beta_hi, g.dt))
    return valve_step(g.valve, state.valve, u, z3)


@njit(cache=True)
def betas_of_theta(theta, beta):
    """beta = beta(theta) of eq. (29) in place (:func:`beta_of`'s order: m_L^1..n, then m_L^k T_n, k = 0..n-1)."""
    n = theta.shape[0] - 1
    m = theta[0]
    mk = 1.0
    for k in range(n):
        for j in range(n):
            beta[n + n * k + j] = mk * theta[1 + j]
        mk = mk * m
        beta[k] = mk


@njit(cache=True)
def overparam_theta(state, out):
    """theta_hat = [theta^, beta^, the least-squares estimates] into out."""
    k, nb = state.theta.shape[0], state.beta.shape[0]
    for i in range(k):
        out[i] = state.theta[i]
    for i in range(nb):
        out[k + i] = state.beta[i]
    est = state.est.theta
    for i in range(est.shape[0]):
        out[k + nb + i] = est[i]
