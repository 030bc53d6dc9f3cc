"""The fast analytic-model path against a slow, straightforward reference and exact derivatives.

``hydroarc_mj.arm.dynamics`` computes the kinematics once per evaluation in scalar loops, and
``rigid_body_terms`` fuses M, C, G and dx/dq; the ARC laws (``controllers.arc_core``,
``observer_accel``, ``adjugate_model``) evaluate it in float and in complex arithmetic. Checked here
at random states, float and complex (a finite imaginary part, so every complex product counts):

* every term against ``_Reference``: the earlier formulation (world frames by matrix products,
  point Jacobians and their closed-form q-derivatives, Christoffel sum over the full dM/dq) in plain
  numpy, to 1e-12 of each array's largest entry (measured: <= 4e-15);
* independent of any shared formulation: dM/dq_k and dx/dq against complex-step derivatives of M and
  x, G against the complex-step gradient of the potential energy, skew symmetry of dM/dt - 2C;
* the controller functions against their equations written with the reference terms.

Dropping or mis-signing any term of M, C, G or dx/dq moves some entry by far more than 1e-12 of
the array's scale (each body's translational and rotational parts are O(1) of M here).
"""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_controllers import arc_core
from hydroarc_controllers.observer import observer_accel
from hydroarc_controllers.overparam import adjugate_model
from hydroarc_mj.arm import dynamics
from hydroarc_mj.control.controller import nominal_model

N_STATES = 12
RTOL = 1e-12
H = 1e-30  # complex step
Q_LO = np.array([-0.785, -0.35, -2.27])   # joint ranges of mjcf/arm.xml
Q_HI = np.array([0.785, 0.7, -0.87])


