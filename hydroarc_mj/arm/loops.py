"""Closed chains in the analytic model: planar dyads closed by an ``<equality connect>``, in the machine's
independent joint coordinates.

A machine's bucket is usually driven through a four-bar linkage: the cylinder pushes the joint between a
rocker (hinged on the arm) and a link whose far end is pinned to the bucket. In the MJCF that is a tree (the
rocker a child of the arm, the link a child of the rocker) and an ``<equality connect>`` from the link's end to
a point on the bucket. The rocker's and the link's hinges are the loop's two dependent joints (a *dyad*); the
machine's joints (those its actuators drive, the bucket among them) are the independent coordinates q.

For the analytic model (M, C, G, dx/dq in q, eqs. 1-3 of docs/machines.md) the dyad's angles follow from q in
closed form: the link's hinge is where two circles meet in the plane of the loop, the rocker's about its pivot
and the link's about the bucket's pin, on the branch of the machine's ``home`` pose. With S = dq_tree/dq
(identity rows for the machine's joints, the dyad's from the loop's velocity constraint J S = 0), the reduced
model is the tree's projected: M = S' M_tree S, G = S' G_tree, dx/dq = dx/dq_tree S, and dM/dq_k (whose
Christoffel symbols give C) the derivative of S' M_tree S, with dS/dq_k from the derivative of J S = 0. Every
function is written for float and complex arrays, so that the controllers' complex-step derivatives run through
it (:func:`loop_angle` is the one piece that needs a complex form of its own: an angle's derivative).

The loader (:func:`find_loops`) takes loops of that kind only: each connect joins a body moved by two hinges
no actuator drives (the link's and, on its parent, the rocker's, their axes parallel) to a body they do not
move; anything else is refused with an error naming the equality or the joints.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit, types
from numba.extending import overload

from hydroarc_mj.arm.assets import HOME_KEY

#: largest distance [m] the MJCF's home pose may leave between a connect's two points (the loop as drawn)
HOME_GAP = 1e-3
#: largest |1 - w_rocker . w_link| of a dyad's hinge axes (they must be parallel: a planar loop)
AXIS_TOLERANCE = 1e-9


class Loop(NamedTuple):
    """A dyad closed by a connect, in the terms of a machine's chain (body and tree-joint indices)."""

    joints: tuple[int, int]        # tree joints of the rocker and the link (the link's body a child of the rocker's)
    bodies: tuple[int, int]        # chain bodies of the connect's points: on the link, on the driven body
    points: np.ndarray             # (2, 3) the points in their bodies' frames
    home: tuple[float, float]      # the dyad's angles in the MJCF's home pose [rad]
    sign: float                    # the branch: the side of the line pivot-pin the link's hinge lies on at home
    lengths: tuple[float, float]   # in the loop's plane: pivot to link hinge, link hinge to its point [m]


def home_qpos(m: mujoco.MjModel) -> np.ndarray:
    """The full qpos of the MJCF's ``home`` keyframe (qpos0 where it has none)."""
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    return np.array(m.key_qpos[key] if key >= 0 else m.qpos0, float)


def _point(m: mujoco.MjModel, e: int, side: int) -> tuple[int, np.ndarray]:
    """A connect's point ``side`` (0, 1): its model body and its position in that body's frame."""
    obj = int(m.eq_obj1id[e] if side == 0 else m.eq_obj2id[e])
    if int(m.eq_objtype[e]) == int(mujoco.mjtObj.mjOBJ_SITE):
        return int(m.site_bodyid[obj]), np.array(m.site_pos[obj], float)
    return obj, np.array(m.eq_data[e, 3 * side:3 * side + 3], float)


