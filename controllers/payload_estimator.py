"""Least-squares payload estimator on the filtered rigid-body dynamics: estimation apart from tracking.

The ARCs' adaptation laws are driven by the tracking error (eq. 24) or the observer error (eq. 17): they
are there to make the errors small, and an estimate that makes the errors small need not be the payload.
On this arm the payload's weight G_L m_L and the lumped torque T_n trade along a direction that the
tracking error barely sees (the boom's T_n takes what m_L leaves), and the gradient laws drift along it.
Mohanty & Yao (IEEE TCST 19(3), 2011, "Indirect adaptive robust control of hydraulic manipulators with
accurate parameter estimates"; only its abstract was read here) separate the two: the parameter estimates
come from an adaptation law "based on physical plant dynamics rather than the tracking error dynamics",
the controller keeps the ARC structure. This module is such an estimator for theta = [m_L, T_n1..3]:
recursive least squares on the arm's dynamics, filtered so that no acceleration is needed.

Regression. The plant (paper eq. 9) is M qdd + C qd + G = dx/dq P_L + T, and T holds the cylinders' seal
friction besides the constant T_n of the paper's design model. With p = M qd and dM/dt = C + C'
(Christoffel C), M qdd + C qd = dp/dt - C' qd, so

    tau := dx/dq P_L = dp/dt - C' qd + G - T_n + dx/dq (F_c tanh(xd / v_c) + b xd) - T~,   xd = dx/dq qd,

with the friction written as the plant's law (Coulomb level F_c and viscous b per cylinder unknown, the
smoothing speed v_c the nominal one). Filtered by H(s) = lam / (s + lam), H[dp/dt] = lam (p - H[p]): no
acceleration. Every term is affine in m_L (M = Mc + ML m_L, C = Cc + CL m_L, G = Gc + GL m_L), so with
theta = [m_L, T_n (3), F_c (3), b (3)]

    y   = H[tau] - lam (p_c - H[p_c]) - H[s_c]          p_c = Mc qd,  s_c = -Cc' qd + Gc
    phi = [lam (p_L - H[p_L]) + H[s_L],  -I,  diag H[dx/dq tanh(xd/v_c)],  diag H[(dx/dq)^2 qd]]
    y   = phi theta + H[-T~]                               (3 equations per sample)

with p_L = ML qd, s_L = -CL' qd + GL. The friction columns matter: without them the friction that the
constant T_n cannot follow (its sign flips with the motion) biases m_L during the first moves (measured,
case 1: 4.4 kg at 1.0 s, 4.8 kg at 1.3 s; with them -0.01 kg from the first move on).

At rest phi = [G_L(q), -I, 0, 0]: one pose cannot tell m_L from T_n (G_L m_L - T_n is all it sees), and the
prior decides the split. Motion does: the information on m_L left after the other parameters are
eliminated (the Schur complement of the accumulated phi' phi) measures the excitation; :func:`excitation`
reports its root mean square per sample, in N m per kg.

Discretisation, consistent with the identity above at the 1 kHz samples: p is filtered by forward Euler,
H[p]_k+1 = H[p]_k + lam dt (p_k - H[p]_k); then lam (p_k - H[p]_k) is exactly the same Euler filter applied
to the sample differences (p_j+1 - p_j)/dt, the mean of dp/dt over each sample. The other terms are
filtered with their trapezoidal sample means (x_j + x_j+1)/2, so the regression holds to the second order
in dt. All filters start at their first input (the arm starts at rest: H[x] = x), so a constant T_n passes
them unchanged.

Estimation. Recursive least squares with unit weights (torques in N m): theta_u += K (y - phi theta_u),
K = P phi' (I + phi P phi')^-1, P -= K phi P, started at P0 (the prior). Optional exponential forgetting at
a rate ``forget`` [1/s], applied only while trace P is below trace P0 (bounded covariance: no wind-up
while the arm rests). Projection: the estimate given out, theta, is theta_u clamped to its bounds; the
recursion runs on the unconstrained theta_u. Clamping inside the recursion instead leaves theta_u and P
inconsistent: measured in the noise case (no payload), where the start at rest puts the unconstrained
m_L at -16 kg, the clamped recursion wandered to the 60 kg bound at 0.5 s and ended at 5.2 kg; the
unconstrained one ends at -0.07 kg (given out as 0).

On a machine of n joints theta has 1 + 3 n entries ([m_L, T_n (n), F_c (n), b (n)]), the regression n
equations per sample; n is read from the bounds (:func:`estimator_gains`) and, in the compiled functions,
from the arrays' shapes. The prior's standard deviations are the same per joint (DEFAULT_PRIOR's).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.linalg import solve
from hydroarc_mj.arm.params import JOINT_NAMES

from .common import choice, gain, name_token

N_THETA = 10   # on the paper arm (1 + 3 n on n joints)
THETA_NAMES = ("m_L", "T_swing", "T_boom", "T_stick", "Fc_swing", "Fc_boom", "Fc_stick", "b_swing", "b_boom",
               "b_stick")
# Bounds of the friction levels (the payload and T_n bounds are the controllers'): F_c in [0, 1000] N,
# b in [0, 1e4] N s/m, 20x and 33x the plant's (docs/reference-arm.md section 3).
FRICTION_MIN = np.zeros(6)
FRICTION_MAX = np.array([1000.0] * 3 + [1e4] * 3)
FC_MAX, B_MAX = 1000.0, 1e4
M_L_REF, T_REF = 60.0, 200.0   # [kg], [N m] the paper arm's payload and T_n bounds (the defaults below are its)
# Defaults. lam = 10 1/s: the filter averages the noise of qd and P over about 0.1 s, and at 1 kHz its
# discretisation stays consistent (lam dt = 0.01). Prior: 30 kg, 100 N m, 200 N, 2000 N s/m standard
# deviations against unit-weight torque residuals: negligible after the first samples of motion (the
# payload regressor is of the order of 10 N m per kg, its information about 1e2 per sample against 1/900).
DEFAULT_LAMBDA = 10.0
DEFAULT_PRIOR = (30.0, 100.0, 100.0, 100.0, 200.0, 200.0, 200.0, 2000.0, 2000.0, 2000.0)
PRIOR_SD = (30.0, 100.0, 200.0, 2000.0)   # m_L [kg], and per joint T_n [N m], F_c [N], b [N s/m]
ROWS = 7   # filtered inputs: p_c, p_L, tau, s_c, s_L, dx/dq tanh(xd/v_c), (dx/dq)^2 qd
PAYLOAD_ESTIMATORS = ("gradient", "ls")
# How a law's m_L follows the estimate (follow_rate). The estimate is trusted once its standard deviation
# per N m of torque residual, sqrt(P_mm), is below DEFAULT_LS_GATE kg/(N m): with the model's torque errors
# of a few N m, below about 0.5 kg; at rest it stays near its prior (about 10 kg/(N m) with no load)
# because one pose cannot tell m_L from T_n. It is then followed at most DEFAULT_LS_RATE kg/s (a bound on
# the rate that enters dP_Ld/dt through dP_Ld/dtheta). Chosen on the paper's cases and held-out-like
# ones (payloads 15, 45 kg, another motion, a constant torque, 2x noise; max|e| after 0.5 s, observer-based
# ARC): rate 100 kg/s left the case-2 boom at 4.9 mrad (the law's m_L still climbing when the motion
# starts), 1000 at 0.81 and the stick at 0.81, 3000 at 0.81 and 0.39 mrad (the gradient law: 0.81, 0.42);
# a gate of 0.2 opened at rest in the constant-torque case and took the torque for a payload (boom 0.98
# against 0.64 mrad), 0.05 left case 2's stick at 0.68 mrad.
DEFAULT_LS_RATE = 3000.0
DEFAULT_LS_GATE = 0.1


def theta_names(joints=JOINT_NAMES) -> tuple[str, ...]:
    """[m_L, T_n, F_c, b per joint] by name (THETA_NAMES on the paper arm)."""
    tokens = [name_token(j) for j in joints]
    return ("m_L",) + tuple(f"{p}_{j}" for p in ("T", "Fc", "b") for j in tokens)


def friction_bounds(n: int, bounds=None) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of [F_c (n), b (n)]: [0, coulomb_max] and [0, viscous_max] of the machine's bounds
    (:class:`~hydroarc_mj.control.controller.ControlBounds`; FRICTION_MIN, FRICTION_MAX on the paper arm)."""
    fc, bv = (FC_MAX, B_MAX) if bounds is None else (bounds.coulomb_max, bounds.viscous_max)
    return np.zeros(2 * n), np.array([fc] * n + [bv] * n)


