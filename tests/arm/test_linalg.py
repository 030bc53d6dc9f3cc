"""hydroarc_mj.arm.linalg: the n x n solve and the det/adj polynomials of M = Mc + m ML.

The solve against numpy's; for n = 3 the closed form of the polynomials against the row expansion every
other n takes (two independent computations), in float and complex arithmetic; for other n the polynomials
must give numpy's determinant and adjugate (det * inv) at several m, and complex-step derivatives through
them the central-difference ones. (That the paper arm's laws are the ones they were bit for bit is the
regression runs' and the study's check.)
"""

import numpy as np
import pytest

from hydroarc_mj.arm.linalg import det_adj_3x3, det_adj_expansion, det_adj_poly, solve


def _spd(rng, n, scale=1.0):
    """A well-conditioned symmetric positive definite matrix (a mass matrix without the payload)."""
    X = rng.normal(size=(n, n))
    return scale * (X @ X.T + n * np.eye(n))


def _payload(rng, n):
    """A point payload's M_L = Jv' Jv: positive semidefinite, rank <= 3."""
    Jv = rng.normal(size=(min(n, 3), n))
    return Jv.T @ Jv


def _complex(rng, A):
    return A + 1j * rng.normal(size=A.shape) * 1e-3


def test_solve_3x3_is_numpys():
    """Random 3x3 systems (general, and mass-matrix-like), float and complex, against numpy to 1e-12."""
    rng = np.random.default_rng(0)
    for k in range(300):
        A = rng.normal(size=(3, 3)) + 3 * np.eye(3) if k % 2 else _spd(rng, 3)
        b = rng.normal(size=3) * 10.0 ** rng.uniform(-3, 3)
        scale = np.max(np.abs(np.linalg.solve(A, b)))
        np.testing.assert_allclose(solve(A, b), np.linalg.solve(A, b), rtol=1e-12, atol=1e-12 * scale)
        Ac, bc = _complex(rng, A), _complex(rng, b)
        np.testing.assert_allclose(solve(Ac, bc), np.linalg.solve(Ac, bc), rtol=1e-12, atol=1e-12 * scale)


@pytest.mark.parametrize("n", [1, 2, 4, 5, 7])
def test_solve_any_n(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        A = rng.normal(size=(n, n)) + n * np.eye(n)
        b = rng.normal(size=n)
        np.testing.assert_allclose(solve(A, b), np.linalg.solve(A, b), rtol=1e-12, atol=1e-12)
        Ac, bc = _complex(rng, A), _complex(rng, b)
        np.testing.assert_allclose(solve(Ac, bc), np.linalg.solve(Ac, bc), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(A, A.copy())


def test_the_3x3_closed_form_is_the_row_expansion():
    """For three joints det_adj_poly takes the closed form of eq. (4); the row expansion of any other n gives
    the same coefficients (to 1e-12 of the largest), float and complex."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        Mc, ML = _spd(rng, 3, 10.0 ** rng.uniform(-1, 2)), _payload(rng, 3)
        for a, b in ((Mc, ML), (_complex(rng, Mc), _complex(rng, ML))):
            I, Mbar = det_adj_poly(a, b)
            I3, Mbar3 = det_adj_3x3(a, b)
            Ie, Mbare = det_adj_expansion(a, b)
            np.testing.assert_array_equal(I, I3)
            np.testing.assert_allclose(I3, Ie, rtol=0, atol=1e-12 * np.max(np.abs(Ie)))
            np.testing.assert_allclose(Mbar3, Mbare, rtol=0, atol=1e-12 * np.max(np.abs(Mbare)))


def _check_polynomials(I, Mbar, Mc, ML, n):
    assert I.shape == (n + 1,) and Mbar.shape == (n, n, n)
    for m in (0.0, 0.7, 5.0, 30.0, 60.0):
        M = Mc + m * ML
        det = np.linalg.det(M)
        adj = det * np.linalg.inv(M)
        got_det = sum(I[k] * m ** k for k in range(n + 1))
        got_adj = sum(Mbar[k] * m ** k for k in range(n))
        assert abs(got_det - det) <= 1e-12 * abs(det), (n, m, got_det, det)
        assert np.max(np.abs(got_adj - adj)) <= 1e-12 * np.max(np.abs(adj)), (n, m)


@pytest.mark.parametrize("n", [1, 2, 4, 5])
def test_det_adj_poly_any_n_is_numpy_det_and_adjugate(n):
    """|Mc + m ML| and adj(Mc + m ML) from the coefficients, against numpy at several m, to 1e-12 relative
    (float and complex, ML of rank <= 3 as a point payload's; the coefficients of |M| are >= 0 then)."""
    rng = np.random.default_rng(10 + n)
    for _ in range(10):
        Mc, ML = _spd(rng, n, 10.0 ** rng.uniform(-1, 2)), _payload(rng, n)
        I, Mbar = det_adj_poly(Mc, ML)
        _check_polynomials(I, Mbar, Mc, ML, n)
        assert np.all(I >= -1e-12 * I[0])
        Mcc, MLc = _complex(rng, Mc), _complex(rng, ML)
        Ic, Mbarc = det_adj_poly(Mcc, MLc)
        _check_polynomials(Ic, Mbarc, Mcc, MLc, n)
        # a general (non-symmetric) pencil too: the recursion needs only an invertible Mc
        A, B = rng.normal(size=(n, n)) + n * np.eye(n), rng.normal(size=(n, n))
        _check_polynomials(*det_adj_poly(A, B), A, B, n)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_complex_step_through_det_adj_poly(n):
    """d/ds of the coefficients along (dMc, dML) by the complex step equals central differences."""
    rng = np.random.default_rng(20 + n)
    Mc, ML = _spd(rng, n, 10.0), _payload(rng, n)
    dMc, dML = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    h = 1e-30
    I, Mbar = det_adj_poly(Mc + 1j * h * dMc, ML + 1j * h * dML)
    e = 1e-6
    Ip, Mp = det_adj_poly(Mc + e * dMc, ML + e * dML)
    Im, Mm = det_adj_poly(Mc - e * dMc, ML - e * dML)
    np.testing.assert_allclose(I.imag / h, (Ip - Im) / (2 * e), rtol=1e-6, atol=1e-8 * np.abs(Ip).max())
    np.testing.assert_allclose(Mbar.imag / h, (Mp - Mm) / (2 * e), rtol=1e-6, atol=1e-8 * np.abs(Mp).max())
    np.testing.assert_array_equal(I.real, det_adj_poly(Mc, ML)[0])


@pytest.mark.parametrize("n", [1, 2, 4])
def test_singular_terms_are_taken(n):
    """Neither Mc nor ML need be invertible: |0 + m I| = m^n and adj(m I) = m^(n-1) I exactly; and |Mc + m 0| =
    |Mc| with adj(Mc) alone."""
    I, Mbar = det_adj_poly(np.zeros((n, n)), np.eye(n))
    np.testing.assert_array_equal(I, np.eye(n + 1)[n])
    np.testing.assert_array_equal(Mbar[:-1], 0.0)
    np.testing.assert_array_equal(Mbar[-1], np.eye(n))
    rng = np.random.default_rng(30 + n)
    Mc = _spd(rng, n)
    I, Mbar = det_adj_poly(Mc, np.zeros((n, n)))
    np.testing.assert_allclose(I[0], np.linalg.det(Mc), rtol=1e-13)
    np.testing.assert_array_equal(I[1:], 0.0)
    np.testing.assert_allclose(Mbar[0], np.linalg.det(Mc) * np.linalg.inv(Mc), rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(Mbar[1:], 0.0)
