"""Compiled (numba) fit of the interpolating quintic B-spline (:class:`QuinticBSpline`).

The numpy :func:`cloudtraj.trajectory.bspline.basis_derivatives` and scipy's
``make_interp_spline`` are its references in the tests.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

P = 5  # the degree


@nb.njit(cache=True, nogil=True, inline="always")
def _ders_basis(
    span: int, u: float, nd: int, U: Array, ders: Array, left: Array, right: Array, ndu: Array,
    a: Array,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """``ders[k, r]`` = the k-th derivative (k <= nd) at u of the degree-5 basis function
    ``N_{span - 5 + r}``, r = 0..5, for the knot vector U (The NURBS Book, algorithm
    A2.3; valid where ``U[span] < U[span + 1]``). left, right (6,), ndu (6, 6), a (2, 6):
    scratch."""
    ndu[0, 0] = 1.0
    for j in range(1, P + 1):
        left[j] = u - U[span + 1 - j]
        right[j] = U[span + j] - u
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for j in range(P + 1):
        ders[0, j] = ndu[j, P]
    for r in range(P + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, nd + 1):
            d = 0.0
            rk = r - k
            pk = P - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else P - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    f = float(P)
    for k in range(1, nd + 1):
        for j in range(P + 1):
            ders[k, j] *= f
        f *= P - k


@nb.njit(cache=True, nogil=True)
def bspline_fit(
    ts: Array, q: Array, knots: Array, ctrl: Array, coeffs: Array
) -> None:  # pragma: no cover - compiled
    """Fit C quintic B-splines through waypoints at rest at both ends.

    ts (C, m): waypoint times from 0, strictly increasing; q (C, m, n) rad.
    Outputs: knots (C, m + 10), the clamped knot vectors; ctrl (C, m + 4, n), the control
    points, from the collocation system (values at the m times, first and second
    derivatives 0 at both ends) solved by Gaussian elimination with partial pivoting;
    coeffs (C, m - 1, n, 6), each segment's power-basis coefficients in the time since
    its start (ascending), from the basis derivatives at its left end.
    """
    C, m, n = q.shape
    N = m + 4
    A = np.empty((N, N))
    B = np.empty((N, n))
    ders = np.empty((P + 1, P + 1))
    left = np.empty(P + 1)
    right = np.empty(P + 1)
    ndu = np.empty((P + 1, P + 1))
    a = np.empty((2, P + 1))
    fact = np.array([1.0, 1.0, 2.0, 6.0, 24.0, 120.0])
    for c in range(C):
        U = knots[c]
        for k in range(P + 1):
            U[k] = ts[c, 0]
            U[m + 4 + k] = ts[c, m - 1]
        for k in range(1, m - 1):
            U[P + k] = ts[c, k]
        A[:, :] = 0.0
        B[:, :] = 0.0
        # rows: the values at the m times, then q', q'' at the start and at the end
        for k in range(m):
            span = min(k + P, m + 3)
            nd = 2 if k == 0 or k == m - 1 else 0
            _ders_basis(span, ts[c, k], nd, U, ders, left, right, ndu, a)
            for r in range(P + 1):
                A[k, span - P + r] = ders[0, r]
                if k == 0:
                    A[m, span - P + r] = ders[1, r]
                    A[m + 1, span - P + r] = ders[2, r]
                elif k == m - 1:
                    A[m + 2, span - P + r] = ders[1, r]
                    A[m + 3, span - P + r] = ders[2, r]
            for j in range(n):
                B[k, j] = q[c, k, j]
        for col in range(N):  # forward elimination, partial pivoting
            piv = col
            for r in range(col + 1, N):
                if abs(A[r, col]) > abs(A[piv, col]):
                    piv = r
            if piv != col:
                for k in range(N):
                    A[col, k], A[piv, k] = A[piv, k], A[col, k]
                for j in range(n):
                    B[col, j], B[piv, j] = B[piv, j], B[col, j]
            for r in range(col + 1, N):
                f = A[r, col] / A[col, col]
                if f != 0.0:
                    for k in range(col, N):
                        A[r, k] -= f * A[col, k]
                    for j in range(n):
                        B[r, j] -= f * B[col, j]
        for r in range(N - 1, -1, -1):  # back substitution
            for j in range(n):
                s = B[r, j]
                for k in range(r + 1, N):
                    s -= A[r, k] * ctrl[c, k, j]
                ctrl[c, r, j] = s / A[r, r]
        for s in range(m - 1):
            span = s + P
            _ders_basis(span, ts[c, s], P, U, ders, left, right, ndu, a)
            for j in range(n):
                for k in range(P + 1):
                    v = 0.0
                    for r in range(P + 1):
                        v += ders[k, r] * ctrl[c, span - P + r, j]
                    coeffs[c, s, j, k] = v / fact[k]