def _arm_bounds(bounds) -> bool:
    return bounds is None or (bounds.payload_max, bounds.disturbance_max, bounds.coulomb_max,
                              bounds.viscous_max) == (M_L_REF, T_REF, FC_MAX, B_MAX)


def default_prior(n: int, bounds=None) -> tuple:
    """The prior's standard deviations on n joints (DEFAULT_PRIOR on the paper arm): on another machine the
    paper arm's scaled with its bounds (m_L by payload_max / 60 kg, T_n by disturbance_max / 200 N m, F_c
    and b by coulomb_max / 1000 N and viscous_max / 1e4 N s/m)."""
    sd = PRIOR_SD
    if not _arm_bounds(bounds):
        sd = (sd[0] * bounds.payload_max / M_L_REF, sd[1] * bounds.disturbance_max / T_REF,
              sd[2] * bounds.coulomb_max / FC_MAX, sd[3] * bounds.viscous_max / B_MAX)
    if n == 3 and sd is PRIOR_SD:
        return DEFAULT_PRIOR
    return (sd[0],) + (sd[1],) * n + (sd[2],) * n + (sd[3],) * n


class EstimatorGains(NamedTuple):
    """The estimator's constants (k = 1 + 3 n entries of theta on n joints)."""

    lam: float          # filter bandwidth [1/s]
    P0: np.ndarray      # (k, k) initial covariance
    forget: float       # forgetting rate [1/s] (0: none)
    lo: np.ndarray      # (k,) bounds of theta
    hi: np.ndarray
    v_c: float          # Coulomb smoothing speed [m/s] (the nominal model's)
    dt: float           # sample period [s]


