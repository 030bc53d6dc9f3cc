"""Step 1 of the coordinated ARC designs (paper eqs. 11-13) and its exact derivatives.

The virtual control P_Ld(q, qd, theta, t) (eq. 11) is written once, generic in dtype, so that its
partial derivatives with respect to q, qd, theta-hat and t are taken by complex-step differentiation:
for a real-analytic f, f'(x) v = Im f(x + i h v) / h with no subtractive cancellation, so with
h = 1e-30 the derivative is exact to round-off (it is forward-mode automatic differentiation with
the imaginary part as the tangent). The time dependence enters through the reference only, so
dP_Ld/dt is the directional derivative along (qd_d, qdd_d, qddd_d) in the reference arguments.

A law takes one such pass per sample (:func:`configuration_pass`, at q + i h qd): its real parts are the float
rigid-body terms the rest of the law uses (:func:`real_terms`), and P_Ld's rate along any direction of the
velocity follows from it (:func:`virtual_control_from_pass`). W = dP_Ld/dqd is in closed form
(:func:`virtual_control_qd_jacobian`).

Any number n of joints: theta = [m_L, T_n1..n] (1 + n), the compiled functions take n from the shapes of
q and th; :class:`Step1ARC` reads n from the nominal model.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hydroarc_mj.arm.dynamics import christoffel_matrix, configuration_terms, rigid_body_terms_dm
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
    return virtual_control_from_pass(configuration_pass(chain, q, dq), qd, dqd, th, dth, r0, r1, r2, dr0, dr1, dr2, k1,
                                     K2, Ks2)


@njit(cache=True)
def configuration_pass(chain, q, dq):
    """(q + i h dq, then the configuration terms Mc, ML, Gc, GL, x, dxdq, dMc, dML there): the one pass through the
    kinematics a law needs per sample.

    Its real parts are the float terms at q (:func:`real_terms`), its imaginary parts / h their derivatives
    along dq; C(q, qd) and P_Ld follow from it for any velocity and any direction of the velocity
    (:func:`virtual_control_from_pass`), so a law can compute what sets that direction (an acceleration, an
    adaptation rate) from the real parts first. The order of the operations is that of the complex pass
    through :func:`~hydroarc_mj.arm.dynamics.rigid_body_terms_dm` (the same numbers).
    """
    h = CS_STEP
    n = q.shape[0]
    qc = np.empty(n, dtype=np.complex128)
    for i in range(n):
        qc[i] = complex(q[i], h * dq[i])
    Mc, ML, Gc, GL, x, dx, dMc, dML = configuration_terms(chain, qc)
    return qc, Mc, ML, Gc, GL, x, dx, dMc, dML


@njit(cache=True)
def real_terms(cterms, qd):
    """(Mc, ML, Cc, CL, Gc, GL, x, dxdq, dMc, dML) at (q, qd), as :func:`~hydroarc_mj.arm.dynamics.rigid_body_terms_dm`
    computes them, from the real parts of a :func:`configuration_pass` at q.

    A real part is the float computation's own number (the complex products drop terms of relative size
    h^2 = 1e-60): bit for bit where the float term is nonzero, below 1e-60 in absolute value where it is an
    exact zero (tests/controllers/test_law_pass.py).
    """
    _, Mc, ML, Gc, GL, x, dx, dMc, dML = cterms
    dMr, dMLr = dMc.real.copy(), dML.real.copy()
    return (Mc.real.copy(), ML.real.copy(), christoffel_matrix(dMr, qd), christoffel_matrix(dMLr, qd),
            Gc.real.copy(), GL.real.copy(), x.real.copy(), dx.real.copy(), dMr, dMLr)


@njit(cache=True)
def virtual_control_from_pass(cterms, qd, dqd, th, dth, r0, r1, r2, dr0, dr1, dr2, k1, K2, Ks2):
    """(P_Ld, its derivative along (dq, dqd, dth, dr0, dr1, dr2)) at (q, qd, th, reference) from the
    :func:`configuration_pass` at q along dq: C(q + i h dq, qd + i h dqd) from its dM, then eq. (11)."""
    h = CS_STEP
    n = qd.shape[0]
    qdc = np.empty(n, dtype=np.complex128)
    rc = np.empty((3, n), dtype=np.complex128)
    for i in range(n):
        qdc[i] = complex(qd[i], h * dqd[i])
        rc[0, i] = complex(r0[i], h * dr0[i])
        rc[1, i] = complex(r1[i], h * dr1[i])
        rc[2, i] = complex(r2[i], h * dr2[i])
    thc = np.empty(th.shape[0], dtype=np.complex128)
    for i in range(th.shape[0]):
        thc[i] = complex(th[i], h * dth[i])
    qc, Mc, ML, Gc, GL, x, dx, dMc, dML = cterms
    Cc = christoffel_matrix(dMc, qdc)
    CL = christoffel_matrix(dML, qdc)
    P = virtual_control_terms(Mc, ML, Cc, CL, Gc, GL, dx, qc, qdc, thc, rc[0], rc[1], rc[2], k1, K2, Ks2)
    return P.real.copy(), P.imag / h


@njit(cache=True)
def virtual_control_qd_jacobian(Mc, ML, dMc, dML, dx, q, qd, th, r0, r1, r2, k1, K2, Ks2):
    """W = dP_Ld/dqd (n, n) at (q, qd, th, reference), in closed form from the float terms at q.

    In eq. (11) qd enters through C(q, qd) qd_r, qdd_r = qdd_d - k1 (qd - qd_d) and z2 = qd - qd_r (qd_r does not
    depend on qd), and the Christoffel symbols Gamma_ijk are symmetric in j, k, so d(C(q, qd) qd_r)/dqd = C(q, qd_r):

        W_ij = [C(q, qd_r)_ij - k1 M_ij - (K2_i + Ks2_i) delta_ij] / (dx/dq)_ii,  M = Mc + ML m_L, C = Cc + CL m_L.

    Each entry is evaluated as the complex step along qd_j evaluates its imaginary part (every term scaled by
    h and the sum divided by h at the end, the products and sums in that order), so W is bit for bit the
    complex step's (tests/controllers/test_law_pass.py), at a fifth of its cost: the overparametrizing law
    amplifies round-off (tests/verify/test_regression.py), and its published runs stay what they were.
    """
    h = CS_STEP
    z1, z2, qr1, qr2 = step1_errors(q, qd, r0, r1, r2, k1)
    m = th[0]
    n = q.shape[0]
    kh = -(k1 * h)          # the imaginary part of qdd_r along qd_j
    W = np.empty((n, n))
    for j in range(n):
        for i in range(n):
            cq = 0.0        # Im(C(q, qd + i h e_j) qd_r)_i, C's column sums in the order of christoffel_matrix
            for jj in range(n):
                ac = 0.5 * (dMc[j, i, jj] + dMc[jj, i, j] - dMc[i, jj, j])
                al = 0.5 * (dML[j, i, jj] + dML[jj, i, j] - dML[i, jj, j])
                cq += (ac * h + (al * h) * m) * qr1[jj]
            tau = (Mc[i, j] + ML[i, j] * m) * kh + cq
            if i == j:
                tau -= (K2[i] + Ks2[i]) * h
            W[i, j] = (tau / dx[i, i]) / h
    return W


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