def _close(a, b, rtol=RTOL, scale=None):
    """max|a - b| <= rtol max|b| (or rtol scale), real and imaginary parts separately (complex-step
    imaginary parts are ~1e-30 of the real ones, so a complex norm would not see an error in them)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    for part in (np.real, np.imag):
        pa, pb = part(a), part(b)
        s = np.max(np.abs(pb)) if scale is None else scale
        if not np.max(np.abs(pa - pb)) <= rtol * s:
            return False
    return True


class _Reference:
    """The straightforward formulation (numpy, any dtype): slow, kept only to check the fast path."""

    def __init__(self, chain):
        self.c = chain

    @staticmethod
    def _rot(a, angle):
        x, y, z = a
        c, s = np.cos(angle), np.sin(angle)
        C = 1.0 - c
        return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                         [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                         [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])

    def kinematics(self, q):
        c = self.c
        nb, nj = len(c.parent), len(c.jbody)
        R, p = [None] * nb, [None] * nb
        w, o = np.zeros((nj, 3), q.dtype), np.zeros((nj, 3), q.dtype)
        for b in range(nb):
            par = c.parent[b]
            Rb = c.rot[b] if par < 0 else R[par] @ c.rot[b]
            pb = c.pos[b] if par < 0 else p[par] + R[par] @ c.pos[b]
            for j in range(nj):
                if c.jbody[j] == b:
                    anchor = pb + Rb @ c.jpos[j]
                    Rj = self._rot(c.jaxis[j], q[j])
                    pb = anchor + Rb @ (Rj @ -c.jpos[j])
                    Rb = Rb @ Rj
                    w[j], o[j] = Rb @ c.jaxis[j], anchor
            R[b], p[b] = Rb + 0 * q[0], pb + 0 * q[0]
        return np.array(R), np.array(p), w, o

    def terms(self, q, qd):
        """(Mc, ML, Cc, CL, Gc, GL, x, dxdq, dMc, dML)."""
        c = self.c
        nb, nj = len(c.parent), len(c.jbody)
        R, p, w, o = self.kinematics(q)
        dt = q.dtype
        Mc, ML = np.zeros((nj, nj), dt), np.zeros((nj, nj), dt)
        dMc, dML = np.zeros((nj, nj, nj), dt), np.zeros((nj, nj, nj), dt)
        Gc, GL = np.zeros(nj, dt), np.zeros(nj, dt)
        for b in range(nb):
            com = p[b] + R[b] @ c.com[b]
            aff = c.affects[:, b]
            Jv = np.stack([np.cross(w[j], com - o[j]) * aff[j] for j in range(nj)], axis=1)
            Jw = (w * aff[:, None]).T
            Iw = R[b] @ c.inertia[b] @ R[b].T
            g = -(Jv.T @ c.gravity)
            if b == c.payload:
                ML += Jv.T @ Jv
                GL += g
            else:
                Mc += c.mass[b] * Jv.T @ Jv + Jw.T @ Iw @ Jw
                Gc += c.mass[b] * g
            for k in range(nj):
                # joint k moves a point x of body b as w_k x (x - o_k), and joint j's axis and anchor alike
                s = np.array([c.affects[k, c.jbody[j]] for j in range(nj)])
                dcom = np.cross(w[k], com - o[k]) * c.affects[k, b]
                dw = np.cross(w[k], w) * s[:, None]
                do = np.cross(w[k], o - o[k]) * s[:, None]
                dJv = np.stack([(np.cross(dw[j], com - o[j]) + np.cross(w[j], dcom - do[j])) * aff[j]
                                for j in range(nj)], axis=1)
                if b == c.payload:
                    dML[k] += dJv.T @ Jv + Jv.T @ dJv
                    continue
                dJw = (dw * aff[:, None]).T
                W = np.array([[0, -w[k, 2], w[k, 1]], [w[k, 2], 0, -w[k, 0]], [-w[k, 1], w[k, 0], 0]])
                dIw = (W @ Iw - Iw @ W) * c.affects[k, b]
                dMc[k] += (c.mass[b] * (dJv.T @ Jv + Jv.T @ dJv) + dJw.T @ Iw @ Jw + Jw.T @ dIw @ Jw
                           + Jw.T @ Iw @ dJw)
        chris = lambda dM: 0.5 * (np.einsum("kij,k->ij", dM, qd) + np.einsum("jik,k->ij", dM, qd)
                                  - np.einsum("ijk,k->ij", dM, qd))
        nc = len(c.L0)
        x, dx = np.zeros(nc, dt), np.zeros((nc, nj), dt)
        for cyl in range(nc):
            pts, dpts = [], []
            for e in range(2):
                b = c.pin_body[cyl, e]
                if b < 0:
                    pts.append(c.pin_pos[cyl, e] + 0 * q[0])
                    dpts.append(np.zeros((nj, 3), dt))
                else:
                    pt = p[b] + R[b] @ c.pin_pos[cyl, e]
                    pts.append(pt)
                    dpts.append(np.array([np.cross(w[k], pt - o[k]) * c.affects[k, b] for k in range(nj)]))
            d = pts[1] - pts[0]
            L = np.sqrt(d @ d)
            x[cyl] = L - c.L0[cyl]
            dx[cyl] = (dpts[1] - dpts[0]) @ d / L
        return Mc, ML, chris(dMc), chris(dML), Gc, GL, x, dx, dMc, dML

    def potential(self, q, m_L):
        R, p, _, _ = self.kinematics(q)
        c = self.c
        V = 0.0 * q[0]
        for b in range(len(c.parent)):
            m = m_L if b == c.payload else c.mass[b]
            V = V - m * (p[b] + R[b] @ c.com[b]) @ c.gravity
        return V


@pytest.fixture(scope="module")
def setup():
    chain = nominal_model().dynamics.chain
    rng = np.random.default_rng(55)
    states = []
    for _ in range(N_STATES):
        q = rng.uniform(Q_LO, Q_HI)
        states.append(dict(q=q, qd=rng.standard_normal(3), th=np.r_[rng.uniform(0, 60), rng.uniform(-200, 200, 3)],
                           r=(q + 0.01 * rng.standard_normal(3), rng.standard_normal(3), 5 * rng.standard_normal(3)),
                           dirs=[rng.standard_normal(n) for n in (3, 3, 4, 3, 3, 3)],
                           imag=(0.05 * rng.standard_normal(3), 0.05 * rng.standard_normal(3))))
    return chain, _Reference(chain), states


def _inputs(s, dtype):
    if dtype == "float":
        return s["q"], s["qd"]
    return s["q"] + 1j * s["imag"][0], s["qd"] + 1j * s["imag"][1]


NAMES = ("Mc", "ML", "Cc", "CL", "Gc", "GL", "x", "dxdq")


@pytest.mark.parametrize("dtype", ["float", "complex"])
def test_model_terms_match_the_reference(setup, dtype):
    chain, ref, states = setup
    for s in states:
        q, qd = _inputs(s, dtype)
        want = ref.terms(q, qd)
        got = dynamics.rigid_body_terms(chain, q, qd)
        for name, a, b in zip(NAMES, got, want):
            assert a.dtype == q.dtype, name
            assert _close(a, b), (name, dtype, q)
        singles = (dynamics.mass_matrix_terms(chain, q) + dynamics.coriolis_terms(chain, q, qd)
                   + dynamics.gravity_terms(chain, q) + dynamics.cylinder_geometry(chain, q))
        for name, a, b in zip(NAMES, singles, want):
            assert _close(a, b), (name, dtype, q)
        dMc, dML = dynamics.mass_matrix_derivatives(chain, q)
        assert _close(dMc, want[8]) and _close(dML, want[9]), (dtype, q)
        for a, b in zip(dynamics.kinematics(chain, q), ref.kinematics(q)):
            assert _close(a, b), (dtype, q)


def test_derivatives_match_complex_step(setup):
    """dM/dq, G and dx/dq from the model's own values, by exact complex-step differentiation."""
    chain, ref, states = setup
    for s in states:
        q, qd, m_L = s["q"], s["qd"], s["th"][0]
        Mc, ML, Cc, CL, Gc, GL, x, dx = dynamics.rigid_body_terms(chain, q, qd)
        dMc, dML = dynamics.mass_matrix_derivatives(chain, q)
        for k in range(3):
            qc = q + 1j * H * np.eye(3)[k]
            Mcc, MLc = dynamics.mass_matrix_terms(chain, qc)
            # scales over all k: dM/dq_swing is zero (M does not depend on the swing angle)
            assert _close(dMc[k], Mcc.imag / H, scale=np.max(np.abs(dMc))), k
            assert _close(dML[k], MLc.imag / H, scale=np.max(np.abs(dML))), k
            assert _close(dx[:, k], dynamics.cylinder_geometry(chain, qc)[0].imag / H, scale=np.max(np.abs(dx))), k
            # G = dV/dq (V of the reference kinematics: only the potential is shared)
            assert abs((Gc + GL * m_L)[k] - ref.potential(qc, m_L).imag / H) <= 1e-12 * np.max(np.abs(Gc + GL * m_L))
        # dM/dt - 2C is skew for the Christoffel C
        Mdot = np.einsum("kij,k->ij", dMc + m_L * dML, qd)
        N = Mdot - 2 * (Cc + m_L * CL)
        assert np.max(np.abs(N + N.T)) <= 1e-12 * np.max(np.abs(Mdot)), q