def find_loops(m: mujoco.MjModel, machine_joints: np.ndarray, home: np.ndarray) -> list[tuple]:
    """The machine's loops: for each ``<equality connect>``, (rocker joint, link joint, link-side point, other
    point) as model ids and (body, position) pairs, the link side first; ``home`` is the full qpos of the home
    pose. ValueError, naming the equality or the joints, for anything that is not a planar dyad closed by a
    connect, and for a passive joint in no loop."""
    mjoint = set(int(j) for j in machine_joints)
    passive = [j for j in range(m.njnt) if j not in mjoint]
    name = lambda t, i: mujoco.mj_id2name(m, t, i) or f"#{i}"
    J, EQ = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_EQUALITY
    for j in passive:
        if m.jnt_type[j] != int(mujoco.mjtJoint.mjJNT_HINGE):
            raise ValueError(f"joint {name(J, j)!r} is driven by no hydraulic actuator and is not a hinge: the "
                             "analytic model takes a passive joint only as a hinge of a closed chain's dyad")

    def passive_joints(body):
        out = []
        while body != 0:
            out += [j for j in range(m.njnt) if m.jnt_bodyid[j] == body and j not in mjoint]
            body = int(m.body_parentid[body])
        return out

    loops, used = [], set()
    for e in range(m.neq):
        if m.eq_type[e] != int(mujoco.mjtEq.mjEQ_CONNECT):
            raise ValueError(f"equality {name(EQ, e)!r} is not a connect: the analytic model takes closed chains "
                             "through <equality connect> only")
        (b0, x0), (b1, x1) = _point(m, e, 0), _point(m, e, 1)
        d0, d1 = passive_joints(b0), passive_joints(b1)
        if d1 and not d0:
            (b0, x0, d0), (b1, x1, d1) = (b1, x1, d1), (b0, x0, d0)
        if len(d0) != 2 or d1:
            raise ValueError(f"equality {name(EQ, e)!r}: one of its points must be on a body moved by two passive "
                             f"hinges (a rocker and a link), the other on a body they do not move; found "
                             f"{[name(J, j) for j in d0]} and {[name(J, j) for j in d1]}")
        link, rocker = d0
        if int(m.body_parentid[m.jnt_bodyid[link]]) != int(m.jnt_bodyid[rocker]) or int(m.jnt_bodyid[link]) != b0:
            raise ValueError(f"equality {name(EQ, e)!r}: its point must be on the link's body, the link a child of "
                             f"the rocker ({name(J, rocker)!r}, {name(J, link)!r})")
        if used & {link, rocker}:
            raise ValueError(f"equality {name(EQ, e)!r} closes a loop through joints another equality closes")
        used |= {link, rocker}
        loops.append((rocker, link, (b0, x0), (b1, x1)))
    free = [name(J, j) for j in passive if j not in used]
    if free:
        raise ValueError(f"joint(s) {free} are driven by no hydraulic actuator and close no loop (a passive "
                         "joint the analytic model cannot take)")
    d = mujoco.MjData(m)
    d.qpos[:] = home
    mujoco.mj_kinematics(m, d)
    for e, (rocker, link, (b0, x0), (b1, x1)) in enumerate(loops):
        w0 = d.xaxis[rocker]
        if 1.0 - float(w0 @ d.xaxis[link]) > AXIS_TOLERANCE:
            raise ValueError(f"equality {name(EQ, e)!r}: the hinges {name(J, rocker)!r} and {name(J, link)!r} must "
                             "have parallel axes of the same sense (a planar loop)")
        p0 = d.xpos[b0] + d.xmat[b0].reshape(3, 3) @ x0
        p1 = d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ x1
        if np.linalg.norm(p0 - p1) > HOME_GAP:
            raise ValueError(f"equality {name(EQ, e)!r}: its points are {np.linalg.norm(p0 - p1):.4g} m apart in the "
                             f"home pose (at most {HOME_GAP} m: draw the linkage closed at home)")
    return loops


def loop_from_model(m: mujoco.MjModel, loop: tuple, index: dict, tree_joint: dict, home: np.ndarray) -> Loop:
    """A :func:`find_loops` loop in the chain's terms: chain bodies (``index``), tree joints (``tree_joint``),
    the home angles, branch and in-plane lengths."""
    rocker, link, (b0, x0), (b1, x1) = loop
    d = mujoco.MjData(m)
    d.qpos[:] = home
    mujoco.mj_kinematics(m, d)
    w = d.xaxis[rocker]
    o_l = d.xanchor[link]
    end = d.xpos[b0] + d.xmat[b0].reshape(3, 3) @ x0
    sign = _branch(d, loop)
    lengths = (float(np.linalg.norm(_flat(w, o_l - d.xanchor[rocker]))), float(np.linalg.norm(_flat(w, end - o_l))))
    angles = (float(home[m.jnt_qposadr[rocker]]), float(home[m.jnt_qposadr[link]]))
    return Loop((tree_joint[rocker], tree_joint[link]), (index[b0], index[b1]), np.array([x0, x1]), angles, sign,
                lengths)


