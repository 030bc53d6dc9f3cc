"""Independent (decentralised) ARC: the paper's baseline.

Yao, Bu, Reedy & Chiu (IEEE/ASME T-Mech 5(1), 2000) single-rod actuator ARC applied to each joint
alone, coupling ignored. Joint i is designed as a one-DOF load

    J_i qdd_i = x'_i(q_i) P_Li - d_i,      P_L = A1 P1 - A2 P2,   x' = dx/dq,

with an unknown constant inertia J_i and lumped disturbance d_i (gravity, coupling torques and
friction all lumped into d_i), theta_i = [J_i, d_i] adapted by projection.

Derivation (scalar, per joint; everything in this module follows it):

Step 1.  z1 = q - q_d, z2 = qd - qd_r, qd_r = qd_d - k1 z1, qdd_r = qdd_d - k1 (qd - qd_d).
    P_Ld = (1/x') (J^ qdd_r + d^ - (k2 + ks2) z2)
    J dz2/dt = x' P_L - d - J qdd_r = -(k2 + ks2) z2 + x' z3 - phi2^T theta~ + Delta,
    theta~ = theta^ - theta, phi2 = [-qdd_r, -1], Delta = what the 1-DOF model leaves out.
    With V2 = J z2^2 / 2 and V_theta = theta~^T Gamma^-1 theta~ / 2, the update
    dtheta^/dt = Proj(Gamma tau), tau = phi2 z2, cancels the theta~ term (the -1 in phi2 is because
    d enters the model with a minus sign: z2 > 0 means the load is lighter than assumed, d^ falls).
    Robust part -(ks2/x') z2 of P_Ld: condition ii  z2 x' P_Lds = -ks2 z2^2 <= 0; condition i
    z2 (x' P_Lds - phi2^T theta~ + Delta) <= -ks2 z2^2 + h2 |z2| <= h2^2 / (4 ks2) = eps2 with
    h2 = |qdd_r| (J_max - J_min) + (d_max - d_min) + delta_d  (delta_d bounds |Delta|).
    The h2 used here: |qdd_r| <= 10 rad/s^2, delta_d = 200 N m, with the default bounds
    (:func:`parameter_bounds`) h2 = 2.9e3 (swing), 1.0e4 (boom), 3.9e3 (stick) N m, so the
    guaranteed eps2 = h2^2/(4 ks2) is loose (4e4, 5e5, 1e5 N m rad/s); as in the paper the real
    performance comes from the adaptation and the linear gains.

Step 2.  z3 = P_L - P_Ld,  dP_L/dt = beta_e (Q_L - (A1^2/V1 + A2^2/V2) xd),
    Q_L = (A1/V1 kq1 g3 + A2/V2 kq2 g4) u (the inversion is eq. 23, ``valve_command``).
    dP_Ld/dt = dP_Ldc + dP_Ldu,
    dP_Ldc = dP_Ld/dq qd + dP_Ld/dqd qdd^ + dP_Ld/dt + dP_Ld/dtheta^ dtheta^/dt,
    qdd^ = (x' P_L - d^)/J^ is the 1-DOF model's acceleration estimate (the ignored coupling makes
    it wrong: this is where the independent ARC loses against the coordinated ones), and
    dP_Ldu = dP_Ld/dqd (qdd - qdd^) is left to the robust term. ``acceleration="reference"`` takes qdd^ =
    qdd_r instead (as the backstepping's default): qdd^ from the measured P_L closes the loop dP_Ld/dqd x'/J^ P_L
    (rate k1 + k2/J^) through the valve, which an 80 Hz spool's lag destabilises (docs/valves.md). The reference
    form leaves dP_Ld/dqd (qdd - qdd_r) in z3's equation; per joint, coupling left out, the (z2, z3) loop then has
    the characteristic polynomial s^2 + (k3 + ks3 - k1) s + ... (as the backstepping's, module docstring there):
    stable only for k3 + ks3 > k1. By default (``acceleration=None``) a joint takes the reference form where the
    nominal model has a valve and its k3 + ks3 > k1, else the model form (without a valve: the model form, as
    before).
    Q_Ld = (A1^2/V1 + A2^2/V2) xd + (1/beta_e) (dP_Ldc - x' z2 - (k3 + ks3) z3)
    With V3 = V2 + z3^2/2:  dV3/dt <= -k2 z2^2 - k3 z3^2 + eps2 + z3 (-ks3 z3 - dP_Ldu),
    so the robust part -(ks3/beta_e) z3 satisfies condition i with eps3 = h3^2/(4 ks3),
    h3 = |dP_Ld/dqd| |qdd - qdd^|max + |beta_e~/beta_e| |Q_L - ...|; with |dP_Ld/dqd| =
    (k1 J^ + k2 + ks2)/|x'| ~ 3e4 N s/rad and a coupling acceleration error of ~2 rad/s^2, h3 ~ 6e4 N/s.
    tau = phi2 z2 only (a choice made here): the theta~ that dP_Ldu carries through qdd - qdd^ is
    also left to the robust term instead of adding phi3 z3 to tau.

The inertia law under sensor noise (what is added to the textbook law, both options):
* ``j_regressor="delayed"``: the J regressor's qdd_r is taken with the previous sample's measured
  velocity, qdd_r,k-1 = qdd_d,k - k1 (qd_k-1 - qd_d,k). With the current sample's, qdd_r and z2 carry the
  same velocity noise n (qdd_r holds -k1 n, z2 holds n), so E[-qdd_r z2] holds +k1 sigma_qd^2 and J^
  climbs for as long as the run lasts (gamma_J k1 sigma_qd^2, about 2 kg m^2/s on the boom with the
  paper's 5e-3 rad/s). White noise one sample apart is uncorrelated (an instrumental variable); what it
  changes in the law, k1 (qd_k - qd_k-1) ~ k1 dt qdd, is left to the robust term like the rest of Delta.
* ``j_settle=T``: the J rates decrease as gamma_J / (1 + t/T) (a stochastic-approximation gain,
  Gamma^-1 growing linearly like a least-squares information): J_i is a constant of the design model,
  and a constant rate integrates whatever zero-mean noise and unmodelled torque leave in phi z2 forever,
  while a decreasing one converges. The d_i keep their constant rates: they follow the pose-dependent
  gravity and coupling (they act as this law's integral action). With Gamma^-1(t) increasing, V_theta
  gains + J~^2 / (2 gamma_J T) >= 0, bounded by the projection: the ARC's guaranteed tracking bound
  stands, asymptotic tracking under constant J no longer follows from it. The cost: a payload that
  changes late in a run is followed slowly (after t = 10 T, at a tenth of the rate).
Measured (docs/controllers.md, "Long runs"): the 10-cycle noisy run's last / first max|e| was 0.85, 2.36, 2.99 with
the textbook law and its tuned gains (J_boom 32 -> 131 kg m^2); each addition alone did not hold it
(those gains: delayed regressor 0.45, 0.85, 3.39; a decreasing rate, T = 4 s, 0.66, 0.96, 3.50), both
together (T = 1 s, gains retuned with the law) 0.72, 1.04, 0.85.

All partial derivatives of P_Ld are in closed form (:func:`desired_load_force`); the cylinder
geometry x(q) = sqrt(c0 + c1 cos q + c2 sin q) - L0 is exact for a pin linkage about a hinge and
is fitted once from the nominal model (:class:`CylinderFit`); a rotary motor's x = c0 + c1 q (its gear).

On a machine of n joints theta = [J (n), d (n)] and every per-joint option has n entries (gamma 2 n);
the defaults there are, per joint, the median of the paper arm's three numbers (the J rates of gamma
the median of its three J rates, the d rates the median of its d rates; :class:`~controllers.common.JointOptions`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.dynamics import mass_gravity_terms
from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.control.controller import Controller, Gain, Kernel, Measurement, NominalModel

from .common import (
    JointOptions,
    choice,
    compressibility_flow,
    copy_into,
    integrate_projected,
    joint_space,
    name_token,
    per_joint_default,
    valve_command,
)
from .gain_sets import CommittedGains
from .valve_step import (
    VALVE_STEP_DEFAULTS,
    ValveStep,
    ValveStepState,
    valve_step,
    valve_step_constants,
    valve_step_state,
)

THETA_NAMES = ("J_swing", "J_boom", "J_stick", "d_swing", "d_boom", "d_stick")
J_REGRESSORS = ("delayed", "measured")   # the qd of the J regressor's qdd_r: the previous sample's or this one's
ACCELERATIONS = ("model", "reference")   # what dP_Ld/dt is taken along: qdd^ at the measured P_L, or qdd_r
DEFAULT_J_SETTLE = 1.0   # [s] T of the decreasing J rates gamma_J / (1 + t/T) (module docstring)
# Default gains: k1 and the totals k2 + ks2, k3 + ks3 are the paper's observer-based ARC set
# (k1 = 200, K2 = K3 = diag[310, 250, 240]), split into a linear and a robust part. Tried on the
# no_load and load cases: k1 = 160 with smaller stick gains (the overparametrising set scaled by
# the stick's small inertia) doubled the loaded stick error; k3 = 400 raised the peak command to
# 8 V for no gain. The adaptation rates matter most: the lumped d_i has to follow gravity and
# coupling as the pose changes (it acts as the integral action of this law); 10x slower rates
# tripled the errors, 2x faster ones halved the loaded errors but drove the swing valve to +-10 V
# in the noise case, so the middle value is kept.
DEFAULT_K1 = 200.0
DEFAULT_K2 = (260.0, 200.0, 200.0)       # [N m s/rad]
DEFAULT_KS2 = (50.0, 50.0, 40.0)         # robust part of the z2 feedback [N m s/rad]
DEFAULT_K3 = (260.0, 200.0, 200.0)       # [1/s]
DEFAULT_KS3 = (50.0, 50.0, 40.0)         # robust part of the z3 feedback [1/s]
DEFAULT_GAMMA = (500.0, 500.0, 50.0, 5e4, 5e4, 1e4)  # J: [kg m^2 s^2/rad^2 / (N m s)], d: [N m/rad]


#: a cylinder's x(q) not of the pin form (a cylinder through a four-bar linkage) is a Chebyshev series in its joint
#: angle over the joint range, of the least degree up to this whose x and x' meet CHEB_TOLERANCE and
#: CHEB_SLOPE_TOLERANCE against the analytic model's x and dx/dq on CHEB_CHECK points (the excavator's bucket:
#: degree 24, 3e-13 m and 2e-10 m/rad)
CHEB_MAX_DEGREE = 40
CHEB_TOLERANCE = 1e-12        # [m]
CHEB_SLOPE_TOLERANCE = 1e-9   # [m/rad]
CHEB_CHECK = 401
PIN, MOTOR, SERIES = 0.0, 1.0, 2.0   # CylinderFit.linear: the closed form of each actuator's x(q)


class CylinderFit(NamedTuple):
    """x(q) per actuator in closed form (see :func:`fit_cylinders`): a cylinder's L(q)^2 = c0 + c1 cos q +
    c2 sin q, x = L - L0; a motor's (``linear`` 1) x = c0 + c1 q; a cylinder through a linkage (``linear`` 2) a
    Chebyshev series in t = (2 q - lo - hi) / (hi - lo), its coefficients and those of its first two derivatives
    in q in ``series`` (n, 3, CHEB_MAX_DEGREE + 1)."""

    c0: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    L0: np.ndarray
    linear: np.ndarray   # PIN 0.0: a cylinder between pins on its joint's two bodies; MOTOR 1.0; SERIES 2.0
    lo: np.ndarray       # (n,) the joint range a SERIES fit covers [rad]
    hi: np.ndarray
    series: np.ndarray   # (n, 3, CHEB_MAX_DEGREE + 1) Chebyshev coefficients of x, x', x'' (zero but for SERIES)


def _series_fit(dynamics, i, lo, hi, n):
    """Chebyshev coefficients (3, CHEB_MAX_DEGREE + 1) of actuator i's x(q_i) and its derivatives, and the largest
    errors of x and x' on CHEB_CHECK points of the range (the other joints at mid-range: x must not depend on
    them)."""
    mid = 0.5 * (lo + hi)
    cheb = np.polynomial.chebyshev
    scale = 2.0 / (hi[i] - lo[i])

    def at(qi):
        q = mid.copy()
        q[i] = qi
        return q

    check = np.linspace(lo[i], hi[i], CHEB_CHECK)
    t_check = (2 * check - lo[i] - hi[i]) / (hi[i] - lo[i])
    x_check = np.array([dynamics.cylinder_x(at(v))[i] for v in check])
    slope_check = np.array([dynamics.dxdq(at(v))[i] for v in check])
    for deg in range(4, CHEB_MAX_DEGREE + 1):
        nodes = np.cos(np.pi * (np.arange(deg + 1) + 0.5) / (deg + 1))
        xs = np.array([dynamics.cylinder_x(at(0.5 * (lo[i] + hi[i]) + 0.5 * (hi[i] - lo[i]) * t))[i] for t in nodes])
        coef = cheb.chebfit(nodes, xs, deg)
        err = (float(np.max(np.abs(cheb.chebval(t_check, coef) - x_check))),
               float(np.max(np.abs(cheb.chebval(t_check, cheb.chebder(coef)) * scale - slope_check))))
        if err[0] <= CHEB_TOLERANCE and err[1] <= CHEB_SLOPE_TOLERANCE:
            break
    out = np.zeros((3, CHEB_MAX_DEGREE + 1))
    out[0, :coef.size] = coef
    d1 = cheb.chebder(coef) * scale
    out[1, :d1.size] = d1
    d2 = cheb.chebder(coef, 2) * scale * scale
    out[2, :d2.size] = d2
    return out, err


def fit_cylinders(dynamics, joint_range, swept=None, joints=JOINT_NAMES) -> CylinderFit:
    """The closed form of each actuator's x(q), fitted once from the nominal model's own cylinder_x.

    A cylinder (``swept`` 1, the default for every actuator): exact for a two-force member between a pin
    fixed to the parent body and one fixed to the child body of the hinge (a point rotated about a fixed
    axis keeps a squared distance to a fixed point that is affine in cos q, sin q); where the residual is above
    1e-9 m^2 (a cylinder through a linkage: the bucket's four-bar), a Chebyshev series in its own joint angle,
    of the least degree that meets CHEB_TOLERANCE and CHEB_SLOPE_TOLERANCE (an x that depends on other joints, or
    that no degree up to
    CHEB_MAX_DEGREE meets, is an error naming the joint). A motor (``swept`` 0): x = c0 + c1 q (its gear), a
    residual above 1e-9 rad means it is not. ``joints`` names the joints in the errors.
    """
    L0 = np.asarray(dynamics.chain.L0, float)
    lo, hi = np.asarray(joint_range, float).T
    n = L0.shape[0]
    motor = np.zeros(n) if swept is None else (np.asarray(swept, float) == 0.0) * 1.0
    c = np.zeros((3, n))
    series = np.zeros((n, 3, CHEB_MAX_DEGREE + 1))
    kind = np.where(motor > 0, MOTOR, PIN)
    qs = np.linspace(lo, hi, 7)                       # (7, n)
    xs = np.array([dynamics.cylinder_x(q) for q in qs])
    L2 = (xs + L0) ** 2
    for i in range(n):
        if motor[i]:
            A = np.stack([np.ones(7), qs[:, i]], axis=1)
            coef, *_ = np.linalg.lstsq(A, xs[:, i], rcond=None)
            res = np.max(np.abs(A @ coef - xs[:, i]))
            if res > 1e-9:
                raise ValueError(f"motor of joint {joints[i]}: x(q) is not linear in q (residual {res:.3g} rad)")
            c[:2, i] = coef
            continue
        A = np.stack([np.ones(7), np.cos(qs[:, i]), np.sin(qs[:, i])], axis=1)
        coef, *_ = np.linalg.lstsq(A, L2[:, i], rcond=None)
        res = np.max(np.abs(A @ coef - L2[:, i]))
        if res <= 1e-9:
            c[:, i] = coef
            continue
        off = max(float(np.max(np.abs(np.delete(dynamics.dxdq_full(q)[i], i)))) for q in qs)
        if off > 1e-9:
            raise ValueError(f"cylinder {joints[i]}: x depends on other joints than its own (|dx/dq| up to "
                             f"{off:.3g} m/rad off the diagonal); the laws with a per-joint x(q) cannot take it")
        series[i], err = _series_fit(dynamics, i, lo, hi, n)
        if err[0] > CHEB_TOLERANCE or err[1] > CHEB_SLOPE_TOLERANCE:
            raise ValueError(f"cylinder {joints[i]}: x(q) is neither of the pin form (L^2 residual {res:.3g} m^2) "
                             f"nor a Chebyshev series of degree <= {CHEB_MAX_DEGREE} within {CHEB_TOLERANCE} m and "
                             f"{CHEB_SLOPE_TOLERANCE} m/rad (errors {err[0]:.3g} m, {err[1]:.3g} m/rad)")
        kind[i] = SERIES
    return CylinderFit(c[0].copy(), c[1].copy(), c[2].copy(), L0.copy(), kind, lo.copy(), hi.copy(), series)


@njit(cache=True)
def _chebyshev(coef, t):
    """Clenshaw's sum of a Chebyshev series at t."""
    b1 = 0.0
    b2 = 0.0
    for k in range(coef.shape[0] - 1, 0, -1):
        b1, b2 = 2.0 * t * b1 - b2 + coef[k], b1
    return t * b1 - b2 + coef[0]


@njit(cache=True)
def cylinder_kinematics(q, fit):
    """x [m], x' = dx/dq [m/rad], x'' [m/rad^2] from L^2 = c0 + c1 cos q + c2 sin q (a motor: x = c0 + c1 q; a
    cylinder through a linkage: its Chebyshev series, outside the joint range extrapolated)."""
    c0, c1, c2, L0 = fit.c0, fit.c1, fit.c2, fit.L0
    n = q.shape[0]
    x = np.empty(n)
    xp = np.empty(n)
    xpp = np.empty(n)
    for i in range(n):
        if fit.linear[i] == SERIES:
            t = (2.0 * q[i] - fit.lo[i] - fit.hi[i]) / (fit.hi[i] - fit.lo[i])
            x[i] = _chebyshev(fit.series[i, 0], t)
            xp[i] = _chebyshev(fit.series[i, 1], t)
            xpp[i] = _chebyshev(fit.series[i, 2], t)
            continue
        if fit.linear[i] > 0.0:
            x[i] = c0[i] + c1[i] * q[i]
            xp[i] = c1[i]
            xpp[i] = 0.0
            continue
        cq, sq = np.cos(q[i]), np.sin(q[i])
        S = c0[i] + c1[i] * cq + c2[i] * sq
        S1 = -c1[i] * sq + c2[i] * cq
        S2 = -c1[i] * cq - c2[i] * sq
        L = np.sqrt(S)
        x[i] = L - L0[i]
        xp[i] = 0.5 * S1 / L
        xpp[i] = 0.5 * S2 / L - 0.25 * S1 * S1 / (L * S)
    return x, xp, xpp


@njit(cache=True)
def desired_load_force(q, qd, q_d, qd_d, qdd_d, qddd_d, J, d, xp, xpp, k1, k2):
    """P_Ld of Step 1 for one joint and its partials, in closed form.

    k2 is the whole z2 feedback gain (linear + robust part). Returns
    (P_Ld, dP/dq, dP/dqd, dP/dt, dP/dJ, dP/dd); dP/dt is the partial through q_d(t) and its
    derivatives at fixed (q, qd, theta).
    """
    z1 = q - q_d
    z2 = qd - qd_d + k1 * z1
    qdd_r = qdd_d - k1 * (qd - qd_d)
    a = 1.0 / xp
    da = -xpp * a * a
    N = J * qdd_r + d - k2 * z2
    P = a * N
    dP_dq = da * N - a * k2 * k1
    dP_dqd = -a * (J * k1 + k2)
    dP_dt = a * (J * (qddd_d + k1 * qdd_d) + k2 * (qdd_d + k1 * qd_d))
    return P, dP_dq, dP_dqd, dP_dt, a * qdd_r, a


class IndependentGains(NamedTuple):
    """The independent ARC's constants (see :class:`IndependentARC`)."""

    k1: float
    k2: np.ndarray          # whole z2 feedback gain (linear + robust) [N m s/rad]
    k3: np.ndarray          # whole z3 feedback gain (linear + robust) [1/s]
    gamma: np.ndarray       # (2 n,) adaptation rates of [J (n), d (n)]
    lo: np.ndarray          # (2 n,) projection bounds
    hi: np.ndarray
    comp_scale: float       # 1: model compensation J^ qdd_r + d^ in P_Ld; 0: dropped (ablation)
    dt: float               # controller period [s]
    delayed: bool           # the J regressor from the previous sample's qd (j_regressor="delayed")
    model_accel: np.ndarray  # (n,) 1: qdd^ the 1-DOF model's at the measured P_L; 0: qdd_r (the reference form)
    j_settle: float         # T [s] of the J rates gamma_J / (1 + t/T); inf: constant rates
    valve: ValveStep        # the spool step (order 0 where the nominal valve is ideal)


class IndependentState(NamedTuple):
    theta: np.ndarray       # theta^ = [J (n), d (n)], advanced in place
    qd_prev: np.ndarray     # (n,) the previous sample's measured qd (the first sample's at the start)
    samples: np.ndarray     # (1,) samples since reset (t = samples dt)
    valve: ValveStepState   # the spool model of the valve step


@njit(cache=True)
def independent_step(fit, hyd, g, state, q, qd, P1, P2, ref):
    """One sample of the independent ARC: returns u [V] and advances ``state.theta`` in place.

    ``ref`` (4, n) is q_d and its first three derivatives at this sample.
    """
    theta, k1, k2, gamma, comp_scale, dt = state.theta, g.k1, g.k2, g.gamma, g.comp_scale, g.dt
    n = q.shape[0]
    x, xp, xpp = cylinder_kinematics(q, fit)
    xd = xp * qd
    PL = hyd.A1 * P1 - hyd.A2 * P2
    rate = np.zeros(2 * n)
    P_Ld = np.empty(n)
    z2 = np.empty(n)
    qd_J = state.qd_prev if g.delayed else qd
    j_scale = 1.0 / (1.0 + state.samples[0] * dt / g.j_settle)
    for i in range(n):
        qdd_r = ref[2, i] - k1 * (qd_J[i] - ref[1, i])
        z2[i] = qd[i] - ref[1, i] + k1 * (q[i] - ref[0, i])
        # tau = phi2 z2, phi2 = [-qdd_r, -1] (module docstring)
        rate[i] = -gamma[i] * j_scale * qdd_r * z2[i]
        rate[n + i] = -gamma[n + i] * z2[i]
    # the projected rate is what theta^ really does this sample, so it is what dP_Ld/dt uses
    th_new = integrate_projected(theta, rate, g.lo, g.hi, dt)
    th_rate = (th_new - theta) / dt
    dPc = np.empty(n)
    for i in range(n):
        J = theta[i] * comp_scale
        d = theta[n + i] * comp_scale
        P, dq_, dqd_, dt_, dJ, dd = desired_load_force(q[i], qd[i], ref[0, i], ref[1, i], ref[2, i],
                                                       ref[3, i], J, d, xp[i], xpp[i], k1, k2[i])
        P_Ld[i] = P
        # 1-DOF model acceleration estimate, with the (uncompensated) estimates themselves
        if g.model_accel[i] > 0.0:
            qdd_hat = (xp[i] * PL[i] - theta[n + i]) / theta[i]
        else:
            qdd_hat = ref[2, i] - k1 * (qd[i] - ref[1, i])
        dPc[i] = (dq_ * qd[i] + dqd_ * qdd_hat + dt_
                  + comp_scale * (dJ * th_rate[i] + dd * th_rate[n + i]))
    z3 = PL - P_Ld
    QLd = compressibility_flow(x, xd, hyd) + (dPc - xp * z2 - g.k3 * z3) / hyd.beta_e
    u = valve_command(QLd, P1, P2, x, hyd, hyd.u_max)
    copy_into(theta, th_new)
    copy_into(state.qd_prev, qd)
    state.samples[0] += 1.0
    return valve_step(g.valve, state.valve, u, z3)


def parameter_bounds(dynamics, joint_range, q_start, payload_max=60.0, disturbance_max=200.0):
    """Adaptation bounds (k = 2 n, 2) and the initial estimate (2 n,).

    J_i in [0.2 M_ii(q_start, 0), max(5 M_ii(q_start, 0), 1.2 max_q M_ii(q, payload_max))]: [0.2x, 5x]
    alone would exclude the stick's true 23.4 kg m^2 with a 30 kg payload (5x is 21), so the
    upper bound also covers the heaviest payload anywhere in the range.
    d_i in +-max(3 max_q |G_i(q, payload_max)|, disturbance_max): the swing axis is vertical (G_1 = 0), so
    disturbance_max (the T_n bound of the coordinated designs: the machine's bounds, 60 kg and 200 N m on
    the paper arm, docs/reference-arm.md section 6) keeps room for its coupling and friction torques.
    The max over q is over a 9^3 grid of the joint range (the extremes are interior for the stick); on n
    joints a p^n grid, p = 9 up to n = 4 and else the largest p >= 2 with p^n <= 9^4 (:func:`grid_points`).
    """
    lo, hi = np.asarray(joint_range, float).T
    n = lo.shape[0]
    q0 = np.asarray(q_start, float)
    M0 = np.diag(dynamics.mass_matrix(q0, 0.0))
    p = grid_points(n)
    grid = np.stack(np.meshgrid(*[np.linspace(lo[i], hi[i], p) for i in range(n)], indexing="ij"), -1).reshape(-1, n)
    Mmax, Gmax = _grid_maxima(dynamics.chain, np.ascontiguousarray(grid), float(payload_max))
    J_lo, J_hi = 0.2 * M0, np.maximum(5.0 * M0, 1.2 * Mmax)
    d_hi = np.maximum(3.0 * Gmax, float(disturbance_max))
    bounds = np.stack([np.r_[J_lo, -d_hi], np.r_[J_hi, d_hi]], axis=1)
    theta0 = np.r_[M0, dynamics.gravity(q0, 0.0)]
    return bounds, theta0


def grid_points(n: int, most: int = 9 ** 4) -> int:
    """Grid points per joint of parameter_bounds' search: 9 while 9^n <= ``most``, else the largest p >= 2
    with p^n <= most (2 if even 2^n is more)."""
    p = 9
    while p > 2 and p ** n > most:
        p -= 1
    return p


@njit(cache=True)
def _grid_maxima(chain, grid, payload):
    """max over the rows q of grid of diag M(q, payload) and of |G(q, payload)|, each from 0 up.

    One compiled call instead of one Python call per grid point (the run's setup, under the GIL);
    the same operations as ArmDynamics.mass_matrix / gravity (Mc + ML m_L, Gc + GL m_L).
    """
    n = chain.indep.shape[0]
    Mmax = np.zeros(n)
    Gmax = np.zeros(n)
    q = np.empty(n)
    for k in range(grid.shape[0]):
        for i in range(n):
            q[i] = grid[k, i]
        Mc, ML, Gc, GL = mass_gravity_terms(chain, q)
        for i in range(n):
            Mmax[i] = max(Mmax[i], Mc[i, i] + ML[i, i] * payload)
            Gmax[i] = max(Gmax[i], abs(Gc[i] + GL[i] * payload))
    return Mmax, Gmax


def theta_names(joints=JOINT_NAMES) -> tuple[str, ...]:
    """[J per joint, d per joint] by name (THETA_NAMES on the paper arm)."""
    tokens = [name_token(j) for j in joints]
    return tuple(f"J_{j}" for j in tokens) + tuple(f"d_{j}" for j in tokens)


def default_gamma(n: int) -> tuple:
    """gamma's default on n joints: DEFAULT_GAMMA for n = 3, else per joint the median of its J rates, then of
    its d rates."""
    if n == 3:
        return DEFAULT_GAMMA
    return per_joint_default(DEFAULT_GAMMA[:3], n) + per_joint_default(DEFAULT_GAMMA[3:], n)


class IndependentARC(CommittedGains, JointOptions, Controller):
    """Per-joint single-rod ARC (Yao et al. 2000), coupling lumped into d_i (module docstring).

    Options: valve_*: the valve step's options (:mod:`controllers.valve_step`), used where the nominal model has a
    valve; k1 [1/s]; k2, ks2 [N m s/rad] (linear and robust z2 gains); k3, ks3 [1/s] (each one number or one per
    joint); gamma (2 n,) adaptation rates for [J (n), d (n)] (n = 3 on the paper arm); adapt (False
    freezes every estimate at its start value, as the coordinated ARCs' option of that name does);
    model_compensation (False drops J^ qdd_r + d^ from P_Ld); acceleration ("model", the 1-DOF model's at the
    measured P_L, or "reference", qdd_r; default "model", "reference" where the nominal model has a valve) along
    which dP_Ld/dt is taken;
    j_regressor ("delayed" or "measured") and j_settle [s] (inf: constant J rates), the inertia law under
    noise (module docstring).
    The adaptation bounds and the initial estimate are set at the start pose (the first sample's q_d).
    On n != 3 joints each default is the median of the paper arm's three (module docstring).
    """

    name = "independent"
    label = "independent ARC"
    valve_aware = True   # the spool step of controllers.valve_step
    theta_names = THETA_NAMES
    # what hydroarc tune searches: every feedback gain of both steps and the six adaptation rates
    search_space = dict(k1=Gain(30.0, 1000.0), k2=Gain(20.0, 20000.0, size=3), ks2=Gain(1.0, 5000.0, size=3),
                        k3=Gain(20.0, 1500.0, size=3), ks3=Gain(1.0, 1000.0, size=3),
                        gamma=Gain((10.0, 10.0, 1.0, 1e2, 1e2, 1e2), (1e4, 1e4, 1e3, 1e6, 1e6, 1e6), size=6))
    defaults = dict(k2=DEFAULT_K2, ks2=DEFAULT_KS2, k3=DEFAULT_K3, ks3=DEFAULT_KS3, gamma=DEFAULT_GAMMA)
    inertia_scaled = ('k2', 'ks2', 'gamma')   # torque units: scaled by the machine's inertia

    @classmethod
    def paper_default(cls, option: str, n: int, scale=None):
        if option != "gamma":
            return super().paper_default(option, n, scale)
        gamma = default_gamma(n)
        if scale is None:
            return gamma
        return tuple(float(v) for v in np.asarray(gamma) * np.r_[scale, scale])

    @classmethod
    def search_space_for(cls, nominal: NominalModel) -> dict[str, Gain]:
        """:attr:`search_space` on n joints: the per-joint gains n entries, gamma 2 n (per joint the median of
        the paper arm's J ranges, then of its d ranges)."""
        n = nominal.n_joints
        if n == 3:
            return cls.machine_space(dict(cls.search_space), nominal)
        space = joint_space(cls.search_space, n)
        g = cls.search_space["gamma"]
        space["gamma"] = g._replace(low=per_joint_default(g.low[:3], n) + per_joint_default(g.low[3:], n),
                                    high=per_joint_default(g.high[:3], n) + per_joint_default(g.high[3:], n),
                                    size=2 * n)
        return cls.machine_space(space, nominal)

    def __init__(self, nominal: NominalModel, dt: float, k1=DEFAULT_K1, k2=DEFAULT_K2,
                 ks2=DEFAULT_KS2, k3=DEFAULT_K3, ks3=DEFAULT_KS3, gamma=DEFAULT_GAMMA, adapt: bool = True,
                 model_compensation: bool = True, j_regressor: str = "delayed", j_settle=DEFAULT_J_SETTLE,
                 acceleration: str | None = None,
                 valve_k4=VALVE_STEP_DEFAULTS["valve_k4"],
                 valve_k5=VALVE_STEP_DEFAULTS["valve_k5"], valve_filter=VALVE_STEP_DEFAULTS["valve_filter"],
                 valve_bandwidth_error=VALVE_STEP_DEFAULTS["valve_bandwidth_error"],
                 valve_eps=VALVE_STEP_DEFAULTS["valve_eps"]):
        super().__init__(nominal, dt)
        self.init_joints(nominal)
        n = self.n
        self.theta_names = theta_names(self.joints)
        choice("j_regressor", j_regressor, J_REGRESSORS)
        if isinstance(j_settle, bool) or not (isinstance(j_settle, (int, float)) and j_settle > 0):
            raise ValueError(f"controller option j_settle must be > 0 [s] (inf: constant J rates); got {j_settle!r}")
        if not (np.isfinite(k1) and k1 > 0):
            raise ValueError(f"controller option k1 must be > 0 [1/s]; got {k1}")
        gamma = self.sized("gamma", gamma)
        try:
            g = np.asarray(gamma, float)
        except (TypeError, ValueError):
            g = np.full(0, np.nan)
        if g.shape != (2 * n,) or not np.all(np.isfinite(g)) or np.any(g < 0):
            raise ValueError(f"controller option gamma must be {2 * n} finite rates >= 0 "
                             f"({', '.join(self.theta_names)}); got {gamma!r}")
        num = self.joint_numbers
        self.valve = valve_step_constants(nominal, self.dt, valve_k4, valve_k5, valve_filter, valve_bandwidth_error,
                                          valve_eps)
        if acceleration is not None:
            choice("acceleration", acceleration, ACCELERATIONS)
        k3_total = num("k3", k3) + num("ks3", ks3, positive=False)
        self._gains = dict(k1=float(k1), k2=num("k2", k2) + num("ks2", ks2, positive=False), k3=k3_total,
                           gamma=g * (1.0 if adapt else 0.0),
                           comp_scale=1.0 if model_compensation else 0.0, dt=self.dt,
                           delayed=j_regressor == "delayed", j_settle=float(j_settle),
                           model_accel=self.model_acceleration(acceleration, k1, k3_total),
                           valve=self.valve)
        self.hyd = nominal.hydraulics
        self.fit = fit_cylinders(nominal.dynamics, nominal.joint_range, nominal.hydraulics.swept, self.joints)
        self._bounds = None

    def model_acceleration(self, acceleration, k1, k3_total) -> np.ndarray:
        """Per joint 1.0 (qdd^ of the 1-DOF model at the measured P_L) or 0.0 (qdd_r): ``acceleration`` for every
        joint, or by default the reference form where the nominal model has a valve and k3 + ks3 (``k3_total``,
        (n,)) > k1 (the reference form's stability condition, module docstring), else the model form."""
        if acceleration is not None:
            return np.full(self.n, 1.0 if acceleration == "model" else 0.0)
        reference = (self.valve.order > 0) & (np.asarray(k3_total, float) > float(k1))
        return np.where(reference, 0.0, 1.0)

    def reset(self, t: float, meas: Measurement) -> None:
        b = self.nominal.bounds
        self._bounds, theta0 = parameter_bounds(self.nominal.dynamics, self.nominal.joint_range, meas.reference[0],
                                                b.payload_max, b.disturbance_max)
        self.gains = IndependentGains(lo=np.ascontiguousarray(self._bounds[:, 0]),
                                      hi=np.ascontiguousarray(self._bounds[:, 1]), **self._gains)
        self.state = IndependentState(theta0, np.array(meas.qd, float), np.zeros(1),
                                      valve_step_state(self.gains.valve))

    def kernel(self) -> Kernel:
        return Kernel(independent_step, independent_theta, (self.fit, self.hyd, self.gains), self.state)

    def update(self, t: float, meas: Measurement) -> np.ndarray:
        return independent_step(self.fit, self.hyd, self.gains, self.state, np.asarray(meas.q, float),
                                np.asarray(meas.qd, float), np.asarray(meas.P1, float), np.asarray(meas.P2, float),
                                meas.reference)

    @property
    def theta_hat(self) -> np.ndarray:
        return self.state.theta.copy()

    @property
    def theta_bounds(self) -> np.ndarray:
        if self._bounds is None:
            raise RuntimeError("the independent ARC's bounds are set at the start pose: call reset() first")
        return self._bounds.copy()


@njit(cache=True)
def independent_theta(state, out):
    """theta_hat = [J (n), d (n)] into out (2 n,)."""
    copy_into(out, state.theta)