def _virtual_control_ref(ref, q, qd, th, r0, r1, r2, k1, K2, Ks2):
    """Eq. (11) written with the reference terms."""
    Mc, ML, Cc, CL, Gc, GL, x, dx = ref.terms(q, qd)[:8]
    z1 = q - r0
    qr1 = r1 - k1 * z1
    z2 = qd - qr1
    qr2 = r2 - k1 * (qd - r1)
    m = th[0]
    tau = (Mc + ML * m) @ qr2 + (Cc + CL * m) @ qr1 + Gc + GL * m - th[1:] - (K2 + Ks2) * z2
    return tau / np.diag(dx)


GAINS = (200.0, np.array([310.0, 250.0, 240.0]), np.array([1500.0, 1500.0, 800.0]))


@pytest.mark.parametrize("dtype", ["float", "complex"])
def test_virtual_control_matches_eq11(setup, dtype):
    chain, ref, states = setup
    for s in states:
        q, qd = _inputs(s, dtype)
        th = s["th"] + (0.05j * s["dirs"][2] if dtype == "complex" else 0.0)
        r = [ri + 0j if dtype == "complex" else ri for ri in s["r"]]
        got = arc_core.virtual_control(chain, q, qd, th, *r, *GAINS)
        assert _close(got, _virtual_control_ref(ref, q, qd, th, *r, *GAINS)), (dtype, q)


