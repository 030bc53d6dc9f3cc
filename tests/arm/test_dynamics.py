"""The analytic model (hydroarc_mj.arm.dynamics) against MuJoCo's own algorithms (Drake acrobot habit).

At 120 random states (q uniform in the joint ranges, qd ~ N(0, 1) rad/s, payload uniform in
[0, 60] kg): M vs mj_fullM, C qd + G vs qfrc_bias, dx/dq vs the actuator moments and central
differences of the tendon lengths, dM/dq_k vs central differences of mj_fullM, skew symmetry of
dM/dt - 2C, G vs the gradient of MuJoCo's potential energy, and the det/adj polynomials of eq. (4)
vs numpy. Tolerances ~1e-9 relative (central differences with step 1e-5 carry ~1e-10).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hydroarc_mj import ArmDynamics
from hydroarc_mj.arm.model import ModelIds, build_model, set_payload

N_STATES = 120
EPS = 1e-5  # central-difference step [rad]
RTOL = 1e-9


@pytest.fixture(scope="module")
def setup(frictionless):
    m = build_model(frictionless, payload=0.0)
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    ids = ModelIds(m)
    dyn = ArmDynamics(m, frictionless)
    rng = np.random.default_rng(20240611)
    lo, hi = m.jnt_range[ids.joints].T
    states = [(rng.uniform(lo, hi), rng.standard_normal(3), rng.uniform(0.0, 60.0)) for _ in range(N_STATES)]
    return m, ids, dyn, states


def _forward(m, ids, q, qd=(0.0, 0.0, 0.0)):
    d = mujoco.MjData(m)
    d.qpos[ids.qpos] = q
    d.qvel[ids.dof] = qd
    from hydroarc_mj.arm import callbacks

    with callbacks.suspended():  # rigid body only: no actuator force enters qfrc_bias anyway
        mujoco.mj_forward(m, d)
    return d


def _full_M(m, d):
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M


def _close(a, b, scale=None, rtol=RTOL):
    scale = np.max(np.abs(b)) if scale is None else scale
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) <= rtol * scale


def _dofs(ids, M):
    """Reorder a (nv, nv) MuJoCo matrix to (swing, boom, stick)."""
    return M[np.ix_(ids.dof, ids.dof)]


def test_mass_matrix_and_bias(setup):
    m, ids, dyn, states = setup
    for q, qd, mL in states:
        set_payload(m, mL)
        d = _forward(m, ids, q, qd)
        M = _dofs(ids, _full_M(m, d))
        assert _close(dyn.mass_matrix(q, mL), M), (q, mL)
        assert _close(dyn.bias(q, qd, mL), d.qfrc_bias[ids.dof], scale=np.max(np.abs(d.qfrc_bias)) + 1.0), (q, qd, mL)
    set_payload(m, 0.0)


def test_dxdq_vs_actuator_moment_and_tendon_length(setup):
    m, ids, dyn, states = setup
    for q, _, _ in states:
        d = _forward(m, ids, q)
        dense = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(dense, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
        moment = dense[np.ix_(ids.actuators, ids.dof)]
        J = dyn.dxdq_full(q)
        assert _close(J, moment), q
        fd = np.zeros((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = EPS
            Lp = _forward(m, ids, q + e).ten_length[ids.tendons]
            Lm = _forward(m, ids, q - e).ten_length[ids.tendons]
            fd[:, k] = (Lp - Lm) / (2 * EPS)
        assert _close(J, fd, rtol=1e-8), q
        x = dyn.cylinder_x(q)
        np.testing.assert_allclose(x, d.ten_length[ids.tendons] - dyn.chain.L0, rtol=0, atol=1e-14)


def test_each_cylinder_depends_on_its_own_joint_only(setup):
    m, ids, dyn, states = setup
    lo, hi = m.jnt_range[ids.joints].T
    for q, _, _ in states:
        J = dyn.dxdq_full(q)
        assert np.all(np.abs(J - np.diag(np.diagonal(J))) < 1e-14)
        assert np.all(np.abs(np.diagonal(J)) > 0.05)  # and every cylinder does move its joint
        Lq = _forward(m, ids, q).ten_length[ids.tendons]
        for j in range(3):
            for end in (lo, hi):  # every other joint to one end of its range
                moved = end.copy()
                moved[j] = q[j]
                assert abs(dyn.cylinder_x(moved)[j] - dyn.cylinder_x(q)[j]) < 1e-14
                assert abs(_forward(m, ids, moved).ten_length[ids.tendons[j]] - Lq[j]) < 1e-14


def test_mass_matrix_derivatives_and_skew_symmetry(setup):
    m, ids, dyn, states = setup
    for q, qd, mL in states:
        set_payload(m, mL)
        dM = dyn.mass_matrix_derivatives(q, mL)
        for k in range(3):
            e = np.zeros(3)
            e[k] = EPS
            fd = (_dofs(ids, _full_M(m, _forward(m, ids, q + e)))
                  - _dofs(ids, _full_M(m, _forward(m, ids, q - e)))) / (2 * EPS)
            assert _close(dM[k], fd, scale=np.max(np.abs(dyn.mass_matrix(q, mL))), rtol=1e-8), (q, k)
        Mdot = np.einsum("kij,k->ij", dM, qd)
        N = Mdot - 2 * dyn.coriolis(q, qd, mL)
        assert _close(N + N.T, np.zeros((3, 3)), scale=np.max(np.abs(Mdot)) + 1e-300)
        # Christoffel form also makes C qd the velocity part of qfrc_bias (checked with G above)
    set_payload(m, 0.0)


def test_gravity_is_gradient_of_mujoco_potential(setup):
    m, ids, dyn, states = setup
    for q, _, mL in states:
        set_payload(m, mL)
        fd = np.zeros(3)
        for k in range(3):
            e = np.zeros(3)
            e[k] = EPS
            fd[k] = (_forward(m, ids, q + e).energy[0] - _forward(m, ids, q - e).energy[0]) / (2 * EPS)
        G = dyn.gravity(q, mL)
        assert _close(G, fd, rtol=1e-8), (q, mL, G, fd)
    set_payload(m, 0.0)


@pytest.mark.parametrize("mL", [0.0, 7.5, 30.0, 60.0])
def test_det_adj_polynomials(setup, mL):
    m, ids, dyn, states = setup
    for q, _, _ in states:
        I, Mbar = dyn.det_adj_terms(q)
        M = dyn.mass_matrix(q, mL)
        det = np.linalg.det(M)
        powers = mL ** np.arange(4)
        assert abs(I @ powers - det) <= RTOL * abs(det)
        adj = np.tensordot(powers[:3], Mbar, axes=1)
        assert _close(adj, det * np.linalg.inv(M))
        Mc, ML = dyn.mass_matrix_terms(q)
        assert abs(I[0] - np.linalg.det(Mc)) <= RTOL * abs(I[0])
        assert abs(I[3] - np.linalg.det(ML)) <= RTOL * abs(I[0]) / 60.0 ** 3