# ----------------------------------------------------------------------------- the dyad's angles
def loop_angle(s, c):
    """The angle whose sine and cosine are proportional to (s, c): atan2 for floats; for complex (a complex
    step) atan2 of the real parts plus i times its first-order change (exact for steps far below round-off)."""
    return np.arctan2(s, c)


@overload(loop_angle)
def _loop_angle_overload(s, c):
    if isinstance(s, types.Complex) or isinstance(c, types.Complex):
        def impl(s, c):
            sr, cr = s.real, c.real
            return np.arctan2(sr, cr) + 1j * ((cr * s.imag - sr * c.imag) / (cr * cr + sr * sr))
        return impl

    def impl(s, c):
        return np.arctan2(s, c)
    return impl


@njit(cache=True)
def _angle_about(w, a0, a1, a2, b0, b1, b2):
    """Signed angle about the unit axis w from vector a to vector b (both in the plane normal to w)."""
    c = a0 * b0 + a1 * b1 + a2 * b2
    s = w[0] * (a1 * b2 - a2 * b1) + w[1] * (a2 * b0 - a0 * b2) + w[2] * (a0 * b1 - a1 * b0)
    return loop_angle(s, c)


@njit(cache=True)
def dyad_angles(chain, R, p, w, o, qt):
    """Add to the tree angles ``qt`` (each dyad at its home angles, kinematics R, p, w, o there) each dyad's
    turn that closes its loop."""
    for lp in range(chain.dyad.shape[0]):
        jr, jl = chain.dyad[lp, 0], chain.dyad[lp, 1]
        b0, b1 = chain.loop_body[lp, 0], chain.loop_body[lp, 1]
        a, b = chain.loop_len[lp, 0], chain.loop_len[lp, 1]
        wr = w[jr]
        pin = np.empty(3, dtype=R.dtype)
        end = np.empty(3, dtype=R.dtype)
        for i in range(3):
            pin[i] = p[b1, i] + (R[b1, i, 0] * chain.loop_pos[lp, 1, 0] + R[b1, i, 1] * chain.loop_pos[lp, 1, 1]
                                 + R[b1, i, 2] * chain.loop_pos[lp, 1, 2])
            end[i] = p[b0, i] + (R[b0, i, 0] * chain.loop_pos[lp, 0, 0] + R[b0, i, 1] * chain.loop_pos[lp, 0, 1]
                                 + R[b0, i, 2] * chain.loop_pos[lp, 0, 2])
        # u: pivot to pin in the loop's plane; the link's hinge T = pivot + x u/D + sign h (w x u)/D
        g0, g1, g2 = pin[0] - o[jr, 0], pin[1] - o[jr, 1], pin[2] - o[jr, 2]
        ax = wr[0] * g0 + wr[1] * g1 + wr[2] * g2
        u0, u1, u2 = g0 - ax * wr[0], g1 - ax * wr[1], g2 - ax * wr[2]
        D = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        x = (a * a - b * b + D * D) / (2.0 * D)
        h = chain.dyad_sign[lp] * np.sqrt(a * a - x * x)
        n0, n1, n2 = wr[1] * u2 - wr[2] * u1, wr[2] * u0 - wr[0] * u2, wr[0] * u1 - wr[1] * u0
        t0, t1, t2 = (x * u0 + h * n0) / D, (x * u1 + h * n1) / D, (x * u2 + h * n2) / D   # T - pivot
        # the rocker: from its home hinge position to T; the link: from its home direction to the pin, less that
        v0, v1, v2 = o[jl, 0] - o[jr, 0], o[jl, 1] - o[jr, 1], o[jl, 2] - o[jr, 2]
        av = wr[0] * v0 + wr[1] * v1 + wr[2] * v2
        phi = _angle_about(wr, v0 - av * wr[0], v1 - av * wr[1], v2 - av * wr[2], t0, t1, t2)
        e0, e1, e2 = end[0] - o[jl, 0], end[1] - o[jl, 1], end[2] - o[jl, 2]
        ae = wr[0] * e0 + wr[1] * e1 + wr[2] * e2
        f0, f1, f2 = u0 - t0, u1 - t1, u2 - t2       # T to the pin, in the plane
        psi = _angle_about(wr, e0 - ae * wr[0], e1 - ae * wr[1], e2 - ae * wr[2], f0, f1, f2) - phi
        qt[jr] += phi
        qt[jl] += psi