class EstimatorState(NamedTuple):
    """What the estimator integrates, advanced in place each sample (k = 1 + 3 n, n joints)."""

    theta: np.ndarray   # (k,) theta_u clamped to the bounds: what is given out
    theta_u: np.ndarray  # (k,) the unconstrained least-squares estimate
    P: np.ndarray       # (k, k) covariance
    filt: np.ndarray    # (7, n) the filtered inputs (ROWS)
    prev: np.ndarray    # (7, n) the previous sample's inputs
    info: np.ndarray    # (k, k) sum of phi' phi over the samples (no prior, no forgetting)
    count: np.ndarray   # (1,) samples seen


def estimator_gains(dt, lo, hi, v_c, lam=DEFAULT_LAMBDA, prior=DEFAULT_PRIOR, forget=0.0,
                    bounds=None) -> EstimatorGains:
    """Gains for the bounds lo, hi of [m_L, T_n1..n] (n = len(lo) - 1; the friction bounds are
    :func:`friction_bounds` of the machine's ``bounds``, FRICTION_MIN, FRICTION_MAX on the paper arm). The
    default prior on another machine is :func:`default_prior`; a prior given must have 1 + 3 n entries."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = lo.shape[0] - 1
    if prior is DEFAULT_PRIOR:
        prior = default_prior(n, bounds)
    prior = gain("ls_prior", prior, (1 + 3 * n,))
    f_lo, f_hi = friction_bounds(n, bounds)
    lo_k = np.concatenate([lo, f_lo])
    hi_k = np.concatenate([hi, f_hi])
    return EstimatorGains(float(lam), np.diag(prior ** 2), float(forget), lo_k, hi_k, float(v_c), float(dt))


def ls_options(dt, lo, hi, v_c, payload_estimator, ls_lambda, ls_forgetting, ls_rate, ls_gate, bounds=None):
    """The controllers' least-squares options checked: (use_ls, EstimatorGains, rate, gate), or a ValueError
    naming the option. On a machine other than the paper arm (its ``bounds``) the default rate scales with
    payload_max / 60 kg and the default gate [kg/(N m)] with (payload_max / disturbance_max) / (60 / 200)."""
    choice("payload_estimator", payload_estimator, PAYLOAD_ESTIMATORS)
    if not _arm_bounds(bounds):
        if ls_rate is DEFAULT_LS_RATE:
            ls_rate = DEFAULT_LS_RATE * bounds.payload_max / M_L_REF
        if ls_gate is DEFAULT_LS_GATE:
            ls_gate = DEFAULT_LS_GATE * (bounds.payload_max / bounds.disturbance_max) / (M_L_REF / T_REF)
    lam, forget, rate, gate = (gain(n, v, ()) for n, v in (("ls_lambda", ls_lambda), ("ls_forgetting", ls_forgetting),
                                                           ("ls_rate", ls_rate), ("ls_gate", ls_gate)))
    if not 0.0 < lam * dt < 1.0:
        raise ValueError(f"controller option ls_lambda must be in (0, 1/dt) = (0, {1 / dt:g}) 1/s; got {lam}")
    return (payload_estimator == "ls", estimator_gains(dt, lo, hi, v_c, lam=lam, forget=forget, bounds=bounds),
            rate, gate)


def estimator_state(theta0, gains: EstimatorGains) -> EstimatorState:
    """Start at [m_L, T_n1..n] = theta0 and no friction."""
    theta0 = np.asarray(theta0, float)
    n = theta0.shape[0] - 1
    k = 1 + 3 * n
    if gains.lo.shape != (k,):
        raise ValueError(f"estimator_state: theta0 has {n + 1} entries ([m_L, T_n] of {n} joints) but the "
                         f"estimator's bounds are for {(gains.lo.shape[0] - 1) // 3} joints")
    theta = np.clip(np.concatenate([theta0, np.zeros(2 * n)]), gains.lo, gains.hi)
    return EstimatorState(theta, theta.copy(), gains.P0.copy(), np.zeros((ROWS, n)), np.zeros((ROWS, n)),
                          np.zeros((k, k)), np.zeros(1))


@njit(cache=True)
def regression_inputs(Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L, v_c):
    """(7, n): p_c = Mc qd, p_L = ML qd, tau = dx/dq P_L, s_c = -Cc' qd + Gc, s_L = -CL' qd + GL,
    dx/dq tanh(xd/v_c), (dx/dq)^2 qd."""
    n = qd.shape[0]
    out = np.empty((ROWS, n))
    for i in range(n):
        pc = 0.0
        pl = 0.0
        sc = 0.0
        sl = 0.0
        for j in range(n):
            pc += Mc[i, j] * qd[j]
            pl += ML[i, j] * qd[j]
            sc += Cc[j, i] * qd[j]
            sl += CL[j, i] * qd[j]
        J = dx[i, i]
        out[0, i] = pc
        out[1, i] = pl
        out[2, i] = J * P_L[i]
        out[3, i] = Gc[i] - sc
        out[4, i] = GL[i] - sl
        out[5, i] = J * np.tanh(J * qd[i] / v_c)
        out[6, i] = J * J * qd[i]
    return out


@njit(cache=True)
def filtered_regression(g, state, x):
    """Advance the filters with this sample's inputs x (7, n); returns (y (n,), phi (n, 1 + 3 n))."""
    filt, prev = state.filt, state.prev
    n = x.shape[1]
    if state.count[0] == 0.0:
        filt[:, :] = x
    else:
        a = g.lam * g.dt
        for i in range(n):
            for r in range(2):      # p_c, p_L: forward Euler (consistent with lam (p - H[p]))
                filt[r, i] += a * (prev[r, i] - filt[r, i])
            for r in range(2, ROWS):   # the others: trapezoidal sample means
                filt[r, i] += a * (0.5 * (prev[r, i] + x[r, i]) - filt[r, i])
    prev[:, :] = x
    y = np.empty(n)
    phi = np.zeros((n, 1 + 3 * n))
    for i in range(n):
        y[i] = filt[2, i] - g.lam * (x[0, i] - filt[0, i]) - filt[3, i]
        phi[i, 0] = g.lam * (x[1, i] - filt[1, i]) + filt[4, i]
        phi[i, 1 + i] = -1.0
        phi[i, 1 + n + i] = filt[5, i]
        phi[i, 1 + 2 * n + i] = filt[6, i]
    return y, phi


