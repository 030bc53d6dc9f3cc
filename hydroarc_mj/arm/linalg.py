"""Small dense linear algebra for machines of any number of joints n, in float or complex arithmetic.

The controllers solve n x n systems with mass matrices and take exact complex-step derivatives through
the determinant and the adjugate of M = Mc + ML m_L (paper eq. 4), so everything here is compiled with
numba, written in scalar loops (on small arrays numba's ``@`` calls BLAS, and in complex arithmetic that
call and its temporaries cost more than the products themselves: see :mod:`hydroarc_mj.arm.dynamics`)
and generic in dtype (a float64 or complex128 argument gives a result of the same dtype; the arguments
of one call share a dtype).

* :func:`solve`: x with A x = b, LU with partial pivoting. For n = 3 it performs the very floating-point
  operations of :func:`hydroarc_mj.arm.dynamics.solve3`, in the same order (the same loops with n for
  3), so its results are bit for bit those of ``solve3``.
* :func:`det_adj_poly`: the coefficients of |Mc + m ML| (degree n) and adj(Mc + m ML) (degree n - 1) as
  polynomials in m. For n = 3 the closed form of :func:`hydroarc_mj.arm.dynamics.det_adj_terms` (bit for
  bit the same numbers); for any other n the expansion of each determinant over its rows (see
  :func:`det_adj_poly`): exact in exact arithmetic for any Mc and ML, and in floating point as accurate
  as an LU determinant of M itself (measured against exact rational arithmetic: 4e-15 relative for
  n = 4, 5, where the Faddeev-LeVerrier recursion on Mc^-1 ML, tried first, lost up to 1e-10 to the
  cancellation of its power sums when M_L is of low rank, as a point payload's is).

Nothing here imports MuJoCo or the rest of the package. numba's cache does not see edits to this file
from the modules that call into it: after changing it, clear their caches (``__pycache__/*.nbi``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def solve(A, b):
    """x with A x = b for an n x n A: LU with partial pivoting, as LAPACK's gesv, without its call overhead.

    A and b are not modified. An exactly singular A raises ZeroDivisionError (numba's error model);
    the callers pass mass matrices plus positive diagonals, which are positive definite. For n = 3 the
    operations and their order are those of :func:`hydroarc_mj.arm.dynamics.solve3`.
    """
    n = A.shape[0]
    U = A.copy()
    x = b.copy()
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(U[r, col]) > abs(U[piv, col]):
                piv = r
        if piv != col:
            for c in range(n):
                U[col, c], U[piv, c] = U[piv, c], U[col, c]
            x[col], x[piv] = x[piv], x[col]
        for r in range(col + 1, n):
            f = U[r, col] / U[col, col]
            for c in range(col + 1, n):
                U[r, c] -= f * U[col, c]
            x[r] -= f * x[col]
    for r in range(n - 1, -1, -1):
        s = x[r]
        for c in range(r + 1, n):
            s -= U[r, c] * x[c]
        x[r] = s / U[r, r]
    return x


# ----------------------------------------------------------------------------- n = 3: the closed form
@njit(cache=True)
def det3(A):
    """|A| of a 3x3 by cofactors along the first row (the operations of ``dynamics.det3``)."""
    return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
            - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))


@njit(cache=True)
def adj3(A):
    """Adjugate of a 3x3 (transpose of the cofactor matrix, A adj(A) = |A| I; the operations of ``dynamics.adj3``)."""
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


@njit(cache=True)
def det_adj_3x3(Mc, ML):
    """det_adj_poly for 3x3: det is cubic and adj quadratic in the entries (``dynamics.det_adj_terms``)."""
    I = np.zeros(4, dtype=Mc.dtype)
    Mbar = np.zeros((3, 3, 3), dtype=Mc.dtype)
    aC = adj3(Mc)
    aL = adj3(ML)
    aS = adj3(Mc + ML)
    I[0] = det3(Mc)
    # trace(aC ML) and trace(Mc aL)
    t1 = 0.0 * I[0]
    t2 = 0.0 * I[0]
    for i in range(3):
        for k in range(3):
            t1 += aC[i, k] * ML[k, i]
            t2 += Mc[i, k] * aL[k, i]
    I[1] = t1
    I[2] = t2
    I[3] = det3(ML)
    for i in range(3):
        for j in range(3):
            Mbar[0, i, j] = aC[i, j]
            Mbar[1, i, j] = aS[i, j] - aC[i, j] - aL[i, j]
            Mbar[2, i, j] = aL[i, j]
    return I, Mbar


# ----------------------------------------------------------------------------- any n
@njit(cache=True)
def _det_in_place(T, k, one):
    """|T[:k, :k]| by LU with partial pivoting, overwriting T (``one``, 1 of T's dtype, for k = 0)."""
    d = one
    for col in range(k):
        piv = col
        for r in range(col + 1, k):
            if abs(T[r, col]) > abs(T[piv, col]):
                piv = r
        if piv != col:
            for c in range(k):
                T[col, c], T[piv, c] = T[piv, c], T[col, c]
            d = -d
        p = T[col, col]
        if p == 0.0:
            return 0.0 * d
        d = d * p
        for r in range(col + 1, k):
            f = T[r, col] / p
            for c in range(col + 1, k):
                T[r, c] -= f * T[col, c]
    return d


@njit(cache=True)
def _pencil_det_coefficients(Mc, ML, rows, cols, k, T, one, out):
    """out[0..k] += the coefficients in m of |(Mc + m ML)[rows, cols]| (k of each), by the expansion of the
    determinant, multilinear in its rows, over the 2^k ways of taking each row from Mc or from m ML."""
    for mask in range(1 << k):
        power = 0
        for a in range(k):
            from_l = (mask >> a) & 1
            power += from_l
            for b in range(k):
                if from_l:
                    T[a, b] = ML[rows[a], cols[b]]
                else:
                    T[a, b] = Mc[rows[a], cols[b]]
        out[power] += _det_in_place(T, k, one)


@njit(cache=True)
def det_adj_expansion(Mc, ML):
    """det_adj_poly for any n by the row expansion of the determinants (see :func:`det_adj_poly`)."""
    n = Mc.shape[0]
    dt = Mc.dtype
    I = np.zeros(n + 1, dtype=dt)
    Mbar = np.zeros((n, n, n), dtype=dt)
    T = np.empty((max(n, 1), max(n, 1)), dtype=dt)
    one = I[0] + 1.0
    idx = np.arange(n)
    _pencil_det_coefficients(Mc, ML, idx, idx, n, T, one, I)
    # adj(M)[i, j] = (-1)^(i + j) |M without row j and column i|
    rows = np.empty(max(n - 1, 1), dtype=np.int64)
    cols = np.empty(max(n - 1, 1), dtype=np.int64)
    coef = np.empty(n, dtype=dt)
    for i in range(n):
        for j in range(n):
            a = 0
            for r in range(n):
                if r != j:
                    rows[a] = r
                    a += 1
            a = 0
            for c in range(n):
                if c != i:
                    cols[a] = c
                    a += 1
            for d in range(n):
                coef[d] = 0.0
            _pencil_det_coefficients(Mc, ML, rows, cols, n - 1, T, one, coef)
            sign = 1.0 if (i + j) % 2 == 0 else -1.0
            for d in range(n):
                Mbar[d, i, j] = sign * coef[d]
    return I, Mbar


@njit(cache=True)
def det_adj_poly(Mc, ML):
    """Coefficients of |M| and adj M as polynomials in m for M = Mc + m ML (n x n; paper eq. 4).

    Returns (I, Mbar): I (n + 1,) with |M| = sum_k I[k] m^k, and Mbar (n, n, n) with adj M =
    sum_k Mbar[k] m^k. Mc and ML share a dtype (float64 or complex128; the result has it).

    n = 3: the closed form (det cubic, adj quadratic in the entries), bit for bit
    :func:`hydroarc_mj.arm.dynamics.det_adj_terms`. Any other n: a determinant is linear in each row, so
    |Mc + m ML| = sum over the 2^n subsets S of the rows of m^|S| |A_S|, A_S with the rows in S taken
    from ML and the others from Mc: I[k] is the sum of |A_S| over the subsets of k rows (each |A_S| by LU
    with partial pivoting). adj(M)[i, j] = (-1)^(i+j) |M without row j and column i| is the same
    expansion of an (n-1) x (n-1) pencil. Exact in exact arithmetic for any Mc and ML (neither need be
    invertible), n^2 2^(n-1) small LU determinants in all: meant for the few joints of a machine
    (n = 6: about 2300 determinants of 5 x 5). Every step is a rational function of the entries (the
    pivot choices are fixed by the real parts), so complex-step derivatives through it are exact.
    """
    if Mc.shape[0] == 3:
        return det_adj_3x3(Mc, ML)
    return det_adj_expansion(Mc, ML)