# ----------------------------------------------------------------------------- the reduction
@njit(cache=True)
def _point_columns(chain, R, p, w, o, lp, side, P, J, H, sign):
    """Add sign times the Jacobian of the loop's point ``side`` (world position P) to J (3, nt) and its
    derivatives along every tree joint to H (3, nt, nt)."""
    nt = chain.jbody.shape[0]
    b = chain.loop_body[lp, side]
    aff, jbody = chain.affects, chain.jbody
    for j in range(nt):
        if aff[j, b] == 0:
            continue
        d0, d1, d2 = P[0] - o[j, 0], P[1] - o[j, 1], P[2] - o[j, 2]
        J[0, j] += sign * (w[j, 1] * d2 - w[j, 2] * d1)
        J[1, j] += sign * (w[j, 2] * d0 - w[j, 0] * d2)
        J[2, j] += sign * (w[j, 0] * d1 - w[j, 1] * d0)
        for k in range(nt):
            if aff[k, b] == 0:
                continue
            s = aff[k, jbody[j]]      # joint k moves joint j's axis and anchor
            wk0, wk1, wk2 = w[k, 0], w[k, 1], w[k, 2]
            dw0 = (wk1 * w[j, 2] - wk2 * w[j, 1]) * s
            dw1 = (wk2 * w[j, 0] - wk0 * w[j, 2]) * s
            dw2 = (wk0 * w[j, 1] - wk1 * w[j, 0]) * s
            e0, e1, e2 = P[0] - o[k, 0], P[1] - o[k, 1], P[2] - o[k, 2]
            f0, f1, f2 = o[j, 0] - o[k, 0], o[j, 1] - o[k, 1], o[j, 2] - o[k, 2]
            # dP - do_j = w_k x (P - o_k) - s w_k x (o_j - o_k)
            g0 = (wk1 * e2 - wk2 * e1) - s * (wk1 * f2 - wk2 * f1)
            g1 = (wk2 * e0 - wk0 * e2) - s * (wk2 * f0 - wk0 * f2)
            g2 = (wk0 * e1 - wk1 * e0) - s * (wk0 * f1 - wk1 * f0)
            H[0, j, k] += sign * ((dw1 * d2 - dw2 * d1) + (w[j, 1] * g2 - w[j, 2] * g1))
            H[1, j, k] += sign * ((dw2 * d0 - dw0 * d2) + (w[j, 2] * g0 - w[j, 0] * g2))
            H[2, j, k] += sign * ((dw0 * d1 - dw1 * d0) + (w[j, 0] * g1 - w[j, 1] * g0))