@njit(cache=True)
def estimator_update(g, state, Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L):
    """One sample: filters, RLS update of theta_u, theta = theta_u clamped; the rigid-body terms are those at
    the measured (q, qd)."""
    x = regression_inputs(Mc, ML, Cc, CL, Gc, GL, dx, qd, P_L, g.v_c)
    y, phi = filtered_regression(g, state, x)
    theta, theta_u, P = state.theta, state.theta_u, state.P
    n = theta.shape[0]      # 1 + 3 nj parameters
    nj = phi.shape[0]       # nj equations per sample
    if g.forget > 0.0:
        tr, tr0 = 0.0, 0.0
        for i in range(n):
            tr += P[i, i]
            tr0 += g.P0[i, i]
        if tr < tr0:
            P *= 1.0 + g.forget * g.dt
    # the products in loops: 10 x 3 on the paper arm, where a BLAS call costs more than the arithmetic.
    # The sums over the nj equations start from their first term (the order of the paper arm's written-out
    # sums a0 + a1 + a2)
    PPhiT = np.zeros((n, nj))            # P phi'
    for i in range(n):
        for r in range(nj):
            acc = 0.0
            for j in range(n):
                acc += P[i, j] * phi[r, j]
            PPhiT[i, r] = acc
    S = np.empty((nj, nj))               # I + phi P phi'
    resid = np.empty(nj)                 # y - phi theta_u
    for r in range(nj):
        acc = 0.0
        for j in range(n):
            acc += phi[r, j] * theta_u[j]
        resid[r] = y[r] - acc
        for c in range(nj):
            acc = 0.0
            for j in range(n):
                acc += phi[r, j] * PPhiT[j, c]
            S[r, c] = acc + (1.0 if r == c else 0.0)
    Sinv = np.empty((nj, nj))
    e = np.zeros(nj)
    for j in range(nj):
        e[:] = 0.0
        e[j] = 1.0
        Sinv[:, j] = solve(S, e)
    K = np.empty((n, nj))                # P phi' S^-1
    for i in range(n):
        for c in range(nj):
            acc = PPhiT[i, 0] * Sinv[0, c]
            for r in range(1, nj):
                acc += PPhiT[i, r] * Sinv[r, c]
            K[i, c] = acc
    for i in range(n):
        acc = K[i, 0] * resid[0]
        for r in range(1, nj):
            acc += K[i, r] * resid[r]
        theta_u[i] += acc
    for i in range(n):                   # P -= K (P phi')', kept symmetric
        for j in range(i, n):
            acc = K[i, 0] * PPhiT[j, 0]
            for r in range(1, nj):
                acc += K[i, r] * PPhiT[j, r]
            v = P[i, j] - acc
            P[i, j] = v
            P[j, i] = v
        theta[i] = min(max(theta_u[i], g.lo[i]), g.hi[i])
    info = state.info
    for i in range(n):
        for j in range(n):
            acc = phi[0, i] * phi[0, j]
            for r in range(1, nj):
                acc += phi[r, i] * phi[r, j]
            info[i, j] += acc
    state.count[0] += 1.0


