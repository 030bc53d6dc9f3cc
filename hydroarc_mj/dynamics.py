"""Analytic rigid-body model of the arm, built from the compiled MuJoCo model's own numbers.

Paper eqs. (1)-(4):  M(q) qdd + C(q, qd) qd + G(q) = dx/dq P_L + T, with
M = Mc + ML m_L, C = Cc + CL m_L (Christoffel form, so dM/dt - 2C is skew), G = Gc + GL m_L, and
|M| = Ic + Is1 m_L + Is2 m_L^2 + Is3 m_L^3, adj M = Mbar_c + Mbar_1 m_L + Mbar_2 m_L^2.

Everything is computed for a serial chain of hinge joints from the body frames, joint axes,
masses, centres of mass and inertias stored in the ``MjModel`` (nothing retyped) by the usual
geometric Jacobians, and the partial derivatives dM/dq_k in closed form (a point p on a body
moved by joint k changes as w_k x (p - o_k)). The numba functions below are written for any
float or complex dtype, so that the controllers can take exact complex-step derivatives through
them (``hydroarc_mj`` never differentiates numerically elsewhere).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

from .model import ModelIds, retracted_lengths
from .params import ArmParams, default_params


class Chain(NamedTuple):
    """Arrays describing the arm (bodies: turret, boom, stick, payload; joints: swing, boom, stick)."""

    parent: np.ndarray     # (nb,) parent body index in this list, -1 = world
    pos: np.ndarray        # (nb, 3) body origin in the parent frame
    rot: np.ndarray        # (nb, 3, 3) body orientation relative to the parent
    mass: np.ndarray       # (nb,) body masses (the payload's entry is ignored: m_L is an argument)
    com: np.ndarray        # (nb, 3) centre of mass in the body frame
    inertia: np.ndarray    # (nb, 3, 3) inertia about the COM in the body frame
    jbody: np.ndarray      # (nj,) body each joint belongs to
    jaxis: np.ndarray      # (nj, 3) joint axis in its body frame
    jpos: np.ndarray       # (nj, 3) joint anchor in its body frame
    affects: np.ndarray    # (nj, nb) 1.0 where joint j moves body b
    pin_body: np.ndarray   # (ncyl, 2) body of base and rod pins, -1 = world
    pin_pos: np.ndarray    # (ncyl, 2, 3) pin positions in their body frames
    L0: np.ndarray         # (ncyl,) pin distance at x = 0
    gravity: np.ndarray    # (3,) gravity vector
    payload: int           # index of the payload body


def _quat2mat(q):
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


def chain_from_model(m: mujoco.MjModel, params: ArmParams | None = None) -> Chain:
    """Read the arm's kinematic and inertial description from a compiled model."""
    params = default_params() if params is None else params
    ids = ModelIds(m)
    names = ["turret", "boom", "stick", "payload"]
    bids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    index = {b: k for k, b in enumerate(bids)}
    nb, nj = len(bids), len(ids.joints)
    parent = np.array([index.get(m.body_parentid[b], -1) for b in bids])
    for k, b in enumerate(bids):
        if parent[k] == -1 and m.body_parentid[b] != 0:
            raise ValueError(f"body {names[k]} is not in the serial chain")
    pos = np.array([m.body_pos[b] for b in bids])
    rot = np.array([_quat2mat(m.body_quat[b]) for b in bids])
    mass = np.array([m.body_mass[b] for b in bids])
    com = np.array([m.body_ipos[b] for b in bids])
    inertia = np.array([_quat2mat(m.body_iquat[b]) @ np.diag(m.body_inertia[b]) @ _quat2mat(m.body_iquat[b]).T
                        for b in bids])
    jbody = np.array([index[m.jnt_bodyid[j]] for j in ids.joints])
    for j in ids.joints:
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError("the analytic model supports hinge joints only")
    jaxis = np.array([m.jnt_axis[j] for j in ids.joints])
    jpos = np.array([m.jnt_pos[j] for j in ids.joints])
    affects = np.zeros((nj, nb))
    for j in range(nj):
        for b in range(nb):
            a = b
            while a != -1:
                if a == jbody[j]:
                    affects[j, b] = 1.0
                a = parent[a]
    pin_body = np.zeros((len(ids.tendons), 2), dtype=np.int64)
    pin_pos = np.zeros((len(ids.tendons), 2, 3))
    for c, t in enumerate(ids.tendons):
        adr, num = m.tendon_adr[t], m.tendon_num[t]
        if num != 2 or any(m.wrap_type[adr + w] != mujoco.mjtWrap.mjWRAP_SITE for w in range(2)):
            raise ValueError("each cylinder must be a spatial tendon between two sites")
        for w in range(2):
            sid = m.wrap_objid[adr + w]
            body = m.site_bodyid[sid]
            pin_body[c, w] = index.get(body, -1)
            if pin_body[c, w] == -1 and body != 0:
                raise ValueError("cylinder pins must be on the world or on chain bodies")
            pin_pos[c, w] = m.site_pos[sid]
    L0 = retracted_lengths(m, ids, params.stroke_margin)
    return Chain(parent, pos, rot, mass, com, inertia, jbody, jaxis, jpos, affects, pin_body,
                 pin_pos, L0, np.array(m.opt.gravity), index[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")])


# ----------------------------------------------------------------------------- small linear algebra
@njit(cache=True)
def _cross(a, b):
    out = np.empty(3, dtype=a.dtype)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True)
def _rot(axis, angle):
    """Rotation matrix about a unit axis (Rodrigues), any dtype of angle."""
    c = np.cos(angle)
    s = np.sin(angle)
    x, y, z = axis[0], axis[1], axis[2]
    C = 1.0 - c
    R = np.empty((3, 3), dtype=axis.dtype)
    R[0, 0] = c + x * x * C
    R[0, 1] = x * y * C - z * s
    R[0, 2] = x * z * C + y * s
    R[1, 0] = y * x * C + z * s
    R[1, 1] = c + y * y * C
    R[1, 2] = y * z * C - x * s
    R[2, 0] = z * x * C - y * s
    R[2, 1] = z * y * C + x * s
    R[2, 2] = c + z * z * C
    return R


@njit(cache=True)
def det3(A):
    return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
            - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))