@njit(cache=True)
def loop_projection(chain, R, p, w, o):
    """(S, dS): S = dq_tree/dq (nt, n) and dS[k] = dS/dq_k (n, nt, n) at the closed tree's kinematics."""
    nt = chain.jbody.shape[0]
    n = chain.indep.shape[0]
    dt = R.dtype
    S = np.zeros((nt, n), dtype=dt)
    dS = np.zeros((n, nt, n), dtype=dt)
    for i in range(n):
        S[chain.indep[i], i] = 1.0
    J = np.empty((3, nt), dtype=dt)
    H = np.empty((3, nt, nt), dtype=dt)
    P = np.empty(3, dtype=dt)
    for lp in range(chain.dyad.shape[0]):
        J[:] = 0.0
        H[:] = 0.0
        for side in range(2):
            b = chain.loop_body[lp, side]
            for i in range(3):
                P[i] = p[b, i] + (R[b, i, 0] * chain.loop_pos[lp, side, 0] + R[b, i, 1] * chain.loop_pos[lp, side, 1]
                                  + R[b, i, 2] * chain.loop_pos[lp, side, 2])
            _point_columns(chain, R, p, w, o, lp, side, P, J, H, 1.0 if side == 0 else -1.0)
        jr, jl = chain.dyad[lp, 0], chain.dyad[lp, 1]
        # the dyad's rows: least squares of J_dep dq_dep = -J_ind dq (consistent: the loop's plane holds it)
        a00 = J[0, jr] * J[0, jr] + J[1, jr] * J[1, jr] + J[2, jr] * J[2, jr]
        a01 = J[0, jr] * J[0, jl] + J[1, jr] * J[1, jl] + J[2, jr] * J[2, jl]
        a11 = J[0, jl] * J[0, jl] + J[1, jl] * J[1, jl] + J[2, jl] * J[2, jl]
        det = a00 * a11 - a01 * a01
        i00, i01, i11 = a11 / det, -a01 / det, a00 / det
        for i in range(n):
            c = chain.indep[i]
            r0 = J[0, jr] * J[0, c] + J[1, jr] * J[1, c] + J[2, jr] * J[2, c]
            r1 = J[0, jl] * J[0, c] + J[1, jl] * J[1, c] + J[2, jl] * J[2, c]
            S[jr, i] = -(i00 * r0 + i01 * r1)
            S[jl, i] = -(i01 * r0 + i11 * r1)
        # d/dq_k of J S = 0: J_dep dS_k = -(dJ/dq_k) S, with dJ/dq_k = sum_m H[:, :, m] S[m, k] (the loop's
        # points move with the machine's joints and its own dyad only, whose rows of S are known now)
        for k in range(n):
            for i in range(n):
                v0 = 0.0 * J[0, 0]
                v1 = 0.0 * J[0, 0]
                v2 = 0.0 * J[0, 0]
                for j in range(nt):
                    if S[j, i] == 0:
                        continue
                    for m in range(nt):
                        if S[m, k] == 0:
                            continue
                        f = S[m, k] * S[j, i]
                        v0 += H[0, j, m] * f
                        v1 += H[1, j, m] * f
                        v2 += H[2, j, m] * f
                r0 = J[0, jr] * v0 + J[1, jr] * v1 + J[2, jr] * v2
                r1 = J[0, jl] * v0 + J[1, jl] * v1 + J[2, jl] * v2
                dS[k, jr, i] = -(i00 * r0 + i01 * r1)
                dS[k, jl, i] = -(i01 * r0 + i11 * r1)
    return S, dS


@njit(cache=True)
def _reduce_mass(S, dS, M, dM):
    nt, n = S.shape
    MS = M @ S
    Mr = S.T @ MS
    dMr = np.empty((n, n, n), dtype=S.dtype)
    dMk = np.empty((nt, nt), dtype=S.dtype)
    for k in range(n):
        dMk[:] = 0.0
        for m in range(nt):
            if S[m, k] != 0:
                dMk += dM[m] * S[m, k]
        A = dS[k].T @ MS
        dMr[k] = A + A.T + S.T @ (dMk @ S)
    return Mr, dMr


@njit(cache=True)
def reduce_terms(S, dS, Mc, ML, Gc, GL, dx, dMc, dML):
    """The tree's terms in the independent coordinates: (Mc, ML, Gc, GL, dxdq, dMc, dML) with M = S' M S,
    G = S' G, dx/dq = dx/dq_tree S and dM/dq_k = dS_k' M S + S' M dS_k + S' (sum_m dM/dq_tree_m S[m, k]) S."""
    Mc_r, dMc_r = _reduce_mass(S, dS, Mc, dMc)
    ML_r, dML_r = _reduce_mass(S, dS, ML, dML)
    return Mc_r, ML_r, S.T @ Gc, S.T @ GL, dx @ S, dMc_r, dML_r