@njit(cache=True)
def follow_rate(state, m, gate, rate_max, dt):
    """(follow, rate): whether a law's payload estimate m should follow this estimator (its standard deviation
    per N m of torque residual, sqrt(P_mm), below ``gate`` kg/(N m)), and the rate [kg/s] that moves m to
    the estimate in one sample, limited to +-rate_max."""
    if not state.P[0, 0] < gate * gate:
        return False, 0.0
    rate = (state.theta[0] - m) / dt
    return True, min(max(rate, -rate_max), rate_max)


def excitation(info, count) -> float:
    """RMS per sample of the payload regressor's part that the other parameters cannot absorb [N m/kg].

    The information on m_L left after eliminating T_n and the friction levels: the Schur complement
    I_mm - I_mo I_oo^-1 I_om of the accumulated sum of phi' phi, divided by the samples, square-rooted
    (a least-squares pseudo-inverse where the others are not all excited themselves). A torque error of
    d N m (unmodelled torque, noise) moves the least-squares m_L by about d / excitation kg; 0 means m_L
    cannot be told from the others (the arm held at one pose).
    """
    info = np.asarray(info, float)
    n = float(np.asarray(count).ravel()[0])
    if n <= 0:
        return 0.0
    schur = info[0, 0] - info[0, 1:] @ np.linalg.pinv(info[1:, 1:]) @ info[1:, 0]
    return float(np.sqrt(max(schur, 0.0) / n))
