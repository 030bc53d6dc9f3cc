"""The coordinated laws' one pass through the kinematics per sample (controllers/arc_core.py).

A law takes its float rigid-body terms at (q, qd) from the real parts of the complex-step pass at
q + i h qd, C(q, qd) and the rate of P_Ld from the same pass, and W = dP_Ld/dqd in closed form. Checked
here against what the laws computed before, separately: the float pass
(``rigid_body_terms_dm(chain, q, qd)``), the complex pass through ``rigid_body_terms_dm`` at
(q + i h dq, qd + i h dqd) followed by eq. (11), and the complex step along each qd_j. Bit for bit:
the study's runs are unchanged by the one pass (tests/verify/test_regression.py, and the committed
study table, tests/reports/test_docs_tables.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_controllers.arc_core import (
    CS_STEP,
    configuration_pass,
    real_terms,
    step1_errors,
    virtual_control_from_pass,
    virtual_control_qd_jacobian,
    virtual_control_terms,
)
from hydroarc_mj.arm.dynamics import christoffel_matrix, rigid_body_terms_dm
from hydroarc_mj.control.controller import nominal_model

NAMES = ("Mc", "ML", "Cc", "CL", "Gc", "GL", "x", "dx", "dMc", "dML")
ZERO_BOUND = 1e-60   # what an exact float zero may come out as: the dropped h^2 terms, relative 1e-60
CLOSED_RTOL = 1e-28  # a closed chain's real parts against its float terms, of each term's largest entry


@pytest.fixture(scope="module", params=["arm", "excavator"])
def chain(request):
    return nominal_model(machine=None if request.param == "arm" else request.param).dynamics.chain


def states(chain, count, seed=0):
    """Random states, directions, parameters, references and gains of the chain's n joints."""
    rng = np.random.default_rng(seed)
    n = chain.indep.shape[0]
    for _ in range(count):
        yield dict(q=rng.uniform(-0.8, 0.8, n), qd=rng.uniform(-2, 2, n), dqd=rng.uniform(-20, 20, n),
                   th=np.r_[rng.uniform(0, 60), rng.uniform(-500, 500, n)], dth=rng.uniform(-50, 50, n + 1),
                   ref=rng.uniform(-1, 1, (4, n)), k1=rng.uniform(20, 200), K2=rng.uniform(100, 5000, n),
                   Ks2=rng.uniform(0, 2000, n))


def test_the_real_parts_of_the_pass_are_the_float_terms(chain):
    """Bit for bit where the float term is nonzero; an exact zero below 1e-60 (a product of two imaginary
    parts, h^2 relative, where the float product is zero). Through a closed chain's loop (the excavator's bucket
    four-bar) entries that are round-off in both (1e-14 of the term's size) may differ by the h^2 terms: there
    within CLOSED_RTOL of each term's largest entry (measured: at most 1.4e-34, in 241 of 2000 arrays)."""
    zeros = 0
    closed = chain.dyad.shape[0] > 0
    for s in states(chain, 200):
        float_terms = rigid_body_terms_dm(chain, s["q"], s["qd"])
        from_pass = real_terms(configuration_pass(chain, s["q"], s["qd"]), s["qd"])
        for name, f, p in zip(NAMES, float_terms, from_pass):
            if closed:
                np.testing.assert_allclose(p, f, rtol=0, atol=CLOSED_RTOL * np.max(np.abs(f)), err_msg=name)
                continue
            nz = f != 0.0
            np.testing.assert_array_equal(p[nz], f[nz], err_msg=name)
            assert np.all(np.abs(p[~nz]) < ZERO_BOUND), name
            zeros += int(np.sum(~nz))
    assert closed or zeros > 0   # the dx off-diagonals of the arm's cylinders, the payload's zero entries


def test_the_rate_from_the_pass_is_the_complex_pass_through_the_whole_model(chain):
    """P_Ld and its rate from the pass along dq, with the velocity's direction given after it, equal the
    complex step through rigid_body_terms_dm at (q + i h dq, qd + i h dqd) and eq. (11), bit for bit."""
    h = CS_STEP
    for s in states(chain, 100, seed=1):
        q, qd, dqd, th, dth, (r0, r1, r2, r3) = s["q"], s["qd"], s["dqd"], s["th"], s["dth"], s["ref"]
        gains = (s["k1"], s["K2"], s["Ks2"])
        P, rate = virtual_control_from_pass(configuration_pass(chain, q, qd), qd, dqd, th, dth, r0, r1, r2, r1, r2,
                                            r3, *gains)
        qc, qdc = q + 1j * h * qd, qd + 1j * h * dqd
        Mc, ML, Cc, CL, Gc, GL, x, dx, _, _ = rigid_body_terms_dm(chain, qc, qdc)
        ref = (r0 + 1j * h * r1, r1 + 1j * h * r2, r2 + 1j * h * r3)
        Pc = virtual_control_terms(Mc, ML, Cc, CL, Gc, GL, dx, qc, qdc, th + 1j * h * dth, *ref, *gains)
        np.testing.assert_array_equal(P, Pc.real)
        np.testing.assert_array_equal(rate, Pc.imag / h)


def test_the_closed_form_qd_jacobian_is_the_complex_step_bit_for_bit(chain):
    """W = (dx/dq)^-1 [C(q, qd_r) - k1 M - K2 - Ks2] against the complex step of eq. (11) along each qd_j
    from the float terms (what the overparametrizing law took before), and against the closed form in
    plain float arithmetic (4e-16 of the largest entry apart: the complex step's rounding)."""
    h = CS_STEP
    for s in states(chain, 100, seed=2):
        q, qd, th, (r0, r1, r2, _) = s["q"], s["qd"], s["th"], s["ref"]
        k1, K2, Ks2 = s["k1"], s["K2"], s["Ks2"]
        Mc, ML, _, _, Gc, GL, _, dx, dMc, dML = rigid_body_terms_dm(chain, q, qd)
        W = virtual_control_qd_jacobian(Mc, ML, dMc, dML, dx, q, qd, th, r0, r1, r2, k1, K2, Ks2)
        n = q.shape[0]
        step = np.empty((n, n))
        for j in range(n):
            qdc = qd + 1j * h * np.eye(n)[j]
            Cc, CL = christoffel_matrix(dMc + 0j, qdc), christoffel_matrix(dML + 0j, qdc)
            step[:, j] = virtual_control_terms(Mc, ML, Cc, CL, Gc, GL, dx, q, qdc, th, r0, r1, r2, k1, K2, Ks2).imag / h
        np.testing.assert_array_equal(W, step)
        qr1 = step1_errors(q, qd, r0, r1, r2, k1)[2]
        m = th[0]
        plain = (christoffel_matrix(dMc, qr1) + m * christoffel_matrix(dML, qr1) - k1 * (Mc + m * ML)
                 - np.diag(K2 + Ks2)) / np.diag(dx)[:, None]
        np.testing.assert_allclose(W, plain, rtol=0, atol=1e-14 * np.max(np.abs(plain)))