def mujoco_projection(m: mujoco.MjModel, d: mujoco.MjData, loops: list, tree: list[int]) -> np.ndarray:
    """S = dq_tree/dq (nt, n) from MuJoCo's own point Jacobians (``mj_jac``) of each connect's points at the
    pose in ``d`` (its kinematics done), the tree's joints in the order of ``tree`` (the machine's first): the
    independent check of :func:`loop_projection`."""
    mujoco.mj_comPos(m, d)   # mj_jac reads cdof and subtree_com
    dof = m.jnt_dofadr[np.asarray(tree)]
    n = len(tree) - 2 * len(loops)
    S = np.zeros((len(tree), n))
    S[:n] = np.eye(n)
    for k, (_, _, (b0, x0), (b1, x1)) in enumerate(loops):
        J = np.zeros((3, m.nv))
        for sign, b, x in ((1.0, b0, x0), (-1.0, b1, x1)):
            jac = np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, jac, None, d.xpos[b] + d.xmat[b].reshape(3, 3) @ x, b)
            J += sign * jac
        J = J[:, dof]
        dep = [n + 2 * k, n + 2 * k + 1]
        S[dep] = -np.linalg.lstsq(J[:, dep], J[:, :n], rcond=None)[0]
    return S


def _flat(w, v):
    """v's part in the plane normal to the unit axis w."""
    return v - w * (w @ v)


def _angle(w, v1, v2) -> float:
    """Signed angle about the unit axis w from v1 to v2 (both normal to w)."""
    return float(np.arctan2(w @ np.cross(v1, v2), v1 @ v2))


def _branch(d: mujoco.MjData, loop: tuple) -> float:
    """The loop's branch in the pose of ``d`` (kinematics done): +1 where the link's hinge lies to the left of the
    line from the rocker's pivot to the pin, about the rocker's axis, else -1."""
    rocker, link, _, (b1, x1) = loop
    w = d.xaxis[rocker]
    u = _flat(w, d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ x1 - d.xanchor[rocker])
    t = _flat(w, d.xanchor[link] - d.xanchor[rocker])
    return 1.0 if float(w @ np.cross(u, t)) >= 0.0 else -1.0


def home_branches(m: mujoco.MjModel, loops: list, home: np.ndarray) -> list[float]:
    """Each loop's branch (:func:`_branch`) in the home pose: the one :func:`close_loops` keeps."""
    d = mujoco.MjData(m)
    d.qpos[:] = home
    mujoco.mj_kinematics(m, d)
    return [_branch(d, loop) for loop in loops]


def close_loops(m: mujoco.MjModel, d: mujoco.MjData, loops: list, home: np.ndarray, branches: list[float]) -> None:
    """Set each loop's dyad in ``d`` (the machine's joints already in d.qpos) to the angles that close it, on the
    home pose's branch (``branches``, :func:`home_branches`; the closed form of :func:`dyad_angles`, on MuJoCo's own
    kinematics), and leave the kinematics done there."""
    for rocker, link, _, _ in loops:
        for j in (rocker, link):
            d.qpos[m.jnt_qposadr[j]] = home[m.jnt_qposadr[j]]
    mujoco.mj_kinematics(m, d)
    for (rocker, link, (b0, x0), (b1, x1)), sign in zip(loops, branches):
        w, o_r, o_l = d.xaxis[rocker].copy(), d.xanchor[rocker].copy(), d.xanchor[link].copy()
        pin = d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ x1
        end = d.xpos[b0] + d.xmat[b0].reshape(3, 3) @ x0
        a, b = np.linalg.norm(_flat(w, o_l - o_r)), np.linalg.norm(_flat(w, end - o_l))
        u = _flat(w, pin - o_r)
        D = np.linalg.norm(u)
        x = (a * a - b * b + D * D) / (2.0 * D)
        if a * a < x * x:
            raise ValueError(f"the loop through joints {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, rocker)!r} "
                             "cannot close at this pose (its pin is out of the linkage's reach)")
        t = (x * u + sign * np.sqrt(a * a - x * x) * np.cross(w, u)) / D
        phi = _angle(w, _flat(w, o_l - o_r), t)
        psi = _angle(w, _flat(w, end - o_l), u - t) - phi
        d.qpos[m.jnt_qposadr[rocker]] += phi
        d.qpos[m.jnt_qposadr[link]] += psi
    mujoco.mj_kinematics(m, d)