@njit(cache=True)
def adj3(A):
    """Adjugate (transpose of the cofactor matrix): A adj(A) = det(A) I."""
    B = np.empty((3, 3), dtype=A.dtype)
    B[0, 0] = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    B[0, 1] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    B[0, 2] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    B[1, 0] = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    B[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    B[1, 2] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    B[2, 0] = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    B[2, 1] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    B[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return B


# ----------------------------------------------------------------------------- kinematics
@njit(cache=True)
def kinematics(chain, q):
    """World rotations R (nb,3,3), origins p (nb,3), joint axes w (nj,3) and anchors o (nj,3)."""
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    dt = q.dtype
    R = np.zeros((nb, 3, 3), dtype=dt)
    p = np.zeros((nb, 3), dtype=dt)
    w = np.zeros((nj, 3), dtype=dt)
    o = np.zeros((nj, 3), dtype=dt)
    for b in range(nb):
        par = chain.parent[b]
        if par < 0:
            Rb = chain.rot[b].astype(dt)
            pb = chain.pos[b].astype(dt)
        else:
            Rb = R[par] @ chain.rot[b].astype(dt)
            pb = p[par] + R[par] @ chain.pos[b].astype(dt)
        for j in range(nj):
            if chain.jbody[j] == b:
                # the joint rotates its body about the axis through the anchor
                a_loc = chain.jaxis[j].astype(dt)
                anchor_w = pb + Rb @ chain.jpos[j].astype(dt)
                Rj = _rot(a_loc, q[j])
                pb = anchor_w + Rb @ (Rj @ (-chain.jpos[j].astype(dt)))
                Rb = Rb @ Rj
                w[j] = Rb @ a_loc
                o[j] = anchor_w
        R[b] = Rb
        p[b] = pb
    return R, p, w, o


@njit(cache=True)
def _point_jacobian(chain, w, o, b, c):
    nj = chain.jbody.shape[0]
    J = np.zeros((3, nj), dtype=c.dtype)
    for j in range(nj):
        if chain.affects[j, b] > 0:
            J[:, j] = _cross(w[j], c - o[j])
    return J


@njit(cache=True)
def _point_jacobian_deriv(chain, w, o, b, c, k):
    """d/dq_k of the translational Jacobian of a point c fixed to body b."""
    nj = chain.jbody.shape[0]
    dJ = np.zeros((3, nj), dtype=c.dtype)
    dc = _cross(w[k], c - o[k]) * chain.affects[k, b]
    for j in range(nj):
        if chain.affects[j, b] > 0:
            s = chain.affects[k, chain.jbody[j]]
            dw = _cross(w[k], w[j]) * s
            do = _cross(w[k], o[j] - o[k]) * s
            dJ[:, j] = _cross(dw, c - o[j]) + _cross(w[j], dc - do)
    return dJ


@njit(cache=True)
def mass_matrix_terms(chain, q):
    """(Mc, ML): M(q) = Mc + ML m_L (eq. 2)."""
    R, p, w, o = kinematics(chain, q)
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    Mc = np.zeros((nj, nj), dtype=q.dtype)
    ML = np.zeros((nj, nj), dtype=q.dtype)
    for b in range(nb):
        c = p[b] + R[b] @ chain.com[b].astype(q.dtype)
        Jv = _point_jacobian(chain, w, o, b, c)
        if b == chain.payload:
            ML += Jv.T @ Jv
            continue
        Jw = np.zeros((3, nj), dtype=q.dtype)
        for j in range(nj):
            Jw[:, j] = w[j] * chain.affects[j, b]
        Iw = R[b] @ chain.inertia[b].astype(q.dtype) @ R[b].T
        Mc += chain.mass[b] * (Jv.T @ Jv) + Jw.T @ Iw @ Jw
    return Mc, ML


@njit(cache=True)
def mass_matrix_derivatives(chain, q):
    """(dMc, dML), each (nj, nj, nj) with dM[k] = dM/dq_k, in closed form."""
    R, p, w, o = kinematics(chain, q)
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    dt = q.dtype
    dMc = np.zeros((nj, nj, nj), dtype=dt)
    dML = np.zeros((nj, nj, nj), dtype=dt)
    for b in range(nb):
        c = p[b] + R[b] @ chain.com[b].astype(dt)
        Jv = _point_jacobian(chain, w, o, b, c)
        Jw = np.zeros((3, nj), dtype=dt)
        for j in range(nj):
            Jw[:, j] = w[j] * chain.affects[j, b]
        Iw = R[b] @ chain.inertia[b].astype(dt) @ R[b].T
        for k in range(nj):
            dJv = _point_jacobian_deriv(chain, w, o, b, c, k)
            if b == chain.payload:
                dML[k] += dJv.T @ Jv + Jv.T @ dJv
                continue
            dJw = np.zeros((3, nj), dtype=dt)
            for j in range(nj):
                if chain.affects[j, b] > 0:
                    dJw[:, j] = _cross(w[k], w[j]) * chain.affects[k, chain.jbody[j]]
            dIw = np.zeros((3, 3), dtype=dt)
            if chain.affects[k, b] > 0:
                for col in range(3):
                    dIw[:, col] = _cross(w[k], Iw[:, col])
                dIw = dIw + dIw.T  # [w]x I - I [w]x, I symmetric
            dMc[k] += (chain.mass[b] * (dJv.T @ Jv + Jv.T @ dJv)
                       + dJw.T @ Iw @ Jw + Jw.T @ dIw @ Jw + Jw.T @ Iw @ dJw)
    return dMc, dML


@njit(cache=True)
def christoffel_matrix(dM, qd):
    """C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k."""
    n = qd.shape[0]
    C = np.zeros((n, n), dtype=dM.dtype)
    for i in range(n):
        for j in range(n):
            s = 0.0 * C[0, 0]
            for k in range(n):
                s += 0.5 * (dM[k, i, j] + dM[j, i, k] - dM[i, j, k]) * qd[k]
            C[i, j] = s
    return C


@njit(cache=True)
def coriolis_terms(chain, q, qd):
    """(Cc, CL): C(q, qd) = Cc + CL m_L in Christoffel form."""
    dMc, dML = mass_matrix_derivatives(chain, q)
    return christoffel_matrix(dMc, qd), christoffel_matrix(dML, qd)


@njit(cache=True)
def gravity_terms(chain, q):
    """(Gc, GL): G(q) = Gc + GL m_L, the gradient of the potential energy."""
    R, p, w, o = kinematics(chain, q)
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    Gc = np.zeros(nj, dtype=q.dtype)
    GL = np.zeros(nj, dtype=q.dtype)
    g = chain.gravity
    for b in range(nb):
        c = p[b] + R[b] @ chain.com[b].astype(q.dtype)
        Jv = _point_jacobian(chain, w, o, b, c)
        for j in range(nj):
            gj = -(Jv[0, j] * g[0] + Jv[1, j] * g[1] + Jv[2, j] * g[2])
            if b == chain.payload:
                GL[j] += gj
            else:
                Gc[j] += chain.mass[b] * gj
    return Gc, GL


@njit(cache=True)
def cylinder_geometry(chain, q):
    """(x, dxdq): cylinder displacements x = L(q) - L0 [m] and the diagonal of dx/dq [m/rad]."""
    R, p, w, o = kinematics(chain, q)
    nc = chain.L0.shape[0]
    nj = chain.jbody.shape[0]
    x = np.zeros(nc, dtype=q.dtype)
    dx = np.zeros((nc, nj), dtype=q.dtype)
    for c in range(nc):
        pts = np.zeros((2, 3), dtype=q.dtype)
        dpts = np.zeros((2, nj, 3), dtype=q.dtype)
        for e in range(2):
            b = chain.pin_body[c, e]
            if b < 0:
                pts[e] = chain.pin_pos[c, e].astype(q.dtype)
            else:
                pts[e] = p[b] + R[b] @ chain.pin_pos[c, e].astype(q.dtype)
                for k in range(nj):
                    if chain.affects[k, b] > 0:
                        dpts[e, k] = _cross(w[k], pts[e] - o[k])
        dvec = pts[1] - pts[0]
        L = np.sqrt(dvec[0] * dvec[0] + dvec[1] * dvec[1] + dvec[2] * dvec[2])
        x[c] = L - chain.L0[c]
        for k in range(nj):
            dd = dpts[1, k] - dpts[0, k]
            dx[c, k] = (dvec[0] * dd[0] + dvec[1] * dd[1] + dvec[2] * dd[2]) / L
    return x, dx


@njit(cache=True)
def det_adj_terms(Mc, ML):
    """Coefficients of |M| and adj M as polynomials in m_L (eq. 4).

    Returns (I, Mbar): I = [Ic, Is1, Is2, Is3] with |M| = sum_i I[i] m_L^i, and Mbar (3,3,3) with
    adj M = sum_i Mbar[i] m_L^i. Exact: det is cubic and adj quadratic in the entries of a 3x3.
    """
    I = np.zeros(4, dtype=Mc.dtype)
    Mbar = np.zeros((3, 3, 3), dtype=Mc.dtype)
    aC = adj3(Mc)
    aL = adj3(ML)
    I[0] = det3(Mc)
    I[1] = np.trace(aC @ ML)
    I[2] = np.trace(Mc @ aL)
    I[3] = det3(ML)
    Mbar[0] = aC
    Mbar[1] = adj3(Mc + ML) - aC - aL
    Mbar[2] = aL
    return I, Mbar


class ArmDynamics:
    """The analytic arm model (Drake habit: the equations are member functions over a parameter set).

    Built from a compiled model (:func:`chain_from_model`); the payload mass is an argument of
    every method, never read from the model, so the controllers can evaluate it at an estimate.
    """

    def __init__(self, m: mujoco.MjModel, params: ArmParams | None = None):
        self.params = default_params() if params is None else params
        self.chain = chain_from_model(m, self.params)

    @staticmethod
    def _q(q):
        return np.ascontiguousarray(q, dtype=np.result_type(np.asarray(q).dtype, np.float64))

    def mass_matrix_terms(self, q):
        return mass_matrix_terms(self.chain, self._q(q))

    def mass_matrix(self, q, m_L=0.0):
        Mc, ML = self.mass_matrix_terms(q)
        return Mc + ML * m_L

    def coriolis_terms(self, q, qd):
        q, qd = self._q(q), self._q(qd)
        dt = np.result_type(q, qd)
        return coriolis_terms(self.chain, q.astype(dt), qd.astype(dt))

    def coriolis(self, q, qd, m_L=0.0):
        Cc, CL = self.coriolis_terms(q, qd)
        return Cc + CL * m_L

    def mass_matrix_derivatives(self, q, m_L=0.0):
        dMc, dML = mass_matrix_derivatives(self.chain, self._q(q))
        return dMc + dML * m_L

    def gravity_terms(self, q):
        return gravity_terms(self.chain, self._q(q))

    def gravity(self, q, m_L=0.0):
        Gc, GL = self.gravity_terms(q)
        return Gc + GL * m_L

    def bias(self, q, qd, m_L=0.0):
        """C(q, qd) qd + G(q): what MuJoCo calls qfrc_bias."""
        qd = self._q(qd)
        return self.coriolis(q, qd, m_L) @ qd + self.gravity(q, m_L)

    def cylinder_x(self, q):
        return cylinder_geometry(self.chain, self._q(q))[0]

    def dxdq(self, q):
        """Diagonal of dx/dq [m/rad] (each x_i depends on q_i alone)."""
        return np.diagonal(cylinder_geometry(self.chain, self._q(q))[1]).copy()

    def dxdq_full(self, q):
        return cylinder_geometry(self.chain, self._q(q))[1]

    def det_adj_terms(self, q):
        return det_adj_terms(*self.mass_matrix_terms(q))

    def tip_position(self, q):
        R, p, w, o = kinematics(self.chain, self._q(q))
        b = self.chain.payload
        return p[b] + R[b] @ self.chain.com[b]
