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

:func:`rigid_body_terms` gives M, C, G and dx/dq from one kinematics pass; :func:`configuration_terms` the part of
them that depends on q alone, which the model-based laws take once per sample in complex arithmetic
(controllers/arc_core.py). Both are written in scalar loops, since the laws' cost per sample is theirs
(tests/arm/test_model_speedpath.py checks them against the plain matrix formulation, ``hydroarc bench --laws``
times the laws). numba's cache does not see edits to this file from the modules that call into it: after changing
it, clear their caches (``__pycache__/*.nbi``) or they keep the old compiled code.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

from hydroarc_mj.arm.hydraulics import CylinderParam
from hydroarc_mj.arm.linalg import det_adj_poly, solve
from hydroarc_mj.arm.loops import dyad_angles, find_loops, home_qpos, loop_from_model, loop_projection, reduce_terms
from hydroarc_mj.arm.model import ModelIds, packed_params
from hydroarc_mj.arm.params import ArmParams, default_params


class Chain(NamedTuple):
    """Arrays describing a machine's serial chain: its moving bodies (each a link of the chain, or
    welded to one; the payload among them), its joints and its actuators (cylinders between two pins,
    motors on a joint through a gear), in the model's order."""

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
    pin_body: np.ndarray   # (ncyl, 2) body of base and rod pins, -1 = world (a motor's: unused)
    pin_pos: np.ndarray    # (ncyl, 2, 3) pin positions in their body frames
    L0: np.ndarray         # (ncyl,) pin distance at x = 0 (a motor's: 0)
    gravity: np.ndarray    # (3,) gravity vector
    payload: int           # index of the payload body
    motor_joint: np.ndarray  # (ncyl,) the joint a motor drives, -1 for a cylinder
    gear: np.ndarray         # (ncyl,) a motor's gear (its x is gear * q), 0 for a cylinder
    # A closed chain (hydroarc_mj.arm.loops): the joints above are the tree's, the machine's first (indep), then
    # each loop's dyad; a serial chain has no loop and indep = 0..n-1.
    indep: np.ndarray        # (n,) the tree joint of each machine joint
    dyad: np.ndarray         # (nl, 2) tree joints of each loop's rocker and link
    loop_body: np.ndarray    # (nl, 2) bodies of each connect's points: on the link, on the driven body
    loop_pos: np.ndarray     # (nl, 2, 3) those points in their bodies' frames
    dyad_home: np.ndarray    # (nl, 2) the dyad's angles at home (where its loop solution turns from)
    dyad_sign: np.ndarray    # (nl,) the branch: the side of the line pivot-pin the link's hinge is on
    loop_len: np.ndarray     # (nl, 2) in-plane lengths: rocker pivot to link hinge, link hinge to its point


def _quat2mat(q):
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


def chain_bodies(m: mujoco.MjModel) -> list[int]:
    """The bodies the machine's joints (and its loops' dyads) move, in the model's order (a tree: each body's
    parent is the world or an earlier one)."""
    return [b for b in range(1, m.nbody) if _moved(m, b)]


def _moved(m: mujoco.MjModel, b: int) -> bool:
    while b != 0:
        if m.body_jntnum[b] > 0:
            return True
        b = int(m.body_parentid[b])
    return False


def tree_joints(m: mujoco.MjModel, ids: ModelIds | None = None, loops: list | None = None) -> list[int]:
    """The model ids of the chain's joints, in its order: the machine's, then each loop's rocker and link."""
    ids = ModelIds(m) if ids is None else ids
    loops = find_loops(m, ids.joints, home_qpos(m)) if loops is None else loops
    return [int(j) for j in ids.joints] + [int(j) for rocker, link, _, _ in loops for j in (rocker, link)]


def chain_from_model(m: mujoco.MjModel) -> Chain:
    """Read a machine's kinematic and inertial description from a model compiled by ``build_model``: its
    bodies, joints and actuators found by :class:`ModelIds` (no name but the payload's is assumed)."""
    ids = ModelIds(m)
    home = home_qpos(m)
    found = find_loops(m, ids.joints, home)
    tree = tree_joints(m, ids, found)
    bids = chain_bodies(m)
    if ids.payload not in bids:
        raise ValueError("the payload body must be moved by the machine's joints")
    index = {b: k for k, b in enumerate(bids)}
    tree_joint = {int(j): k for k, j in enumerate(tree)}
    loops = [loop_from_model(m, lp, index, tree_joint, home) for lp in found]
    nb, nj = len(bids), len(tree)
    parent = np.array([index.get(m.body_parentid[b], -1) for b in bids])
    pos = np.array([m.body_pos[b] for b in bids])
    rot = np.array([_quat2mat(m.body_quat[b]) for b in bids])
    mass = np.array([m.body_mass[b] for b in bids])
    com = np.array([m.body_ipos[b] for b in bids])
    inertia = np.array([_quat2mat(m.body_iquat[b]) @ np.diag(m.body_inertia[b]) @ _quat2mat(m.body_iquat[b]).T
                        for b in bids])
    jbody = np.array([index[m.jnt_bodyid[j]] for j in tree])
    jaxis = np.array([m.jnt_axis[j] for j in tree])
    jpos = np.array([m.jnt_pos[j] for j in tree])
    affects = np.zeros((nj, nb))
    for j in range(nj):
        for b in range(nb):
            a = b
            while a != -1:
                if a == jbody[j]:
                    affects[j, b] = 1.0
                a = parent[a]
    nc = ids.n
    pin_body = np.full((nc, 2), -1, dtype=np.int64)
    pin_pos = np.zeros((nc, 2, 3))
    fixed = None   # world positions of the sites, for pins on bodies that do not move
    for c, t in enumerate(ids.tendons):
        if ids.motor[c]:
            continue
        adr = m.tendon_adr[t]
        for w in range(2):
            sid = m.wrap_objid[adr + w]
            body = m.site_bodyid[sid]
            pin_body[c, w] = index.get(body, -1)
            if pin_body[c, w] >= 0 or body == 0:
                pin_pos[c, w] = m.site_pos[sid]
            else:
                if fixed is None:
                    d = mujoco.MjData(m)
                    mujoco.mj_kinematics(m, d)
                    fixed = d.site_xpos.copy()
                pin_pos[c, w] = fixed[sid]
    L0 = packed_params(m, ids)[:, CylinderParam.L0].copy()
    motor_joint = np.where(ids.motor, np.arange(nc), -1).astype(np.int64)
    gear = np.where(ids.motor, ids.gear, 0.0)
    return Chain(parent, pos, rot, mass, com, inertia, jbody, jaxis, jpos, affects, pin_body,
                 pin_pos, L0, np.array(m.opt.gravity), index[ids.payload], motor_joint, gear,
                 **loop_fields(len(ids.joints), loops))


def loop_fields(n: int, loops=()) -> dict:
    """The Chain fields of a machine's loops (hydroarc_mj.arm.loops.Loop; none: a serial chain of its n joints)."""
    nl = len(loops)
    return dict(indep=np.arange(n, dtype=np.int64),
                dyad=np.array([lp.joints for lp in loops], dtype=np.int64).reshape(nl, 2),
                loop_body=np.array([lp.bodies for lp in loops], dtype=np.int64).reshape(nl, 2),
                loop_pos=np.array([lp.points for lp in loops], dtype=float).reshape(nl, 2, 3),
                dyad_home=np.array([lp.home for lp in loops], dtype=float).reshape(nl, 2),
                dyad_sign=np.array([lp.sign for lp in loops], dtype=float).reshape(nl),
                loop_len=np.array([lp.lengths for lp in loops], dtype=float).reshape(nl, 2))


# ----------------------------------------------------------------------------- small linear algebra
# One implementation for any number of joints: hydroarc_mj.arm.linalg. solve3 and det_adj_terms (the
# coefficients of |M| and adj M as polynomials in m_L, eq. 4) are its names of the paper arm's days.
solve3 = solve
det_adj_terms = det_adj_poly


# ----------------------------------------------------------------------------- kinematics
# The private helpers are inlined (inline='always'): every numba call boundary increfs and decrefs
# each of the chain's 15 arrays, which cost more than a helper's arithmetic.
@njit(cache=True, inline='always')
def _forward_kinematics(chain, q, R, p, w, o):
    """Fill world rotations R (nb,3,3), origins p (nb,3), joint axes w (nj,3) and anchors o (nj,3).

    Indexes whole arrays throughout: in numba an array view (R[b]) costs more than the 3x3 product.
    """
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    for b in range(nb):
        par = chain.parent[b]
        for i in range(3):
            if par < 0:
                p[b, i] = chain.pos[b, i]
                for k in range(3):
                    R[b, i, k] = chain.rot[b, i, k]
            else:
                p[b, i] = p[par, i] + (R[par, i, 0] * chain.pos[b, 0] + R[par, i, 1] * chain.pos[b, 1]
                                       + R[par, i, 2] * chain.pos[b, 2])
                for k in range(3):
                    R[b, i, k] = (R[par, i, 0] * chain.rot[b, 0, k] + R[par, i, 1] * chain.rot[b, 1, k]
                                  + R[par, i, 2] * chain.rot[b, 2, k])
        for j in range(nj):
            if chain.jbody[j] == b:
                _apply_hinge(chain, q[j], b, j, R, p, w, o)


@njit(cache=True, inline='always')
def _apply_hinge(chain, angle, b, j, R, p, w, o):
    """Rotate body b's frame (R[b], p[b]) by hinge j about its axis through its anchor; set w[j], o[j].

    The hinge rotation Rj is Rodrigues' formula about the axis in the body frame.
    """
    c = np.cos(angle)
    s = np.sin(angle)
    x, y, z = chain.jaxis[j, 0], chain.jaxis[j, 1], chain.jaxis[j, 2]
    a0, a1, a2 = chain.jpos[j, 0], chain.jpos[j, 1], chain.jpos[j, 2]
    C = 1.0 - c
    r00, r01, r02 = c + x * x * C, x * y * C - z * s, x * z * C + y * s
    r10, r11, r12 = y * x * C + z * s, c + y * y * C, y * z * C - x * s
    r20, r21, r22 = z * x * C - y * s, z * y * C + x * s, c + z * z * C
    for i in range(3):
        o[j, i] = p[b, i] + (R[b, i, 0] * a0 + R[b, i, 1] * a1 + R[b, i, 2] * a2)
    # the anchor stays put: p_b = o_j + R_b Rj (-anchor)
    v0 = r00 * -a0 + r01 * -a1 + r02 * -a2
    v1 = r10 * -a0 + r11 * -a1 + r12 * -a2
    v2 = r20 * -a0 + r21 * -a1 + r22 * -a2
    for i in range(3):
        p[b, i] = o[j, i] + (R[b, i, 0] * v0 + R[b, i, 1] * v1 + R[b, i, 2] * v2)
    for i in range(3):
        b0, b1, b2 = R[b, i, 0], R[b, i, 1], R[b, i, 2]
        R[b, i, 0] = b0 * r00 + b1 * r10 + b2 * r20
        R[b, i, 1] = b0 * r01 + b1 * r11 + b2 * r21
        R[b, i, 2] = b0 * r02 + b1 * r12 + b2 * r22
        w[j, i] = R[b, i, 0] * x + R[b, i, 1] * y + R[b, i, 2] * z


@njit(cache=True)
def kinematics(chain, q):
    """World rotations R (nb,3,3), origins p (nb,3), joint axes w (nj,3) and anchors o (nj,3) of the tree at the
    machine's joint angles q (a closed chain's dyads at the angles that close its loops)."""
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    dt = q.dtype
    R = np.zeros((nb, 3, 3), dtype=dt)
    p = np.zeros((nb, 3), dtype=dt)
    w = np.zeros((nj, 3), dtype=dt)
    o = np.zeros((nj, 3), dtype=dt)
    if chain.dyad.shape[0] > 0:
        q = tree_angles(chain, q)
    _forward_kinematics(chain, q, R, p, w, o)
    return R, p, w, o


@njit(cache=True)
def tree_angles(chain, q):
    """Every tree joint's angle at the machine's joint angles q: q itself, then each loop's dyad at the angles
    that close it (hydroarc_mj.arm.loops.dyad_angles, on the branch of the home pose)."""
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    dt = q.dtype
    qt = np.empty(nj, dtype=dt)
    for i in range(chain.indep.shape[0]):
        qt[chain.indep[i]] = q[i]
    for lp in range(chain.dyad.shape[0]):
        qt[chain.dyad[lp, 0]] = chain.dyad_home[lp, 0]
        qt[chain.dyad[lp, 1]] = chain.dyad_home[lp, 1]
    R = np.empty((nb, 3, 3), dtype=dt)
    p = np.empty((nb, 3), dtype=dt)
    w = np.zeros((nj, 3), dtype=dt)
    o = np.zeros((nj, 3), dtype=dt)
    _forward_kinematics(chain, qt, R, p, w, o)
    dyad_angles(chain, R, p, w, o, qt)
    return qt


@njit(cache=True)
def tree_projection(chain, q):
    """S = dq_tree/dq (nt, n) at the machine's joint angles q: the tree's joint velocities are S qd."""
    R, p, w, o = kinematics(chain, q)
    return loop_projection(chain, R, p, w, o)[0]


@njit(cache=True)
def closed_chain_terms(chain, q):
    """:func:`configuration_terms` of a closed chain: the tree's terms at :func:`tree_angles`, in the machine's
    joint coordinates (hydroarc_mj.arm.loops.reduce_terms)."""
    qt = tree_angles(chain, q)
    R, p, w, o, Mc, ML, Gc, GL, dMc, dML = _model_terms(chain, qt, True)
    x, dx = _cylinder_terms(chain, qt, R, p, w, o)
    S, dS = loop_projection(chain, R, p, w, o)
    Mc, ML, Gc, GL, dx, dMc, dML = reduce_terms(S, dS, Mc, ML, Gc, GL, dx, dMc, dML)
    return Mc, ML, Gc, GL, x, dx, dMc, dML


# ----------------------------------------------------------------------------- rigid-body terms
@njit(cache=True, inline='always')
def _world_inertia(R, inertia, b, Iw):
    """Iw = R_b I_b R_b' (inertia about the COM in world axes)."""
    for i in range(3):
        ri0 = R[b, i, 0] * inertia[b, 0, 0] + R[b, i, 1] * inertia[b, 1, 0] + R[b, i, 2] * inertia[b, 2, 0]
        ri1 = R[b, i, 0] * inertia[b, 0, 1] + R[b, i, 1] * inertia[b, 1, 1] + R[b, i, 2] * inertia[b, 2, 1]
        ri2 = R[b, i, 0] * inertia[b, 0, 2] + R[b, i, 1] * inertia[b, 1, 2] + R[b, i, 2] * inertia[b, 2, 2]
        for k in range(3):
            Iw[i, k] = ri0 * R[b, k, 0] + ri1 * R[b, k, 1] + ri2 * R[b, k, 2]


@njit(cache=True, inline='always')
def _body_terms(chain, R, p, w, o, Mc, ML, Gc, GL, dMc, dML, derivatives):
    """Accumulate M = Mc + ML m_L (eq. 2), G = Gc + GL m_L and, if ``derivatives``, dM/dq_k.

    Body b with COM c contributes m_b Jv' Jv + Jw' Iw Jw to M (Jv[:, j] = w_j x (c - o_j), Jw[:, j] = w_j
    for the joints that move b, Iw = R I R') and -m_b Jv' g to G; the payload only m_L Jv' Jv and
    -m_L Jv' g (a point mass). Joint k moves a point of b as w_k x (p - o_k), which gives dJv, dJw
    and dIw = [w_k]x Iw - Iw [w_k]x in closed form; with T = m dJv' Jv + dJw' Iw Jw + Jw' [w_k]x Iw Jw,
    dM/dq_k = sum_b T + T'. A joint that does not move b gives zero columns and moves none of b's
    joints either, so it is skipped.
    """
    # chain fields read once: each attribute access of the named tuple costs a reference count
    affects, jbody, mass, com, inertia, g = (chain.affects, chain.jbody, chain.mass, chain.com, chain.inertia,
                                             chain.gravity)
    nb = chain.parent.shape[0]
    nj = jbody.shape[0]
    # one scratch allocation (numba allocations cost more than these products): per joint column j,
    # S[0] = Jv, S[1] = Iw Jw, S[2] = dJv, S[3] = dJw, S[4] = [w_k]x Iw Jw; Jw[:, j] is w_j itself
    S = np.empty((5, nj, 3), dtype=R.dtype)
    Iw = np.empty((3, 3), dtype=R.dtype)  # R I R' of the current body
    for b in range(nb):
        payload = b == chain.payload
        m = 1.0 if payload else mass[b]
        c0 = p[b, 0] + (R[b, 0, 0] * com[b, 0] + R[b, 0, 1] * com[b, 1] + R[b, 0, 2] * com[b, 2])
        c1 = p[b, 1] + (R[b, 1, 0] * com[b, 0] + R[b, 1, 1] * com[b, 1] + R[b, 1, 2] * com[b, 2])
        c2 = p[b, 2] + (R[b, 2, 0] * com[b, 0] + R[b, 2, 1] * com[b, 1] + R[b, 2, 2] * com[b, 2])
        _world_inertia(R, inertia, b, Iw)
        for j in range(nj):
            if affects[j, b] > 0:
                d0, d1, d2 = c0 - o[j, 0], c1 - o[j, 1], c2 - o[j, 2]
                S[0, j, 0] = w[j, 1] * d2 - w[j, 2] * d1
                S[0, j, 1] = w[j, 2] * d0 - w[j, 0] * d2
                S[0, j, 2] = w[j, 0] * d1 - w[j, 1] * d0
                for i in range(3):
                    S[1, j, i] = Iw[i, 0] * w[j, 0] + Iw[i, 1] * w[j, 1] + Iw[i, 2] * w[j, 2]
        for i in range(nj):
            if affects[i, b] == 0:
                continue
            for j in range(i, nj):  # M is symmetric
                if affects[j, b] == 0:
                    continue
                sv = S[0, i, 0] * S[0, j, 0] + S[0, i, 1] * S[0, j, 1] + S[0, i, 2] * S[0, j, 2]
                if payload:
                    ML[i, j] += sv
                    if j != i:
                        ML[j, i] += sv
                else:
                    mij = m * sv + (w[i, 0] * S[1, j, 0] + w[i, 1] * S[1, j, 1] + w[i, 2] * S[1, j, 2])
                    Mc[i, j] += mij
                    if j != i:
                        Mc[j, i] += mij
            gi = -(S[0, i, 0] * g[0] + S[0, i, 1] * g[1] + S[0, i, 2] * g[2])
            if payload:
                GL[i] += gi
            else:
                Gc[i] += m * gi
        if not derivatives:
            continue
        for k in range(nj):
            if affects[k, b] == 0:
                continue
            wk0, wk1, wk2 = w[k, 0], w[k, 1], w[k, 2]
            e0, e1, e2 = c0 - o[k, 0], c1 - o[k, 1], c2 - o[k, 2]
            dc0, dc1, dc2 = wk1 * e2 - wk2 * e1, wk2 * e0 - wk0 * e2, wk0 * e1 - wk1 * e0
            for j in range(nj):
                if affects[j, b] == 0:
                    continue
                # joint j's axis and anchor move with joint k only if k is above j
                s = affects[k, jbody[j]]
                dw0 = (wk1 * w[j, 2] - wk2 * w[j, 1]) * s
                dw1 = (wk2 * w[j, 0] - wk0 * w[j, 2]) * s
                dw2 = (wk0 * w[j, 1] - wk1 * w[j, 0]) * s
                f0, f1, f2 = o[j, 0] - o[k, 0], o[j, 1] - o[k, 1], o[j, 2] - o[k, 2]
                do0 = (wk1 * f2 - wk2 * f1) * s
                do1 = (wk2 * f0 - wk0 * f2) * s
                do2 = (wk0 * f1 - wk1 * f0) * s
                d0, d1, d2 = c0 - o[j, 0], c1 - o[j, 1], c2 - o[j, 2]
                u0, u1, u2 = dc0 - do0, dc1 - do1, dc2 - do2
                S[2, j, 0] = (dw1 * d2 - dw2 * d1) + (w[j, 1] * u2 - w[j, 2] * u1)
                S[2, j, 1] = (dw2 * d0 - dw0 * d2) + (w[j, 2] * u0 - w[j, 0] * u2)
                S[2, j, 2] = (dw0 * d1 - dw1 * d0) + (w[j, 0] * u1 - w[j, 1] * u0)
                S[3, j, 0], S[3, j, 1], S[3, j, 2] = dw0, dw1, dw2
                S[4, j, 0] = wk1 * S[1, j, 2] - wk2 * S[1, j, 1]
                S[4, j, 1] = wk2 * S[1, j, 0] - wk0 * S[1, j, 2]
                S[4, j, 2] = wk0 * S[1, j, 1] - wk1 * S[1, j, 0]
            for i in range(nj):
                if affects[i, b] == 0:
                    continue
                for j in range(i, nj):  # T + T' is symmetric
                    if affects[j, b] == 0:
                        continue
                    tij = m * (S[2, i, 0] * S[0, j, 0] + S[2, i, 1] * S[0, j, 1] + S[2, i, 2] * S[0, j, 2])
                    tji = m * (S[2, j, 0] * S[0, i, 0] + S[2, j, 1] * S[0, i, 1] + S[2, j, 2] * S[0, i, 2])
                    if not payload:
                        tij += (S[3, i, 0] * S[1, j, 0] + S[3, i, 1] * S[1, j, 1] + S[3, i, 2] * S[1, j, 2]
                                + w[i, 0] * S[4, j, 0] + w[i, 1] * S[4, j, 1] + w[i, 2] * S[4, j, 2])
                        tji += (S[3, j, 0] * S[1, i, 0] + S[3, j, 1] * S[1, i, 1] + S[3, j, 2] * S[1, i, 2]
                                + w[j, 0] * S[4, i, 0] + w[j, 1] * S[4, i, 1] + w[j, 2] * S[4, i, 2])
                    dM = dML if payload else dMc
                    dM[k, i, j] += tij + tji
                    if j != i:
                        dM[k, j, i] += tij + tji


@njit(cache=True, inline='always')
def _cylinder_terms(chain, q, R, p, w, o):
    """(x, dxdq): x = L(q) - L0 [m] and dx/dq (ncyl, nj) [m/rad] from the kinematics at q: dL/dq_k = d' (dp_rod -
    dp_base) / L; a motor's x = gear q_j [rad] and dx/dq = gear e_j."""
    pin_body, pin_pos, affects, L0 = chain.pin_body, chain.pin_pos, chain.affects, chain.L0
    nc = L0.shape[0]
    nj = chain.jbody.shape[0]
    x = np.empty(nc, dtype=q.dtype)
    dx = np.empty((nc, nj), dtype=q.dtype)
    dt = R.dtype
    pts = np.empty((2, 3), dtype=dt)
    dpts = np.empty((2, nj, 3), dtype=dt)
    for c in range(nc):
        jm = chain.motor_joint[c]
        if jm >= 0:
            x[c] = chain.gear[c] * q[jm]
            for k in range(nj):
                dx[c, k] = chain.gear[c] if k == jm else 0.0
            continue
        for e in range(2):
            b = pin_body[c, e]
            if b < 0:
                for i in range(3):
                    pts[e, i] = pin_pos[c, e, i]
            else:
                for i in range(3):
                    pts[e, i] = p[b, i] + (R[b, i, 0] * pin_pos[c, e, 0] + R[b, i, 1] * pin_pos[c, e, 1]
                                           + R[b, i, 2] * pin_pos[c, e, 2])
            for k in range(nj):
                if b >= 0 and affects[k, b] > 0:
                    e0, e1, e2 = pts[e, 0] - o[k, 0], pts[e, 1] - o[k, 1], pts[e, 2] - o[k, 2]
                    dpts[e, k, 0] = w[k, 1] * e2 - w[k, 2] * e1
                    dpts[e, k, 1] = w[k, 2] * e0 - w[k, 0] * e2
                    dpts[e, k, 2] = w[k, 0] * e1 - w[k, 1] * e0
                else:
                    for i in range(3):
                        dpts[e, k, i] = 0.0
        v0, v1, v2 = pts[1, 0] - pts[0, 0], pts[1, 1] - pts[0, 1], pts[1, 2] - pts[0, 2]
        L = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        x[c] = L - L0[c]
        for k in range(nj):
            dx[c, k] = (v0 * (dpts[1, k, 0] - dpts[0, k, 0]) + v1 * (dpts[1, k, 1] - dpts[0, k, 1])
                        + v2 * (dpts[1, k, 2] - dpts[0, k, 2])) / L
    return x, dx


@njit(cache=True, inline='always')
def _model_terms(chain, q, derivatives):
    """Kinematics once, then Mc, ML, Gc, GL and (if ``derivatives``) dMc, dML; dM is (0,0,0) otherwise."""
    nb = chain.parent.shape[0]
    nj = chain.jbody.shape[0]
    dt = q.dtype
    R = np.empty((nb, 3, 3), dtype=dt)
    p = np.empty((nb, 3), dtype=dt)
    w = np.zeros((nj, 3), dtype=dt)
    o = np.zeros((nj, 3), dtype=dt)
    _forward_kinematics(chain, q, R, p, w, o)
    Mc = np.zeros((nj, nj), dtype=dt)
    ML = np.zeros((nj, nj), dtype=dt)
    Gc = np.zeros(nj, dtype=dt)
    GL = np.zeros(nj, dtype=dt)
    nd = nj if derivatives else 0
    dMc = np.zeros((nd, nd, nd), dtype=dt)
    dML = np.zeros((nd, nd, nd), dtype=dt)
    _body_terms(chain, R, p, w, o, Mc, ML, Gc, GL, dMc, dML, derivatives)
    return R, p, w, o, Mc, ML, Gc, GL, dMc, dML


@njit(cache=True)
def mass_gravity_terms(chain, q):
    """(Mc, ML, Gc, GL): M(q) = Mc + ML m_L (eq. 2) and G(q) = Gc + GL m_L from one kinematics pass
    (what :func:`mass_matrix_terms` and :func:`gravity_terms` return: one compiled body for both)."""
    if chain.dyad.shape[0] > 0:
        Mc, ML, Gc, GL, _, _, _, _ = closed_chain_terms(chain, q)
        return Mc, ML, Gc, GL
    _, _, _, _, Mc, ML, Gc, GL, _, _ = _model_terms(chain, q, False)
    return Mc, ML, Gc, GL


@njit(cache=True)
def mass_matrix_terms(chain, q):
    """(Mc, ML): M(q) = Mc + ML m_L (eq. 2)."""
    Mc, ML, _, _ = mass_gravity_terms(chain, q)
    return Mc, ML


@njit(cache=True)
def mass_matrix_derivatives(chain, q):
    """(dMc, dML), each (nj, nj, nj) with dM[k] = dM/dq_k, in closed form."""
    if chain.dyad.shape[0] > 0:
        _, _, _, _, _, _, dMc, dML = closed_chain_terms(chain, q)
        return dMc, dML
    _, _, _, _, _, _, _, _, dMc, dML = _model_terms(chain, q, True)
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
    _, _, Gc, GL = mass_gravity_terms(chain, q)
    return Gc, GL


@njit(cache=True)
def cylinder_geometry(chain, q):
    """(x, dxdq): cylinder displacements x = L(q) - L0 [m] and dx/dq (ncyl, n) [m/rad]."""
    if chain.dyad.shape[0] > 0:
        _, _, _, _, x, dx, _, _ = closed_chain_terms(chain, q)
        return x, dx
    R, p, w, o = kinematics(chain, q)
    x, dx = _cylinder_terms(chain, q, R, p, w, o)
    return x, dx


@njit(cache=True)
def rigid_body_terms(chain, q, qd):
    """Everything the ARC laws need at one state, from one kinematics pass (eqs. 1-3).

    Returns (Mc, ML, Cc, CL, Gc, GL, x, dxdq): the same arrays as :func:`mass_matrix_terms`,
    :func:`coriolis_terms`, :func:`gravity_terms` and :func:`cylinder_geometry`. q and qd share a
    dtype (float64 or complex128).
    """
    Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = rigid_body_terms_dm(chain, q, qd)
    return Mc, ML, Cc, CL, Gc, GL, x, dx


@njit(cache=True)
def rigid_body_terms_dm(chain, q, qd):
    """:func:`rigid_body_terms` and the mass-matrix derivatives it is built from: (Mc, ML, Cc, CL, Gc, GL,
    x, dxdq, dMc, dML), dM[k] = dM/dq_k (what the kernels call: one compiled body for both)."""
    Mc, ML, Gc, GL, x, dx, dMc, dML = configuration_terms(chain, q)
    return Mc, ML, christoffel_matrix(dMc, qd), christoffel_matrix(dML, qd), Gc, GL, x, dx, dMc, dML


@njit(cache=True)
def configuration_terms(chain, q):
    """The terms of :func:`rigid_body_terms_dm` that depend on q alone, from one kinematics pass: (Mc, ML, Gc,
    GL, x, dxdq, dMc, dML). C(q, qd) is ``christoffel_matrix(dM, qd)`` of them, for any qd."""
    if chain.dyad.shape[0] > 0:
        return closed_chain_terms(chain, q)
    R, p, w, o, Mc, ML, Gc, GL, dMc, dML = _model_terms(chain, q, True)
    x, dx = _cylinder_terms(chain, q, R, p, w, o)
    return Mc, ML, Gc, GL, x, dx, dMc, dML


class ArmDynamics:
    """The analytic model of a machine (Drake habit: the equations are member functions over a parameter set).

    Built from a compiled model (:func:`chain_from_model`); the payload mass is an argument of
    every method, never read from the model, so the controllers can evaluate it at an estimate.
    """

    def __init__(self, m: mujoco.MjModel, params: ArmParams | None = None):
        self.params = default_params() if params is None else params
        self.chain = chain_from_model(m)
        self.tree_joints = tree_joints(m)   # model ids of the chain's joints (a closed chain's dyads after q's)

    @property
    def closed(self) -> bool:
        """The machine has loops (its dyads' angles follow from q)."""
        return self.chain.dyad.shape[0] > 0

    def tree_state(self, q, qd=None):
        """(angles, velocities) of every joint of :attr:`tree_joints` at the machine's q, qd (velocities None
        without qd): a closed chain's dyads where they close its loops."""
        q = self._q(q)
        if not self.closed:
            return q.copy(), None if qd is None else self._q(qd).copy()
        qt = tree_angles(self.chain, q)
        return qt, None if qd is None else tree_projection(self.chain, q) @ self._q(qd)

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
