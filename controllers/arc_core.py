"""Step 1 of the coordinated ARC designs (paper eqs. 11-13) and its exact derivatives.

The virtual control P_Ld(q, qd, theta, t) (eq. 11) is written once, generic in dtype, so that its
partial derivatives with respect to q, qd, theta-hat and t are taken by complex-step differentiation:
for a real-analytic f, f'(x) v = Im f(x + i h v) / h with no subtractive cancellation, so with
h = 1e-30 the derivative is exact to round-off (it is forward-mode automatic differentiation with
the imaginary part as the tangent). The time dependence enters through the reference only, so
dP_Ld/dt is the directional derivative along (qd_d, qdd_d, qddd_d) in the reference arguments.

Any number n of joints: theta = [m_L, T_n1..n] (1 + n), the compiled functions take n from the shapes of
q and th; :class:`Step1ARC` reads n from the nominal model.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hydroarc_mj.arm.dynamics import rigid_body_terms_dm
from hydroarc_mj.control.controller import Controller

from .common import JointOptions, gain, name_token

CS_STEP = 1e-30  # complex-step size: far below round-off of any term, so Im/h is exact


@njit(cache=True)
def step1_errors(q, qd, r0, r1, r2, k1):
    """z1 = q - q_d, z2 = qd - qd_r, qd_r = qd_d - k1 z1, qdd_r = qdd_d - k1 (qd - qd_d)."""
    z1 = q - r0
    qr1 = r1 - k1 * z1
    z2 = qd - qr1
    qr2 = r2 - k1 * (qd - r1)
    return z1, z2, qr1, qr2


@njit(cache=True)
def virtual_control(chain, q, qd, th, r0, r1, r2, k1, K2, Ks2):
    """P_Ld = P_Lda + P_Lds (eq. 11): desired cylinder force [N] for joint-space errors (eq. 13).

    P_Lda = (dx/dq)^-1 [M^ qdd_r + C^ qd_r + G^ - theta^_2 - K2 z2], P_Lds = -(dx/dq)^-1 Ks2 z2.
    th = [m_L, T_n1..n]. Any dtype (float for the law, complex for its derivatives).
    """
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = rigid_body_terms_dm(chain, q, qd)
    return virtual_control_terms(Mc, ML, Cc, CL, Gc, GL, dx, q, qd, th, r0, r1, r2, k1, K2, Ks2)


@njit(cache=True, inline='always')
def virtual_control_terms(Mc, ML, Cc, CL, Gc, GL, dx, q, qd, th, r0, r1, r2, k1, K2, Ks2):
    """:func:`virtual_control` from the rigid-body terms at (q, qd); the result takes the widest dtype of
    the arguments (a float term enters complex arithmetic as x + 0i)."""
    z1, z2, qr1, qr2 = step1_errors(q, qd, r0, r1, r2, k1)
    m = th[0]
    n = q.shape[0]
    out = np.empty(n, dtype=qr2.dtype)
    for i in range(n):
        Mq = 0.0 * m
        Cq = 0.0 * m
        for j in range(n):
            Mq += (Mc[i, j] + ML[i, j] * m) * qr2[j]
            Cq += (Cc[i, j] + CL[i, j] * m) * qr1[j]
        tau = Mq + Cq + Gc[i] + GL[i] * m - th[1 + i] - (K2[i] + Ks2[i]) * z2[i]
        out[i] = tau / dx[i, i]
    return out


@njit(cache=True)
def virtual_control_rate(chain, q, qd, th, r0, r1, r2, dq, dqd, dth, dr0, dr1, dr2, k1, K2, Ks2):
    """(P_Ld, directional derivative of P_Ld along (dq, dqd, dth, dr0, dr1, dr2)), by complex step."""
    P, dP, _, _ = virtual_control_rate_mass(chain, q, qd, th, r0, r1, r2, dq, dqd, dth, dr0, dr1, dr2, k1, K2, Ks2)
    return P, dP


@njit(cache=True)
def virtual_control_rate_mass(chain, q, qd, th, r0, r1, r2, dq, dqd, dth, dr0, dr1, dr2, k1, K2, Ks2):
    """:func:`virtual_control_rate` and the complex mass-matrix terms (Mc, ML) at q + i h dq it computed on
    the way (what the kernels call: the overparametrizing law takes its d|M|/dt from them)."""
    h = CS_STEP
    c = 1j * h
    qc = q + c * dq
    qdc = qd + c * dqd
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = rigid_body_terms_dm(chain, qc, qdc)
    P = virtual_control_terms(Mc, ML, Cc, CL, Gc, GL, dx, qc, qdc, th + c * dth, r0 + c * dr0, r1 + c * dr1,
                              r2 + c * dr2, k1, K2, Ks2)
    return P.real, P.imag / h, Mc, ML


@njit(cache=True)
def virtual_control_qd_jacobian(Mc, ML, dMc, dML, Gc, GL, dx, q, qd, th, r0, r1, r2, k1, K2, Ks2):
    """W = dP_Ld/dqd (n, n) at (q, qd, th, reference), by the complex step along each qd_j.

    The same numbers as :func:`virtual_control_rate` along (0, e_j, 0, 0, 0, 0), from the float
    rigid-body terms at (q, qd) (:func:`~hydroarc_mj.arm.dynamics.rigid_body_terms_dm`): along qd only
    C(q, qd) and the errors carry an imaginary part, and a complex pass through the kinematics at
    q + 0i computes, in its real parts, exactly the float terms (its imaginary parts stay zero), so
    only C and the last step are taken in complex arithmetic.
    """
    h = CS_STEP
    c = 1j * h
    n = qd.shape[0]
    W = np.empty((n, n))
    e = np.zeros(n)
    for j in range(n):
        for i in range(n):
            e[i] = 0.0
        e[j] = 1.0
        qdc = qd + c * e
        Cc = christoffel_along(dMc, qdc)
        CL = christoffel_along(dML, qdc)
        P = virtual_control_terms(Mc, ML, Cc, CL, Gc, GL, dx, q, qdc, th, r0, r1, r2, k1, K2, Ks2)
        col = P.imag / h
        for i in range(n):
            W[i, j] = col[i]
    return W


@njit(cache=True, inline='always')
def christoffel_along(dM, qd):
    """:func:`~hydroarc_mj.arm.dynamics.christoffel_matrix` with the dtype of qd (a float dM along a
    complex qd: the same operations as with dM + 0i)."""
    n = qd.shape[0]
    C = np.zeros((n, n), dtype=qd.dtype)
    for i in range(n):
        for j in range(n):
            s = 0.0 * C[0, 0]
            for k in range(n):
                s += 0.5 * (dM[k, i, j] + dM[j, i, k] - dM[i, j, k]) * qd[k]
            C[i, j] = s
    return C


def virtual_control_jacobians(chain, q, qd, th, ref, k1, K2, Ks2):
    """Full partials of P_Ld (tests and analysis): dP/dq (n,n), dP/dqd (n,n), dP/dtheta (n,1+n), dP/dt (n,).

    ``ref`` is (4, n): q_d and its first three derivatives at t.
    """
    q, qd, th = (np.asarray(a, float) for a in (q, qd, th))
    r0, r1, r2, r3 = (np.asarray(r, float) for r in ref)
    n = q.shape[0]
    zn, zt = np.zeros(n), np.zeros(n + 1)
    cols = lambda k, fn: np.column_stack([fn(np.eye(k)[i]) for i in range(k)])
    rate = lambda dq, dqd, dth, dr0, dr1, dr2: virtual_control_rate(
        chain, q, qd, th, r0, r1, r2, dq, dqd, dth, dr0, dr1, dr2, k1, K2, Ks2)[1]
    dPdq = cols(n, lambda e: rate(e, zn, zt, zn, zn, zn))
    dPdqd = cols(n, lambda e: rate(zn, e, zt, zn, zn, zn))
    dPdth = cols(n + 1, lambda e: rate(zn, zn, e, zn, zn, zn))
    dPdt = rate(zn, zn, zt, r1, r2, r3)
    return dPdq, dPdqd, dPdth, dPdt


@njit(cache=True, inline='always')
def step1_regressor_terms(ML, CL, GL, q, qd, r0, r1, r2, k1):
    """phi2 (n, 1 + n) of eq. (13): [-M_L qdd_r - C_L qd_r - G_L, I], and z2, from the payload terms at (q, qd)."""
    z1, z2, qr1, qr2 = step1_errors(q, qd, r0, r1, r2, k1)
    n = q.shape[0]
    phi = np.zeros((n, n + 1))
    for i in range(n):
        Mq = 0.0
        Cq = 0.0
        for j in range(n):
            Mq += ML[i, j] * qr2[j]
            Cq += CL[i, j] * qr1[j]
        phi[i, 0] = -(Mq + Cq + GL[i])
        phi[i, i + 1] = 1.0
    return phi, z2


@njit(cache=True)
def step1_regressor(chain, q, qd, r0, r1, r2, k1):
    """phi2 (n, 1 + n) of eq. (13) and z2 at (q, qd)."""
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = rigid_body_terms_dm(chain, q, qd)
    return step1_regressor_terms(ML, CL, GL, q, qd, r0, r1, r2, k1)


def step1_theta_names(joints) -> tuple[str, ...]:
    """theta = [m_L, T_n per joint] by name: ("m_L", "T_swing", "T_boom", "T_stick") on the paper arm."""
    return ("m_L",) + tuple("T_" + name_token(j) for j in joints)


class Step1ARC(JointOptions, Controller):
    """What the two coordinated ARCs share: the nominal model, step 1's gains and theta^ = [m_L, T_n].

    On n joints K2, K3, Ks2, ks3 have n entries and theta0 1 + n (:class:`~controllers.common.JointOptions`
    for the defaults on n != 3 joints).
    """

    def __init__(self, nominal, dt, k1, K2, K3, Ks2, ks3, theta0, theta_min, theta_max):
        super().__init__(nominal, dt)
        self.init_joints(nominal, analytic=True)
        self.chain = nominal.dynamics.chain
        self.hyd = nominal.hydraulics
        self.k1 = gain("k1", k1, ())
        self.K2, self.K3, self.Ks2, self.ks3 = (self.joint_gain(o, v) for o, v in
                                                (("K2", K2), ("K3", K3), ("Ks2", Ks2), ("ks3", ks3)))
        self.theta0 = np.clip(self.theta_gain("theta0", theta0, step1_theta_names(self.joints),
                                              allow_negative=True), theta_min, theta_max)