def test_virtual_control_rate_matches_reference_complex_step(setup):
    chain, ref, states = setup
    for s in states:
        q, qd, th = s["q"], s["qd"], s["th"]
        d = s["dirs"]
        P, rate = arc_core.virtual_control_rate(chain, q, qd, th, *s["r"], *d, *GAINS)
        args = [a + 1j * H * da for a, da in zip((q, qd, th) + s["r"], d)]
        Pc = _virtual_control_ref(ref, *args, *GAINS)
        assert _close(P, Pc.real) and _close(rate, Pc.imag / H), q


def test_step1_regressor_matches_eq13(setup):
    chain, ref, states = setup
    k1 = GAINS[0]
    for s in states:
        q, qd = s["q"], s["qd"]
        r0, r1, r2 = s["r"]
        phi, z2 = arc_core.step1_regressor(chain, q, qd, r0, r1, r2, k1)
        Mc, ML, Cc, CL, Gc, GL = ref.terms(q, qd)[:6]
        qr1 = r1 - k1 * (q - r0)
        qr2 = r2 - k1 * (qd - r1)
        want = np.column_stack([-(ML @ qr2 + CL @ qr1 + GL), np.eye(3)])
        assert _close(phi, want) and _close(z2, qd - qr1), q


def test_observer_accel_matches_eq18(setup):
    chain, ref, states = setup
    rng = np.random.default_rng(7)
    Ko, dt = np.array([5500.0, 6000.0, 3500.0]), 1e-3
    for s in states:
        q, qd = s["q"], s["qd"]
        ydr, P_L, theta_bar = rng.standard_normal(3), rng.uniform(-2e4, 2e4, 3), s["th"] + rng.standard_normal(4)
        yddr, w, eo2 = observer_accel(chain, q, qd, ydr, P_L, theta_bar, Ko, dt)
        Mc, ML, Cc, CL, Gc, GL, x, dx = ref.terms(q, qd)[:8]
        m = theta_bar[0]
        # the model part explicit, only the gain term semi-implicit (observer_accel's docstring)
        rhs = np.diag(dx) * P_L + theta_bar[1:] - (Cc + CL * m) @ ydr - Gc - GL * m
        want = np.linalg.solve(Mc + ML * m, rhs) + np.linalg.solve(Mc + ML * m + dt * np.diag(Ko), Ko * (qd - ydr))
        assert _close(yddr, want), q
        assert _close(w, CL @ ydr + GL + ML @ want) and _close(eo2, qd - ydr), q


def test_adjugate_model_matches_eqs26_28(setup):
    """|M|, adj M and adj M (C qd + G) as polynomials in m_L, checked at four payloads with numpy."""
    chain, ref, states = setup
    for s in states:
        q, qd = s["q"], s["qd"]
        I, Idot, CG, Mbar = adjugate_model(chain, q, qd)
        Mc, ML, Cc, CL, Gc, GL = ref.terms(q, qd)[:6]
        Mc_c, ML_c = ref.terms(q + 1j * H * qd, qd + 0j)[:2]
        for m in (0.0, 7.0, 30.0, 60.0):
            M = Mc + ML * m
            det = np.linalg.det(M)
            adj = det * np.linalg.inv(M)
            powers = m ** np.arange(4)
            assert abs(powers @ I - det) <= 1e-12 * abs(det), (q, m)
            assert _close(np.einsum("i,ijk->jk", powers[:3], Mbar), adj, 1e-11), (q, m)
            assert _close(powers @ CG, adj @ ((Cc + CL * m) @ qd + Gc + GL * m), 1e-11), (q, m)
            Idot_want = np.linalg.det(Mc_c + ML_c * m).imag / H
            assert abs(powers @ Idot - Idot_want) <= 1e-11 * abs(det), (q, m)
